"""Velocity mode's setpoints: a host's body velocity to four wheel speeds within every limit.

Per tick, in this order (each step bounds what the next one sees):

1. **clamp** the host's request to ``[drive] max_speed_m_s`` (the translation's magnitude,
   scaled so its direction holds) and ``[drive] max_omega_rad_s``;
2. **saturate** it as the mission's setpoints are: its wheel speeds (inverse kinematics) scaled
   jointly to ``limits.wheel_speed_limit_rad_s`` (:func:`omr_fw.kinematics.saturate_jointly`),
   which keeps the ratio of vx, vy and Ω, so the robot goes where it was asked, slower;
3. **ramp** the body velocity toward that target at ``[drive] accel_m_s2`` (translation, as a
   vector) and ``[drive] alpha_rad_s2`` (yaw): a step in the request is never a step at the
   wheels;
4. **wheels**: the inverse kinematics of the ramped velocity, saturated jointly again (the ramp
   stays between two velocities within the limit, so this is a guard) and rate-limited jointly
   at ``limits.wheel_accel_limit_rad_s2``, what the motors can follow; the body velocity these
   wheels give (forward kinematics) is the ramp's state for the next tick.

A stale request (the deadman) is the state machine's business: it leaves VELOCITY for STOPPING,
whose ramp is the loop's (:meth:`omr_fw.runtime.firmware.Firmware._ramp_down`).
"""

from __future__ import annotations

import math

from omr_fw.kinematics import MecanumKinematics, saturate_jointly


class VelocityCommander:
    """Body-velocity requests to wheel speeds; :meth:`step` once per tick, :meth:`reset` at rest."""

    def __init__(self, kin: MecanumKinematics, period_s: float, *, max_speed_m_s: float,
                 max_omega_rad_s: float, accel_m_s2: float, alpha_rad_s2: float,
                 wheel_speed_limit_rad_s: float, wheel_accel_limit_rad_s2: float) -> None:
        """Limits as in the module docstring; ``period_s`` is the loop period [s]."""
        self._kin = kin
        self.max_speed_m_s = max_speed_m_s
        self.max_omega_rad_s = max_omega_rad_s
        self._dv_m_s = accel_m_s2 * period_s
        self._dw_rad_s = alpha_rad_s2 * period_s
        self._wheel_limit_rad_s = wheel_speed_limit_rad_s
        self._wheel_step_rad_s = wheel_accel_limit_rad_s2 * period_s
        #: The body velocity of the last setpoints [vx m/s, vy m/s, Ω rad/s].
        self.body = [0.0, 0.0, 0.0]
        #: The last wheel setpoints [rad/s].
        self.out_rad_s = [0.0, 0.0, 0.0, 0.0]
        self._want = [0.0, 0.0, 0.0, 0.0]
        self._target = [0.0, 0.0, 0.0]
        #: Whether the last request was scaled down to the wheel speed limit.
        self.saturated = False

    def reset(self) -> None:
        """At rest: the next ramp starts from zero."""
        self.body[0] = self.body[1] = self.body[2] = 0.0
        out = self.out_rad_s
        out[0] = out[1] = out[2] = out[3] = 0.0
        self.saturated = False

    def step(self, vx_m_s: float, vy_m_s: float, omega_rad_s: float) -> list[float]:
        """The wheel speeds for this tick toward the request (robot frame); non-finite = zero."""
        if not (math.isfinite(vx_m_s) and math.isfinite(vy_m_s) and math.isfinite(omega_rad_s)):
            vx_m_s = vy_m_s = omega_rad_s = 0.0
        speed = math.hypot(vx_m_s, vy_m_s)
        if speed > self.max_speed_m_s:
            scale = self.max_speed_m_s / speed
            vx_m_s *= scale
            vy_m_s *= scale
        omega_rad_s = max(-self.max_omega_rad_s, min(self.max_omega_rad_s, omega_rad_s))
        want = self._want
        target = self._target
        self._kin.inverse_into(vx_m_s, vy_m_s, omega_rad_s, want)
        self.saturated = saturate_jointly(want, self._wheel_limit_rad_s)
        self._kin.forward_into(want, target)
        body = self.body
        dx = target[0] - body[0]
        dy = target[1] - body[1]
        dv = math.hypot(dx, dy)
        if dv > self._dv_m_s:
            scale = self._dv_m_s / dv
            dx *= scale
            dy *= scale
        dw = max(-self._dw_rad_s, min(self._dw_rad_s, target[2] - body[2]))
        self._kin.inverse_into(body[0] + dx, body[1] + dy, body[2] + dw, want)
        saturate_jointly(want, self._wheel_limit_rad_s)
        out = self.out_rad_s
        d0, d1, d2, d3 = want[0] - out[0], want[1] - out[1], want[2] - out[2], want[3] - out[3]
        peak = max(abs(d0), abs(d1), abs(d2), abs(d3))
        scale = self._wheel_step_rad_s / peak if peak > self._wheel_step_rad_s else 1.0
        out[0] += d0 * scale
        out[1] += d1 * scale
        out[2] += d2 * scale
        out[3] += d3 * scale
        self._kin.forward_into(out, body)
        return out
