"""Exact arc integration of a constant body velocity, and the plant built on it."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.angles import wrap_angle_rad
from hil.plant import Plant
from hil.plant_config import IDEAL, PlantConfig
from hil.robot import arc_factors, arc_step, offset_pose
from omr_fw.config import Config


def _arc(pose: tuple[float, float, float], vx: float, vy: float, om: float,
         t: float) -> tuple[float, float, float]:
    return arc_step(pose, vx * t, vy * t, om * t)


def _circle_closed_form(pose: tuple[float, float, float], vx: float, vy: float, om: float,
                        t: float) -> tuple[float, float, float]:
    """Rotation about the instantaneous centre: independent of hil.robot's formula."""
    x, y, phi = pose
    c, s = math.cos(phi), math.sin(phi)
    # Centre of rotation: at (-vy/Ω, vx/Ω) in the robot frame.
    cx = x + c * (-vy / om) - s * (vx / om)
    cy = y + s * (-vy / om) + c * (vx / om)
    a = om * t
    rx, ry = x - cx, y - cy
    return (cx + math.cos(a) * rx - math.sin(a) * ry, cy + math.sin(a) * rx + math.cos(a) * ry,
            phi + a)


def _fine_euler(pose: tuple[float, float, float], vx: float, vy: float, om: float,
                t: float, *, n: int = 2_000_000) -> tuple[float, float, float]:
    h = t / n
    phi = pose[2] + om * h * np.arange(n)
    x = pose[0] + h * np.sum(vx * np.cos(phi) - vy * np.sin(phi))
    y = pose[1] + h * np.sum(vx * np.sin(phi) + vy * np.cos(phi))
    return float(x), float(y), pose[2] + om * t


@pytest.mark.parametrize(("vx", "vy", "om"), [(0.6, 0.0, 0.0865), (0.3, -0.2, -0.5),
                                              (0.0, 0.4, 1.3), (0.5, 0.1, 0.0)])
def test_arc_equals_closed_form_and_fine_euler(vx: float, vy: float, om: float) -> None:
    start = (1.0, -2.0, 0.7)
    t = 10.0
    got = _arc(start, vx, vy, om, t)
    if om != 0.0:
        expected = _circle_closed_form(start, vx, vy, om, t)
    else:
        expected = (start[0] + t * (vx * math.cos(0.7) - vy * math.sin(0.7)),
                    start[1] + t * (vx * math.sin(0.7) + vy * math.cos(0.7)), 0.7)
    assert got == pytest.approx(expected, abs=1e-12)
    # Euler with 2e6 steps: error ~ v·Ω·t·h/2 ≈ 1e-5 m at most.
    assert got == pytest.approx(_fine_euler(start, vx, vy, om, t), abs=2e-5)


def test_straight_line_limit_has_no_division_blow_up() -> None:
    start = (0.0, 0.0, 0.3)
    straight = _arc(start, 0.6, 0.1, 0.0, 5.0)
    for om in (1e-300, 1e-15, 1e-9, -1e-9, 1e-5):
        bent = _arc(start, 0.6, 0.1, om, 5.0)
        assert all(math.isfinite(v) for v in bent)
        # The deviation from the straight line is ~ v·Ω·t²/2.
        assert math.dist(bent[:2], straight[:2]) <= 0.61 * abs(om) * 25 / 2 + 1e-15


@given(st.floats(-3.0, 3.0), st.floats(-1e-3, 1e-3))
def test_arc_factors_series_matches_the_closed_form(dphi: float, tiny: float) -> None:
    for a in (dphi, tiny):
        s, c = arc_factors(a)
        if abs(a) > 1e-3:
            assert s == pytest.approx(math.sin(a) / a, rel=1e-14)
            assert c == pytest.approx((1 - math.cos(a)) / a, rel=1e-9)  # naive form cancels
        else:
            assert s == pytest.approx(1 - a * a / 6, abs=1e-13)
            assert c == pytest.approx(a / 2, abs=1e-10)


@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-2.0, 2.0),
       st.floats(0.01, 3.0), st.floats(0.05, 0.95))
def test_arcs_compose(vx: float, vy: float, om: float, t: float, split: float) -> None:
    start = (0.2, 0.1, -1.0)
    one = _arc(start, vx, vy, om, t)
    two = _arc(_arc(start, vx, vy, om, t * split), vx, vy, om, t * (1 - split))
    assert one == pytest.approx(two, abs=1e-12)


def test_wrap_angle_rad_is_half_open() -> None:
    assert wrap_angle_rad(math.pi) == -math.pi
    assert wrap_angle_rad(-math.pi) == -math.pi
    assert wrap_angle_rad(3 * math.pi) == -math.pi
    assert wrap_angle_rad(0.5) == pytest.approx(0.5)
    assert wrap_angle_rad(2 * math.pi + 0.5) == pytest.approx(0.5)
    assert wrap_angle_rad(-0.5 - 4 * math.pi) == pytest.approx(-0.5)


def test_offset_pose_is_in_the_robot_frame() -> None:
    x, y, phi = offset_pose((1.0, 2.0, math.pi / 2), 0.1, 0.2, 0.3)
    assert (x, y, phi) == pytest.approx((1.0 - 0.2, 2.0 + 0.1, math.pi / 2 + 0.3))


def _spin_up(plant: PlantConfig, w: tuple[float, float, float, float], t_ns: int,
             ) -> Plant:
    p = Plant(Config(), plant, (0.0, 0.0, 0.0))
    for drive, target in zip(p.drives, w, strict=True):
        drive.set_target(target)
    p.advance_to(t_ns)
    return p


def test_plant_with_constant_wheels_is_one_exact_arc() -> None:
    cfg = Config()
    k = (cfg.robot.wheelbase_m + cfg.robot.track_width_m) / 2
    r = cfg.robot.wheel_radius_m
    vx, vy, om = 0.4, 0.1, 0.3
    w = ((vx + vy - k * om) / r, (vx - vy + k * om) / r, (vx + vy + k * om) / r,
         (vx - vy - k * om) / r)
    p = _spin_up(IDEAL, w, 7_000_000_000)
    truth = p.truth()
    assert (truth.x_m, truth.y_m, truth.phi_rad) == pytest.approx(
        _circle_closed_form((0.0, 0.0, 0.0), vx, vy, om, 7.0), abs=1e-12)
    assert (truth.vx_m_s, truth.vy_m_s, truth.omega_rad_s) == pytest.approx((vx, vy, om))


def test_plant_with_lag_converges_with_the_sub_step() -> None:
    w = (20.0, 22.0, 24.0, 18.0)
    coarse = _spin_up(PlantConfig(integration_step_s=0.001), w, 1_000_000_000).truth()
    fine = _spin_up(PlantConfig(integration_step_s=0.00001), w, 1_000_000_000).truth()
    assert coarse.wheel_rad_s == pytest.approx(fine.wheel_rad_s, abs=1e-9)
    assert coarse.phi_rad == pytest.approx(fine.phi_rad, abs=1e-12)  # heading is exact
    assert math.dist((coarse.x_m, coarse.y_m), (fine.x_m, fine.y_m)) < 1e-8


def test_default_sub_step_stays_within_a_micrometre_of_a_fine_integration() -> None:
    """The default ``integration_step_s`` is chosen for an error far below any sensor's quantum.

    Hard driving: full-range random targets every 100 ms, so the drives spend much of the time
    at the acceleration limit (ramp/exponential joins inside sub-steps), for 3 s.
    """
    def drive(step_s: float) -> Plant:
        p = Plant(Config(), dataclasses.replace(PlantConfig(), integration_step_s=step_s),
                  (0.0, 0.0, 0.0))
        rng = random.Random(7)
        targets = [0.0] * 4
        for k in range(300):
            if k % 10 == 0:
                targets = [rng.uniform(-25.0, 25.0) for _ in range(4)]
            for d, target in zip(p.drives, targets, strict=True):
                d.set_target(target)
            p.advance_to((k + 1) * 10_000_000)
        return p

    default, fine = drive(PlantConfig().integration_step_s).truth(), drive(1e-5).truth()
    assert math.dist((default.x_m, default.y_m), (fine.x_m, fine.y_m)) < 1e-6
    assert default.phi_rad == pytest.approx(fine.phi_rad, abs=1e-12)
    # and the comparison sees the sub-step: one arc per 10 ms tick is off by more (O(h²) overall)
    coarse = drive(0.01).truth()
    assert math.dist((default.x_m, default.y_m), (fine.x_m, fine.y_m)) < 0.5 * math.dist(
        (coarse.x_m, coarse.y_m), (fine.x_m, fine.y_m))


def test_radius_scale_and_slip_scale_the_motion() -> None:
    w = (10.0, 10.0, 10.0, 10.0)
    nominal = _spin_up(IDEAL, w, 1_000_000_000).truth().x_m
    assert nominal == pytest.approx(10.0 * 0.030)
    bigger = dataclasses.replace(IDEAL, wheel_radius_scale=(1.1,))
    assert _spin_up(bigger, w, 1_000_000_000).truth().x_m == pytest.approx(1.1 * nominal)
    slipping = dataclasses.replace(IDEAL, wheel_slip=(0.2,))
    assert _spin_up(slipping, w, 1_000_000_000).truth().x_m == pytest.approx(0.8 * nominal)
    # One wheel bigger (wheel 3, front-right): the robot turns left (counter-clockwise).
    one = dataclasses.replace(IDEAL, wheel_radius_scale=(1.0, 1.0, 1.2, 1.0))
    assert _spin_up(one, w, 1_000_000_000).truth().phi_rad > 0


def _reference_advance(p: Plant, t_ns: int) -> None:
    """What ``Plant.advance_to`` does, one :func:`arc_step` per sub-step (its inlined arc)."""
    pinv = p.mecanum.pinv
    g = p.ground_m_per_rad
    while p.t_ns < t_ns:
        remaining = t_ns - p.t_ns
        settled = all(d.settled for d in p.drives)
        h_ns = remaining if settled else min(remaining, p.step_ns)
        s = [gi * d.advance(h_ns * 1e-9) for gi, d in zip(g, p.drives, strict=True)]
        body = [row[0] * s[0] + row[1] * s[1] + row[2] * s[2] + row[3] * s[3] for row in pinv]
        p.x_m, p.y_m, p.phi_rad = arc_step((p.x_m, p.y_m, p.phi_rad), *body)
        p.t_ns += h_ns


@pytest.mark.parametrize("targets", [
    [(20.0, 22.0, 24.0, 18.0), (5.0, -3.0, 4.0, 1.0), (0.0, 0.0, 0.0, 0.0)],  # big arcs, ramps
    [(1e-4, 1e-4, 1e-4, 1e-4), (1e-4, 2e-4, 1e-4, 2e-4)],                   # series branch
])
def test_plant_sub_steps_are_bit_identical_to_arc_step(
        targets: list[tuple[float, float, float, float]]) -> None:
    """The plant writes the arc out for speed: bit for bit the same numbers as ``arc_step``."""
    plant = dataclasses.replace(PlantConfig(), wheel_slip=(0.0, 0.05, 0.0, 0.1))
    fast = Plant(Config(), plant, (1.0, -2.0, 0.7))
    ref = Plant(Config(), plant, (1.0, -2.0, 0.7))
    t_ns = 0
    for w in targets:
        for p in (fast, ref):
            for drive, target in zip(p.drives, w, strict=True):
                drive.set_target(target)
        for _ in range(40):     # 10.5 ms per call: full and partial sub-steps
            t_ns += 10_500_000
            fast.advance_to(t_ns)
            _reference_advance(ref, t_ns)
            assert (fast.x_m, fast.y_m, fast.phi_rad) == (ref.x_m, ref.y_m, ref.phi_rad)
    assert fast.truth() == ref.truth()
