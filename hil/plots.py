"""Figures of a SIL run in the spirit of the paper's figs. 4-12 (matplotlib, optional extra).

Only ``omr-fw sim --plot`` imports this module; matplotlib never loads on the target.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib as mpl

mpl.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from hil.sil import Series


def write_plots(series: Series, directory: str | Path) -> list[Path]:
    """Write the figures as PNG files into ``directory``; returns their paths."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(series.t_s)
    written: list[Path] = []

    def save(fig: Figure, name: str) -> None:
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    ax.plot(series.xd_m, series.yd_m, "k--", lw=1.2, label="desired (Bézier)")
    ax.plot(series.x_m, series.y_m, "tab:blue", lw=1.0, label="actual (ground truth)")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Path: desired vs actual", aspect="equal")
    ax.grid(visible=True, alpha=0.3)
    ax.legend()
    save(fig, "path.png")

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    a1.plot(t, np.asarray(series.pos_err_m) * 100.0, "tab:red")
    a1.set(ylabel="position error [cm]", title="Tracking errors")
    a2.plot(t, series.heading_err_deg, "tab:purple")
    a2.set(xlabel="time [s]", ylabel="heading error [deg]")
    for a in (a1, a2):
        a.grid(visible=True, alpha=0.3)
    save(fig, "errors.png")

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    a1.plot(t, series.speed_d_m_s, "k--", lw=1.2, label="desired $V_d$")
    a1.plot(t, series.speed_m_s, "tab:blue", lw=1.0, label="actual $V$")
    a1.set(ylabel="speed [m/s]", title="Linear speed and yaw rate")
    a2.plot(t, series.omega_d_rad_s, "k--", lw=1.2, label=r"desired $\Omega_d$")
    a2.plot(t, series.omega_rad_s, "tab:green", lw=1.0, label=r"actual $\Omega$")
    a2.set(xlabel="time [s]", ylabel="yaw rate [rad/s]")
    for a in (a1, a2):
        a.grid(visible=True, alpha=0.3)
        a.legend()
    save(fig, "velocities.png")

    cmd = np.asarray(series.wheel_cmd_rad_s)
    act = np.asarray(series.wheel_rad_s)
    fig, axes = plt.subplots(2, 2, figsize=(9, 6), sharex=True)
    corners = ("rear-left", "rear-right", "front-right", "front-left")
    for i, a in enumerate(axes.flat):
        a.plot(t, cmd[:, i], "k--", lw=1.0, label="setpoint (wheel)")
        a.plot(t, act[:, i], "tab:orange", lw=0.9, label="actual (wheel)")
        a.set(title=f"wheel {i + 1} ({corners[i]})", ylabel="speed [rad/s]")
        a.grid(visible=True, alpha=0.3)
    for a in axes[1]:
        a.set_xlabel("time [s]")
    axes[0, 0].legend(fontsize="small")
    save(fig, "wheels.png")

    gains = np.asarray(series.k_1_s)
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, name in enumerate(("$K_1$", "$K_2$", "$K_3$")):
        ax.plot(t, gains[:, i], label=name)
    ax.set(xlabel="time [s]", ylabel="gain [1/s]", title="Time-varying gains K(t)",
           yscale="log")
    ax.grid(visible=True, alpha=0.3, which="both")
    ax.legend()
    save(fig, "gains.png")
    return written
