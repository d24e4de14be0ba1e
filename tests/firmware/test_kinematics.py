"""Wheel kinematics (eq. 1): sign table, identity over random geometries, mirrored motors."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from omr_fw.config import CORNERS, Config, WheelConfig, WheelsConfig
from omr_fw.kinematics import MecanumKinematics

PAPER_J = (1 / 0.030) * np.array([[1, 1, -0.293], [1, -1, 0.293], [1, 1, 0.293],
                                  [1, -1, -0.293]])


def _inverse(kin: MecanumKinematics, vx: float, vy: float, om: float) -> list[float]:
    out = [0.0] * 4
    kin.inverse_into(vx, vy, om, out)
    return out


def test_default_matrix_is_the_papers_eq1() -> None:
    kin = MecanumKinematics.from_config(Config())
    np.testing.assert_allclose(kin.inverse_matrix(), PAPER_J, rtol=1e-12)
    np.testing.assert_allclose(kin.forward_matrix(), np.linalg.pinv(PAPER_J), rtol=1e-12,
                               atol=1e-15)


@pytest.mark.parametrize(("body", "signs"), [
    ((1.0, 0.0, 0.0), (1, 1, 1, 1)),      # pure +Vx: all four forward
    ((0.0, 1.0, 0.0), (1, -1, 1, -1)),    # pure +Vy: wheels 1 and 3 +, 2 and 4 -
    ((0.0, 0.0, 1.0), (-1, 1, 1, -1)),    # pure +Ω: wheels 2 and 3 +, 1 and 4 -
])
def test_sign_table(body: tuple[float, float, float], signs: tuple[int, ...]) -> None:
    w = _inverse(MecanumKinematics.from_config(Config()), *body)
    assert tuple(int(np.sign(x)) for x in w) == signs


def test_corners_of_the_paper_numbering() -> None:
    cfg = Config()
    assert [w.corner for w in cfg.wheels.as_tuple()] == [
        "rear-left", "rear-right", "front-right", "front-left"]


geometry = st.tuples(st.floats(0.01, 0.5), st.floats(0.05, 2.0), st.floats(0.05, 2.0))
body = st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-5, 5))


@given(geometry, body, st.permutations(CORNERS))
def test_inverse_then_forward_is_identity(geom: tuple[float, float, float],
                                          v: tuple[float, float, float],
                                          corners: list[str]) -> None:
    r, half_l, half_d = geom
    kin = MecanumKinematics(r, half_l + half_d, tuple(corners))
    w = _inverse(kin, *v)
    out = [0.0] * 3
    kin.forward_into(w, out)
    np.testing.assert_allclose(out, v, atol=1e-9)
    np.testing.assert_allclose(kin.inverse_matrix() @ np.array(v), w, atol=1e-9)


@pytest.mark.parametrize("mirrored", [set(c) for n in range(5)
                                      for c in itertools.combinations(range(4), n)])
def test_motor_mounting_does_not_change_the_wheel_speeds(mirrored: set[int]) -> None:
    """The bus carries wheel speeds: mirrored and geared motors are the motor controllers' job."""
    base = Config()
    wheels = [dataclass_replace(w, direction=-1 if i in mirrored else 1,
                                gear_ratio=19.2 if i in mirrored else 1.0)
              for i, w in enumerate(base.wheels.as_tuple())]
    cfg = Config(wheels=WheelsConfig(*wheels))
    v = (0.3, -0.2, 0.4)
    plain = _inverse(MecanumKinematics.from_config(base), *v)
    mounted = _inverse(MecanumKinematics.from_config(cfg), *v)
    assert mounted == plain


def dataclass_replace(w: WheelConfig, **kw: object) -> WheelConfig:
    import dataclasses
    return dataclasses.replace(w, **kw)  # type: ignore[arg-type]
