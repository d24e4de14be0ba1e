"""The supervisor link: HostCommand in; FwStatus, FwTelemetry, FwPose, FwVelocity out.

The host sides of both directions are here too.

Command codes and state/fault/refusal names come from the DBC's value tables; nothing here
restates a number.

**Host counter rule.** HostCommand is event-driven and every ``omr-fw host ...`` run is a new
process whose counter starts afresh (``--counter``, default 0), so a strict alive-counter
sequence cannot hold across senders. The receiver therefore applies:

1. The E2E CRC (with the data ID of the frame's counter) must be right: this, not the counter,
   is what keeps corrupt and foreign frames out.
2. A frame more than ``session_gap_ticks`` after the last E2E-valid HostCommand frame (or the
   first one ever) starts a new sender session: its counter is accepted whatever it is.
3. Within a session any counter change is accepted (``max_delta = 15``: a lost command frame is
   no reason to refuse the next one), and an unchanged counter is REPEATED and rejected: a stuck
   or replayed frame must not start the robot twice.

A sender that sends several commands within the gap (a supervisor's heartbeat stream) simply
counts +1 per frame. Two senders interleaving within the gap can collide on a counter; the
colliding frame is rejected as REPEATED, which is why ``omr-fw host estop`` sends its frame twice
with consecutive counters by default.

**Rate limit** (``monitor.host_command_interval_s``). A Start (either kind), Resume or Reset
closer than the interval to the previous one of them that was let through is dropped and counted
in :attr:`HostCommandReceiver.rate_limited`: a host script stuck in a loop must not restart a
robot that keeps faulting, nor clear its faults faster than a person can look. Commands that
only make the robot safer or carry nothing (Stop, Pause, EmergencyStop, Heartbeat) are never
limited. A dropped command's frame was E2E-valid, so it is an accepted *frame* (the inbox counts
it as such) whose *command* the policy refused. No host frame carries a wheel speed: HostCommand
carries one of the DBC's command codes, and HostVelocity (:mod:`omr_fw.protocol.host_velocity`,
only with ``[drive] velocity_mode = true``) a body velocity that the firmware limits itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from omr_fw.errors import ProtocolError
from omr_fw.protocol.codec import MessageCodec, build_codecs, choice_code
from omr_fw.protocol.dbc import dbc_version
from omr_fw.protocol.e2e import COUNTER_MODULUS, CounterCheck, RxStatus
from omr_fw.protocol.frame_buffer import FrameBuffer

COMMAND_MESSAGE = "HostCommand"
STATUS_MESSAGE = "FwStatus"
TELEMETRY_MESSAGE = "FwTelemetry"
POSE_MESSAGE = "FwPose"
VELOCITY_MESSAGE = "FwVelocity"
#: Every message the firmware sends to the host, in the order of :class:`StatusTransmitter`.
FIRMWARE_MESSAGES = (STATUS_MESSAGE, TELEMETRY_MESSAGE, POSE_MESSAGE, VELOCITY_MESSAGE)

#: Default gap that separates two host sessions [s]: longer than a heartbeat period, shorter
#: than starting a new ``omr-fw host`` process (which imports cantools and loads the DBC).
DEFAULT_SESSION_GAP_S = 0.2
#: Repeated host frames in a row that latch the host link's counter fault.
HOST_MAX_REPEATED_IN_ROW = 3


def _codec(codecs: dict[str, MessageCodec], name: str) -> MessageCodec:
    try:
        return codecs[name]
    except KeyError:
        raise ProtocolError(f"DBC has no message {name!r}", "DBC") from None


@dataclass(frozen=True)
class HostCommandCodes:
    """``Host_Command`` values, read by name from the DBC's value table."""

    start: int
    stop: int
    emergency_stop: int
    reset: int
    heartbeat: int
    start_at_start_pose: int
    pause: int
    resume: int
    go_to_start: int
    names: dict[int, str]

    @classmethod
    def from_codec(cls, codec: MessageCodec) -> HostCommandCodes:
        """Codes of the ``HostCommand`` codec; ProtocolError when one is missing."""
        sig = "Host_Command"
        return cls(start=choice_code(codec, sig, "Start"), stop=choice_code(codec, sig, "Stop"),
                   emergency_stop=choice_code(codec, sig, "EmergencyStop"),
                   reset=choice_code(codec, sig, "Reset"),
                   heartbeat=choice_code(codec, sig, "Heartbeat"),
                   start_at_start_pose=choice_code(codec, sig, "StartAtStartPose"),
                   pause=choice_code(codec, sig, "Pause"),
                   resume=choice_code(codec, sig, "Resume"),
                   go_to_start=choice_code(codec, sig, "GoToStart"),
                   names=dict(codec.choices[codec.index(sig)] or {}))


def session_gap_ticks_for(period_s: float, gap_s: float = DEFAULT_SESSION_GAP_S) -> int:
    """The session gap of the host counter rule in loop ticks (at least 1)."""
    return max(1, math.ceil(gap_s / period_s - 1e-9))


class SessionCheckedReceiver:
    """The host counter rule's receive steps, shared by the receivers of host frames.

    A subclass sets ``_codec``, ``check`` (its CounterCheck), ``session_gap_ticks`` and
    ``_last_valid_tick = -1``; :meth:`_decode_in_session` then checks the ID and the CRC, starts a
    new sender session after the gap (rule 2 of the module docstring) and decodes with the counter
    check, so every host stream applies one rule.
    """

    _codec: MessageCodec
    check: CounterCheck
    session_gap_ticks: int
    _last_valid_tick: int

    def _decode_in_session(self, frame_id: int, data: bytes | bytearray | memoryview, tick: int,
                           values: Any) -> int:
        """Decode one frame into ``values``; an RxStatus (0 = E2E-valid and in sequence)."""
        codec = self._codec
        if frame_id != codec.frame_id:
            return RxStatus.UNKNOWN_ID
        if not codec.crc_ok(data):
            return RxStatus.BAD_LENGTH if len(data) != codec.length else RxStatus.BAD_CRC
        if self._last_valid_tick < 0 or tick - self._last_valid_tick > self.session_gap_ticks:
            self.check.reset()  # a new sender session: its first counter is accepted
        self._last_valid_tick = tick
        return codec.decode_checked_into(data, self.check, values)


class HostCommandReceiver(SessionCheckedReceiver):
    """Host commands for the loop: :meth:`take` once per tick, or read the latest.

    :attr:`command` / :attr:`command_tick` are the latest accepted command (0 / -1 = none yet)
    and :attr:`sequence` counts accepted commands. Several commands can arrive within one tick;
    :meth:`take` hands out one, chosen so that nothing important is swallowed: EmergencyStop,
    once pending, stays pending until taken; a Heartbeat never replaces another pending
    command; otherwise the later command wins. See the module docstring for the counter rule.
    """

    def __init__(self, db: Any, codecs: dict[str, MessageCodec] | None = None, *,
                 period_s: float = 0.01, session_gap_s: float = DEFAULT_SESSION_GAP_S,
                 min_interval_s: float = 0.0) -> None:
        """Locate the signals; count the session gap and the rate limit in loop ticks.

        ``period_s`` is the loop period [s] (``cfg.period_s``); ``min_interval_s`` the rate
        limit of Start/Reset [s] (0 = none).
        """
        codecs = codecs if codecs is not None else build_codecs(db)
        self._codec = _codec(codecs, COMMAND_MESSAGE)
        self._idx = self._codec.index("Host_Command")
        self._scratch = self._codec.new_values()
        self.codes = HostCommandCodes.from_codec(self._codec)
        if not (math.isfinite(min_interval_s) and min_interval_s >= 0.0):
            raise ValueError(f"min_interval_s must be >= 0, got {min_interval_s}")
        #: Ticks a Start/Reset must be from the previous one let through (0 = no limit).
        self.min_interval_ticks = (math.ceil(min_interval_s / period_s - 1e-9)
                                   if min_interval_s > 0.0 else 0)
        self._limited = frozenset((self.codes.start, self.codes.start_at_start_pose,
                                   self.codes.resume, self.codes.reset,
                                   self.codes.go_to_start))
        self._limited_tick = -1
        #: Start/Reset commands dropped by the rate limit.
        self.rate_limited = 0
        #: Tick of the last frame that passed CRC and counter (-1 = never): the host is alive,
        #: whatever the rate limit did with its command.
        self.alive_tick = -1
        #: Ticks without a valid HostCommand frame that end a sender session.
        self.session_gap_ticks = session_gap_ticks_for(period_s, session_gap_s)
        self.check = CounterCheck(max_delta=COUNTER_MODULUS - 1,
                                  max_bad_in_row=HOST_MAX_REPEATED_IN_ROW, sync_frames=0)
        #: Arbitration IDs this receiver consumes.
        self.frame_ids: tuple[int, ...] = (self._codec.frame_id,)
        self._last_valid_tick = -1
        self.command = 0
        self.command_tick = -1
        self.sequence = 0
        self._pending = 0
        self._pending_tick = -1

    def accept(self, frame_id: int, data: bytes | bytearray | memoryview, tick: int) -> int:
        """Take one HostCommand frame; returns an RxStatus (0 = command accepted)."""
        status = self._decode_in_session(frame_id, data, tick, self._scratch)
        if status:
            return status
        code = int(self._scratch[self._idx])
        self.alive_tick = tick
        if code in self._limited:
            last = self._limited_tick
            if last >= 0 and tick - last < self.min_interval_ticks:
                self.rate_limited += 1
                return RxStatus.OK
            self._limited_tick = tick
        self.command = code
        self.command_tick = tick
        self.sequence += 1
        pending = self._pending
        if pending != self.codes.emergency_stop and (
                code != self.codes.heartbeat or pending in (0, code)):
            self._pending = code
            self._pending_tick = tick
        return RxStatus.OK

    def take(self, tick: int) -> int:
        """The command accepted since the last take, at or before ``tick``; 0 = none.

        Call once per tick; the command is handed out once.
        """
        code = self._pending
        if code == 0 or self._pending_tick > tick:
            return 0
        self._pending = 0
        return code


class HostCommandTransmitter:
    """Host side: HostCommand frames with counters from ``first_counter`` (+1 per frame)."""

    def __init__(self, db: Any, codecs: dict[str, MessageCodec] | None = None,
                 first_counter: int = 0) -> None:
        """``first_counter`` 0..15: where this sender session's counter starts."""
        if not 0 <= first_counter < COUNTER_MODULUS:
            raise ValueError(f"counter must be 0..15, got {first_counter}")
        codecs = codecs if codecs is not None else build_codecs(db)
        self._codec = _codec(codecs, COMMAND_MESSAGE)
        self._values = self._codec.new_values()
        self._idx = self._codec.index("Host_Command")
        self.codes = HostCommandCodes.from_codec(self._codec)
        self.counter = first_counter
        self.frame_id = self._codec.frame_id

    def command_frame(self, code: int) -> tuple[int, bytearray]:
        """A new frame for command ``code``; the counter advances."""
        self._values[self._idx] = code
        data = self._codec.encode(self._values, self.counter)
        self.counter = (self.counter + 1) % COUNTER_MODULUS
        return self.frame_id, data


class StatusTransmitter:
    """Firmware side: FwStatus, FwTelemetry, FwPose and FwVelocity, each with its counter.

    FwPose and FwVelocity say where the robot is and how it moves, so a host or any CAN
    tool sees it without the black box.

    Frames are preallocated and rewritten by the next call of the same method: send before
    calling again. ``Fw_DbcVersion`` is the DBC's ``OmrDbcVersion`` attribute.
    """

    def __init__(self, db: Any, codecs: dict[str, MessageCodec] | None = None) -> None:
        """Locate the signals of every frame by name."""
        codecs = codecs if codecs is not None else build_codecs(db)
        st = self._status = _codec(codecs, STATUS_MESSAGE)
        tm = self._telemetry = _codec(codecs, TELEMETRY_MESSAGE)
        version = dbc_version(db)
        if version is None:
            raise ProtocolError("no OmrDbcVersion attribute", "DBC")
        self._st_values = st.new_values()
        self._st_values[st.index("Fw_DbcVersion")] = version
        self._i_state, self._i_fault = st.index("Fw_State"), st.index("Fw_FaultCode")
        self._i_refusal, self._i_tick = st.index("Fw_StartRefusal"), st.index("Fw_Tick")
        self._tick_modulus = 1 << st.message.get_signal_by_name("Fw_Tick").length
        self._tm_values = tm.new_values()
        self._i_pos, self._i_heading = tm.index("Fw_PosErr"), tm.index("Fw_HeadingErr")
        self._i_progress, self._i_overruns = tm.index("Fw_Progress"), tm.index("Fw_Overruns")
        self._st_frame = (st.frame_id, FrameBuffer(st.length))
        self._tm_frame = (tm.frame_id, FrameBuffer(tm.length))
        self._st_counter = 0
        self._tm_counter = 0
        self._three = {name: _Triple(_codec(codecs, name), signals) for name, signals in (
            (POSE_MESSAGE, ("Fw_PoseX", "Fw_PoseY", "Fw_PosePhi")),
            (VELOCITY_MESSAGE, ("Fw_Vx", "Fw_Vy", "Fw_Omega")))}
        #: Arbitration IDs this transmitter sends.
        self.tx_frame_ids: tuple[int, ...] = (st.frame_id, tm.frame_id, *(
            t.frame[0] for t in self._three.values()))

    def status_frame(self, state: int, fault: int, refusal: int,
                     tick: int) -> tuple[int, bytearray]:
        """FwStatus: state, latched fault, last start refusal, tick (wraps modulo 2^24)."""
        v = self._st_values
        v[self._i_state] = state
        v[self._i_fault] = fault
        v[self._i_refusal] = refusal
        v[self._i_tick] = tick % self._tick_modulus
        frame = self._st_frame
        self._status.encode_into(v, self._st_counter, frame[1])
        self._st_counter = (self._st_counter + 1) & 0x0F
        return frame

    def telemetry_frame(self, pos_err_m: float, heading_err_deg: float, progress_pct: float,
                        overruns: int) -> tuple[int, bytearray]:
        """FwTelemetry: |position error| [m], heading error [deg], progress [%], overruns.

        Each saturates at its DBC limit (the codec clamps).
        """
        v = self._tm_values
        v[self._i_pos] = pos_err_m
        v[self._i_heading] = heading_err_deg
        v[self._i_progress] = progress_pct
        v[self._i_overruns] = overruns
        frame = self._tm_frame
        self._telemetry.encode_into(v, self._tm_counter, frame[1])
        self._tm_counter = (self._tm_counter + 1) & 0x0F
        return frame


    def pose_frame(self, x_m: float, y_m: float, phi_rad: float) -> tuple[int, bytearray]:
        """FwPose: the pose estimate, world frame [m, m, rad]; each saturates at its limit."""
        return self._three[POSE_MESSAGE].frame_of(x_m, y_m, phi_rad)

    def velocity_frame(self, vx_m_s: float, vy_m_s: float,
                       omega_rad_s: float) -> tuple[int, bytearray]:
        """FwVelocity: robot-frame velocity [m/s, m/s, rad/s]; each saturates."""
        return self._three[VELOCITY_MESSAGE].frame_of(vx_m_s, vy_m_s, omega_rad_s)


class _Triple:
    """A frame of three physical signals with its own buffer and alive counter."""

    def __init__(self, codec: MessageCodec, signals: tuple[str, str, str]) -> None:
        self._codec = codec
        self._values = codec.new_values()
        self._idx = tuple(codec.index(name) for name in signals)
        self.frame = (codec.frame_id, FrameBuffer(codec.length))
        self._counter = 0

    def frame_of(self, a: float, b: float, c: float) -> tuple[int, bytearray]:
        v, (ia, ib, ic) = self._values, self._idx
        v[ia], v[ib], v[ic] = a, b, c
        self._codec.encode_into(v, self._counter, self.frame[1])
        self._counter = (self._counter + 1) & 0x0F
        return self.frame


class FirmwareStatusReceiver:
    """Host side: the firmware's frames to the host, E2E-checked, with names.

    After :meth:`accept` returns 0, :attr:`values` of :attr:`last_name` (also :attr:`status`,
    :attr:`telemetry`, :attr:`pose`, :attr:`velocity`) holds the frame's values by signal
    name; names of value-table signals via :meth:`label`. A watcher joins mid-stream, so each
    message's first frame is accepted (CounterCheck).
    """

    def __init__(self, db: Any, codecs: dict[str, MessageCodec] | None = None) -> None:
        """Checks per message."""
        codecs = codecs if codecs is not None else build_codecs(db)
        self._codecs = {c.frame_id: c for c in (_codec(codecs, name)
                                                for name in FIRMWARE_MESSAGES)}
        self._checks = {fid: CounterCheck() for fid in self._codecs}
        self._scratch = {fid: c.new_values() for fid, c in self._codecs.items()}
        self.frame_ids: tuple[int, ...] = tuple(self._codecs)
        #: The last accepted values of each message, by message name.
        self.values: dict[str, dict[str, float]] = {name: {} for name in FIRMWARE_MESSAGES}
        self.status = self.values[STATUS_MESSAGE]
        self.telemetry = self.values[TELEMETRY_MESSAGE]
        self.pose = self.values[POSE_MESSAGE]
        self.velocity = self.values[VELOCITY_MESSAGE]
        self.last_name = ""
        self.rx_tick = -1

    def accept(self, frame_id: int, data: bytes | bytearray | memoryview, tick: int) -> int:
        """Take one frame of the firmware's to the host; returns an RxStatus (0 = accepted)."""
        codec = self._codecs.get(frame_id)
        if codec is None:
            return RxStatus.UNKNOWN_ID
        values = self._scratch[frame_id]
        status = codec.decode_checked_into(data, self._checks[frame_id], values)
        self.last_name = codec.name
        if status:
            return status
        target = self.values[codec.name]
        target.clear()
        target.update(zip(codec.signals, values, strict=True))
        self.rx_tick = tick
        return RxStatus.OK

    def label(self, signal: str, value: float) -> str:
        """Value-table name of ``value`` for ``signal`` (the number when it has none)."""
        for codec in self._codecs.values():
            if signal in codec.signals:
                choices = codec.choices[codec.index(signal)] or {}
                return choices.get(int(value), str(int(value)))
        raise ProtocolError(f"no signal {signal!r} in {'/'.join(FIRMWARE_MESSAGES)}", "DBC")
