"""The configured path: one Bézier curve, Bézier segments, or a spline through waypoints.

What the bake needs of it beyond the curve: the configuration key that names it in errors, the
joins with their continuity (:mod:`~omr_fw.trajectory.continuity`) and the stops (parameter and
wait) that the speed profile comes to rest at.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from omr_fw.trajectory.bezier import BezierCurve, Curve
from omr_fw.trajectory.composite import CompositeCurve
from omr_fw.trajectory.continuity import Join, joins
from omr_fw.trajectory.waypoints import spline_path

Points = Sequence[Sequence[float]]


@dataclass(frozen=True)
class Path:
    """A curve with its joins and stops; ``key`` is the configuration key that gave it."""

    curve: Curve
    key: str
    joins: tuple[Join, ...] = ()
    stops: tuple[tuple[float, float], ...] = ()

    @property
    def curvature_steps(self) -> tuple[tuple[float, float], ...]:
        """(u, Δκ [1/m]) of the joins where the curvature jumps."""
        return tuple((j.u, j.curvature_jump_1_m) for j in self.joins if not j.is_g2)


def path_of(control_points_m: Points, segments_m: Sequence[Points] = (),
            waypoints: Points = ()) -> Path:
    """The path the configuration gives (it allows one of the three, see its check)."""
    if segments_m:
        if len(segments_m) == 1:
            return Path(BezierCurve(segments_m[0]), "trajectory.segments_m")
        comp = CompositeCurve([BezierCurve(s) for s in segments_m])
        return Path(comp, "trajectory.segments_m", tuple(joins(comp)))
    if waypoints:
        comp = spline_path([row[:2] for row in waypoints])
        stops = tuple((float(comp.breaks[k]), float(row[2]))
                      for k, row in enumerate(waypoints) if len(row) > 2)
        return Path(comp, "trajectory.waypoints", tuple(joins(comp)), stops)
    return Path(BezierCurve(control_points_m), "trajectory.control_points_m")
