"""Arc length along a path (one Bézier curve or several), both ways: s(u) and u(s).

Why: a speed profile is a function of the distance travelled, not of the curve parameter, and a
heading schedule is given as a fraction of the path's length. The Bézier parameter is far from
arc length on the paper's curve (|B'| varies 3.5x), so both maps are needed to rounding, not to
a grid's interpolation error.

s(u) is composite Gauss-Legendre quadrature of |B'| on a dense grid, plus one quadrature over the
last partial interval; u(s) starts from the grid's linear interpolation and takes Newton steps
(ds/du = |B'|) kept inside the grid interval that brackets the answer, so a point where the
curve stops (|B'| = 0) cannot send it astray.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from omr_fw.trajectory.bezier import Curve, FloatArray

#: Grid intervals of the cumulative table (the curve's dense grid).
INTERVALS = 8192
#: Gauss-Legendre nodes per interval: |B'| is smooth inside each, so 8 give it to rounding.
NODES = 8
#: Newton steps of u(s) after the interpolated start (each squares the relative error).
NEWTON_STEPS = 3


class ArcLength:
    """s(u) [m] and u(s) of one curve, from a cumulative quadrature table."""

    __slots__ = ("_d1", "_s", "_u", "_w", "_x", "length_m")

    def __init__(self, curve: Curve, intervals: int = INTERVALS) -> None:
        """Tabulate the arc length at ``intervals + 1`` evenly spaced parameter values."""
        self._d1 = curve.derivative()
        self._x, self._w = np.polynomial.legendre.leggauss(NODES)
        grid = np.linspace(0.0, 1.0, intervals + 1)
        if curve.breaks.size > 2:
            # No quadrature interval straddles a join, where |B'| has a kink or a step.
            grid = np.union1d(grid, curve.breaks)
        self._u = grid
        seg = self._partial(self._u[:-1], self._u[1:])
        self._s = np.concatenate(([0.0], np.cumsum(seg)))
        #: Length of the whole curve [m].
        self.length_m = float(self._s[-1])

    def _speed(self, u: FloatArray) -> FloatArray:
        d = self._d1.evaluate(u)
        return np.asarray(np.hypot(d[..., 0], d[..., 1]), dtype=np.float64)

    def _partial(self, a: FloatArray, b: FloatArray) -> FloatArray:
        """∫ |B'| du from ``a`` to ``b`` (each pair within one grid interval)."""
        half = 0.5 * (b - a)
        mid = 0.5 * (a + b)
        nodes = mid[:, None] + half[:, None] * self._x[None, :]
        return np.asarray((half[:, None] * self._w[None, :] * self._speed(nodes)).sum(axis=1),
                          dtype=np.float64)

    def s_of_u(self, u: npt.ArrayLike) -> FloatArray:
        """Arc length [m] from the start to parameter ``u`` (clipped to [0, 1])."""
        uu = np.clip(np.asarray(u, dtype=np.float64).reshape(-1), 0.0, 1.0)
        n = self._u.size - 1
        j = np.clip(np.searchsorted(self._u, uu, side="right") - 1, 0, n - 1)
        return np.asarray(self._s[j] + self._partial(self._u[j], uu), dtype=np.float64)

    def u_of_s(self, s_m: npt.ArrayLike) -> FloatArray:
        """Parameter u at arc length ``s_m`` [m] (clipped to [0, length])."""
        ss = np.clip(np.asarray(s_m, dtype=np.float64).reshape(-1), 0.0, self.length_m)
        n = self._u.size - 1
        j = np.clip(np.searchsorted(self._s, ss, side="right") - 1, 0, n - 1)
        lo, hi = self._u[j], self._u[j + 1]
        u = np.interp(ss, self._s, self._u)
        for _ in range(NEWTON_STEPS):
            f = self.s_of_u(u) - ss
            d = self._speed(u)
            step = np.divide(f, d, out=np.zeros_like(f), where=d > 0.0)
            u = np.clip(u - step, lo, hi)
        return u
