"""Wheel drive dynamics: exact lag, acceleration and speed limits, braking."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.motors import WheelDrive


def _reference(lag: float, accel: float, w0: float, u: float, t: float, *,
               n: int = 200_000) -> tuple[float, float]:
    """Tiny-step Euler of dω/dt = clamp((u − ω)/τ, −a, a): speed and angle."""
    h = t / n
    w, angle = w0, 0.0
    for _ in range(n):
        rate = (u - w) / lag if lag > 0 else (u - w) / h
        if accel > 0:
            rate = max(-accel, min(accel, rate))
        w_next = w + rate * h
        angle += 0.5 * (w + w_next) * h
        w = w_next
    return w, angle


def test_lag_step_response_reaches_63_percent_after_one_time_constant() -> None:
    d = WheelDrive(lag_s=0.05, accel_limit_rad_s2=0.0, speed_limit_rad_s=0.0)
    d.set_target(10.0)
    d.advance(0.05)
    assert d.omega_rad_s == pytest.approx(10.0 * (1 - math.exp(-1)), rel=1e-12)
    assert d.omega_rad_s == pytest.approx(6.32, abs=0.005)


def test_acceleration_limit_is_a_straight_ramp() -> None:
    d = WheelDrive(lag_s=0.0, accel_limit_rad_s2=60.0, speed_limit_rad_s=0.0)
    d.set_target(30.0)
    assert d.advance(0.25) == pytest.approx(0.5 * 60.0 * 0.25**2)
    assert d.omega_rad_s == pytest.approx(15.0)
    d.advance(0.5)  # reaches 30 after 0.5 s total, then holds
    assert d.omega_rad_s == 30.0
    assert d.settled


def test_lag_with_acceleration_limit_matches_a_fine_integration() -> None:
    d = WheelDrive(lag_s=0.05, accel_limit_rad_s2=60.0, speed_limit_rad_s=0.0)
    d.set_target(20.0)
    angle = d.advance(0.6)
    w_ref, angle_ref = _reference(0.05, 60.0, 0.0, 20.0, 0.6)
    assert d.omega_rad_s == pytest.approx(w_ref, abs=1e-4)
    assert angle == pytest.approx(angle_ref, abs=1e-5)
    # The saturated ramp ends where (u - ω)/τ = a: at ω = 20 - 3 = 17 rad/s, t = 17/60 s.
    d2 = WheelDrive(lag_s=0.05, accel_limit_rad_s2=60.0, speed_limit_rad_s=0.0)
    d2.set_target(20.0)
    d2.advance(17.0 / 60.0)
    assert d2.omega_rad_s == pytest.approx(17.0)


@settings(max_examples=60)
@given(lag=st.sampled_from([0.0, 0.01, 0.05, 0.3]), accel=st.sampled_from([0.0, 5.0, 60.0]),
       w0=st.floats(-30, 30), u=st.floats(-30, 30), t=st.floats(0.001, 1.0),
       pieces=st.integers(2, 200))
def test_result_does_not_depend_on_how_the_interval_is_cut(
        *, lag: float, accel: float, w0: float, u: float, t: float, pieces: int) -> None:
    one = WheelDrive(lag, accel, 0.0)
    many = WheelDrive(lag, accel, 0.0)
    for d in (one, many):
        d.omega_rad_s = w0
        d.set_target(u)
    one.advance(t)
    for _ in range(pieces):
        many.advance(t / pieces)
    assert many.omega_rad_s == pytest.approx(one.omega_rad_s, abs=1e-9)
    assert many.angle_rad == pytest.approx(one.angle_rad, abs=1e-9)


def test_speed_limit_clamps_the_setpoint() -> None:
    d = WheelDrive(lag_s=0.0, accel_limit_rad_s2=0.0, speed_limit_rad_s=30.0)
    d.set_target(45.0)
    assert d.target_rad_s == 30.0
    d.set_target(-45.0)
    d.advance(0.01)
    assert d.omega_rad_s == -30.0


def test_no_limits_no_lag_is_an_ideal_speed_loop() -> None:
    d = WheelDrive(lag_s=0.0, accel_limit_rad_s2=0.0, speed_limit_rad_s=0.0)
    d.set_target(70.0)
    assert d.advance(0.01) == pytest.approx(0.7)
    assert d.omega_rad_s == 70.0


def test_brake_ramps_to_zero_at_the_acceleration_limit_even_with_lag() -> None:
    d = WheelDrive(lag_s=0.05, accel_limit_rad_s2=60.0, speed_limit_rad_s=0.0)
    d.omega_rad_s = 24.0
    d.brake()
    d.advance(0.2)
    assert d.omega_rad_s == pytest.approx(24.0 - 12.0)
    d.advance(0.2)
    assert d.omega_rad_s == 0.0
    assert d.angle_rad == pytest.approx(24.0**2 / (2 * 60.0))


def test_brake_without_acceleration_limit_follows_the_lag() -> None:
    d = WheelDrive(lag_s=0.05, accel_limit_rad_s2=0.0, speed_limit_rad_s=0.0)
    d.omega_rad_s = 10.0
    d.brake()
    d.advance(0.05)
    assert d.omega_rad_s == pytest.approx(10.0 * math.exp(-1))
