"""The four motor controllers' side of the protocol: E2E check, set pairing, enable, watchdog.

What a controller does with a frame, in order: length and CRC (profile 2, its own code), then
the alive counter (:class:`~hil.e2e.AliveCounterCheck`, one per message). Rejected frames are
counted per reason and never applied; a CRC failure does not touch the counter state (its
content is not to be trusted).

- ``MotorCmdA`` (wheels 1, 2) and ``MotorCmdB`` (wheels 3, 4) with the same counter form one
  set, in either order. A set is applied only when both halves have arrived; a half whose
  partner never comes is dropped (when a half with another counter, or a newer half of the same
  message, arrives) and the previous set stays in force.
- ``MotorEnable``: ``Motor_ClearFault`` clears a command-timeout latch, then ``Motor_Enable``
  enables (setpoints zero until the next complete set; the watchdog starts counting) or disables
  (setpoints ignored, wheels ramp to zero at the acceleration limit). While latched, enable
  requests are ignored.
- Watchdog (like an ODrive's): enabled and no valid complete set for longer than the timeout
  (it trips at the first nanosecond beyond) -> ramp to zero, disable, latch ``CmdTimeout``.

All four controllers see the same frames and so reach the same decisions; one instance stands
for the four, with a status per wheel. Setpoints are wheel speeds, the DBC's units: a real
controller multiplies them by its motor's direction and gear ratio for its speed loop, and the
drives here model the wheel side of that loop, so the set goes to them as it is (the gear and
direction show in the encoder count, :mod:`hil.wheel_feedback`).
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from hil.codec import FrameCodec, crc8_frame8
from hil.e2e import AliveCounterCheck, CounterVerdict
from hil.mecanum import Vec4
from hil.motors import WheelDrive
from omr_fw.errors import ProtocolError

#: Why a command frame is rejected (keys of :attr:`CommandStats.rejected`).
REJECT_REASONS = ("length", "crc", "repeated", "wrong_sequence")

_OK = CounterVerdict.OK     # an enum member read per frame costs a class attribute lookup

#: What an accepted command frame does: called with (t_ns, counter, decoded values).
_Handler = Callable[[int, int, tuple[float, ...]], None]
#: What an accepted setpoint half does: called with (t_ns, counter, its two values).
_HalfHandler = Callable[[int, int, float, float], None]
#: Checks and applies one command frame: called with (t_ns, payload).
Receiver = Callable[[int, bytes | bytearray], None]


class MotorStatus(enum.Enum):
    """State of a motor controller; the values are the DBC's names of ``W*_Status``."""

    DISABLED = "Disabled"
    ENABLED = "Enabled"
    CMD_TIMEOUT = "CmdTimeout"
    FAULT = "Fault"


# Read four times per SIL tick: module constants, not enum class attribute lookups.
_CMD_TIMEOUT = MotorStatus.CMD_TIMEOUT
_ENABLED = MotorStatus.ENABLED
_DISABLED = MotorStatus.DISABLED


@dataclass
class CommandStats:
    """Counters of the command side."""

    received: int = 0
    accepted: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECT_REASONS, 0))
    sets_applied: int = 0
    sets_ignored_disabled: int = 0
    halves_dropped: int = 0
    timeouts: int = 0
    enables: int = 0
    disables: int = 0
    faults_cleared: int = 0


class MotorControllers:
    """Command handling of the four motor controllers, driving ``drives``."""

    def __init__(self, db: Any, drives: tuple[WheelDrive, ...], timeout_ns: int,
                 max_delta: int) -> None:
        self.drives = drives
        self.timeout_ns = timeout_ns
        self.stats = CommandStats()
        self.enable_codec = FrameCodec(db.get_message_by_name("MotorEnable"),
                                       ("Motor_Enable", "Motor_ClearFault"))
        self.cmd_a_codec = FrameCodec(db.get_message_by_name("MotorCmdA"),
                                      ("W1_SpeedCmd", "W2_SpeedCmd"))
        self.cmd_b_codec = FrameCodec(db.get_message_by_name("MotorCmdB"),
                                      ("W3_SpeedCmd", "W4_SpeedCmd"))
        #: Per (standard) command frame ID, its receiver: ``receiver(t_ns, payload)`` is
        #: :meth:`on_frame` for that ID, bound once (the emulator calls it directly, so a frame
        #: is dispatched with one lookup). Each has its own counter check.
        self.receivers: dict[int, Receiver] = {
            self.enable_codec.frame_id: self._receiver(
                self.enable_codec, AliveCounterCheck(max_delta), self._on_enable_frame),
            self.cmd_a_codec.frame_id: self._half_receiver(
                self.cmd_a_codec, AliveCounterCheck(max_delta), self._on_half_a),
            self.cmd_b_codec.frame_id: self._half_receiver(
                self.cmd_b_codec, AliveCounterCheck(max_delta), self._on_half_b)}
        #: The (standard) IDs of the command frames (:meth:`handles`).
        self.frame_ids = frozenset(self.receivers)
        self._enabled = False
        self._latched = False
        self.last_set_ns = 0
        #: State of every controller, kept in step with :attr:`enabled` and :attr:`latched`
        #: by :meth:`_set_state` (a plain attribute: every feedback frame reads it).
        self.status: MotorStatus = _DISABLED
        #: When the command timeout trips unless a set arrives first (None when not armed),
        #: kept in step by :meth:`_set_state` and every applied set (a plain attribute: the
        #: emulator reads it at every event).
        self.deadline_ns: int | None = None
        #: The set in force, wheel speeds [rad/s] as on the bus, wheels 1..4.
        self.setpoints_wheel_rad_s: Vec4 = (0.0, 0.0, 0.0, 0.0)
        # The half waiting for its partner: (counter, its two wheel speeds) or None.
        self._pending_a: tuple[int, float, float] | None = None
        self._pending_b: tuple[int, float, float] | None = None
        #: Called with (t_ns, counter, wheel speeds) for every set applied: lets a test check
        #: that only genuine sets, in order, ever reach the drives. None = no observer.
        self.on_apply: Callable[[int, int, Vec4], None] | None = None

    def handles(self, frame_id: int) -> bool:
        """Whether a frame with this (standard) ID is a command to the motors."""
        return frame_id in self.frame_ids

    @property
    def enabled(self) -> bool:
        """Armed and following setpoints (read-only: :meth:`_set_state` keeps the rest in step)."""
        return self._enabled

    @property
    def latched(self) -> bool:
        """The command timeout has latched ``CmdTimeout`` (cleared by a ClearFault)."""
        return self._latched

    def _set_state(self, *, enabled: bool, latched: bool) -> None:
        """Enable and latch as given; :attr:`status` and :attr:`deadline_ns` follow."""
        self._enabled = enabled
        self._latched = latched
        self.status = _CMD_TIMEOUT if latched else _ENABLED if enabled else _DISABLED
        self.deadline_ns = self.last_set_ns + self.timeout_ns + 1 if enabled else None

    def on_frame(self, t_ns: int, frame_id: int, data: bytes | bytearray) -> None:
        """Check and apply one command frame at ``t_ns``."""
        self.receivers[frame_id](t_ns, data)

    def _receiver(self, codec: FrameCodec, check: AliveCounterCheck,
                  handler: _Handler) -> Receiver:
        """The receiver of one command message: length and CRC, the counter, then ``handler``."""
        stats = self.stats
        counter_check = check.check

        def receive(t_ns: int, data: bytes | bytearray) -> None:
            stats.received += 1
            unpacked = codec.unpack(data)
            if unpacked is None:    # the rare path tells the two reasons apart
                stats.rejected["length" if len(data) != codec.length else "crc"] += 1
                return
            counter, values = unpacked
            verdict = counter_check(counter)
            if verdict is not _OK:
                stats.rejected[verdict.value] += 1
                return
            stats.accepted += 1
            handler(t_ns, counter, values)
        return receive

    def _half_receiver(self, codec: FrameCodec, check: AliveCounterCheck,
                       handler: _HalfHandler) -> Receiver:
        """:meth:`_receiver` of a setpoint half, written out byte-wise for its DBC layout.

        The same checks in the same order with the same results as ``codec.unpack`` (a test
        compares the two on arbitrary payloads), but on the payload's bytes as small integers:
        two of these frames arrive every SIL tick, and the generic path converts the payload to
        a 64-bit integer, runs the CRC as a loop and decodes the values in a loop, which cost
        over half of a frame's handling. The CRC is :func:`~hil.codec.crc8_frame8` of the
        bytes, as the emulator's encoders compute it. The layout (counter in byte 1's low
        nibble, two 24-bit signals in bytes 2..4 and 5..7) is checked here, so a DBC that moved
        a signal is refused, not misread.
        """
        f1, f2 = codec.fields
        if (codec.length != 8 or codec.counter_shift != 8 or codec.byte_span(0) != (2, 5)
                or codec.byte_span(1) != (5, 8)):
            raise ProtocolError("layout differs from the one the motors read byte-wise "
                                "(CRC, counter, two 24-bit setpoints)", f"DBC: {codec.name}")
        scale1, offset1, scale2, offset2 = f1.scale, f1.offset, f2.scale, f2.offset
        # As FrameCodec: a raw value with its sign bit set is taken minus 2^24 if signed.
        sign1 = 1 << 23 if f1.signed else 0
        sign2 = 1 << 23 if f2.signed else 0
        ids = codec.data_ids
        stats = self.stats
        counter_check = check.check

        def receive(t_ns: int, data: bytes | bytearray) -> None:
            stats.received += 1
            if len(data) != 8:
                stats.rejected["length"] += 1
                return
            crc, b1, b2, b3, b4, b5, b6, b7 = data
            counter = b1 & 0x0F
            if crc != crc8_frame8(b1, b2, b3, b4, b5, b6, b7, ids[counter]):
                stats.rejected["crc"] += 1
                return
            verdict = counter_check(counter)
            if verdict is not _OK:
                stats.rejected[verdict.value] += 1
                return
            stats.accepted += 1
            raw1 = b2 | (b3 << 8) | (b4 << 16)
            if raw1 & sign1:
                raw1 -= 1 << 24
            raw2 = b5 | (b6 << 8) | (b7 << 16)
            if raw2 & sign2:
                raw2 -= 1 << 24
            handler(t_ns, counter, raw1 * scale1 + offset1, raw2 * scale2 + offset2)
        return receive

    def on_watchdog(self, t_ns: int) -> None:
        """Trip the command timeout if it is due at ``t_ns``."""
        deadline = self.deadline_ns
        if deadline is None or t_ns < deadline:
            return
        self._set_state(enabled=False, latched=True)
        self.stats.timeouts += 1
        for drive in self.drives:
            drive.brake()

    def _on_enable_frame(self, t_ns: int, _counter: int, values: tuple[float, ...]) -> None:
        """A ``MotorEnable`` frame; its counter only serves the counter check."""
        self._on_enable(t_ns, enable=values[0] != 0, clear_fault=values[1] != 0)

    def _on_enable(self, t_ns: int, *, enable: bool, clear_fault: bool) -> None:
        if clear_fault and self.latched:
            self._set_state(enabled=self.enabled, latched=False)
            self.stats.faults_cleared += 1
        if self.latched:
            return
        if enable and not self.enabled:
            self.last_set_ns = t_ns
            self._set_state(enabled=True, latched=False)
            self.setpoints_wheel_rad_s = (0.0, 0.0, 0.0, 0.0)
            self.stats.enables += 1
            for drive in self.drives:
                drive.set_target(0.0)
        elif not enable and self.enabled:
            self._set_state(enabled=False, latched=False)
            self.stats.disables += 1
            for drive in self.drives:
                drive.brake()

    def _on_half_a(self, t_ns: int, counter: int, v1: float, v2: float) -> None:
        """A ``MotorCmdA`` half (wheels 1, 2): completes a set with a waiting B of its counter."""
        other = self._pending_b
        if other is not None and other[0] == counter:
            self._pending_b = None
            self._apply(t_ns, counter, (v1, v2, other[1], other[2]))
            return
        self.stats.halves_dropped += (other is not None) + (self._pending_a is not None)
        self._pending_a, self._pending_b = (counter, v1, v2), None

    def _on_half_b(self, t_ns: int, counter: int, v3: float, v4: float) -> None:
        """A ``MotorCmdB`` half (wheels 3, 4): completes a set with a waiting A of its counter."""
        other = self._pending_a
        if other is not None and other[0] == counter:
            self._pending_a = None
            self._apply(t_ns, counter, (other[1], other[2], v3, v4))
            return
        self.stats.halves_dropped += (other is not None) + (self._pending_b is not None)
        self._pending_a, self._pending_b = None, (counter, v3, v4)

    def _apply(self, t_ns: int, counter: int, wheel_rad_s: Vec4) -> None:
        """Drive the wheels at a complete set (wheel speeds: the drives model the wheel side)."""
        if not self.enabled:
            self.stats.sets_ignored_disabled += 1
            return
        self.setpoints_wheel_rad_s = wheel_rad_s
        self.last_set_ns = t_ns
        self.deadline_ns = t_ns + self.timeout_ns + 1
        self.stats.sets_applied += 1
        if self.on_apply is not None:
            self.on_apply(t_ns, counter, wheel_rad_s)
        d = self.drives
        d[0].set_target(wheel_rad_s[0])
        d[1].set_target(wheel_rad_s[1])
        d[2].set_target(wheel_rad_s[2])
        d[3].set_target(wheel_rad_s[3])
