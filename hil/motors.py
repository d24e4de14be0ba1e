"""One wheel drive's speed dynamics, integrated exactly over any interval of constant setpoint.

Model (all at the wheel): the setpoint is clamped to the speed limit; the speed follows it with
a first-order lag ``τ`` whose rate is clamped to the acceleration limit ``a``:

    dω/dt = clamp((u − ω) / τ, −a, a)

While ``|u − ω| > aτ`` the rate saturates (a straight ramp), then the exponential takes over;
both pieces and the wheel angle (the integral of ω) are closed form, so the result does not
depend on how the interval is cut (this is why the emulator may take one step per event).
``τ = 0`` is an ideal speed loop (a pure ramp at ``a``, or a jump with no limit); ``a = 0`` means
no acceleration limit.

Braking (disabled or command timeout) ramps to zero at exactly ``a``, as a controller's
deceleration ramp does; with no acceleration limit it follows the lag to zero instead.

Injected faults (:mod:`hil.faults`) override what the drive is told with :meth:`WheelDrive.force`:
a runaway speed loop drives toward a speed of its own (and, if its enable input is broken, keeps
doing so when braked), a jammed wheel stands still at once. :meth:`WheelDrive.release` gives the
drive back to the last request it received, as if nothing had happened.
"""

from __future__ import annotations

import math

#: A speed within this of its target [rad/s] is snapped onto it, so a settled plant is detected
#: and integrated in one exact arc (the exponential otherwise never reaches it in floats).
SETTLE_RAD_S = 1e-12


class WheelDrive:
    """Speed ``omega_rad_s`` and angle ``angle_rad`` of one wheel, driven toward ``target``."""

    __slots__ = ("_decay_h", "_decay_value", "_force_ignores_brake", "_req_braking",
                 "_req_rad_s", "accel_limit_rad_s2", "angle_rad", "braking", "forced_rad_s",
                 "lag_s", "omega_rad_s", "speed_limit_rad_s", "target_rad_s")

    def __init__(self, lag_s: float, accel_limit_rad_s2: float, speed_limit_rad_s: float) -> None:
        self.lag_s = lag_s
        self.accel_limit_rad_s2 = accel_limit_rad_s2
        self.speed_limit_rad_s = speed_limit_rad_s
        self.omega_rad_s = 0.0
        self.angle_rad = 0.0
        self.target_rad_s = 0.0
        self.braking = False
        self._decay_h = -1.0
        self._decay_value = 0.0
        #: Speed an injected fault makes the drive go to, whatever it is told (None = healthy).
        self.forced_rad_s: float | None = None
        self._force_ignores_brake = False
        self._req_rad_s = 0.0
        self._req_braking = False

    def set_target(self, wheel_rad_s: float) -> None:
        """Track a new setpoint (clamped to the speed limit); ends braking.

        With neither lag nor acceleration limit the speed jumps to it at once.
        """
        lim = self.speed_limit_rad_s
        if lim > 0.0:
            # min(lim, max(-lim, ω)) without the two builtin calls (same result, NaN included)
            if not wheel_rad_s > -lim:
                wheel_rad_s = -lim
            elif not wheel_rad_s < lim:
                wheel_rad_s = lim
        self._req_rad_s = wheel_rad_s
        self._req_braking = False
        if self.forced_rad_s is not None:
            wheel_rad_s = self.forced_rad_s
        self.target_rad_s = wheel_rad_s
        self.braking = False
        if self.lag_s == 0.0 and self.accel_limit_rad_s2 == 0.0:
            self.omega_rad_s = wheel_rad_s

    def brake(self) -> None:
        """Ramp to zero at the acceleration limit (disabled, or command timeout)."""
        self._req_rad_s = 0.0
        self._req_braking = True
        if self.forced_rad_s is not None and self._force_ignores_brake:
            return
        self.target_rad_s = 0.0
        self.braking = True
        if self.lag_s == 0.0 and self.accel_limit_rad_s2 == 0.0:
            self.omega_rad_s = 0.0

    def force(self, wheel_rad_s: float, *, ignore_brake: bool, instant: bool = False) -> None:
        """An injected fault: drive toward ``wheel_rad_s`` whatever the controller says.

        ``ignore_brake``: braking (disable, command timeout) does not stop it either (a drive
        whose enable input is broken). ``instant``: the speed is there at once (a jam).
        """
        lim = self.speed_limit_rad_s
        if lim > 0.0:
            wheel_rad_s = min(lim, max(-lim, wheel_rad_s))
        self.forced_rad_s = wheel_rad_s
        self._force_ignores_brake = ignore_brake
        if instant:
            self.omega_rad_s = wheel_rad_s
        if self._req_braking and not ignore_brake:
            self.target_rad_s = 0.0
            self.braking = True
        else:
            self.target_rad_s = wheel_rad_s
            self.braking = False

    def release(self) -> None:
        """End an injected fault: follow the last request again."""
        self.forced_rad_s = None
        if self._req_braking:
            self.brake()
        else:
            self.set_target(self._req_rad_s)

    @property
    def settled(self) -> bool:
        """Whether the speed sits on its target, so it stays constant."""
        return self.omega_rad_s == self.target_rad_s

    def advance(self, dt_s: float) -> float:
        """Move ``dt_s`` forward; returns the angle turned [rad] (also added to ``angle_rad``)."""
        turned: list[float] = []
        self.advance_steps(dt_s, 1, turned)
        return turned[0]

    def advance_steps(self, h: float, n: int, turned: list[float], *,
                      stop_when_settled: bool = False) -> None:
        """Move ``n`` steps of ``h`` forward, appending each step's angle [rad] to ``turned``.

        The same as ``n`` calls of :meth:`advance` (the same operations on the same numbers,
        step by step, so bit for bit), in one call: the plant sub-steps four drives every SIL
        tick, and a method call and its attribute reads per step cost more than the step's
        arithmetic. ``stop_when_settled``: stop before a step that starts settled (the
        plant then integrates the rest in one arc once every drive is).
        """
        w = self.omega_rad_s
        u = self.target_rad_s
        angle = self.angle_rad
        a = self.accel_limit_rad_s2
        tau = 0.0 if self.braking and a > 0.0 else self.lag_s
        decay_h = self._decay_h
        decay = self._decay_value
        append = turned.append
        for _ in range(n):
            if w == u:
                if stop_when_settled:
                    break
                step = w * h
                angle += step
                append(step)
                continue
            step = 0.0
            rest = h
            err = u - w
            # |err| compared without abs() calls: the same comparisons and the same numbers,
            # NaN included, so bit-identical results.
            if a > 0.0 and (err > a * tau or err < -(a * tau)):
                # Saturated piece: a straight ramp until |u - ω| = aτ.
                if err > 0.0:
                    rate = a
                    t_ramp = (err - a * tau) / a
                else:
                    rate = -a
                    t_ramp = (-err - a * tau) / a
                if t_ramp >= rest:
                    step = w * rest + 0.5 * rate * rest * rest
                    w += rate * rest
                    rest = 0.0
                else:
                    step = w * t_ramp + 0.5 * rate * t_ramp * t_ramp
                    w = u - rate * tau
                    rest -= t_ramp
                err = u - w
            if rest > 0.0:
                if tau > 0.0:
                    # exp(-h/τ) is cached for the usual fixed sub-step. τ here is always
                    # lag_s, so the interval alone keys the cache.
                    if rest != decay_h:
                        decay_h = rest
                        decay = math.exp(-rest / tau)
                    step += u * rest - err * tau * (1.0 - decay)
                    w = u - err * decay
                else:
                    step += u * rest
                    w = u
            if -SETTLE_RAD_S <= u - w <= SETTLE_RAD_S:
                w = u
            angle += step
            append(step)
        self.omega_rad_s = w
        self.angle_rad = angle
        self._decay_h = decay_h
        self._decay_value = decay
