"""The figure of ``omr-fw path show --plot``, and the path marks ``omr-fw sim --plot`` shares.

Three panels: the path in the world frame (each segment's control polygon, joins, inflections,
the start pose, the end and the heading along it), its curvature along the arc length, and the
baked profile's speed along the arc length. :func:`draw_path_marks` draws the first panel's marks
on any axes, so the simulator's path figure (:mod:`hil.plots`) shows the same marks as this one.
Only those two commands import this module (matplotlib, the ``plot`` extra). It draws on
:class:`~matplotlib.figure.Figure` objects of its own, never through pyplot, so it chooses no
backend for the process that imports it.

Every artist of a mark carries a ``gid`` (:data:`GIDS`): tests find the marks by it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path as FilePath

import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.quiver import Quiver

from omr_fw.tables import Tables
from omr_fw.trajectory.arclength import ArcLength
from omr_fw.trajectory.continuity import ANGLE_TOL_RAD, GAP_TOL_M
from omr_fw.trajectory.path import Path
from omr_fw.trajectory.survey import Inflection, curvature_along, samples

#: Heading arrows drawn along a path (evenly spaced in time over its poses).
HEADING_ARROWS = 24
#: Length of a heading arrow, as a fraction of the path's extent (its bounding box's diagonal).
ARROW_FRACTION = 0.05
#: The marks' ``gid``: the reference path, control polygons, joins, inflections, start, end,
#: heading arrows.
GIDS = ("path", "control-polygon", "join", "inflection", "start", "end", "heading")

Poses = npt.NDArray[np.float64]


def segments_control_points(path: Path) -> list[npt.NDArray[np.float64]]:
    """Each segment's control points [m], ``(n + 1, 2)`` each (one for a single curve)."""
    parts = getattr(path.curve, "segments", None)
    if parts is None:
        return [np.asarray(path.curve.control_points_m, dtype=np.float64)]
    return [np.asarray(s.control_points_m, dtype=np.float64) for s in parts]


def arrow_length_m(path: Path) -> float:
    """Length of the heading arrows [m]: :data:`ARROW_FRACTION` of the path's extent."""
    pts = path.curve.evaluate(samples(path.curve))
    extent = float(np.hypot(*(pts.max(axis=0) - pts.min(axis=0))))
    return ARROW_FRACTION * extent if extent > 0.0 else 0.05


def draw_headings(ax: Axes, poses: Poses, *, length_m: float, colour: str, label: str,
                  gid: str = "heading", count: int = HEADING_ARROWS) -> Quiver | None:
    """Arrows of length ``length_m`` along ``poses`` (rows x [m], y [m], φ [rad]), evenly spaced.

    Arrows are scaled in data units (metres), so arrows of two paths on one axes compare.
    Returns the quiver (None when there are no poses).
    """
    if len(poses) == 0:
        return None
    k = np.unique(np.linspace(0, len(poses) - 1, min(count, len(poses))).astype(int))
    x, y, phi = poses[k, 0], poses[k, 1], poses[k, 2]
    return ax.quiver(x, y, length_m * np.cos(phi), length_m * np.sin(phi), angles="xy",
                     scale_units="xy", scale=1.0, color=colour, width=0.004, label=label,
                     gid=gid)


def draw_path_marks(ax: Axes, path: Path, bends: Sequence[Inflection], *,
                    reference: Poses | None, label: str = "path") -> None:
    """The path and its marks on ``ax`` (the world frame, x/y in metres).

    ``reference``: the baked rows' poses (x [m], y [m], φ [rad]) when the path was baked; their
    first row is the start pose and their headings are drawn as arrows. Without it the start is
    the curve's first point and no heading is drawn (the bake refused the path).
    """
    curve = path.curve
    pts = curve.evaluate(samples(curve))
    ax.plot(pts[:, 0], pts[:, 1], "k-", lw=1.4, label=label, gid="path")
    for i, cp in enumerate(segments_control_points(path)):
        ax.plot(cp[:, 0], cp[:, 1], ":", color="0.55", lw=0.8, marker="o", ms=3,
                label="control points" if i == 0 else None, gid="control-polygon")
    kinds = {"tab:red": "join (gap or corner)", "tab:orange": "join (curvature jump)",
             "tab:green": "join (G2)"}
    for j in path.joins:
        colour = ("tab:red" if j.angle_rad > ANGLE_TOL_RAD or j.gap_m > GAP_TOL_M
                  else "tab:green" if j.is_g2 else "tab:orange")
        ax.plot(*j.point_m, "s", ms=7, mfc="none", color=colour,
                label=kinds.pop(colour, None), gid="join")
    if bends:
        xy = np.array([b.point_m for b in bends])
        ax.plot(xy[:, 0], xy[:, 1], "D", color="tab:purple", ms=6, label="inflection",
                gid="inflection")
    end = curve.evaluate(np.array([1.0]))[0]
    ax.plot(end[0], end[1], "s", color="k", mfc="none", ms=12, mew=1.5, label="end", gid="end")
    if reference is not None and len(reference):
        draw_headings(ax, reference, length_m=arrow_length_m(path), colour="0.35",
                      label="heading (reference)")
        ax.plot(reference[0, 0], reference[0, 1], "o", color="tab:blue", ms=9,
                label="start pose", gid="start")
    else:
        ax.plot(pts[0, 0], pts[0, 1], "o", color="tab:blue", ms=9, label="start", gid="start")


def table_poses(tables: Tables) -> Poses:
    """The rows' reference poses, ``(n_rows, 3)``: x [m], y [m], φ [rad]."""
    return np.column_stack([tables.column(n).astype(np.float64)
                            for n in ("x_m", "y_m", "phi_rad")])


def _row_distance_m(tables: Tables) -> npt.NDArray[np.float64]:
    """Arc length of each row [m]: the rows' positions, summed (the plot's resolution)."""
    x, y = tables.column("x_m").astype(float), tables.column("y_m").astype(float)
    return np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))


def path_figure(path: Path, arc: ArcLength, bends: Sequence[Inflection],
                tables: Tables | None, *, title: str) -> Figure:
    """The three panels; ``title`` (:func:`omr_fw.revision.figure_title`) heads the figure.

    Without ``tables`` the speed panel says the bake refused.
    """
    curve = path.curve
    fig = Figure(figsize=(7.5, 11))
    ax, ak, av = fig.subplots(3, 1, gridspec_kw={"height_ratios": [3, 1, 1]})
    fig.suptitle(title, fontsize=9)
    draw_path_marks(ax, path, bends, reference=None if tables is None else table_poses(tables))
    ax.set(xlabel="x [m]", ylabel="y [m]", title=f"{path.key}: {arc.length_m:.3f} m",
           aspect="equal")
    ax.grid(visible=True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    s_m, kappa = curvature_along(curve, arc)
    ak.plot(s_m, kappa, "tab:orange", lw=1.0)
    for j in path.joins:
        ak.axvline(float(arc.s_of_u(np.array([j.u]))[0]), color="0.7", lw=0.6)
    ak.set(xlabel="arc length s [m]", ylabel="curvature κ [1/m]")
    ak.grid(visible=True, alpha=0.3)
    if tables is not None:
        av.plot(_row_distance_m(tables), tables.column("speed_m_s"), "tab:blue", lw=1.0)
        av.set(title=f"{tables.header.get('time_scaling')} time scaling, "
                     f"{tables.duration_s:.2f} s")
    else:
        av.text(0.5, 0.5, "not baked: the bake refuses this configuration",
                ha="center", va="center", transform=av.transAxes)
    av.set(xlabel="arc length s [m]", ylabel="speed V [m/s]")
    av.grid(visible=True, alpha=0.3)
    fig.tight_layout()
    return fig


def plot_path(out: str | FilePath, path: Path, arc: ArcLength, bends: Sequence[Inflection],
              tables: Tables | None, *, title: str) -> None:
    """Write :func:`path_figure` to ``out`` (PNG)."""
    path_figure(path, arc, bends, tables, title=title).savefig(out, dpi=100)
