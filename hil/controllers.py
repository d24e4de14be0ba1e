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
for the four, with a status per wheel.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from hil.codec import FrameCodec
from hil.e2e import AliveCounterCheck, CounterVerdict
from hil.mecanum import Vec4
from hil.motors import WheelDrive

#: Why a command frame is rejected (keys of :attr:`CommandStats.rejected`).
REJECT_REASONS = ("length", "crc", "repeated", "wrong_sequence")

_OK = CounterVerdict.OK     # an enum member read per frame costs a class attribute lookup

#: What an accepted command frame does: called with (t_ns, counter, decoded values).
_Handler = Callable[[int, int, tuple[float, ...]], None]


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

    def __init__(self, db: Any, drives: tuple[WheelDrive, ...], shaft_factors: Vec4,
                 timeout_ns: int, max_delta: int) -> None:
        self.drives = drives
        self.shaft_factors = shaft_factors
        self.timeout_ns = timeout_ns
        self.stats = CommandStats()
        self.enable_codec = FrameCodec(db.get_message_by_name("MotorEnable"),
                                       ("Motor_Enable", "Motor_ClearFault"))
        self.cmd_a_codec = FrameCodec(db.get_message_by_name("MotorCmdA"),
                                      ("W1_SpeedCmd", "W2_SpeedCmd"))
        self.cmd_b_codec = FrameCodec(db.get_message_by_name("MotorCmdB"),
                                      ("W3_SpeedCmd", "W4_SpeedCmd"))
        # Per frame ID: its codec, its counter check and what an accepted frame does. The
        # handler is bound here so :meth:`on_frame` dispatches with one lookup, not a chain of
        # codec comparisons.
        self._rx: dict[int, tuple[FrameCodec, AliveCounterCheck, _Handler]] = {
            codec.frame_id: (codec, AliveCounterCheck(max_delta), handler)
            for codec, handler in ((self.enable_codec, self._on_enable_frame),
                                   (self.cmd_a_codec, self._on_half_a),
                                   (self.cmd_b_codec, self._on_half_b))}
        #: The (standard) IDs of the command frames (:meth:`handles`, as a set to test inline).
        self.frame_ids = frozenset(self._rx)
        self.enabled = False
        self.latched = False
        self.last_set_ns = 0
        #: The set in force, motor-shaft speeds [rad/s] as on the bus, wheels 1..4.
        self.setpoints_shaft_rad_s: Vec4 = (0.0, 0.0, 0.0, 0.0)
        # The half waiting for its partner: (counter, its two shaft speeds) or None.
        self._pending_a: tuple[int, float, float] | None = None
        self._pending_b: tuple[int, float, float] | None = None
        #: Called with (t_ns, counter, shaft speeds) for every set applied: lets a test check
        #: that only genuine sets, in order, ever reach the drives. None = no observer.
        self.on_apply: Callable[[int, int, Vec4], None] | None = None

    def handles(self, frame_id: int) -> bool:
        """Whether a frame with this (standard) ID is a command to the motors."""
        return frame_id in self.frame_ids

    @property
    def status(self) -> MotorStatus:
        """State of every controller."""
        if self.latched:
            return _CMD_TIMEOUT
        return _ENABLED if self.enabled else _DISABLED

    @property
    def watchdog_deadline_ns(self) -> int | None:
        """When the command timeout trips unless a set arrives first; None when not armed."""
        return self.last_set_ns + self.timeout_ns + 1 if self.enabled else None

    def on_frame(self, t_ns: int, frame_id: int, data: bytes | bytearray) -> None:
        """Check and apply one command frame at ``t_ns``."""
        codec, check, handler = self._rx[frame_id]
        st = self.stats
        st.received += 1
        unpacked = codec.unpack(data)
        if unpacked is None:    # the rare path tells the two reasons apart
            st.rejected["length" if len(data) != codec.length else "crc"] += 1
            return
        counter, values = unpacked
        verdict = check.check(counter)
        if verdict is not _OK:
            st.rejected[verdict.value] += 1
            return
        st.accepted += 1
        handler(t_ns, counter, values)

    def on_watchdog(self, t_ns: int) -> None:
        """Trip the command timeout if it is due at ``t_ns``."""
        deadline = self.watchdog_deadline_ns
        if deadline is None or t_ns < deadline:
            return
        self.enabled = False
        self.latched = True
        self.stats.timeouts += 1
        for drive in self.drives:
            drive.brake()

    def _on_enable_frame(self, t_ns: int, _counter: int, values: tuple[float, ...]) -> None:
        """A ``MotorEnable`` frame; its counter only serves the counter check."""
        self._on_enable(t_ns, enable=values[0] != 0, clear_fault=values[1] != 0)

    def _on_enable(self, t_ns: int, *, enable: bool, clear_fault: bool) -> None:
        if clear_fault and self.latched:
            self.latched = False
            self.stats.faults_cleared += 1
        if self.latched:
            return
        if enable and not self.enabled:
            self.enabled = True
            self.last_set_ns = t_ns
            self.setpoints_shaft_rad_s = (0.0, 0.0, 0.0, 0.0)
            self.stats.enables += 1
            for drive in self.drives:
                drive.set_target(0.0)
        elif not enable and self.enabled:
            self.enabled = False
            self.stats.disables += 1
            for drive in self.drives:
                drive.brake()

    def _on_half_a(self, t_ns: int, counter: int, values: tuple[float, ...]) -> None:
        """A ``MotorCmdA`` half (wheels 1, 2): completes a set with a waiting B of its counter."""
        v1, v2 = values
        other = self._pending_b
        if other is not None and other[0] == counter:
            self._pending_b = None
            self._apply(t_ns, counter, (v1, v2, other[1], other[2]))
            return
        self.stats.halves_dropped += (other is not None) + (self._pending_a is not None)
        self._pending_a, self._pending_b = (counter, v1, v2), None

    def _on_half_b(self, t_ns: int, counter: int, values: tuple[float, ...]) -> None:
        """A ``MotorCmdB`` half (wheels 3, 4): completes a set with a waiting A of its counter."""
        v3, v4 = values
        other = self._pending_a
        if other is not None and other[0] == counter:
            self._pending_a = None
            self._apply(t_ns, counter, (other[1], other[2], v3, v4))
            return
        self.stats.halves_dropped += (other is not None) + (self._pending_b is not None)
        self._pending_a, self._pending_b = None, (counter, v3, v4)

    def _apply(self, t_ns: int, counter: int, shaft_rad_s: Vec4) -> None:
        if not self.enabled:
            self.stats.sets_ignored_disabled += 1
            return
        self.setpoints_shaft_rad_s = shaft_rad_s
        self.last_set_ns = t_ns
        self.stats.sets_applied += 1
        if self.on_apply is not None:
            self.on_apply(t_ns, counter, shaft_rad_s)
        d = self.drives
        f = self.shaft_factors
        d[0].set_target(shaft_rad_s[0] / f[0])
        d[1].set_target(shaft_rad_s[1] / f[1])
        d[2].set_target(shaft_rad_s[2] / f[2])
        d[3].set_target(shaft_rad_s[3] / f[3])
