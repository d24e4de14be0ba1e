"""A C2 cubic spline through waypoints, written as cubic Bézier segments.

Parameterised by chord length (the knot spacing h_i is the distance between neighbouring
waypoints): with uniform knots, unevenly spaced points make loops and overshoots, with chord
length the parametric speed stays near the path speed.

End conditions, and why:

* a closed path (the first waypoint repeated as the last) is **periodic**: position, tangent and
  curvature agree where the loop closes, so the start is not a join of its own;
* an open path has **natural** ends (zero second derivative, so zero curvature, at both ends).
  Of all C2 curves through the points it bends least (it minimises ∫|B''|²), and it needs no
  end tangent the user did not give. The curvature is zero where the robot starts from rest and
  comes to rest, so Ωd starts and ends at zero with the speed. A clamped end would need an end
  direction the waypoints do not say, and not-a-knot ends let the first and last spans overshoot.

The spline's second derivatives M_i solve the usual tridiagonal (periodic: cyclic) system
``h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = 6 (Δ_i − Δ_{i-1})`` with
``Δ_i = (P_{i+1} − P_i) / h_i``; span i is then the Bézier curve with control points
``P_i, P_i + h_i d_i⁺ / 3, P_{i+1} − h_i d_{i+1}⁻ / 3, P_{i+1}`` (end derivatives d from the M's).
The composite curve's speed-continuous spans (:mod:`~omr_fw.trajectory.composite`) are then
proportional to h_i: the spline's own parameter.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from omr_fw.errors import DesignError
from omr_fw.trajectory.bezier import BezierCurve, FloatArray
from omr_fw.trajectory.composite import CompositeCurve


def spline_segments(points_m: npt.ArrayLike, where: str = "trajectory.waypoints"
                    ) -> list[BezierCurve]:
    """The cubic Bézier segments of the C2 spline through ``points_m`` ((n, 2), n >= 2)."""
    p = np.asarray(points_m, dtype=np.float64)
    h = np.hypot(*np.diff(p, axis=0).T)
    if np.any(h == 0.0):
        k = int(np.argmax(h == 0.0))
        raise DesignError(f"waypoints {k + 1} and {k + 2} are the same point: a spline needs "
                          f"distinct neighbours", where)
    closed = p.shape[0] >= 4 and bool(np.all(p[0] == p[-1]))
    m = _second_derivatives(p, h, closed=closed)
    delta = np.diff(p, axis=0) / h[:, None]
    d_start = delta - h[:, None] * (2.0 * m[:-1] + m[1:]) / 6.0
    d_end = delta + h[:, None] * (m[:-1] + 2.0 * m[1:]) / 6.0
    return [BezierCurve(np.stack((p[i], p[i] + h[i] * d_start[i] / 3.0,
                                  p[i + 1] - h[i] * d_end[i] / 3.0, p[i + 1])))
            for i in range(h.size)]


def _second_derivatives(p: FloatArray, h: FloatArray, *, closed: bool) -> FloatArray:
    n = p.shape[0]
    delta = np.diff(p, axis=0) / h[:, None]
    a = np.zeros((n, n))
    rhs = np.zeros((n, 2))
    for i in range(1, n - 1):
        a[i, i - 1], a[i, i], a[i, i + 1] = h[i - 1], 2.0 * (h[i - 1] + h[i]), h[i]
        rhs[i] = 6.0 * (delta[i] - delta[i - 1])
    if closed:
        # Row 0 is the closing point seen from both sides; the last equals the first.
        a[0, 0], a[0, 1], a[0, n - 2] = 2.0 * (h[-1] + h[0]), h[0], h[-1]
        rhs[0] = 6.0 * (delta[0] - delta[-1])
        a[n - 1, 0], a[n - 1, n - 1] = 1.0, -1.0
    else:
        a[0, 0] = a[n - 1, n - 1] = 1.0     # natural ends: M = 0
    return np.asarray(np.linalg.solve(a, rhs), dtype=np.float64)


def spline_path(points_m: npt.ArrayLike, where: str = "trajectory.waypoints") -> CompositeCurve:
    """The spline through ``points_m`` as one composite curve; waypoint k is at breaks[k]."""
    return CompositeCurve(spline_segments(points_m, where))
