"""The safety invariants every SIL case of the review is judged by, tick by tick and at its end.

* In FAULT, EMERGENCY_STOP and IDLE no wheel is commanded and the last enable frame disabled;
  in every state but RUNNING and STOPPING no wheel is commanded (:class:`TickWatch`).
* When the firmware faulted, its run ends with zero setpoints, motors disabled and the
  ground-truth robot at rest (:func:`end_state_problem`).
* Every frame is accounted for (:meth:`hil.sil.Rig.frames`'s ``balanced``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hil.emulator import Emulator
from hil.sil import STOP_SPEED_M_S
from omr_fw.runtime.firmware import Firmware
from omr_fw.runtime.states import State

#: States in which nothing may turn a wheel.
STILL_STATES = (State.FAULT, State.EMERGENCY_STOP, State.IDLE)
#: States in which the firmware may command a wheel.
DRIVING_STATES = (State.RUNNING, State.STOPPING)
#: Violations kept per run (the count is complete).
KEEP = 3


@dataclass
class TickWatch:
    """An observer of :func:`hil.sil.run_sil` (or a tick loop): the per-tick invariants."""

    period_s: float
    violations: int = 0
    examples: list[str] = field(default_factory=list)
    faulted: bool = False

    def __call__(self, k: int, fw: Firmware, _emu: object) -> None:
        """Look at tick ``k`` after it ran."""
        state = fw.sm.state
        if state in (State.FAULT, State.EMERGENCY_STOP):
            self.faulted = True
        cmd = fw.cmd_rad_s
        moving = any(c != 0.0 for c in cmd)
        why = ""
        if moving and state not in DRIVING_STATES:
            why = f"wheels commanded {[round(c, 3) for c in cmd]} rad/s"
        elif state in STILL_STATES and fw.enable_sent:
            why = "motors enabled"
        if why:
            self.violations += 1
            if len(self.examples) < KEEP:
                self.examples.append(f"t={k * self.period_s:.2f} s in {state.name}: {why}")

    def problem(self) -> str:
        """What went wrong ("" when nothing)."""
        if not self.violations:
            return ""
        return f"{self.violations} unsafe ticks, e.g. {'; '.join(self.examples)}"


def robot_speed_m_s(emu: Emulator, half_span_m: float) -> float:
    """Ground-truth speed bound of the robot, as :meth:`hil.sil.Rig.robot_speed_m_s` has it."""
    tr = emu.truth
    return math.hypot(tr.vx_m_s, tr.vy_m_s) + abs(tr.omega_rad_s) * half_span_m


def end_state_problem(fw: Firmware, speed_m_s: float | None, *, faulted: bool) -> str:
    """What is unsafe at the end of a run ("" when nothing): after a fault, the robot stopped.

    ``speed_m_s``: the ground-truth robot's speed at the end (None: not known here).
    """
    if not faulted:
        return ""
    problems = []
    state = fw.sm.state
    if state not in (State.FAULT, State.EMERGENCY_STOP, State.IDLE):
        problems.append(f"ends in {state.name} after a fault")
    if any(c != 0.0 for c in fw.cmd_rad_s):
        problems.append(f"ends commanding {fw.cmd_rad_s} rad/s")
    if fw.enable_sent:
        problems.append("ends with motors enabled")
    if speed_m_s is not None and speed_m_s >= STOP_SPEED_M_S:
        problems.append(f"the robot still moves at {speed_m_s:.3f} m/s")
    return "; ".join(problems)
