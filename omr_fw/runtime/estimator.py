"""The firmware's pose estimate: from the pose frame, from wheel odometry, or both.

* ``pose_frame`` (default, the paper's assumption): the latest accepted pose sample.
* ``odometry``: wheel feedback integrated tick by tick (a constant body velocity over a tick is an
  arc), set to the trajectory's start pose when a run starts on the operator's StartAtStartPose
  (:mod:`omr_fw.runtime.states`; a pose sample, if one is fresh, must agree with it).
* ``both``: the latest accepted pose sample, carried forward to now by the odometry displacement
  since the sample was taken (its reported age included): the pose frame fixes the drift, the
  odometry fixes the delay and fills the ticks between pose frames.

A pose sample further from the estimate than the robot can physically move since the last
accepted sample (speed limit · elapsed time + ``pose.jump_margin_m``; likewise for heading) is
rejected and counted. So is a sample whose reported age (``Pose_Age``) exceeds ``pose.max_age_s``:
the source itself says the pose is old, and delay compensation cannot carry it forward further
than its history, so a sample older than the limit is not used at all (counted in
:attr:`PoseEstimator.ages_rejected`). A source that only sends such samples goes stale like a
silent one: a PoseTimeout while running. Re-acquiring after a loss: once no sample has been
accepted for longer than the pose timeout, the estimate is stale and the next sample is accepted
as it is. While running, that same staleness is a PoseTimeout fault first, so a jump never moves
a running robot.
"""

from __future__ import annotations

import math

from omr_fw.angles import wrap_angle_rad
from omr_fw.kinematics import MecanumKinematics

#: Ticks of odometry history kept for delay compensation (longer ages are clamped to it).
HISTORY_TICKS = 256


class PoseEstimator:
    """Pose estimate ``x_m, y_m, phi_rad`` (φ wrapped to [−π, π)) updated once per tick."""

    def __init__(self, source: str, kinematics: MecanumKinematics, period_s: float, *,
                 max_speed_m_s: float, max_yaw_rate_rad_s: float, jump_margin_m: float,
                 jump_margin_rad: float, stale_after_ticks: int,
                 max_age_s: float = math.inf) -> None:
        """Limits bound the physically possible motion used by the jump check.

        ``max_age_s``: the largest sample age accepted (``pose.max_age_s``) [s].
        """
        if source not in ("pose_frame", "odometry", "both"):
            raise ValueError(f"unknown pose source {source!r}")
        self.source = source
        self._kin = kinematics
        self._ts = period_s
        self._vmax = max_speed_m_s
        self._wmax = max_yaw_rate_rad_s
        self._margin_m = jump_margin_m
        self._margin_rad = jump_margin_rad
        self._stale_after = stale_after_ticks
        self._max_age_s = max_age_s
        self.x_m = 0.0
        self.y_m = 0.0
        self.phi_rad = 0.0
        self.valid = False
        self.last_sample_tick = -1
        self.jumps_rejected = 0
        #: Samples refused because their reported age exceeds ``max_age_s``.
        self.ages_rejected = 0
        self.samples_accepted = 0
        #: Body velocity [vx m/s, vy m/s, Ω rad/s] of the last :meth:`on_tick` (the slip monitor
        #: reads it instead of solving the same kinematics again).
        self.body = [0.0, 0.0, 0.0]
        # Odometry: a pose integrated from feedback since start-up, and its recent history.
        self.odom_x_m = 0.0
        self.odom_y_m = 0.0
        self.odom_phi_rad = 0.0
        self._hist_x = [0.0] * HISTORY_TICKS
        self._hist_y = [0.0] * HISTORY_TICKS
        self._hist_phi = [0.0] * HISTORY_TICKS
        # Raw last accepted sample, and the odometry pose at its sampling time (for "both").
        self._sx = 0.0
        self._sy = 0.0
        self._sphi = 0.0
        self._ox = 0.0
        self._oy = 0.0
        self._ophi = 0.0
        self._last_tick = -1

    def pose_fresh(self, tick: int) -> bool:
        """A pose sample was accepted within the staleness window."""
        return self.last_sample_tick >= 0 and tick - self.last_sample_tick <= self._stale_after

    @property
    def last_sample(self) -> tuple[float, float, float]:
        """The last accepted pose sample as it arrived (x [m], y [m], φ [rad])."""
        return (self._sx, self._sy, self._sphi)

    def seed(self, x_m: float, y_m: float, phi_rad: float) -> None:
        """Set the estimate (odometry mode at the start of a run)."""
        self.x_m = x_m
        self.y_m = y_m
        self.phi_rad = wrap_angle_rad(phi_rad)
        self.valid = True

    def on_pose_sample(self, x_m: float, y_m: float, phi_rad: float, age_s: float,
                       tick: int) -> bool:
        """Offer a complete pose sample received this tick; returns whether it was accepted."""
        if not (math.isfinite(x_m) and math.isfinite(y_m) and math.isfinite(phi_rad)
                and math.isfinite(age_s)):
            self.jumps_rejected += 1
            return False
        if not 0.0 <= age_s <= self._max_age_s:
            self.ages_rejected += 1
            return False
        if self.pose_fresh(tick):
            dt = (tick - self.last_sample_tick) * self._ts
            dist = math.hypot(x_m - self._sx, y_m - self._sy)
            dphi = abs(wrap_angle_rad(phi_rad - self._sphi))
            if (dist > self._vmax * dt + self._margin_m
                    or dphi > self._wmax * dt + self._margin_rad):
                self.jumps_rejected += 1
                return False
        self._sx = x_m
        self._sy = y_m
        self._sphi = phi_rad
        self.last_sample_tick = tick
        self.samples_accepted += 1
        if self.source == "both":
            back = min(HISTORY_TICKS - 1, max(0, round(age_s / self._ts)))
            i = (tick - back) % HISTORY_TICKS
            self._ox = self._hist_x[i]
            self._oy = self._hist_y[i]
            self._ophi = self._hist_phi[i]
            self._fuse()
        elif self.source == "pose_frame" or not self.valid:
            self.seed(x_m, y_m, phi_rad)
        return True

    def on_tick(self, motor_rad_s: list[float], tick: int) -> None:
        """Integrate odometry up to ``tick`` from the latest measured motor speeds.

        Call once per executed tick, before :meth:`on_pose_sample` of the same tick: the
        odometry pose stored for ``tick`` is then the one a sample of age 0 at that tick is
        paired with. Ticks the loop skipped (an overrun it only counts) are integrated too, one
        period each at these speeds, and stored in the history, so a skipped tick neither
        shortens the odometry nor leaves a stale history slot for delay compensation. At most
        ``HISTORY_TICKS - 1`` of them: a longer stall is far past the overrun fault's limit,
        and the odometry is then short by the excess (nothing drives on it any more).
        """
        body = self.body
        self._kin.forward_into(motor_rad_s, body)
        vx, vy, om = body[0], body[1], body[2]
        ts = self._ts
        dth = om * ts
        if abs(dth) < 1e-9:
            fwd = vx * ts
            lat = vy * ts
        else:
            sn = math.sin(dth) / om
            cs = (1.0 - math.cos(dth)) / om
            fwd = sn * vx - cs * vy
            lat = cs * vx + sn * vy
        last = self._last_tick
        self._last_tick = tick
        if 0 <= last < tick - 1:
            self._integrate_skipped(min(tick - last - 1, HISTORY_TICKS - 1), tick, fwd, lat, dth)
        phi = self.odom_phi_rad
        c = math.cos(phi)
        s = math.sin(phi)
        x = self.odom_x_m + (c * fwd - s * lat)
        y = self.odom_y_m + (s * fwd + c * lat)
        phi += dth
        self.odom_x_m = x
        self.odom_y_m = y
        self.odom_phi_rad = phi
        i = tick % HISTORY_TICKS
        self._hist_x[i] = x
        self._hist_y[i] = y
        self._hist_phi[i] = phi
        source = self.source
        if source == "pose_frame":
            return
        if source == "odometry" and self.valid:
            self._integrate_estimate(fwd, lat, dth)
        elif source == "both" and self.last_sample_tick >= 0:
            self._fuse()

    def _integrate_skipped(self, periods: int, tick: int, fwd: float, lat: float,
                           dth: float) -> None:
        """The ``periods`` ticks before ``tick`` the loop skipped, one period each (rare)."""
        for t in range(tick - periods, tick):
            c = math.cos(self.odom_phi_rad)
            s = math.sin(self.odom_phi_rad)
            self.odom_x_m += c * fwd - s * lat
            self.odom_y_m += s * fwd + c * lat
            self.odom_phi_rad += dth
            i = t % HISTORY_TICKS
            self._hist_x[i] = self.odom_x_m
            self._hist_y[i] = self.odom_y_m
            self._hist_phi[i] = self.odom_phi_rad
            if self.source == "odometry" and self.valid:
                self._integrate_estimate(fwd, lat, dth)

    def _integrate_estimate(self, fwd: float, lat: float, dth: float) -> None:
        """Move the estimate (``odometry`` source) by one period's arc."""
        c = math.cos(self.phi_rad)
        s = math.sin(self.phi_rad)
        self.x_m += c * fwd - s * lat
        self.y_m += s * fwd + c * lat
        self.phi_rad = wrap_angle_rad(self.phi_rad + dth)

    def _fuse(self) -> None:
        """Estimate = sample ⊕ (odometry now ⊖ odometry at the sample's time)."""
        dx = self.odom_x_m - self._ox
        dy = self.odom_y_m - self._oy
        dphi = self.odom_phi_rad - self._ophi
        # The displacement in the odometry frame at sample time, re-expressed in the sample's.
        rot = self._sphi - self._ophi
        c = math.cos(rot)
        s = math.sin(rot)
        self.x_m = self._sx + c * dx - s * dy
        self.y_m = self._sy + s * dx + c * dy
        self.phi_rad = wrap_angle_rad(self._sphi + dphi)
        self.valid = True
