"""The pose estimate: sources, jump rejection, re-acquisition, delay compensation."""

from __future__ import annotations

import math

import pytest

from omr_fw.config import Config
from omr_fw.kinematics import MecanumKinematics
from omr_fw.runtime.estimator import PoseEstimator

KIN = MecanumKinematics.from_config(Config())
TS = 0.01


def make(source: str, stale: int = 8) -> PoseEstimator:
    return PoseEstimator(source, KIN, TS, max_speed_m_s=0.9, max_yaw_rate_rad_s=3.0,
                         jump_margin_m=0.01, jump_margin_rad=math.radians(2),
                         stale_after_ticks=stale)


def wheels_for(vx: float, vy: float, om: float) -> list[float]:
    out = [0.0] * 4
    KIN.inverse_into(vx, vy, om, out)
    return out


def test_pose_frame_source_follows_samples() -> None:
    est = make("pose_frame")
    assert not est.pose_fresh(0)
    assert est.on_pose_sample(1.0, 2.0, 0.5, 0.0, tick=0)
    assert (est.x_m, est.y_m, est.phi_rad) == (1.0, 2.0, 0.5)
    assert est.pose_fresh(8)
    assert not est.pose_fresh(9)


def test_jump_is_rejected_and_counted() -> None:
    est = make("pose_frame")
    est.on_pose_sample(0.0, 0.0, 0.0, 0.0, tick=0)
    # 0.9 m/s × 10 ms + 1 cm = 1.9 cm possible in one tick
    assert est.on_pose_sample(0.018, 0.0, 0.0, 0.0, tick=1)
    assert not est.on_pose_sample(0.5, 0.0, 0.0, 0.0, tick=2)
    assert est.jumps_rejected == 1
    assert est.x_m == 0.018
    assert not est.on_pose_sample(0.018, 0.0, 1.0, 0.0, tick=3)   # heading jump
    assert est.jumps_rejected == 2


def test_reacquires_after_the_estimate_went_stale() -> None:
    est = make("pose_frame", stale=8)
    est.on_pose_sample(0.0, 0.0, 0.0, 0.0, tick=0)
    for t in range(1, 9):
        assert not est.on_pose_sample(5.0, 5.0, 0.0, 0.0, tick=t)   # relocalised far away
    assert not est.pose_fresh(9)
    assert est.on_pose_sample(5.0, 5.0, 0.0, 0.0, tick=9)
    assert (est.x_m, est.y_m) == (5.0, 5.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_sample_rejected(bad: float) -> None:
    est = make("pose_frame")
    assert not est.on_pose_sample(bad, 0.0, 0.0, 0.0, tick=0)
    assert not est.valid


def test_odometry_integrates_an_exact_arc() -> None:
    est = make("odometry")
    est.seed(0.0, 0.0, 0.0)
    v, om = 0.5, 0.4
    w = wheels_for(v, 0.0, om)
    n = 500
    for t in range(n):
        est.on_tick(w, t)
    th = om * n * TS
    assert est.x_m == pytest.approx(v / om * math.sin(th), abs=1e-9)
    assert est.y_m == pytest.approx(v / om * (1 - math.cos(th)), abs=1e-9)
    assert est.phi_rad == pytest.approx(th, abs=1e-9)


@pytest.mark.parametrize("source", ["odometry", "both"])
def test_skipped_ticks_are_integrated_and_kept_in_the_history(source: str) -> None:
    """An overrun the loop only counts (ticks 40 and 41 never run) must not shorten odometry:
    the estimate after tick 100 is the one of a loop that ran every tick, and a delayed sample
    taken during the skipped ticks is carried forward from the right odometry pose."""
    w = wheels_for(0.5, 0.1, 0.3)
    every, skipping = make(source), make(source)
    for est in (every, skipping):
        est.seed(0.0, 0.0, 0.0)
    at_41 = (0.0, 0.0, 0.0)
    for t in range(101):
        every.on_tick(w, t)
        if t not in (40, 41):
            skipping.on_tick(w, t)
        if t == 41:
            at_41 = (every.odom_x_m, every.odom_y_m, every.odom_phi_rad)
        if t == 45:     # a sample of the pose at the skipped tick 41, 4 ticks old
            for est in (every, skipping):
                assert est.on_pose_sample(*at_41, 4 * TS, t)
    assert (skipping.odom_x_m, skipping.odom_y_m, skipping.odom_phi_rad) == pytest.approx(
        (every.odom_x_m, every.odom_y_m, every.odom_phi_rad), abs=1e-12)
    assert (skipping.x_m, skipping.y_m, skipping.phi_rad) == pytest.approx(
        (every.x_m, every.y_m, every.phi_rad), abs=1e-12)
    assert every.x_m > 0.3          # it did move: the comparison is not between two zeros


def test_odometry_sideways_motion() -> None:
    est = make("odometry")
    est.seed(1.0, 1.0, math.pi / 2)       # facing +y; +Vy (left) moves along −x
    w = wheels_for(0.0, 0.2, 0.0)
    for t in range(100):
        est.on_tick(w, t)
    assert est.x_m == pytest.approx(1.0 - 0.2, abs=1e-9)
    assert est.y_m == pytest.approx(1.0, abs=1e-9)


def test_both_carries_a_delayed_sample_forward_by_odometry() -> None:
    """A sample 30 ms old plus odometry since then lands on the true current pose."""
    est = make("both")
    v = 0.5
    w = wheels_for(v, 0.0, 0.0)
    truth_x = [v * TS * (t + 1) for t in range(100)]   # truth after tick t's motion
    for t in range(100):
        est.on_tick(w, t)
        if t >= 3 and t % 5 == 0:
            age_ticks = 3
            est.on_pose_sample(truth_x[t - age_ticks], 0.0, 0.0, age_ticks * TS, t)
    assert est.x_m == pytest.approx(truth_x[99], abs=1e-9)
    est_pose_frame = make("pose_frame")
    est_pose_frame.on_pose_sample(truth_x[96], 0.0, 0.0, 0.03, 99)
    assert truth_x[99] - est_pose_frame.x_m == pytest.approx(3 * v * TS)   # what "both" fixes


def test_both_fixes_odometry_drift() -> None:
    est = make("both")
    w = wheels_for(0.5, 0.0, 0.0)
    for t in range(11):
        est.on_tick(w, t)                        # the loop integrates tick t, then fuses
    est.on_pose_sample(0.0, 0.3, 0.0, 0.0, 10)   # the pose source says: not where odometry is
    assert (est.x_m, est.y_m) == pytest.approx((0.0, 0.3))
