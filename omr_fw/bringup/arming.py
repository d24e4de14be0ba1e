"""The start every driving procedure shares: sync, refuse a second sender, arm, wait for it.

First :data:`SYNC_S` of zero setpoints with the motors disarmed: a controller that checks a
sequence counter (the own protocol's E2E) accepts a new sender's frames after a few, and a
frame on an ID this tool sends that did not come from it means another node (a running
``omr-fw run``) commands the motors: that is refused, naming the frame. Then the arm, until the
link says every motor is enabled, for at most :data:`ARM_TIMEOUT_S`; a timeout names each
wheel's controller, state and error. The arm clears latched faults first (a drive whose
watchdog expired while nothing commanded it, as after power-up, would not arm otherwise): what
was latched is kept in :attr:`Arming.cleared` for the report.
"""

from __future__ import annotations

import math

from omr_fw.bringup.driver import Command, MotorDriver
from omr_fw.errors import MotorCheckError

#: Zero setpoints, disarmed, before arming [s].
SYNC_S = 0.2
#: Longest wait for every motor to report enabled [s].
ARM_TIMEOUT_S = 2.0

DISARMED = Command()
ARMED_STILL = Command(armed=True)
ARM_CLEARING = Command(armed=True, clear_fault=True)


class Arming:
    """Steps of the shared start; :meth:`step` returns None once every motor is enabled."""

    def __init__(self, driver: MotorDriver, where: str) -> None:
        self.driver = driver
        self.where = where
        self._sync_ticks = math.ceil(SYNC_S / driver.period_s)
        self._timeout_ticks = math.ceil(ARM_TIMEOUT_S / driver.period_s)
        self._start = -1
        self.done_tick = -1
        #: ``wheel 1 (node 1): axis error 0x...`` for each fault latched when the arm began.
        self.cleared: list[str] = []

    def step(self, tick: int) -> Command | None:
        """The command of ``tick`` while arming; None from the tick the motors are enabled."""
        if self.done_tick >= 0:
            return None
        if self._start < 0:
            self._start = tick
        age = tick - self._start
        if age < self._sync_ticks:
            return DISARMED
        competing = self.driver.rx.competing
        if competing:
            fid = min(competing)
            raise MotorCheckError(
                f"another node sends frame 0x{fid:03X}, which this tool sends to the motors "
                "(is omr-fw run running?); stop it first", self.where)
        link = self.driver.link
        if age == self._sync_ticks:
            for i in range(4):
                r = link.describe_wheel(i)
                if r.error:
                    self.cleared.append(f"wheel {i + 1} ({r.where}): {r.error}")
            return ARM_CLEARING
        if link.motors_enabled():
            self.done_tick = tick
            return None
        if age >= self._sync_ticks + self._timeout_ticks:
            raise MotorCheckError(
                f"the motors did not arm within {ARM_TIMEOUT_S:g} s: "
                f"{describe_wheels(self.driver)}", self.where)
        return ARMED_STILL


def describe_wheels(driver: MotorDriver) -> str:
    """``wheel 1 (node 1): IDLE, axis error 0x...; ...``: every wheel's controller."""
    parts = []
    for i in range(4):
        r = driver.link.describe_wheel(i)
        parts.append(f"wheel {i + 1} ({r.where}): {r.state}" + (f", {r.error}" if r.error
                                                                else ""))
    return "; ".join(parts)


def check_still_armed(driver: MotorDriver, where: str) -> None:
    """MotorCheckError when a motor dropped out after arming (a latched fault, a timeout).

    A run that missed its setpoints (a stalled host) trips the controllers' command timeout;
    what follows would measure a braking wheel, not the step asked for.
    """
    if not driver.link.motors_enabled():
        raise MotorCheckError(f"the motors dropped out while driving: {describe_wheels(driver)}",
                              where)
