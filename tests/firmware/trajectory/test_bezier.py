"""Bézier curves (eq. 10): endpoints, exact derivatives against finite differences, accuracy."""

from __future__ import annotations

from fractions import Fraction
from math import comb

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from omr_fw.config import PAPER_CONTROL_POINTS_M
from omr_fw.trajectory.bezier import BezierCurve, refine_extremum

coord = st.floats(-10.0, 10.0, allow_nan=False)
curves = st.integers(1, 15).flatmap(
    lambda n: st.lists(st.tuples(coord, coord), min_size=n + 1, max_size=n + 1))


def _hull_bound(curve: BezierCurve, order: int) -> float:
    """max |B^(order)| over [0, 1] is at most its largest control point (convex hull)."""
    pts = curve.derivative(order).control_points_m
    return float(np.max(np.hypot(pts[:, 0], pts[:, 1])))


@given(curves)
def test_endpoints_are_the_end_control_points(pts: list[tuple[float, float]]) -> None:
    c = BezierCurve(pts)
    n = c.degree
    assert np.array_equal(c.evaluate(0.0), np.array(pts[0]))
    assert np.array_equal(c.evaluate(1.0), np.array(pts[-1]))
    d = c.derivative()
    np.testing.assert_allclose(d.evaluate(0.0), n * (np.array(pts[1]) - np.array(pts[0])),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.evaluate(1.0), n * (np.array(pts[-1]) - np.array(pts[-2])),
                               rtol=0, atol=1e-12)


@settings(max_examples=150)
@given(curves, st.lists(st.floats(0.01, 0.99), min_size=1, max_size=8), st.integers(1, 2))
def test_derivatives_match_finite_differences(pts: list[tuple[float, float]], us: list[float],
                                              order: int) -> None:
    """Five-point central differences of B^(order-1) against the exact B^(order)."""
    c = BezierCurve(pts)
    lower, exact = c.derivative(order - 1), c.derivative(order)
    h = 1e-3
    u = np.array(us)
    fd = (-lower.evaluate(u + 2 * h) + 8 * lower.evaluate(u + h) - 8 * lower.evaluate(u - h)
          + lower.evaluate(u - 2 * h)) / (12 * h)
    # Truncation h⁴/30 max|B^(order+4)| plus rounding ~ 20 eps max|B^(order-1)| / h.
    tol = h**4 / 30 * _hull_bound(c, order + 4) * 1.01 + 1e-13 / h * (
        1.0 + _hull_bound(c, order - 1)) * 20
    np.testing.assert_allclose(fd, exact.evaluate(u), rtol=0, atol=tol)


@given(curves)
def test_second_derivative_is_derivative_of_derivative(pts: list[tuple[float, float]]) -> None:
    c = BezierCurve(pts)
    np.testing.assert_array_equal(c.derivative(2).control_points_m,
                                  c.derivative().derivative().control_points_m)
    assert c.derivative(2).degree == max(c.degree - 2, 0)


def _exact_point(pts: list[tuple[float, float]], u: Fraction) -> tuple[Fraction, Fraction]:
    n = len(pts) - 1
    w = [comb(n, i) * u**i * (1 - u) ** (n - i) for i in range(n + 1)]
    return (sum((wi * Fraction(p[0]) for wi, p in zip(w, pts, strict=True)), Fraction(0)),
            sum((wi * Fraction(p[1]) for wi, p in zip(w, pts, strict=True)), Fraction(0)))


@settings(max_examples=40)
@given(st.lists(st.tuples(coord, coord), min_size=14, max_size=16),
       st.fractions(0, 1, max_denominator=10**6))
def test_evaluation_is_accurate_against_exact_rationals(pts: list[tuple[float, float]],
                                                        u: Fraction) -> None:
    """Degree 13-15 in float64 stays within a few ulps of the control points' magnitude."""
    c = BezierCurve(pts)
    got = c.evaluate(float(u))
    want = _exact_point(pts, Fraction(float(u)))
    scale = max(1.0, *(abs(v) for p in pts for v in p))
    assert abs(got[0] - float(want[0])) <= 1e-14 * scale
    assert abs(got[1] - float(want[1])) <= 1e-14 * scale


def test_paper_curve_is_closed_and_leaves_along_x() -> None:
    c = BezierCurve(PAPER_CONTROL_POINTS_M)
    assert c.degree == 13
    np.testing.assert_array_equal(c.evaluate([0.0, 1.0]), [[0.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(c.derivative().evaluate(0.0), [13 * 6.5, 0.0])


def test_shapes_and_chunking() -> None:
    """Batches larger than the evaluation chunk give the same values as one at a time."""
    c = BezierCurve(PAPER_CONTROL_POINTS_M)
    u = np.linspace(0.0, 1.0, 5001)
    batch = c.evaluate(u)
    assert batch.shape == (5001, 2)
    for i in (0, 2047, 2048, 2049, 4096, 5000):
        np.testing.assert_array_equal(batch[i], c.evaluate(u[i]))
    assert c.evaluate(0.5).shape == (2,)
    assert c.evaluate(np.zeros((3, 4))).shape == (3, 4, 2)


def test_degree_zero_and_beyond_the_degree() -> None:
    line = BezierCurve([(0.0, 0.0), (2.0, 1.0)])
    np.testing.assert_array_equal(line.derivative().control_points_m, [[2.0, 1.0]])
    np.testing.assert_array_equal(line.derivative(2).evaluate([0.1, 0.9]), np.zeros((2, 2)))
    np.testing.assert_array_equal(line.derivative(5).control_points_m, [[0.0, 0.0]])
    assert line.length_m() == pytest.approx(np.hypot(2.0, 1.0), rel=1e-14)


def test_length_matches_a_fine_polyline() -> None:
    c = BezierCurve([(0, 0), (1, 3), (4, -2), (5, 1), (2, 2)])
    p = c.evaluate(np.linspace(0.0, 1.0, 200001))
    poly = float(np.sum(np.hypot(*np.diff(p, axis=0).T)))
    assert c.length_m() == pytest.approx(poly, rel=1e-9)


@pytest.mark.parametrize("bad", [[(0.0, 0.0, 0.0)], [], [(0.0, float("nan"))], [[0.0], [1.0]]])
def test_rejects_bad_control_points(bad: list[tuple[float, ...]]) -> None:
    with pytest.raises(ValueError, match="control points"):
        BezierCurve(bad)


def test_refine_finds_interior_and_end_extrema() -> None:
    grid = np.linspace(0.0, 1.0, 11)

    def f(u: np.ndarray) -> np.ndarray:
        return np.asarray(-((u - 0.337) ** 2) + 0.5 * u, dtype=np.float64)

    u, v = refine_extremum(f, grid, f(grid), maximum=True)
    assert u == pytest.approx(0.337 + 0.25, abs=1e-8)
    u, v = refine_extremum(f, grid, f(grid), maximum=False)
    assert u == 0.0
    assert v == pytest.approx(-(0.337**2))


def test_refine_checks_more_than_the_best_sample() -> None:
    """A narrow peak between samples beats a broad one that the grid hits exactly."""
    grid = np.linspace(0.0, 1.0, 11)

    def f(u: np.ndarray) -> np.ndarray:
        return np.asarray(0.99 * np.exp(-(((u - 0.2) / 0.2) ** 2))
                          + np.exp(-(((u - 0.55) / 0.05) ** 2)), dtype=np.float64)

    vals = f(grid)
    assert int(np.argmax(vals)) == 2  # the grid's best is the broad peak
    u, v = refine_extremum(f, grid, vals, maximum=True)
    dense = np.linspace(0.0, 1.0, 1_000_001)
    fd = f(dense)
    assert u == pytest.approx(dense[np.argmax(fd)], abs=2e-6)
    assert v >= fd.max()
