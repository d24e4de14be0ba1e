"""Go to start: from where the robot stands to the mission's start pose, slowly, on its own law.

The mission's controller tracks a reference in time; the way to the start has none, so a
proportional pose law steers it instead. Per tick:

1. **error** in the world frame (position, and the heading wrapped to one turn), rotated into
   the body frame: the holonomic base drives the straight line to the start while it turns;
2. **proportional** body velocity ``gain_1_s`` × error, its translation capped to
   ``[go_to_start] speed_m_s`` and to ``√(2 a d)`` (so the remaining distance d always suffices
   to stop at ``accel_m_s2``; likewise the yaw rate with ``alpha_rad_s2``), the yaw rate to
   ``omega_rad_s``;
3. **wheels** through a :class:`~omr_fw.runtime.velocity.VelocityCommander` with these limits:
   the joint wheel saturation at ``limits.wheel_speed_limit_rad_s`` and the ramps velocity mode
   and the mission use.

It has **arrived** when the pose is within ``[go_to_start] arrive_tolerance_m`` /
``arrive_tolerance_deg`` of the start, tighter than the start tolerances (``config check``
holds them so): the Start that follows is judged on those, and a mission that starts within
its tracking bars is judged on the bars from its first row. Plain floats and preallocated
lists only: a step allocates nothing.
"""

from __future__ import annotations

import math

from omr_fw.angles import wrap_angle_rad
from omr_fw.kinematics import MecanumKinematics
from omr_fw.runtime.velocity import VelocityCommander


class GoToStartLaw:
    """Pose to wheel speeds toward one goal pose; :meth:`step` once per tick from rest."""

    def __init__(self, kin: MecanumKinematics, period_s: float, goal: tuple[float, float, float],
                 *, gain_1_s: float, speed_m_s: float, omega_rad_s: float, accel_m_s2: float,
                 alpha_rad_s2: float, wheel_speed_limit_rad_s: float,
                 wheel_accel_limit_rad_s2: float, arrive_m: float,
                 arrive_rad: float) -> None:
        """``goal``: (x [m], y [m], φ [rad]) in the world frame; limits as the module says."""
        self.goal_x_m, self.goal_y_m, self.goal_phi_rad = goal
        self.gain_1_s = gain_1_s
        self.speed_m_s = speed_m_s
        self.omega_rad_s = omega_rad_s
        self._two_a = 2.0 * accel_m_s2
        self._two_alpha = 2.0 * alpha_rad_s2
        self._arrive_m = arrive_m
        self._arrive_rad = arrive_rad
        self.commander = VelocityCommander(
            kin, period_s, max_speed_m_s=speed_m_s, max_omega_rad_s=omega_rad_s,
            accel_m_s2=accel_m_s2, alpha_rad_s2=alpha_rad_s2,
            wheel_speed_limit_rad_s=wheel_speed_limit_rad_s,
            wheel_accel_limit_rad_s2=wheel_accel_limit_rad_s2)
        #: The pose's distance to the goal at the last step [m].
        self.distance_m = math.inf
        #: The heading error at the last step [rad], wrapped.
        self.heading_error_rad = math.inf
        #: The last step found the pose within the arrival tolerances.
        self.arrived = False

    def distance_to_goal_m(self, x_m: float, y_m: float) -> float:
        """How far (x, y) is from the goal's position [m]."""
        return math.hypot(self.goal_x_m - x_m, self.goal_y_m - y_m)

    def reset(self) -> None:
        """At rest: the next step ramps up from zero."""
        self.commander.reset()
        self.arrived = False

    def step(self, x_m: float, y_m: float, phi_rad: float) -> list[float]:
        """The wheel speeds [rad/s] for this tick from pose (x, y, φ); sets :attr:`arrived`."""
        ex = self.goal_x_m - x_m
        ey = self.goal_y_m - y_m
        e_phi = wrap_angle_rad(self.goal_phi_rad - phi_rad)
        d = math.hypot(ex, ey)
        self.distance_m = d
        self.heading_error_rad = e_phi
        self.arrived = d <= self._arrive_m and abs(e_phi) <= self._arrive_rad
        c = math.cos(phi_rad)
        s = math.sin(phi_rad)
        k = self.gain_1_s
        vx = k * (c * ex + s * ey)
        vy = k * (c * ey - s * ex)
        v = k * d
        cap = min(self.speed_m_s, math.sqrt(self._two_a * d))
        if v > cap:
            scale = cap / v
            vx *= scale
            vy *= scale
        w_cap = min(self.omega_rad_s, math.sqrt(self._two_alpha * abs(e_phi)))
        w = max(-w_cap, min(w_cap, k * e_phi))
        return self.commander.step(vx, vy, w)
