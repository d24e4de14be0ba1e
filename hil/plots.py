"""Figures of a SIL run in the spirit of the paper's figs. 4-12 (matplotlib, optional extra).

Only ``omr-fw sim --plot`` imports this module; matplotlib never loads on the target. Each figure
is built as a :class:`~matplotlib.figure.Figure` of its own (no pyplot, so no backend is chosen
for the process) by one function per file, so tests read the drawn data back from the axes.
Every figure's title names the design, plant, loop rate and code revision
(:func:`omr_fw.revision.figure_title`).

The path figure draws the path's marks as ``omr-fw path show --plot`` does
(:func:`omr_fw.path_plot.draw_path_marks`), with the actual path, its heading arrows (at the same
times as the reference's), and a marker at the true pose where each fault latched and where each
injected fault began. Marks carry a ``gid`` (``actual``, ``heading-actual``, ``fault``,
``fault-label``, ``injection``, ``injection-label``, and those of :data:`~omr_fw.path_plot.GIDS`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from hil.sil import PoseMark, Series
from omr_fw.config import Config
from omr_fw.path_plot import (
    HEADING_ARROWS,
    Poses,
    arrow_length_m,
    draw_headings,
    draw_path_marks,
    table_poses,
)
from omr_fw.revision import figure_title
from omr_fw.tables import Tables
from omr_fw.trajectory.path import Path as TrajectoryPath
from omr_fw.trajectory.survey import Inflection

#: The wheels' corners in the paper's numbering (wheels 1..4).
CORNERS = ("rear-left", "rear-right", "front-right", "front-left")
#: The unit every wheel-speed trace of wheels.png is in.
WHEEL_AXIS_LABEL = "wheel speed ω [rad/s, at the wheel]"


@dataclass(frozen=True)
class RunContext:
    """What the figures show beside the series: the title, the path and its reference rows."""

    title: str
    path: TrajectoryPath
    bends: tuple[Inflection, ...]
    #: The baked rows' poses (x [m], y [m], φ [rad]).
    reference: Poses


def run_context(cfg: Config, tables: Tables, plant_name: str) -> RunContext:
    """The context of a run of ``cfg`` on the plant named ``plant_name`` with ``tables``."""
    from omr_fw.bake import configured_path  # noqa: PLC0415 (offline maths, with the plots)
    from omr_fw.trajectory.arclength import ArcLength  # noqa: PLC0415
    from omr_fw.trajectory.survey import inflections  # noqa: PLC0415

    path = configured_path(cfg)
    return RunContext(
        title=figure_title(design=cfg.controller.design, plant=plant_name,
                           rate_hz=cfg.controller.rate_hz),
        path=path, bends=tuple(inflections(path.curve, ArcLength(path.curve))),
        reference=table_poses(tables))


def _titled(fig: Figure, ctx: RunContext) -> Figure:
    fig.suptitle(ctx.title, fontsize=9)
    fig.tight_layout()
    return fig


def _marks(ax: Axes, marks: Sequence[PoseMark], *, style: str, colour: str, gid: str,
           what: str, offset_pt: tuple[float, float]) -> None:
    """A marker at each mark's position, labelled with its name and simulated time."""
    for i, m in enumerate(marks):
        ax.plot(m.x_m, m.y_m, style, color=colour, ms=10, mew=2,
                label=what if i == 0 else None, gid=gid)
        ax.annotate(f"{m.label} ({m.t_s:.2f} s)", (m.x_m, m.y_m), xytext=offset_pt,
                    textcoords="offset points", fontsize=8, color=colour, gid=f"{gid}-label")


def path_figure(series: Series, ctx: RunContext) -> Figure:
    """The reference with its marks, the actual path and headings, faults and injections."""
    fig = Figure(figsize=(7.5, 7.5))
    ax = fig.subplots()
    draw_path_marks(ax, ctx.path, ctx.bends, reference=ctx.reference,
                    label="desired (reference)")
    ax.plot(series.x_m, series.y_m, color="tab:blue", lw=1.0, label="actual (ground truth)",
            gid="actual")
    actual = np.column_stack([series.x_m, series.y_m, series.phi_rad]) if series.t_s else \
        np.empty((0, 3))
    # The actual's arrows at the rows the reference's are drawn at, when the run covered them.
    count = HEADING_ARROWS if len(actual) == len(ctx.reference) else \
        max(1, round(HEADING_ARROWS * len(actual) / max(1, len(ctx.reference))))
    draw_headings(ax, actual, length_m=arrow_length_m(ctx.path), colour="tab:blue",
                  label="heading (actual)", gid="heading-actual", count=count)
    _marks(ax, series.injection_marks, style="v", colour="tab:brown", gid="injection",
           what="fault injected", offset_pt=(8, -12))
    _marks(ax, series.fault_marks, style="X", colour="tab:red", gid="fault",
           what="fault latched", offset_pt=(8, 6))
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Path: desired vs actual", aspect="equal")
    ax.grid(visible=True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _titled(fig, ctx)


def errors_figure(series: Series, ctx: RunContext) -> Figure:
    """Position and heading error against the ground truth over mission time."""
    t = np.asarray(series.t_s)
    fig = Figure(figsize=(8, 5.5))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    a1.plot(t, np.asarray(series.pos_err_m) * 100.0, "tab:red")
    a1.set(ylabel="position error [cm]", title="Tracking errors")
    a2.plot(t, series.heading_err_deg, "tab:purple")
    a2.set(xlabel="mission time [s]", ylabel="heading error [deg]")
    for a in (a1, a2):
        a.grid(visible=True, alpha=0.3)
    return _titled(fig, ctx)


def velocities_figure(series: Series, ctx: RunContext) -> Figure:
    """Linear speed and yaw rate, desired and actual."""
    t = np.asarray(series.t_s)
    fig = Figure(figsize=(8, 5.5))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    a1.plot(t, series.speed_d_m_s, "k--", lw=1.2, label="desired $V_d$")
    a1.plot(t, series.speed_m_s, "tab:blue", lw=1.0, label="actual $V$")
    a1.set(ylabel="speed [m/s]", title="Linear speed and yaw rate")
    a2.plot(t, series.omega_d_rad_s, "k--", lw=1.2, label=r"desired $\Omega_d$")
    a2.plot(t, series.omega_rad_s, "tab:green", lw=1.0, label=r"actual $\Omega$")
    a2.set(xlabel="mission time [s]", ylabel="yaw rate [rad/s]")
    for a in (a1, a2):
        a.grid(visible=True, alpha=0.3)
        a.legend()
    return _titled(fig, ctx)


def wheels_figure(series: Series, ctx: RunContext) -> Figure:
    """Each wheel's setpoint, the firmware's feedback and the truth, all at the wheel [rad/s].

    The controller commands wheel speeds and each motor link converts its feedback back to the
    wheel through ``[wheels.wN] gear_ratio`` and ``direction``, so the three traces compare
    whatever the gear; the plant's truth is the wheel's own speed.
    """
    t = np.asarray(series.t_s)
    shape = (0, 4)
    cmd = np.asarray(series.wheel_cmd_rad_s).reshape(-1, 4) if series.t_s else np.empty(shape)
    fb = np.asarray(series.wheel_fb_rad_s).reshape(-1, 4) if series.t_s else np.empty(shape)
    act = np.asarray(series.wheel_rad_s).reshape(-1, 4) if series.t_s else np.empty(shape)
    fig = Figure(figsize=(9, 6.5))
    axes = fig.subplots(2, 2, sharex=True)
    for i, a in enumerate(axes.flat):
        a.plot(t, cmd[:, i], "k--", lw=1.0, label="setpoint (controller)", gid="setpoint")
        a.plot(t, act[:, i], color="tab:orange", lw=1.6, label="actual (ground truth)",
               gid="actual")
        a.plot(t, fb[:, i], color="tab:green", lw=0.7, label="feedback (firmware)",
               gid="feedback")
        a.set(title=f"wheel {i + 1} ({CORNERS[i]})", ylabel=WHEEL_AXIS_LABEL)
        a.grid(visible=True, alpha=0.3)
    for a in axes[1]:
        a.set_xlabel("mission time [s]")
    axes[0, 0].legend(fontsize="small")
    return _titled(fig, ctx)


def gains_figure(series: Series, ctx: RunContext) -> Figure:
    """The time-varying gains of the rows run."""
    t = np.asarray(series.t_s)
    gains = np.asarray(series.k_1_s).reshape(-1, 3) if series.t_s else np.empty((0, 3))
    fig = Figure(figsize=(8, 4))
    ax = fig.subplots()
    for i, name in enumerate(("$K_1$", "$K_2$", "$K_3$")):
        ax.plot(t, gains[:, i], label=name)
    ax.set(xlabel="mission time [s]", ylabel="gain [1/s]", title="Time-varying gains K(t)",
           yscale="log")
    ax.grid(visible=True, alpha=0.3, which="both")
    ax.legend()
    return _titled(fig, ctx)


#: The files ``sim --plot`` writes and the function drawing each.
FIGURES: dict[str, Callable[[Series, RunContext], Figure]] = {
    "path.png": path_figure,
    "errors.png": errors_figure,
    "velocities.png": velocities_figure,
    "wheels.png": wheels_figure,
    "gains.png": gains_figure,
}


def write_plots(series: Series, directory: str | Path, ctx: RunContext) -> list[Path]:
    """Write the figures as PNG files into ``directory``; returns their paths."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for name, draw in FIGURES.items():
        path = out / name
        draw(series, ctx).savefig(path, dpi=110)
        written.append(path)
    return written
