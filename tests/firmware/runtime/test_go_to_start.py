"""The go-to-start law: it converges on the goal within its limits and allocates nothing."""

from __future__ import annotations

import math
import tracemalloc

import pytest

from omr_fw.angles import wrap_angle_rad
from omr_fw.config import Config
from omr_fw.kinematics import MecanumKinematics
from omr_fw.runtime.go_to_start import GoToStartLaw

KIN = MecanumKinematics.from_config(Config())
PERIOD_S = 0.01
SPEED_M_S = 0.1
OMEGA_RAD_S = 0.3
ACCEL_M_S2 = 0.2
WHEEL_LIMIT_RAD_S = 20.0


def law(goal: tuple[float, float, float] = (1.0, 2.0, 0.5), **kw: float) -> GoToStartLaw:
    args = {"gain_1_s": 1.0, "speed_m_s": SPEED_M_S, "omega_rad_s": OMEGA_RAD_S,
            "accel_m_s2": ACCEL_M_S2, "alpha_rad_s2": 0.5,
            "wheel_speed_limit_rad_s": WHEEL_LIMIT_RAD_S, "wheel_accel_limit_rad_s2": 50.0,
            "arrive_m": 0.002, "arrive_rad": math.radians(0.1), **kw}
    return GoToStartLaw(KIN, PERIOD_S, goal, **args)


def drive(g: GoToStartLaw, pose: list[float], ticks: int) -> tuple[float, float, int]:
    """Integrate the commanded wheels as an ideal robot; (top speed, top yaw rate, ticks)."""
    body = [0.0, 0.0, 0.0]
    top_v = top_w = 0.0
    for k in range(ticks):
        out = g.step(*pose)
        if g.arrived:
            return top_v, top_w, k
        KIN.forward_into(out, body)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pose[0] += (c * body[0] - s * body[1]) * PERIOD_S
        pose[1] += (s * body[0] + c * body[1]) * PERIOD_S
        pose[2] += body[2] * PERIOD_S
        top_v = max(top_v, math.hypot(body[0], body[1]))
        top_w = max(top_w, abs(body[2]))
    return top_v, top_w, ticks


@pytest.mark.parametrize("start", [(0.0, 0.0, 0.0), (2.5, 1.0, -2.5), (1.2, 2.1, 3.0)])
def test_it_arrives_within_its_limits(start: tuple[float, float, float]) -> None:
    g = law()
    pose = list(start)
    top_v, top_w, k = drive(g, pose, 60_000)
    assert g.arrived, (pose, g.distance_m)
    assert math.hypot(pose[0] - 1.0, pose[1] - 2.0) <= 0.002
    assert abs(wrap_angle_rad(pose[2] - 0.5)) <= math.radians(0.1)
    assert top_v <= SPEED_M_S * (1 + 1e-9)
    assert top_w <= OMEGA_RAD_S * (1 + 1e-9)
    assert k < 60_000


def test_the_straight_line_is_driven_whatever_the_heading_does() -> None:
    """World-frame error, body-frame command: the path is the line, not a curve."""
    g = law(goal=(1.0, 0.0, math.pi / 2))
    pose = [0.0, 0.0, 0.0]
    body = [0.0, 0.0, 0.0]
    worst_y = 0.0
    for _ in range(3000):
        out = g.step(*pose)
        KIN.forward_into(out, body)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pose[0] += (c * body[0] - s * body[1]) * PERIOD_S
        pose[1] += (s * body[0] + c * body[1]) * PERIOD_S
        pose[2] += body[2] * PERIOD_S
        worst_y = max(worst_y, abs(pose[1]))
    assert worst_y < 1e-3


def test_the_wheels_are_saturated_jointly() -> None:
    g = law(speed_m_s=1.0, omega_rad_s=3.0, wheel_speed_limit_rad_s=5.0, accel_m_s2=5.0,
            alpha_rad_s2=20.0)
    for _ in range(500):
        out = g.step(-3.0, 0.0, -2.0)
        assert max(abs(w) for w in out) <= 5.0 + 1e-9


def test_the_heading_error_is_wrapped() -> None:
    g = law(goal=(0.0, 0.0, math.radians(179.0)))
    g.step(0.0, 0.0, math.radians(-179.0))
    assert g.heading_error_rad == pytest.approx(math.radians(-2.0))


def test_a_step_allocates_nothing() -> None:
    """Nothing kept, and transiently no more than a few float objects (law and commander).

    The bound is the controller's (:mod:`tests.firmware.test_controller`) for each of the
    two parts the step runs: the law's arithmetic and the velocity commander's.
    """
    g = law()
    poses = [(0.01 * (i % 7), -0.02 * (i % 5), 0.001 * (i % 11)) for i in range(64)]
    for i in range(200):
        g.step(*poses[i % 64])
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot()
        worst = 0
        for i in range(5010):
            base = tracemalloc.get_traced_memory()[0]
            tracemalloc.reset_peak()
            g.step(*poses[i % 64])
            peak = tracemalloc.get_traced_memory()[1] - base
            if i >= 10:
                worst = max(worst, peak)
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    filt = [tracemalloc.Filter(inclusive=True, filename_pattern="*omr_fw/*")]
    growth = sum(stat.size_diff for stat in after.filter_traces(filt).compare_to(
        before.filter_traces(filt), "filename"))
    assert worst <= 2 * 64, f"a step allocated {worst} bytes transiently"
    assert growth <= 0, f"omr_fw/ grew by {growth} bytes over 5,000 steps"
