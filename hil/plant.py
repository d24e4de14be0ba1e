"""The physical plant: four wheel drives and the rigid body they carry, with ground truth.

Integration: each wheel's angle over a sub-step is exact (:mod:`hil.motors`); the body moves
along the arc whose body-frame integrals are the least-squares fit of the four wheels' ground
travel (:mod:`hil.mecanum`, :mod:`hil.robot`). Heading is therefore exact; position is exact
while the wheel speeds are constant (one arc for the whole interval, whatever its length) and
otherwise sub-stepped at ``integration_step_s``, where the arc of the mean velocity is off by
O(h³) per step. Measured over the whole paper trajectory against a 20 µs integration
(``python bench/plant_step.py``): 0.006 µm at 1 ms, 0.15 µm at the default 5 ms, 0.6 µm at
10 ms, all far below the pose source's 0.1 mm quantum and the encoder's 0.05 mm.

Slip model: ``wheel_slip`` is the fraction of a wheel's surface speed lost to the floor, so wheel
i moves the ground by ``r·scale_i·(1 − slip_i)`` per radian; the body velocity is the
least-squares fit of the four. An injected slip (:meth:`Plant.set_extra_slip`, a wet patch)
multiplies in: ``1 − slip = (1 − slip_plant)(1 − slip_injected)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hil.mecanum import Mecanum, Vec3
from hil.motors import WheelDrive
from hil.plant_config import PlantConfig
from hil.robot import SERIES_BELOW_RAD
from omr_fw.config import Config


@dataclass(frozen=True)
class Truth:
    """Ground truth at ``t_ns``: pose (φ continuous, not wrapped), body velocity, wheel speeds."""

    t_ns: int
    x_m: float
    y_m: float
    phi_rad: float
    vx_m_s: float
    vy_m_s: float
    omega_rad_s: float
    wheel_rad_s: tuple[float, float, float, float]


class Plant:
    """Wheels and body, advanced in integer nanoseconds."""

    def __init__(self, cfg: Config, plant: PlantConfig,
                 initial_pose: tuple[float, float, float]) -> None:
        self.mecanum = Mecanum.from_config(cfg)
        r = cfg.robot.wheel_radius_m
        scale = plant.per_wheel("wheel_radius_scale")
        slip = plant.per_wheel("wheel_slip")
        self._base_m_per_rad = tuple(r * scale[i] * (1.0 - slip[i]) for i in range(4))
        #: Ground travel per wheel radian [m/rad], wheels 1..4.
        self.ground_m_per_rad = self._base_m_per_rad
        self.drives = tuple(WheelDrive(plant.motor_lag_s, plant.wheel_accel_limit_rad_s2,
                                       plant.wheel_speed_limit_rad_s) for _ in range(4))
        self.step_ns = max(1, round(plant.integration_step_s * 1e9))
        self.x_m, self.y_m, self.phi_rad = (float(v) for v in initial_pose)
        self.t_ns = 0

    def advance_to(self, t_ns: int) -> None:
        """Integrate from ``self.t_ns`` to ``t_ns`` (one exact arc when every wheel is settled).

        Sub-steps of ``step_ns`` while any wheel is still changing speed, then whatever is left
        in one step: the rest of the interval, as one exact arc once every wheel is settled, or
        the last partial sub-step. Each drive integrates its run of sub-steps in one call
        (:meth:`~hil.motors.WheelDrive.advance_steps`); a drive that settles before the others
        keeps turning at its speed, step by step, exactly as a per-step :meth:`advance` would.

        Each sub-step is :func:`~hil.robot.arc_step` of the wheels' least-squares travel. The
        SIL runs it every tick (two 5 ms sub-steps at 100 Hz), so the arc is written out here
        (the same operations in the same order, bit for bit: a test checks it against
        ``arc_step``) and the pose, the time and the pseudo-inverse stay in locals until the
        end.
        """
        t = self.t_ns
        if t >= t_ns:
            return
        drives = self.drives
        step_ns = self.step_ns
        full = (t_ns - t) // step_ns
        steps: list[list[float]] = [[], [], [], []]
        taken = 0
        if full:
            h = step_ns * 1e-9
            for d, turned in zip(drives, steps, strict=True):
                d.advance_steps(h, full, turned, stop_when_settled=True)
                taken = max(taken, len(turned))
            for d, turned in zip(drives, steps, strict=True):
                if len(turned) < taken:  # settled before the others: constant speed
                    d.advance_steps(h, taken - len(turned), turned)
        rest_ns = t_ns - t - taken * step_ns
        if rest_ns:
            h = rest_ns * 1e-9
            for d, turned in zip(drives, steps, strict=True):
                turned.append(d.advance(h))
        g0, g1, g2, g3 = self.ground_m_per_rad
        (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3) = self.mecanum.pinv
        x, y, phi = self.x_m, self.y_m, self.phi_rad
        sin, cos = math.sin, math.cos
        for t0, t1, t2, t3 in zip(*steps, strict=True):
            s0 = g0 * t0
            s1 = g1 * t1
            s2 = g2 * t2
            s3 = g3 * t3
            forward = a0 * s0 + a1 * s1 + a2 * s2 + a3 * s3
            left = b0 * s0 + b1 * s1 + b2 * s2 + b3 * s3
            dphi = c0 * s0 + c1 * s1 + c2 * s2 + c3 * s3
            # arc_step(pose, forward, left, dphi), with arc_factors(dphi) inline
            if abs(dphi) < SERIES_BELOW_RAD:
                p2 = dphi * dphi
                s_f = 1.0 - p2 / 6.0 + p2 * p2 / 120.0
                c_f = dphi * (0.5 - p2 / 24.0 + p2 * p2 / 720.0)
            else:
                half = sin(0.5 * dphi)
                s_f = sin(dphi) / dphi
                c_f = 2.0 * half * half / dphi
            dx_b = s_f * forward - c_f * left
            dy_b = c_f * forward + s_f * left
            cos_p = cos(phi)
            sin_p = sin(phi)
            x, y, phi = (x + cos_p * dx_b - sin_p * dy_b, y + sin_p * dx_b + cos_p * dy_b,
                         phi + dphi)
        self.x_m, self.y_m, self.phi_rad = x, y, phi
        self.t_ns = t_ns

    def set_extra_slip(self, wheel_index: int, slip: float) -> None:
        """Injected slip of wheel ``wheel_index`` (0..3) on top of the plant's; 0 ends it."""
        if not 0.0 <= slip < 1.0:
            raise ValueError(f"slip must be in [0, 1), got {slip}")
        g = list(self.ground_m_per_rad)
        g[wheel_index] = self._base_m_per_rad[wheel_index] * (1.0 - slip)
        self.ground_m_per_rad = (g[0], g[1], g[2], g[3])

    def place(self, pose: tuple[float, float, float]) -> None:
        """Put the body at ``pose`` (x [m], y [m], φ [rad]): an operator carrying it back."""
        self.x_m, self.y_m, self.phi_rad = (float(v) for v in pose)

    def body_velocity(self) -> Vec3:
        """Body velocity (vx [m/s], vy [m/s], Ω [rad/s]) from the wheels' speeds now."""
        d0, d1, d2, d3 = self.drives
        g0, g1, g2, g3 = self.ground_m_per_rad
        return self.mecanum.body_velocity((g0 * d0.omega_rad_s, g1 * d1.omega_rad_s,
                                           g2 * d2.omega_rad_s, g3 * d3.omega_rad_s))

    def truth(self) -> Truth:
        """Ground truth now (body velocity from the wheels' instantaneous speeds)."""
        d0, d1, d2, d3 = self.drives
        vx, vy, om = self.body_velocity()
        return Truth(t_ns=self.t_ns, x_m=self.x_m, y_m=self.y_m, phi_rad=self.phi_rad,
                     vx_m_s=vx, vy_m_s=vy, omega_rad_s=om,
                     wheel_rad_s=(d0.omega_rad_s, d1.omega_rad_s, d2.omega_rad_s,
                                  d3.omega_rad_s))

