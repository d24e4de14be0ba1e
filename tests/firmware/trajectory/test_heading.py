"""Heading modes beyond the paper's tangent: constant and scheduled (Vyd != 0, Ωd = dφd/dt)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from omr_fw.bake import bake
from omr_fw.config import PAPER_CONTROL_POINTS_M, load_config
from omr_fw.errors import DesignError
from omr_fw.trajectory.arclength import ArcLength
from omr_fw.trajectory.bezier import BezierCurve
from omr_fw.trajectory.heading import Heading, scheduled_heading
from omr_fw.trajectory.reference import Reference, reference
from omr_fw.trajectory.timing import uniform_timing

RATE_HZ = 100.0
DT = 1.0 / RATE_HZ


def rows(heading: Heading, points: object = PAPER_CONTROL_POINTS_M,
         vmax: float = 0.6) -> Reference:
    curve = BezierCurve(points)  # type: ignore[arg-type]
    timing = uniform_timing(curve, vmax).on_grid(RATE_HZ)
    n = round(timing.duration_s * RATE_HZ) + 1
    return reference(curve, timing, np.arange(n) / RATE_HZ, heading=heading)


def assert_consistent(ref: Reference) -> None:
    """World velocity of the pose = R(φ)(Vxd, Vyd), dφ/dt = Ωd, V = |(Vxd, Vyd)|."""
    xdot = (ref.x_m[2:] - ref.x_m[:-2]) / (2 * DT)
    ydot = (ref.y_m[2:] - ref.y_m[:-2]) / (2 * DT)
    phidot = (ref.phi_rad[2:] - ref.phi_rad[:-2]) / (2 * DT)
    c, s = np.cos(ref.phi_rad[1:-1]), np.sin(ref.phi_rad[1:-1])
    vx, vy = ref.vx_m_s[1:-1], ref.vy_m_s[1:-1]
    np.testing.assert_allclose(xdot, c * vx - s * vy, atol=1e-5)
    np.testing.assert_allclose(ydot, s * vx + c * vy, atol=1e-5)
    # 5e-5: a central difference where a smoothstep's second derivative jumps (at the knots).
    np.testing.assert_allclose(phidot, ref.omega_rad_s[1:-1], atol=5e-5)
    np.testing.assert_allclose(np.hypot(ref.vx_m_s, ref.vy_m_s), ref.speed_m_s, rtol=1e-12)


def test_constant_heading_keeps_the_start_tangent_and_drives_sideways() -> None:
    ref = rows(Heading("constant"))
    np.testing.assert_array_equal(ref.phi_rad, 0.0)          # the paper's curve starts along +x
    np.testing.assert_array_equal(ref.omega_rad_s, 0.0)
    assert float(np.max(np.abs(ref.vy_m_s))) > 0.15           # Vyd != 0: it drives sideways
    assert float(np.min(ref.vx_m_s)) < -0.15                  # and backwards, facing +x
    assert_consistent(ref)


def test_constant_heading_of_choice() -> None:
    ref = rows(Heading("constant", constant_rad=math.radians(90.0)))
    np.testing.assert_allclose(ref.phi_rad, math.pi / 2)
    assert ref.vy_m_s[0] == pytest.approx(-ref.speed_m_s[0])  # +x world is the robot's right
    assert_consistent(ref)


def test_scheduled_heading_meets_its_knots_with_zero_rate() -> None:
    knots = ((0.0, 0.0), (0.25, math.pi / 2), (0.5, math.pi / 2), (0.75, -math.pi / 4))
    ref = rows(Heading("scheduled", schedule=knots))
    curve = BezierCurve(PAPER_CONTROL_POINTS_M)
    arc = ArcLength(curve)
    fraction = arc.s_of_u(ref.u) / arc.length_m
    for sigma, phi in knots:
        k = int(np.argmin(np.abs(fraction - sigma)))
        assert ref.phi_rad[k] == pytest.approx(phi, abs=2e-3)
        assert abs(ref.omega_rad_s[k]) < 2e-3
    after = fraction >= 0.75
    np.testing.assert_allclose(ref.phi_rad[after], -math.pi / 4)     # held after the last knot
    np.testing.assert_array_equal(ref.omega_rad_s[after], 0.0)
    assert float(np.max(np.abs(np.diff(ref.omega_rad_s)))) < 1e-3    # Ωd continuous
    assert_consistent(ref)


def test_smoothstep_schedule() -> None:
    phi, rate = scheduled_heading(np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.6, 1.0]),
                                  ((0.2, 1.0), (0.4, 3.0)))
    np.testing.assert_allclose(phi, [1.0, 1.0, 1.0, 2.0, 3.0, 3.0, 3.0])
    np.testing.assert_allclose(rate, [0.0, 0.0, 0.0, 1.5 * 2.0 / 0.2, 0.0, 0.0, 0.0])


def test_a_reversing_path_is_fine_without_a_tangent_heading() -> None:
    """An omnidirectional robot drives back the way it came without turning round."""
    points = [(0.0, 0.0), (2.0, 0.0), (1.0, 0.0)]
    with pytest.raises(DesignError, match="reverses"):
        rows(Heading("tangent"), points, vmax=0.5)
    ref = rows(Heading("constant"), points, vmax=0.5)
    np.testing.assert_array_equal(ref.phi_rad, 0.0)
    assert ref.vx_m_s[0] > 0.0
    assert ref.vx_m_s[-1] < 0.0
    assert_consistent(ref)


def test_paper_gains_refuse_a_still_heading_the_improved_design_bakes_it() -> None:
    with pytest.raises(DesignError, match="holds still on every moving row") as info:
        bake(load_config(None, ["trajectory.heading_mode=constant"]))
    assert info.value.where == "controller.zeta"
    t = bake(load_config(None, ["trajectory.heading_mode=constant", "controller.rate_hz=10"],
                         design="improved"))
    np.testing.assert_array_equal(t.column("omega_rad_s"), 0.0)
    np.testing.assert_allclose(t.column("k1_1_s"), 4.0)       # ζ = 1, ωn = the floor, Ωd = 0
    np.testing.assert_allclose(t.column("k2_1_s"), 4.0)
    np.testing.assert_allclose(t.column("k3_1_s"), 8.0)
    assert t.header["heading_mode"] == "constant"


def test_schedule_in_the_config() -> None:
    cfg = load_config(None, ["trajectory.heading_mode=scheduled", "controller.rate_hz=10",
                             "trajectory.heading_schedule=[[0, 0], [0.5, 180], [1, 360]]"],
                      design="improved")
    t = bake(cfg)
    phi = t.column("phi_rad")
    assert phi[0] == 0.0
    assert float(phi[-1]) == pytest.approx(2 * math.pi, abs=1e-6)   # not wrapped
    assert float(np.max(t.column("omega_rad_s"))) > 0.1
