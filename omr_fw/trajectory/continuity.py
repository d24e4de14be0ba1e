"""Continuity at the joins of a composite path: position (C0), tangent (G1), curvature (G2).

Why each matters:

* a gap (no C0) is a jump in the desired position: the controller would see a step error of the
  gap's size, so it is refused;
* a tangent break (no G1) is a corner: with the tangent heading the robot would have to turn by
  the angle in no time, and the path speed's direction steps, so it is refused;
* a curvature jump (no G2) is, with the tangent heading, a step in Ωd = V κ and so in the wheel
  speeds (eq. 1). The improved design's speed profile slows through the join until the step is
  what the wheels' acceleration limit delivers in one control period
  (:mod:`~omr_fw.trajectory.profile`); the paper design's uniform time scaling runs through it
  at speed, so it is refused there. A constant or scheduled heading's Ωd does not depend on κ
  and the velocity's direction is continuous at a G1 join: no wheel speed steps there.

Tolerances are far below anything a user draws and far above rounding of the control points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omr_fw.errors import DesignError
from omr_fw.trajectory.bezier import BezierCurve
from omr_fw.trajectory.composite import CompositeCurve

#: Largest gap [m] between a segment's end and the next one's start still called a join.
GAP_TOL_M = 1e-6
#: Largest angle [rad] between the tangents at a join still called smooth (G1).
ANGLE_TOL_RAD = 1e-6
#: A curvature difference below this [1/m], plus 1e-6 of the larger |κ|, is no jump (G2).
CURVATURE_TOL_1_M = 1e-6


@dataclass(frozen=True)
class Join:
    """Where segment ``index`` (0-based) ends and segment ``index + 1`` begins."""

    index: int
    u: float
    point_m: tuple[float, float]
    gap_m: float
    angle_rad: float
    kappa_before_1_m: float
    kappa_after_1_m: float

    @property
    def curvature_jump_1_m(self) -> float:
        """κ after − κ before [1/m] (signed curvature)."""
        return self.kappa_after_1_m - self.kappa_before_1_m

    @property
    def is_g2(self) -> bool:
        """Whether the curvature is continuous here, within the tolerance."""
        top = max(abs(self.kappa_before_1_m), abs(self.kappa_after_1_m))
        return abs(self.curvature_jump_1_m) <= CURVATURE_TOL_1_M + 1e-6 * top

    @property
    def name(self) -> str:
        """How a message names the join: 1-based segment numbers and the point."""
        x, y = self.point_m
        return (f"the join of segments {self.index + 1} and {self.index + 2} at x = {x:.4f} m, "
                f"y = {y:.4f} m")

    def as_json(self) -> dict[str, float | int]:
        """For the tables' header."""
        return {"segment": self.index + 1, "x_m": self.point_m[0], "y_m": self.point_m[1],
                "gap_m": self.gap_m, "angle_deg": math.degrees(self.angle_rad),
                "curvature_jump_1_m": self.curvature_jump_1_m}


def _end_direction(seg: BezierCurve, end: int) -> np.ndarray:
    """Unit tangent at the start (0) or end (1): the first control-point step that moves."""
    pts = seg.control_points_m
    diffs = np.diff(pts, axis=0)
    order = range(diffs.shape[0] - 1, -1, -1) if end else range(diffs.shape[0])
    for k in order:
        n = float(np.hypot(diffs[k, 0], diffs[k, 1]))
        if n > 0.0:
            return np.asarray(diffs[k] / n)
    return np.zeros(2)


def _end_curvature(seg: BezierCurve, end: int) -> float:
    d1 = seg.derivative().evaluate(np.array([float(end)]))[0]
    d2 = seg.derivative(2).evaluate(np.array([float(end)]))[0]
    speed = float(np.hypot(d1[0], d1[1]))
    if speed == 0.0:
        return 0.0
    return float(d1[0] * d2[1] - d1[1] * d2[0]) / speed ** 3


def joins(curve: CompositeCurve) -> list[Join]:
    """Every join of ``curve`` with its gap, tangent angle and curvatures on both sides."""
    out: list[Join] = []
    for i in range(len(curve.segments) - 1):
        a, b = curve.segments[i], curve.segments[i + 1]
        end, start = a.control_points_m[-1], b.control_points_m[0]
        ta, tb = _end_direction(a, 1), _end_direction(b, 0)
        cross = float(ta[0] * tb[1] - ta[1] * tb[0])
        dot = float(ta[0] * tb[0] + ta[1] * tb[1])
        out.append(Join(index=i, u=float(curve.breaks[i + 1]),
                        point_m=(float(end[0]), float(end[1])),
                        gap_m=float(np.hypot(*(start - end))),
                        angle_rad=abs(math.atan2(cross, dot)),
                        kappa_before_1_m=_end_curvature(a, 1),
                        kappa_after_1_m=_end_curvature(b, 0)))
    return out


def check_joins(found: list[Join], where: str, *, refuse_curvature_jumps: bool) -> None:
    """Refuse a gap, a tangent break, and (``refuse_curvature_jumps``) a curvature jump.

    Raises :class:`DesignError` at ``where`` naming the join and the gap, angle or jump.
    """
    for j in found:
        if j.gap_m > GAP_TOL_M:
            raise DesignError(f"{j.name}: segment {j.index + 2} starts {j.gap_m:.6g} m away "
                              f"from where segment {j.index + 1} ends (the path must be "
                              f"continuous, C0)", where)
        if j.angle_rad > ANGLE_TOL_RAD:
            raise DesignError(f"{j.name}: the tangent turns {math.degrees(j.angle_rad):.4g}° "
                              f"(a corner, not G1); put the control points on either side of "
                              f"the join on one line through it", where)
    for j in found:
        if refuse_curvature_jumps and not j.is_g2:
            raise DesignError(
                f"{j.name}: the curvature jumps from {j.kappa_before_1_m:.4g} to "
                f"{j.kappa_after_1_m:.4g} 1/m (not G2), a step in Ωd and the wheel speeds at "
                f"full speed, which the paper design's uniform time scaling cannot slow "
                f"through; use controller.design = \"improved\" (or trajectory.time_scaling "
                f"= \"profile\") or make the curvature continuous at the join", where)
