"""The figure of ``omr-fw path show --plot``: a path and its marks before it is baked.

Three panels: the path in the world frame (control points, joins, inflections, the start pose
and the heading along it), its curvature along the arc length, and the baked profile's speed
along the arc length. Only that command imports this module (matplotlib, the ``plot`` extra).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path as FilePath

import matplotlib as mpl

mpl.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from omr_fw.tables import Tables
from omr_fw.trajectory.arclength import ArcLength
from omr_fw.trajectory.continuity import ANGLE_TOL_RAD, GAP_TOL_M
from omr_fw.trajectory.path import Path
from omr_fw.trajectory.survey import Inflection, curvature_along, samples

#: Heading arrows drawn along the path (from the baked rows).
HEADING_ARROWS = 24


def _row_distance_m(tables: Tables) -> np.ndarray:
    """Arc length of each row [m]: the rows' positions, summed (the plot's resolution)."""
    x, y = tables.column("x_m").astype(float), tables.column("y_m").astype(float)
    return np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))


def plot_path(out: str | FilePath, path: Path, arc: ArcLength, bends: Sequence[Inflection],
              tables: Tables | None) -> None:
    """Write the figure to ``out`` (PNG); without ``tables`` the speed panel says not baked."""
    curve = path.curve
    pts = curve.evaluate(samples(curve))
    fig, (ax, ak, av) = plt.subplots(3, 1, figsize=(7.5, 11),
                                     gridspec_kw={"height_ratios": [3, 1, 1]})
    ax.plot(pts[:, 0], pts[:, 1], "k-", lw=1.4, label="path")
    cp = curve.control_points_m
    ax.plot(cp[:, 0], cp[:, 1], ":", color="0.6", lw=0.8, marker="o", ms=3,
            label="control points")
    kinds = {"tab:red": "join (gap or corner)", "tab:orange": "join (curvature jump)",
             "tab:green": "join (G2)"}
    for j in path.joins:
        colour = ("tab:red" if j.angle_rad > ANGLE_TOL_RAD or j.gap_m > GAP_TOL_M
                  else "tab:green" if j.is_g2 else "tab:orange")
        ax.plot(*j.point_m, "s", ms=7, mfc="none", color=colour,
                label=kinds.pop(colour, None))
    if bends:
        xy = np.array([b.point_m for b in bends])
        ax.plot(xy[:, 0], xy[:, 1], "D", color="tab:purple", ms=6, label="inflection")
    if tables is not None:
        k = np.linspace(0, tables.n_rows - 1, HEADING_ARROWS).astype(int)
        x, y, phi = (tables.column(n)[k] for n in ("x_m", "y_m", "phi_rad"))
        ax.quiver(x, y, np.cos(phi), np.sin(phi), color="tab:blue", width=0.004,
                  label="heading")
        ax.plot(x[0], y[0], "o", color="tab:blue", ms=9, label="start pose")
    else:
        start = pts[0]
        ax.plot(*start, "o", color="tab:blue", ms=9, label="start")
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
    fig.savefig(out, dpi=100)
    plt.close(fig)
