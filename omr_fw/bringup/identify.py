"""``motors identify``: a speed step per wheel, its lag and acceleration limit, config lines.

After the shared start (:mod:`omr_fw.bringup.arming`), each chosen wheel in turn, the others
zero: :data:`HOLD_S` at rest, a step to ``speed_rad_s`` for ``step_s``, then zero again for
``step_s`` (a wheel that does not stand by then is an error: the next step would start moving).
The step's feedback samples (time of reception, measured wheel speed) are kept, and fitted
once the run is over (a fit takes longer than a loop period, and a stalled loop would trip the
controllers' command timeout) by
:func:`omr_fw.bringup.fit.fit_step` against the plateau the wheel reached (the mean of the
step's last :data:`PLATEAU_FRACTION`), so a wheel held below the command by its controller's
speed limit still fits; that it fell short is reported.

The lines to paste: ``controller.lag_compensation_s`` = the mean of the wheels' τ (the
feedforward compensates one lag for all four), ``limits.wheel_accel_limit_rad_s2`` = the
smallest a (what every motor can deliver; the speed profile plans with it). A step too small to
reach the acceleration limit (``|u| ≤ aτ``) gives no acceleration line, and says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omr_fw.bringup.arming import ARMED_STILL, Arming, check_still_armed
from omr_fw.bringup.driver import Command, MotorDriver
from omr_fw.bringup.fit import StepFit, fit_step
from omr_fw.errors import MotorCheckError

#: At rest before each step [s].
HOLD_S = 0.2
#: The plateau is the mean of this last fraction of the step.
PLATEAU_FRACTION = 0.3
#: A plateau further than this from the command is reported as a shortfall.
SHORTFALL = 0.05
#: After the step down, the wheel must be below this fraction of the step.
STAND_FRACTION = 0.05


@dataclass(frozen=True)
class WheelFit:
    """One wheel's step: the command, the plateau reached, the fit."""

    wheel: int
    commanded_rad_s: float
    plateau_rad_s: float
    fit: StepFit
    samples: int


class Identify:
    """The procedure; :attr:`fits` is one :class:`WheelFit` per wheel stepped, after the run."""

    def __init__(self, driver: MotorDriver, wheels: tuple[int, ...], speed_rad_s: float,
                 step_s: float) -> None:
        self.driver = driver
        self.wheels = wheels
        self.speed_rad_s = speed_rad_s
        self.arming = Arming(driver, "motors identify")
        p = driver.period_s
        self._hold = math.ceil(HOLD_S / p)
        self._step = math.ceil(step_s / p)
        self._per_wheel = self._hold + 2 * self._step
        self._t0 = -1
        self._last_rx = -1
        self._samples: list[tuple[int, float]] = []
        self._w0 = 0.0
        #: (wheel, samples (ticks after the step, speed), speed before the step) per step.
        self._steps: list[tuple[int, list[tuple[int, float]], float]] = []
        self._fits: list[WheelFit] | None = None

    @property
    def fits(self) -> list[WheelFit]:
        """The fit of each wheel stepped, computed on first use (after the run)."""
        if self._fits is None:
            self._fits = [self._fit(*step) for step in self._steps]
        return self._fits

    def step(self, tick: int) -> Command | None:
        """Arm, then hold, step up and step down each wheel in turn; None when all are done."""
        cmd = self.arming.step(tick)
        if cmd is not None:
            return cmd
        if self._t0 < 0:
            self._t0 = tick
        check_still_armed(self.driver, self.arming.where)
        age = tick - self._t0
        n_done, phase = divmod(age, self._per_wheel)
        if n_done >= len(self.wheels):
            return None
        index = self.wheels[n_done] - 1
        link = self.driver.link
        if phase == 0 and n_done:
            self._check_standing(self.wheels[n_done - 1])
        if phase < self._hold:
            self._last_rx = link.rx_tick[index]
            self._w0 = link.speed_rad_s[index]
            self._samples.clear()
            return ARMED_STILL
        step_tick = self._t0 + n_done * self._per_wheel + self._hold
        rx = link.rx_tick[index]
        if rx != self._last_rx and phase > self._hold:
            self._last_rx = rx
            self._samples.append((rx - step_tick, link.speed_rad_s[index]))
        if phase < self._hold + self._step:
            speeds = [0.0, 0.0, 0.0, 0.0]
            speeds[index] = self.speed_rad_s
            return Command(wheel_rad_s=(speeds[0], speeds[1], speeds[2], speeds[3]), armed=True)
        if phase == self._hold + self._step:
            self._steps.append((index + 1, list(self._samples), self._w0))
        if n_done == len(self.wheels) - 1 and phase == self._per_wheel - 1:
            self._check_standing(index + 1)
        return ARMED_STILL

    def _check_standing(self, wheel: int) -> None:
        speed = self.driver.link.speed_rad_s[wheel - 1]
        if abs(speed) > STAND_FRACTION * abs(self.speed_rad_s):
            raise MotorCheckError(f"wheel {wheel} still turns at {speed:+.3g} rad/s after its "
                                  "step down: lengthen --step", "motors identify")

    def _fit(self, wheel: int, samples: list[tuple[int, float]], w0: float) -> WheelFit:
        p = self.driver.period_s
        pts = [(k, w) for k, w in samples if k <= self._step]
        if len(pts) < 8:
            raise MotorCheckError(f"wheel {wheel} sent {len(pts)} feedback frames during its "
                                  "step, too few to fit", "motors identify")
        t = np.array([k for k, _ in pts], dtype=float) * p
        w = np.array([v for _, v in pts])
        tail = w[t >= (1.0 - PLATEAU_FRACTION) * t[-1]]
        plateau = float(np.mean(tail))
        return WheelFit(wheel, self.speed_rad_s, plateau, fit_step(t, w, w0, plateau, p),
                        len(pts))


def config_lines(fits: list[WheelFit]) -> tuple[list[str], list[str]]:
    """The TOML lines to paste, and notes (shortfalls, an acceleration not observed)."""
    notes = [f"wheel {f.wheel} reached {f.plateau_rad_s:+.3g} of {f.commanded_rad_s:+.3g} "
             "rad/s: its controller limits the speed there (fitted against what it reached)"
             for f in fits
             if abs(f.plateau_rad_s - f.commanded_rad_s) > SHORTFALL * abs(f.commanded_rad_s)]
    tau = sum(f.fit.tau_s for f in fits) / len(fits)
    lines = ["[controller]",
             f"lag_compensation_s = {min(tau, 1.0):.3g}    # mean of the wheels' time constants"]
    ramped = [f for f in fits if f.fit.ramp_seen]
    if ramped:
        low = min(ramped, key=lambda f: f.fit.accel_rad_s2)
        lines += ["[limits]", (f"wheel_accel_limit_rad_s2 = {low.fit.accel_rad_s2:.3g}    "
                               f"# the smallest, wheel {low.wheel}")]
    notes.extend(f"wheel {f.wheel}: the step never reached the acceleration limit (a larger "
                 "--speed shows it)" for f in fits if not f.fit.ramp_seen)
    return lines, notes
