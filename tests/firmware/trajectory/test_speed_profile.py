"""The speed profile (trajectory.time_scaling = "profile"): from rest to rest within every limit.

Checked on the baked rows, independently of how the profile computes them: speeds against the
limit, finite differences of the speed against the tangential limits, V²|κ| against the
lateral one, |vx| + |vy| + k|Ω| against r·ω_max, and the wheels' own speed and acceleration.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from omr_fw.bake import bake
from omr_fw.config import load_config
from omr_fw.tables import Tables
from omr_fw.trajectory.arclength import ArcLength
from omr_fw.trajectory.bezier import BezierCurve
from omr_fw.trajectory.heading import Heading
from omr_fw.trajectory.profile import ProfileLimits, speed_profile

RATE_HZ = 100.0
TS = 1.0 / RATE_HZ
K_M = 0.5 * (0.316 + 0.270)
F32 = 1e-5  # float32 storage of the columns, relative


@cache
def profile_tables(*sets: str) -> Tables:
    return bake(load_config(None, ["trajectory.time_scaling=profile", "controller.zeta=1",
                                   *sets]))


def wheel_columns(t: Tables) -> np.ndarray:
    return t.data[:, [t.col(f"w{i}_ff_rad_s") for i in range(1, 5)]].astype(np.float64)


def test_starts_and_ends_at_rest_on_the_end_point() -> None:
    t = profile_tables()
    v = t.column("speed_m_s")
    assert v[0] == 0.0
    assert v[-1] == 0.0
    assert (t.data[-1, t.col("x_m")], t.data[-1, t.col("y_m")]) == (0.0, 0.0)
    assert t.duration_s * RATE_HZ == pytest.approx(round(t.duration_s * RATE_HZ), abs=1e-6)
    assert t.header["time_scaling"] == "profile"
    # The paper's curve at 0.6 m/s most of the way, 0.5 m/s² ramps: L / v + v / a.
    assert t.duration_s == pytest.approx(31.075 / 0.6 + 0.6 / 0.5, abs=0.1)


def test_speed_and_tangential_limits_hold() -> None:
    t = profile_tables("trajectory.accel_limit_m_s2=0.3", "trajectory.decel_limit_m_s2=0.8")
    v = t.column("speed_m_s").astype(np.float64)
    assert float(v.max()) <= 0.6 * (1 + F32)
    assert float(v.max()) >= 0.6 * 0.999
    dv = np.diff(v) / TS
    assert float(dv.max()) <= 0.3 * (1 + 1e-3)
    assert float(dv.min()) >= -0.8 * (1 + 1e-3)
    assert float(dv.max()) >= 0.3 * 0.99          # the limits are used, not just respected
    assert float(dv.min()) <= -0.8 * 0.99


def test_lateral_acceleration_limit_holds_and_binds() -> None:
    t = profile_tables("trajectory.lateral_accel_limit_m_s2=0.05")
    v = t.column("speed_m_s").astype(np.float64)
    kappa = t.column("curvature_1_m").astype(np.float64)
    lateral = v * v * np.abs(kappa)
    assert float(lateral.max()) <= 0.05 * (1 + 1e-4)
    assert float(lateral.max()) >= 0.05 * 0.99
    assert float(v.min(initial=1.0, where=np.abs(kappa) > 0.3)) < 0.4   # slows in the turns


@pytest.mark.parametrize("mode", ["tangent", "constant"])
def test_wheel_speed_limit_holds_and_binds(mode: str) -> None:
    """|vx| + |vy| + k|Ω| <= r ω_max: the desired body velocity and the baked wheels."""
    t = profile_tables("limits.wheel_speed_limit_rad_s=15", f"trajectory.heading_mode={mode}")
    vx, vy, om = (t.column(c).astype(np.float64) for c in ("vx_m_s", "vy_m_s", "omega_rad_s"))
    body = np.abs(vx) + np.abs(vy) + K_M * np.abs(om)
    assert float(body.max()) <= 0.030 * 15.0 * (1 + F32)
    wheels = np.abs(wheel_columns(t))
    assert float(wheels.max()) <= 15.0 * (1 + F32)
    assert float(wheels.max()) >= 15.0 * 0.99
    assert t.header["max_wheel_speed_rad_s"] <= 15.0


@pytest.mark.parametrize("heading_deg", [45.0, 135.0])
def test_lag_compensated_profile_with_wheels_that_pass_through_zero(heading_deg: float) -> None:
    """At 45° to the path two wheels hardly turn (c ≈ 0): the bound must not divide by it."""
    t = bake(load_config(None, ["trajectory.heading_mode=constant",
                                f"trajectory.heading_deg={heading_deg}",
                                "limits.wheel_speed_limit_rad_s=20"], design="improved"))
    assert t.header["max_wheel_speed_rad_s"] <= 20.0
    assert np.all(np.isfinite(t.data))


def test_wheel_acceleration_limit_holds_when_it_binds() -> None:
    """A slow motor (5 rad/s² at the wheel, tangential limits out of the way)."""
    t = profile_tables("limits.wheel_accel_limit_rad_s2=5", "trajectory.accel_limit_m_s2=10",
                       "trajectory.decel_limit_m_s2=10")
    accel = np.diff(wheel_columns(t), axis=0) / TS
    assert float(np.abs(accel).max()) <= 5.0 * 1.01
    assert float(np.abs(accel).max()) >= 5.0 * 0.9


def test_lag_compensated_command_stays_within_the_wheel_speed_limit() -> None:
    """Told ω + τ dω/dt, a wheel that speeds up is told more than it turns: the profile keeps
    that within the limit too (the bake would refuse it otherwise)."""
    t = bake(load_config(None, ["controller.design=improved",
                                "limits.wheel_speed_limit_rad_s=15"]))
    jac = np.array([[1, 1, -K_M], [1, -1, K_M], [1, 1, K_M], [1, -1, -K_M]]) / 0.030
    ff = t.data[:, [t.col(c) for c in ("vx_ff_m_s", "vy_ff_m_s", "omega_ff_rad_s")]]
    assert float(np.abs(ff.astype(np.float64) @ jac.T).max()) <= 15.0 * (1 + F32)


def test_velocities_agree_with_the_pose() -> None:
    """ds/dt is V exactly on each piece: the world velocity of the rows is R(φ)(Vxd, Vyd)."""
    t = profile_tables()
    x, y, phi = (t.column(c).astype(np.float64) for c in ("x_m", "y_m", "phi_rad"))
    vx, vy = (t.column(c).astype(np.float64) for c in ("vx_m_s", "vy_m_s"))
    xdot = (x[2:] - x[:-2]) / (2 * TS)
    ydot = (y[2:] - y[:-2]) / (2 * TS)
    c, s = np.cos(phi[1:-1]), np.sin(phi[1:-1])
    ex = np.abs(xdot - (c * vx[1:-1] - s * vy[1:-1]))
    ey = np.abs(ydot - (s * vx[1:-1] + c * vy[1:-1]))
    # Where the acceleration jumps (a ramp begins or ends) a central difference is off by
    # about a Ts / 4 = 1.25e-3 m/s; everywhere else by float32 rounding of the poses.
    assert float(max(ex.max(), ey.max())) < 0.5 * TS / 4 * 1.1
    assert np.count_nonzero(np.maximum(ex, ey) > 1e-4) <= 8


def test_straight_line_is_a_trapezoid() -> None:
    """4 m at 0.5 m/s, 0.25 m/s² up and 0.5 m/s² down: 0.5 m in 2 s, 3.25 m, 0.25 m in 1 s."""
    curve = BezierCurve([(0.0, 0.0), (4.0, 0.0)])
    arc = ArcLength(curve)
    jac = np.array([[1, 1, -K_M], [1, -1, K_M], [1, 1, K_M], [1, -1, -K_M]]) / 0.030
    limits = ProfileLimits(speed_m_s=0.5, accel_m_s2=0.25, decel_m_s2=0.5,
                           lateral_accel_m_s2=1.0, wheel_speed_rad_s=30.0,
                           wheel_accel_rad_s2=60.0)
    timing = speed_profile(curve, arc, Heading("tangent"), wheel_rows=jac, limits=limits)
    assert timing.duration_s == pytest.approx(2.0 + 3.25 / 0.5 + 1.0, rel=1e-6)
    s, v = timing.distance_m(np.array([1.0, 2.0, 5.0, timing.duration_s, -1.0, 99.0]))
    np.testing.assert_allclose(v, [0.25, 0.5, 0.5, 0.0, 0.0, 0.0], atol=2e-3)
    np.testing.assert_allclose(s[[0, 3, 4, 5]], [0.125, 4.0, 0.0, 4.0], atol=2e-3)
    grid = timing.on_grid(100.0)
    assert grid.duration_s == pytest.approx(math.ceil(timing.duration_s * 100) / 100)
    assert grid.duration_s >= timing.duration_s


def test_arc_length_both_ways() -> None:
    from omr_fw.config import PAPER_CONTROL_POINTS_M
    curve = BezierCurve(PAPER_CONTROL_POINTS_M)
    arc = ArcLength(curve)
    assert arc.length_m == pytest.approx(curve.length_m(), rel=1e-12)
    assert round(arc.length_m, 3) == 31.075
    s = np.linspace(0.0, arc.length_m, 1001)
    np.testing.assert_allclose(arc.s_of_u(arc.u_of_s(s)), s, atol=1e-9)
    stop = ArcLength(BezierCurve([(0.0, 0.0), (0.0, 0.0), (1.0, 1.0), (2.0, 1.0)]))
    s2 = np.linspace(0.0, stop.length_m, 101)
    np.testing.assert_allclose(stop.s_of_u(stop.u_of_s(s2)), s2, atol=1e-9)
