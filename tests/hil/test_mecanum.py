"""The emulator's own mecanum kinematics: the sign table, the pseudo-inverse, corners."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from hil.mecanum import Mecanum, shaft_factors
from omr_fw.config import Config, WheelConfig, WheelsConfig

CFG = Config()
R = CFG.robot.wheel_radius_m
K = (CFG.robot.wheelbase_m + CFG.robot.track_width_m) / 2
#: Paper eq. 1 (times r), written out here independently of hil.mecanum.
PAPER_J_TIMES_R = np.array([[1, 1, -K], [1, -1, K], [1, 1, K], [1, -1, -K]])


def _signs(values: tuple[float, ...]) -> list[int]:
    return [int(np.sign(v)) for v in values]


def test_sign_table_in_the_paper_numbering() -> None:
    m = Mecanum.from_config(CFG)
    assert _signs(m.surface_speeds_m_s(1.0, 0.0, 0.0)) == [1, 1, 1, 1]
    assert _signs(m.surface_speeds_m_s(0.0, 1.0, 0.0)) == [1, -1, 1, -1]
    assert _signs(m.surface_speeds_m_s(0.0, 0.0, 1.0)) == [-1, 1, 1, -1]


def test_rows_are_the_paper_jacobian() -> None:
    m = Mecanum.from_config(CFG)
    assert np.allclose(np.array(m.rows), PAPER_J_TIMES_R, rtol=0, atol=1e-15)
    assert math.isclose(K, 0.293)


def test_forward_is_the_papers_pseudo_inverse() -> None:
    m = Mecanum.from_config(CFG)
    paper_pinv_over_r = np.array([[1, 1, 1, 1], [1, -1, 1, -1],
                                  [-1 / K, 1 / K, 1 / K, -1 / K]]) / 4
    assert np.allclose(np.array(m.pinv), paper_pinv_over_r, rtol=0, atol=1e-12)


speeds = st.floats(-2.0, 2.0, allow_nan=False)


@given(speeds, speeds, speeds)
def test_forward_inverts_inverse(vx: float, vy: float, om: float) -> None:
    m = Mecanum.from_config(CFG)
    assert np.allclose(m.body_velocity(m.surface_speeds_m_s(vx, vy, om)), (vx, vy, om),
                       rtol=0, atol=1e-12)


@given(st.lists(speeds, min_size=4, max_size=4))
def test_forward_is_least_squares_for_disagreeing_wheels(surface: list[float]) -> None:
    m = Mecanum.from_config(CFG)
    expected = np.linalg.lstsq(PAPER_J_TIMES_R, np.array(surface), rcond=None)[0]
    s = (surface[0], surface[1], surface[2], surface[3])
    assert np.allclose(m.body_velocity(s), expected, rtol=0, atol=1e-12)


def test_rows_follow_the_configured_corners() -> None:
    # Wheel 1 mounted front-left and wheel 4 rear-left: their rows swap.
    wheels = WheelsConfig(w1=WheelConfig(corner="front-left"), w4=WheelConfig(corner="rear-left"))
    m = Mecanum.from_config(dataclasses.replace(CFG, wheels=wheels))
    assert m.rows[0] == (1.0, -1.0, -K)
    assert m.rows[3] == (1.0, 1.0, -K)
    assert _signs(m.surface_speeds_m_s(0.0, 0.0, 1.0)) == [-1, 1, 1, -1]
    assert _signs(m.surface_speeds_m_s(0.0, 1.0, 0.0)) == [-1, -1, 1, 1]


def test_shaft_factors_are_direction_times_gear() -> None:
    wheels = WheelsConfig(w2=WheelConfig(corner="rear-right", direction=-1, gear_ratio=3.0),
                          w3=WheelConfig(corner="front-right", gear_ratio=2.5))
    assert shaft_factors(dataclasses.replace(CFG, wheels=wheels)) == (1.0, -3.0, 2.5, 1.0)
