"""Planar Bézier curves of any degree (paper eq. 10) with exact derivatives.

Evaluation is de Casteljau's algorithm, vectorised over the parameter values: every step is a
convex combination of control points, so the rounding error stays at a few ulps of the control
points' magnitude for any degree, where the power basis or the expanded Bernstein polynomials lose
digits to cancellation. Derivatives are exact Bézier curves of their own (the derivative control
points ``n (P[i+1] - P[i])``), not finite differences as in the paper's eqs. 12-14.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: Golden-section search stops at this bracket width in u: near a smooth extremum the value is
#: then off by O(1e-20) relative, far below float64 rounding.
_GOLDEN_TOL_U = 1e-10
#: Local extrema of the samples that :func:`refine_extremum` refines.
_CANDIDATES = 4
#: Parameter values evaluated together by :meth:`BezierCurve.evaluate`.
_CHUNK = 2048


class Curve(Protocol):
    """What the trajectory maths needs of a path: one Bézier curve or a composite of several.

    ``control_points_m`` bound the curve (every point lies in their convex hull, piece by piece);
    ``breaks`` are the parameter values where pieces join (0 and 1 included), where the curve's
    derivatives may jump and a quadrature must not straddle.
    """

    @property
    def control_points_m(self) -> FloatArray:
        """Control points (m, 2) [m] whose norms bound the curve."""
        ...

    @property
    def breaks(self) -> FloatArray:
        """Parameter values of the joins, 0 and 1 included."""
        ...

    def derivative(self, order: int = 1) -> Curve:
        """The ``order``-th derivative with respect to the parameter."""
        ...

    def evaluate(self, u: npt.ArrayLike) -> FloatArray:
        """Points at ``u``, shape ``u.shape + (2,)``."""
        ...

    def speed(self, u: npt.ArrayLike) -> FloatArray:
        """|dB/du| at ``u``."""
        ...

    def length_m(self, intervals: int = 256, nodes: int = 16) -> float:
        """Arc length [m]."""
        ...


class BezierCurve:
    """A planar Bézier curve ``B(u) = Σ b_{i,n}(u) P_i`` for ``u`` in [0, 1].

    ``control_points_m`` is an ``(n + 1, 2)`` array of (x, y) [m]; the degree is ``n``. A
    degree-0 curve (one point) is allowed: it is what the derivative of a line's derivative is.
    """

    __slots__ = ("control_points_m",)

    def __init__(self, control_points_m: Sequence[Sequence[float]] | FloatArray) -> None:
        """Copy and check the control points (finite, shape (n + 1, 2), n >= 0)."""
        pts = np.array(control_points_m, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 1:
            raise ValueError(f"control points must have shape (n + 1, 2), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("control points must be finite")
        pts.setflags(write=False)
        self.control_points_m = pts

    @property
    def breaks(self) -> FloatArray:
        """One piece: [0, 1]."""
        return np.array([0.0, 1.0])

    @property
    def degree(self) -> int:
        """n: one less than the number of control points."""
        return int(self.control_points_m.shape[0]) - 1

    def derivative(self, order: int = 1) -> BezierCurve:
        """The ``order``-th derivative dᵏB/duᵏ, itself a Bézier curve of degree n - order.

        Differentiating past the degree gives the zero curve (one control point at the origin).
        """
        if order < 0:
            raise ValueError(f"derivative order must be >= 0, got {order}")
        pts = self.control_points_m
        for _ in range(order):
            n = pts.shape[0] - 1
            if n == 0:
                return BezierCurve(np.zeros((1, 2)))
            pts = n * np.diff(pts, axis=0)
        return BezierCurve(pts)

    def evaluate(self, u: npt.ArrayLike) -> FloatArray:
        """Points ``B(u)`` [m] as an array of shape ``u.shape + (2,)`` (de Casteljau).

        Values of ``u`` outside [0, 1] extrapolate the polynomial; nothing here needs them.
        """
        uu = np.asarray(u, dtype=np.float64)
        flat = uu.reshape(-1)
        pts = self.control_points_m
        n = pts.shape[0] - 1
        out = np.empty((flat.size, 2), dtype=np.float64)
        # Chunks keep the work array in cache: 2048 values × 14 points × 2 × 8 B ≈ 0.5 MB.
        for start in range(0, flat.size, _CHUNK):
            t = flat[start:start + _CHUNK]
            s = 1.0 - t
            # work[i, c, j]: control point i, coordinate c, parameter value j.
            work = np.repeat(pts[:, :, None], t.size, axis=2)
            for level in range(n, 0, -1):
                right = work[1:level + 1] * t  # read before the in-place update below
                left = work[:level]
                left *= s
                left += right
            out[start:start + _CHUNK] = work[0].T
        return out.reshape(*uu.shape, 2)

    def speed(self, u: npt.ArrayLike) -> FloatArray:
        """|dB/du| [m per unit of u], the parametric speed."""
        d = self.derivative().evaluate(u)
        return np.asarray(np.hypot(d[..., 0], d[..., 1]), dtype=np.float64)

    def length_m(self, intervals: int = 256, nodes: int = 16) -> float:
        """Arc length [m] by composite Gauss-Legendre quadrature of |B'(u)| over [0, 1].

        |B'| is the square root of a polynomial, smooth wherever it is not zero, so a few
        thousand nodes give the length to near machine precision for any practical degree.
        """
        x, w = np.polynomial.legendre.leggauss(nodes)
        edges = np.linspace(0.0, 1.0, intervals + 1)
        half = 0.5 * np.diff(edges)
        mid = 0.5 * (edges[:-1] + edges[1:])
        u = (mid[:, None] + half[:, None] * x[None, :]).reshape(-1)
        weights = (half[:, None] * w[None, :]).reshape(-1)
        return float(np.dot(weights, self.speed(u)))


def refine_extremum(f: Callable[[FloatArray], FloatArray], u_grid: FloatArray,
                    values: FloatArray, *, maximum: bool) -> tuple[float, float]:
    """The extremum of a smooth scalar function of the curve parameter, refined off a grid.

    ``values = f(u_grid)`` on a sorted grid; ``f`` is vectorised. Each of the few best local
    extrema of the samples (ends included) brackets a true one with its neighbours;
    golden-section search, run on all brackets at once, shrinks them to rounding and the best
    result wins. Returns ``(u, f(u))``, never worse than the best grid sample. Why refine: a
    grid sample of a speed or curvature extremum is off by O(Δu²), which shows in the 4th digit
    of the paper's figures at coarse rates, and the global extremum may be the peak next to the
    second-best sample.
    """
    sign = -1.0 if maximum else 1.0
    g = sign * np.asarray(values, dtype=np.float64)
    grid = np.asarray(u_grid, dtype=np.float64)
    if g.size < 3:
        i = int(np.argmin(g))
        return float(grid[i]), float(values[i])
    left = np.concatenate(([True], g[1:] <= g[:-1]))
    right = np.concatenate((g[:-1] <= g[1:], [True]))
    local = np.flatnonzero(left & right)
    cand = local[np.argsort(g[local], kind="stable")[:_CANDIDATES]]
    a = grid[np.maximum(cand - 1, 0)]
    b = grid[np.minimum(cand + 1, g.size - 1)]

    def h(x: FloatArray) -> FloatArray:
        return sign * np.asarray(f(x), dtype=np.float64)

    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    hc, hd = h(c), h(d)
    while float(np.max(b - a)) > _GOLDEN_TOL_U:
        lower = hc < hd                  # the minimum is in [a, d]: drop (d, b]
        a, b = np.where(lower, a, c), np.where(lower, d, b)
        c_new = np.where(lower, b - ratio * (b - a), d)
        d_new = np.where(lower, c, a + ratio * (b - a))
        fresh = h(np.where(lower, c_new, d_new))
        hc, hd = np.where(lower, fresh, hd), np.where(lower, hc, fresh)
        c, d = c_new, d_new
    xs = np.concatenate((grid[cand], c, d, a, b))
    hs = np.concatenate((g[cand], hc, hd, h(a), h(b)))
    k = int(np.argmin(hs))
    return float(xs[k]), float(sign * hs[k])
