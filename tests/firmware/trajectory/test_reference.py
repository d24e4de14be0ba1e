"""The reference (eqs. 11-15): time scaling, tangent heading, held heading, curvature, no NaN."""

from __future__ import annotations

import math

import numpy as np
import pytest

from omr_fw.config import PAPER_CONTROL_POINTS_M
from omr_fw.errors import DesignError
from omr_fw.trajectory.bezier import BezierCurve
from omr_fw.trajectory.reference import Reference, curvature_summary, reference
from omr_fw.trajectory.timing import UniformTiming, speed_extremes, uniform_timing

RATE_HZ = 100.0


def _rows(points: object, vmax: float = 0.6, rate: float = RATE_HZ
          ) -> tuple[BezierCurve, UniformTiming, Reference]:
    curve = BezierCurve(points)  # type: ignore[arg-type]
    timing = uniform_timing(curve, vmax).on_grid(rate)
    n = round(timing.duration_s * rate) + 1
    return curve, timing, reference(curve, timing, np.arange(n) / rate)


@pytest.fixture(scope="module")
def paper() -> tuple[BezierCurve, UniformTiming, Reference]:
    return _rows(PAPER_CONTROL_POINTS_M)


def _all_finite(ref: Reference) -> bool:
    return all(bool(np.all(np.isfinite(getattr(ref, f)))) for f in (
        "x_m", "y_m", "phi_rad", "vx_m_s", "vy_m_s", "omega_rad_s", "speed_m_s",
        "curvature_1_m"))


def test_uniform_duration_makes_the_max_speed_the_limit() -> None:
    curve = BezierCurve(PAPER_CONTROL_POINTS_M)
    timing = uniform_timing(curve, 0.6)
    assert round(timing.duration_s, 3) == 140.833
    ext = speed_extremes(curve)
    assert ext.max_m / timing.duration_s == pytest.approx(0.6, rel=1e-12)
    # Nothing on a much denser grid is faster than the refined maximum.
    assert float(np.max(curve.speed(np.linspace(0, 1, 400001)))) <= ext.max_m * (1 + 1e-12)


def test_speed_limit_holds_on_every_row_and_is_reached(paper) -> None:
    _, timing, ref = paper
    assert float(ref.speed_m_s.max()) <= 0.6 * (1 + 1e-12)
    assert float(ref.speed_m_s.max()) >= 0.6 * (1 - 1 / (timing.duration_s * RATE_HZ))


def test_grid_timing_ends_on_the_end_point(paper) -> None:
    _, timing, ref = paper
    assert timing.duration_s == pytest.approx(140.84)
    assert ref.u[-1] == 1.0
    assert (ref.x_m[-1], ref.y_m[-1]) == (0.0, 0.0)
    assert ref.t_s[-1] == pytest.approx(timing.duration_s)


def test_tangent_mode(paper) -> None:
    _, _, ref = paper
    np.testing.assert_array_equal(ref.vy_m_s, 0.0)
    np.testing.assert_array_equal(ref.vx_m_s, ref.speed_m_s)
    np.testing.assert_allclose(ref.omega_rad_s, ref.speed_m_s * ref.curvature_1_m, rtol=1e-15)


def test_heading_is_continuous_and_turns_once(paper) -> None:
    _, _, ref = paper
    assert ref.phi_rad[0] == 0.0
    assert ref.phi_rad[-1] == pytest.approx(2 * math.pi, abs=1e-9)  # never wrapped
    assert float(np.max(np.abs(np.diff(ref.phi_rad)))) < 0.01


def test_velocities_agree_with_the_pose(paper) -> None:
    """World velocity of the pose = R(φ) (Vxd, Vyd) and dφ/dt = Ωd (central differences)."""
    _, _, ref = paper
    dt = 1.0 / RATE_HZ
    xdot = (ref.x_m[2:] - ref.x_m[:-2]) / (2 * dt)
    ydot = (ref.y_m[2:] - ref.y_m[:-2]) / (2 * dt)
    phidot = (ref.phi_rad[2:] - ref.phi_rad[:-2]) / (2 * dt)
    c, s = np.cos(ref.phi_rad[1:-1]), np.sin(ref.phi_rad[1:-1])
    vx, vy = ref.vx_m_s[1:-1], ref.vy_m_s[1:-1]
    np.testing.assert_allclose(xdot, c * vx - s * vy, atol=1e-5)
    np.testing.assert_allclose(ydot, s * vx + c * vy, atol=1e-5)
    np.testing.assert_allclose(phidot, ref.omega_rad_s[1:-1], atol=1e-6)


def test_paper_curvature_range(paper) -> None:
    curve, _, ref = paper
    cs = curvature_summary(curve, ref)
    assert not cs.straight_or_inflection
    assert round(cs.rho_min_m, 3) == 2.787
    assert round(cs.rho_max_m, 3) == 14.645
    # The refined extremes are at least as extreme as every row.
    k = np.abs(ref.curvature_1_m)
    assert cs.kappa_abs_min_1_m <= k.min()
    assert cs.kappa_abs_max_1_m >= k.max()


def test_straight_line_has_zero_curvature_and_no_nan() -> None:
    curve, _, ref = _rows([(0.0, 0.0), (3.0, 4.0)], vmax=0.5)
    assert _all_finite(ref)
    np.testing.assert_array_equal(ref.curvature_1_m, 0.0)
    np.testing.assert_array_equal(ref.omega_rad_s, 0.0)
    np.testing.assert_allclose(ref.phi_rad, math.atan2(4.0, 3.0))
    cs = curvature_summary(curve, ref)
    assert cs.straight_or_inflection
    assert math.isinf(cs.rho_max_m)
    assert math.isinf(cs.rho_min_m)


def test_collinear_points_with_rounding_are_straight() -> None:
    """y = 3/7 x is not exact in binary: rounding noise must not read as curvature."""
    curve, _, ref = _rows([(0.0, 0.0), (0.7, 0.3), (2.1, 0.9), (2.8, 1.2)], vmax=0.5)
    np.testing.assert_array_equal(ref.curvature_1_m, 0.0)
    assert curvature_summary(curve, ref).straight_or_inflection


@pytest.mark.parametrize(("points", "u_zero"), [
    (((0.0, 0.0), (1.0, 1.0), (2.0, -1.0), (3.0, 0.0)), 0.5),      # symmetric: κ(0.5) = 0
    (((0.0, 0.0), (1.0, 1.3), (2.2, -0.9), (3.0, 0.1)), 0.5313),   # no sample is zero
])
def test_inflection_is_found_between_rows(points: tuple[tuple[float, float], ...],
                                          u_zero: float) -> None:
    """An S curve sampled at 4 rows: the sign change is found though no row is on it."""
    curve = BezierCurve(points)
    timing = uniform_timing(curve, 1.0)
    t = np.array([0.0, 0.33, 0.71, 1.0]) * timing.duration_s
    ref = reference(curve, timing, t)
    assert np.all(ref.curvature_1_m != 0.0)
    assert ref.curvature_1_m[1] * ref.curvature_1_m[2] < 0.0
    cs = curvature_summary(curve, ref)
    assert cs.straight_or_inflection
    assert cs.zero_u == pytest.approx(u_zero, abs=1e-3)
    assert math.isinf(cs.rho_max_m)
    assert math.isfinite(cs.rho_min_m)


def test_zero_speed_at_the_start_holds_the_first_tangent() -> None:
    """P0 = P1: B'(0) = 0, the heading at t = 0 is the first defined one."""
    _, _, ref = _rows([(0.0, 0.0), (0.0, 0.0), (1.0, 1.0), (2.0, 1.0)], vmax=0.5)
    assert _all_finite(ref)
    assert ref.speed_m_s[0] == 0.0
    assert ref.omega_rad_s[0] == 0.0
    assert ref.phi_rad[0] == ref.phi_rad[1]
    assert ref.phi_rad[1] == pytest.approx(math.pi / 4, abs=0.01)


def test_zero_speed_at_the_end_holds_the_last_tangent() -> None:
    _, _, ref = _rows([(0.0, 0.0), (1.0, 0.0), (2.0, 1.0), (2.0, 1.0)], vmax=0.5)
    assert _all_finite(ref)
    assert ref.speed_m_s[-1] == 0.0
    assert ref.phi_rad[-1] == ref.phi_rad[-2]


def test_a_path_that_reverses_is_refused() -> None:
    with pytest.raises(DesignError, match="reverses") as info:
        _rows([(0.0, 0.0), (2.0, 0.0), (1.0, 0.0)], vmax=0.5)
    assert info.value.where == "trajectory.control_points_m"


def test_a_path_of_one_point_is_refused() -> None:
    with pytest.raises(DesignError, match="zero length"):
        uniform_timing(BezierCurve([(1.0, 2.0), (1.0, 2.0), (1.0, 2.0)]), 0.6)


def test_unknown_heading_mode_is_refused(paper) -> None:
    curve, timing, _ = paper
    with pytest.raises(DesignError, match="heading mode"):
        reference(curve, timing, [0.0, 1.0], heading_mode="sideways")


def test_on_grid_never_shortens() -> None:
    for t_min in (0.001, 1.0, 140.83333333333334, 3.0000000001):
        for rate in (1.0, 10.0, 100.0, 1000.0):
            t = UniformTiming(t_min).on_grid(rate).duration_s
            assert t >= t_min * (1 - 1e-12)
            assert t < t_min + 1.0 / rate + 1e-12
            assert abs(t * rate - round(t * rate)) < 1e-6
