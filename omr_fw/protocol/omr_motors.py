"""The OMR motor-controller protocol: four setpoints to frames, feedback frames to four wheels.

This is the one module that knows how this project's motor controllers talk (rule 7): two
setpoint frames per tick (``MotorCmdA`` = wheels 1-2, ``MotorCmdB`` = wheels 3-4, one shared
counter tagging the set), one ``MotorEnable`` frame, and one ``WheelFb<n>`` feedback frame per
wheel. It is the ``omr`` backend of :class:`omr_fw.protocol.motor_link.MotorLink`; a controller
that speaks another protocol (ODrive CAN Simple, CiA 402, VESC) gets its own backend module
there, and the loop does not change.

Speeds are wheel speeds [rad/s] as they go on the bus (positive drives the robot forward, see
:mod:`omr_fw.kinematics`, which produces them); each motor controller applies its motor's direction
and gear ratio, so no conversion happens here, and the DBC's range covers every wheel speed the
configuration allows (:func:`omr_fw.config_check.check_bus_range`): the packer's clamp to that
range never acts on a setpoint of an accepted configuration.
Which signal is which wheel comes from the signal names (``W<n>_SpeedCmd``, ``W<n>_Speed``, ...),
where each sits in its frame from the DBC.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from omr_fw.errors import ProtocolError
from omr_fw.protocol.codec import MessageCodec, build_codecs, choice_code
from omr_fw.protocol.dbc import cycle_time_s
from omr_fw.protocol.e2e import (
    DEFAULT_MAX_BAD_IN_ROW,
    DEFAULT_MAX_DELTA,
    DEFAULT_SYNC_FRAMES,
    CounterCheck,
    RxStatus,
)
from omr_fw.protocol.frame_buffer import FrameBuffer
from omr_fw.protocol.motor_link import Traffic, WheelReport

WHEELS = (1, 2, 3, 4)
_RX_OK = RxStatus.OK                # module globals: cheaper than enum class attributes
_RX_UNKNOWN_ID = RxStatus.UNKNOWN_ID
#: The two frames of one setpoint set, in the order they are sent.
SETPOINT_MESSAGES = ("MotorCmdA", "MotorCmdB")
ENABLE_MESSAGE = "MotorEnable"
FEEDBACK_MESSAGES = tuple(f"WheelFb{n}" for n in WHEELS)
#: Every frame of this protocol in the DBC: counted on the bus only when it is the backend.
MOTOR_MESSAGES = (ENABLE_MESSAGE, *SETPOINT_MESSAGES, *FEEDBACK_MESSAGES)

Frame = tuple[int, bytearray]


def omr_bus_traffic(db: Any) -> tuple[Traffic, ...]:
    """The protocol's frames in ``db``: the setpoint set every tick, the rest at their cycles."""
    out = []
    for name in MOTOR_MESSAGES:
        msg = db.get_message_by_name(name)
        per_tick = name in SETPOINT_MESSAGES
        if per_tick or msg.cycle_time:
            out.append(Traffic(name, msg.length, 1,
                               None if per_tick else msg.cycle_time / 1000.0))
    return tuple(out)


class OmrMotorLink:
    """Setpoint/enable frames out, wheel feedback in, for the four OMR motor controllers.

    Frames returned by :meth:`setpoint_frames`, :meth:`enable_frame` (and :meth:`arm_frames`,
    :meth:`disarm_frames`, which wrap it) are preallocated and rewritten by the next call: send
    them (python-can copies or serialises at ``send``) before calling again, and do not keep a
    ``can.Message`` built on them across ticks.

    Feedback state, per wheel index 0..3 (wheel n at index n-1), updated only by accepted
    frames: :attr:`speed_rad_s`, :attr:`position_counts`, :attr:`status` (``W<n>_Status``:
    Disabled, Enabled, CmdTimeout, Fault) and :attr:`rx_tick` (tick of the last accepted frame,
    -1 = never). :attr:`checks` holds each wheel's counter check.
    """

    #: The frames sent every tick (bus load): the setpoint set.
    per_tick_messages: tuple[str, ...] = SETPOINT_MESSAGES
    #: The controllers report cyclically and take no requests.
    request_frames: tuple[tuple[int, int], ...] = ()
    #: ``W<n>_Speed`` is the controller's wheel speed (it applies its gear and direction),
    #: ``W<n>_Position`` counts its motor shaft: their ratio is ``direction × gear_ratio``.
    counts_check_mounting = True

    def __init__(self, db: Any, codecs: dict[str, MessageCodec] | None = None, *,
                 max_delta: int = DEFAULT_MAX_DELTA,
                 max_bad_in_row: int = DEFAULT_MAX_BAD_IN_ROW,
                 sync_frames: int = DEFAULT_SYNC_FRAMES) -> None:
        """Find every frame and signal of the protocol in ``db``; ProtocolError when missing."""
        codecs = codecs if codecs is not None else build_codecs(db)
        try:
            cmd = [codecs[name] for name in SETPOINT_MESSAGES]
            self._enable_codec = codecs[ENABLE_MESSAGE]
            fb = [codecs[name] for name in FEEDBACK_MESSAGES]
        except KeyError as exc:
            raise ProtocolError(f"DBC has no message {exc.args[0]!r}", "DBC") from None
        self._traffic = omr_bus_traffic(db)
        self._pack_a, self._pack_b = cmd[0].pack, cmd[1].pack
        # Wheel i -> (frame of the set, index of its signal in that frame).
        slots: list[tuple[int, int]] = []
        for n in WHEELS:
            name = f"W{n}_SpeedCmd"
            where = [(k, c.signals.index(name)) for k, c in enumerate(cmd) if name in c.signals]
            if len(where) != 1:
                raise ProtocolError(f"signal {name} must be in exactly one of "
                                    f"{', '.join(SETPOINT_MESSAGES)}", "DBC")
            slots.append(where[0])
        self._cmd_slots = tuple(slots)
        speed_names = {f"W{n}_SpeedCmd" for n in WHEELS}
        for c in cmd:
            extra = [s for s in c.signals if s not in speed_names]
            if extra:
                raise ProtocolError(f"setpoint frames carry only W<n>_SpeedCmd, not {extra[0]}",
                                    f"DBC message {c.name}")
        self._cmd_values = tuple(c.new_values() for c in cmd)
        self._cmd_frames: tuple[Frame, Frame] = (
            (cmd[0].frame_id, FrameBuffer(cmd[0].length)),
            (cmd[1].frame_id, FrameBuffer(cmd[1].length)))
        self._cmd_counter = 0

        ec = self._enable_codec
        self._enable_idx = ec.index("Motor_Enable")
        self._clear_idx = ec.index("Motor_ClearFault")
        self._enable_values = ec.new_values()
        self._enable_frame: Frame = (ec.frame_id, FrameBuffer(ec.length))
        self._enable_frames: tuple[Frame] = (self._enable_frame,)
        self._enable_counter = 0
        #: MotorEnable's cycle [s] (None: every tick): the loop repeats the last arm or
        #: disarm at it, so a motor controller that restarted learns the state again.
        self.arm_cycle_s = cycle_time_s(db, ENABLE_MESSAGE)

        self._fb_codecs = tuple(fb)
        self._fb_slots = tuple((c.index(f"W{n}_Speed"), c.index(f"W{n}_Position"),
                                c.index(f"W{n}_Status")) for n, c in zip(WHEELS, fb, strict=True))
        self._scratch = [c.new_values() for c in fb]
        # Per feedback ID, what accept needs, in one lookup: wheel, decoder, scratch, slots.
        self._rx_route = {
            c.frame_id: (i, c.decode_checked, self._scratch[i], *self._fb_slots[i])
            for i, c in enumerate(fb)}
        #: Arbitration IDs this link consumes (the four feedback frames).
        self.frame_ids: tuple[int, ...] = tuple(c.frame_id for c in fb)
        #: Setpoint/enable IDs this link sends.
        self.tx_frame_ids: tuple[int, ...] = (*(c.frame_id for c in cmd), ec.frame_id)
        #: Data length of each transmitted ID.
        self.tx_lengths: dict[int, int] = {c.frame_id: c.length for c in (*cmd, ec)}
        #: W<n>_Status value table by name, from the DBC (``status_codes["Enabled"]``).
        self.status_codes: dict[str, int] = {
            label: code for code, label in (fb[0].choices[self._fb_slots[0][2]] or {}).items()}
        self._enabled_code = choice_code(fb[0], "W1_Status", "Enabled")
        self._disabled_code = choice_code(fb[0], "W1_Status", "Disabled")
        #: Statuses a motor controller reports for a fault of its own (its latched CmdTimeout
        #: included): cleared by an enable frame with ``Motor_ClearFault``.
        self._fault_codes = (choice_code(fb[0], "W1_Status", "CmdTimeout"),
                             choice_code(fb[0], "W1_Status", "Fault"))
        self._fb_names = tuple(f"{c.name} 0x{c.frame_id:03X}" for c in fb)
        self.checks = tuple(CounterCheck(max_delta, max_bad_in_row, sync_frames) for _ in fb)
        self.speed_rad_s: list[float] = [0.0, 0.0, 0.0, 0.0]
        self.position_counts: list[int] = [0, 0, 0, 0]
        self.status: list[int] = [self._disabled_code] * 4
        self.rx_tick: list[int] = [-1, -1, -1, -1]

    # -- tx -------------------------------------------------------------------------------

    @property
    def setpoint_counter(self) -> int:
        """Counter the next setpoint set will carry (0..15)."""
        return self._cmd_counter

    def setpoint_frames(self, w_rad_s: Sequence[float]) -> tuple[Frame, Frame]:
        """The two frames of one setpoint set: wheel speeds of wheels 1..4 [rad/s].

        Both frames carry the same counter, which advances by one per set; values are clamped
        to the DBC range. Returns ``((id_A, data_A), (id_B, data_B))``, reused by the next call.
        """
        values = self._cmd_values
        (k0, j0), (k1, j1), (k2, j2), (k3, j3) = self._cmd_slots
        values[k0][j0] = w_rad_s[0]
        values[k1][j1] = w_rad_s[1]
        values[k2][j2] = w_rad_s[2]
        values[k3][j3] = w_rad_s[3]
        counter = self._cmd_counter
        frames = self._cmd_frames
        self._pack_a(values[0], counter, frames[0][1])
        self._pack_b(values[1], counter, frames[1][1])
        self._cmd_counter = (counter + 1) & 0x0F
        return frames

    def enable_frame(self, enabled: bool, clear_fault: bool = False) -> Frame:
        """The MotorEnable frame (its own counter, +1 per call), reused by the next call."""
        values = self._enable_values
        values[self._enable_idx] = 1.0 if enabled else 0.0
        values[self._clear_idx] = 1.0 if clear_fault else 0.0
        frame = self._enable_frame
        self._enable_codec.encode_into(values, self._enable_counter, frame[1])
        self._enable_counter = (self._enable_counter + 1) & 0x0F
        return frame

    @property
    def frames_per_tick(self) -> int:
        """Frames of one setpoint set (both go out every tick)."""
        return len(self._cmd_frames)

    def arm_frames(self, *, clear_fault: bool = False) -> tuple[Frame]:
        """:meth:`enable_frame` asking for enabled motors, as the one frame of a tuple."""
        self.enable_frame(enabled=True, clear_fault=clear_fault)
        return self._enable_frames

    def disarm_frames(self, *, clear_fault: bool = False, estop: bool = False) -> tuple[Frame]:
        """:meth:`enable_frame` asking for disabled motors, as the one frame of a tuple.

        This protocol has no E-stop command: the disable is its E-stop (``estop`` changes
        nothing).
        """
        del estop
        self.enable_frame(enabled=False, clear_fault=clear_fault)
        return self._enable_frames

    # -- rx -------------------------------------------------------------------------------

    def accept(self, frame_id: int, data: bytes | bytearray | memoryview, tick: int) -> int:
        """Take one WheelFb frame: E2E (CRC, counter) and range checks; returns an RxStatus.

        The wheel's state changes only when the frame is accepted (status 0).
        """
        route = self._rx_route.get(frame_id)
        if route is None:
            return _RX_UNKNOWN_ID
        wheel, decode, scratch, i_speed, i_pos, i_status = route
        status = decode(data, self.checks[wheel], scratch)
        if status:
            return status
        self.speed_rad_s[wheel] = scratch[i_speed]
        self.position_counts[wheel] = int(scratch[i_pos])
        self.status[wheel] = int(scratch[i_status])
        self.rx_tick[wheel] = tick
        return _RX_OK

    def motors_enabled(self) -> bool:
        """Every wheel's last accepted status is Enabled (unrolled: the loop asks every tick).

        A wheel that never reported holds Disabled. Freshness is the loop's business (compare
        :attr:`rx_tick` with its timeout).
        """
        s = self.status
        code = self._enabled_code
        return s[0] == code and s[1] == code and s[2] == code and s[3] == code

    def motors_faulted(self) -> bool:
        """Some wheel's last accepted status is CmdTimeout or Fault (its controller latched it)."""
        faults = self._fault_codes
        s = self.status
        return s[0] in faults or s[1] in faults or s[2] in faults or s[3] in faults

    def describe_wheel(self, wheel: int) -> WheelReport:
        """Wheel index ``wheel``: its feedback frame, its last ``W<n>_Status`` by name.

        CmdTimeout and Fault are latched errors of the controller (cleared by an enable
        with ``Motor_ClearFault``).
        """
        heard = self.rx_tick[wheel] >= 0
        code = self.status[wheel]
        label = next((k for k, v in self.status_codes.items() if v == code), str(code))
        return WheelReport(where=self._fb_names[wheel], heard=heard,
                           state=label if heard else "never heard",
                           error=label if heard and code in self._fault_codes else "")

    def foreign_node(self, frame_id: int, length: int) -> int | None:
        """None: the protocol's wheels have fixed frames, there is no node to misconfigure."""
        del frame_id, length
        return None

    def bus_traffic(self) -> tuple[Traffic, ...]:
        """Setpoints every tick, MotorEnable and the four WheelFb at their DBC cycles."""
        return self._traffic
