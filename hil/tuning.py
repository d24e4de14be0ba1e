"""Gain sweeps through the lockstep SIL: the paper's tuning (its figs. 6 and 7), reproduced.

Why a sweep through the SIL and not a formula: the paper chose ζ = 0.19 and g = 3e-5 from
simulations whose figures are missing from the text. Re-running them on a stated plant is the
only honest check, and on the ideal plant at 10 Hz it does not find the paper's optimum: the
error falls steadily as ζ rises and is almost flat in g (docs/derivation.md, "The paper's tuning,
swept").

Sweeps (each point is one bake and one whole mission on the plant):

* ``zeta``: ζ over a list, g fixed at the eq. 20 bound for the smallest ζ of the list (the
  paper's procedure: every ζ of the sweep then admits that g);
* ``g``: g over a list at ζ = 0.19 (the paper's);
* ``floor``: the improved design's floor on ωn over a list, at the configured ζ and g.

Each point is one ``omr-fw sim`` command line (:func:`point_argv`: the tune's own flags and the
point's ``--set controller.*``), run by a campaign executor (:mod:`hil.campaign.executor`): in
this process, on a local Dask cluster or at a scheduler, with the same rows wherever it ran.
``omr-fw tune`` (:mod:`hil.fw_commands.tune`) is the command line.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from omr_fw.config import Config, effective, replace
from omr_fw.errors import UsageError

if TYPE_CHECKING:
    from hil.campaign.executor import Executor

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: Criterion name -> SIL report key (all minimised).
CRITERIA: dict[str, str] = {
    "max_pos": "max_pos_err_m",
    "rms_pos": "rms_pos_err_m",
    "max_heading": "max_heading_err_deg",
    "rms_heading": "rms_heading_err_deg",
}
SWEEPS = ("zeta", "g", "floor")
#: The sweep's parameter in the config (controller section) per sweep name.
PARAMETER = {"zeta": "zeta", "g": "g", "floor": "omega_n_floor_1_s"}
PAPER_ZETA = 0.19
PAPER_G = 3e-5
DEFAULT_ZETAS = (0.01, 0.05, 0.1, 0.19, 0.3, 0.5, 0.7, 0.9, 0.99)
DEFAULT_GS = (1e-5, 1.5e-5, 2e-5, 2.5e-5, 3e-5)
DEFAULT_FLOORS = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0)
#: Report keys kept per point.
METRICS = ("max_pos_err_m", "rms_pos_err_m", "max_heading_err_deg", "rms_heading_err_deg",
           "max_speed_err_m_s", "max_yaw_rate_err_rad_s", "pos_err_settle_s", "final_state",
           "outcome", "outcome_reason")


@dataclass(frozen=True)
class Point:
    """One design to run: ζ, g and the ωn floor (None = the design's)."""

    zeta: float
    g: float
    omega_n_floor_1_s: float | None = None


@dataclass(frozen=True)
class Sweep:
    """One sweep: its name, the parameter it varies, what it holds fixed, its points."""

    name: str
    parameter: str
    fixed: dict[str, float | None]
    points: tuple[Point, ...]


def default_sweeps(cfg: Config) -> tuple[str, ...]:
    """The paper's two sweeps for the paper design; the ωn floor for the improved one."""
    return ("zeta", "g") if cfg.controller.design == "paper" else ("floor",)


def eq20_g_for(cfg: Config, zeta: float, where: str = "--g-at") -> float:
    """The eq. 20 bound on g [1/m²] for ``zeta`` on the configured path (offline maths)."""
    from omr_fw.bake import curve_of  # noqa: PLC0415 (offline maths, lazily)
    from omr_fw.gains import g_bound  # noqa: PLC0415
    from omr_fw.trajectory.reference import curvature_summary  # noqa: PLC0415

    bound = g_bound(zeta, curvature_summary(curve_of(cfg)).rho_max_m)
    if not (math.isfinite(bound) and bound > 0.0):
        raise UsageError(f"the eq. 20 bound for ζ = {zeta:g} is {bound:g} on this path (it "
                         f"has a straight segment or an inflection, or ζ >= 1): give the g of "
                         f"the ζ sweep explicitly", where)
    return bound


def plan(cfg: Config, sweeps: Sequence[str], *, zetas: Sequence[float] = DEFAULT_ZETAS,
         gs: Sequence[float] = DEFAULT_GS, floors: Sequence[float] = DEFAULT_FLOORS,
         g_at: float | None = None, zeta_at: float = PAPER_ZETA) -> list[Sweep]:
    """The points of each sweep (see the module docstring for what each holds fixed)."""
    ctl = cfg.controller
    out: list[Sweep] = []
    for name in sweeps:
        if name == "zeta":
            g = g_at if g_at is not None else eq20_g_for(cfg, min(zetas))
            out.append(Sweep(name, "zeta", {"g": g, "omega_n_floor_1_s": ctl.omega_n_floor_1_s},
                             tuple(Point(z, g, ctl.omega_n_floor_1_s) for z in zetas)))
        elif name == "g":
            out.append(Sweep(name, "g", {"zeta": zeta_at,
                                         "omega_n_floor_1_s": ctl.omega_n_floor_1_s},
                             tuple(Point(zeta_at, g, ctl.omega_n_floor_1_s) for g in gs)))
        elif name == "floor":
            out.append(Sweep(name, "omega_n_floor_1_s", {"zeta": ctl.zeta, "g": ctl.g},
                             tuple(Point(ctl.zeta, ctl.g, f) for f in floors)))
        else:
            raise UsageError(f"unknown sweep {name!r} (known: {', '.join(SWEEPS)})", "--sweep")
    return out


def config_for(cfg: Config, point: Point) -> Config:
    """``cfg`` with the point's ζ, g and ωn floor."""
    return replace(cfg, "controller", zeta=point.zeta, g=point.g,
                   omega_n_floor_1_s=point.omega_n_floor_1_s)


def point_argv(base: Sequence[str], point: Point) -> tuple[str, ...]:
    """The ``omr-fw sim`` arguments of one point: ``base`` (the tune's own flags), then its gains.

    The point's ``--set`` come last, so they win over the same keys in ``base``; floats by
    ``repr``, which TOML reads back as the same number. A floor of None is the design's.
    """
    sets = [f"controller.zeta={float(point.zeta)!r}", f"controller.g={float(point.g)!r}"]
    if point.omega_n_floor_1_s is not None:
        sets.append(f"controller.omega_n_floor_1_s={float(point.omega_n_floor_1_s)!r}")
    return (*base, *(item for text in sets for item in ("--set", text)))


def point_row(cfg: Config, point: Point, run: dict[str, Any] | None,
              error: str | None) -> dict[str, Any]:
    """A point's row: its gains, the run's :data:`METRICS`, or the error that refused it."""
    row: dict[str, Any] = {"zeta": point.zeta, "g": point.g,
                           "omega_n_floor_1_s": effective(config_for(cfg, point)).omega_n_floor_1_s}
    if run is None:
        row.update(dict.fromkeys(METRICS), error=error, wall_s=0.0)
    else:
        row.update({k: _plain(run[k]) for k in METRICS}, error=None, wall_s=run["run_wall_s"])
    return row


def _plain(v: Any) -> Any:
    """Python numbers for numpy scalars (the result is JSON)."""
    return float(v) if isinstance(v, float) else v


def run(cfg: Config, sweeps: Sequence[Sweep], base_argv: Sequence[str], executor: Executor, *,
        criterion: str = "max_pos", seed: int = 0, plant_name: str = "custom",
        where: str = "in this process",
        progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Run every point on ``executor`` and pick each sweep's best.

    ``base_argv`` is the ``omr-fw sim`` command line every point shares (the configuration,
    plant, design, rate and seed that ``cfg`` was built from); ``where`` (where the executor runs
    the points) is only reported.
    Returns the JSON-ready result: the plant, rate, design, criterion and, per sweep, its
    points with their figures and the index of the best one by ``criterion`` among the points
    whose mission finished (None when none did). The rows do not depend on the executor: each
    lands at its point's place, whatever order the runs finish in.
    """
    from hil.campaign.sampling import RunSpec  # noqa: PLC0415 (the executors' run type)

    if criterion not in CRITERIA:
        raise UsageError(f"unknown criterion {criterion!r} (known: {', '.join(CRITERIA)})",
                         "--criterion")
    points = [p for s in sweeps for p in s.points]
    specs = [RunSpec(i, {}, point_argv(base_argv, p)) for i, p in enumerate(points)]
    results: list[dict[str, Any] | None] = [None] * len(points)
    start = time.perf_counter()
    if progress is not None:
        progress(0, len(points))

    def land(index: int, row: dict[str, Any]) -> None:
        results[index] = row
        if progress is not None:
            progress(sum(r is not None for r in results), len(points))

    executor.run(specs, lambda r: land(r["index"], point_row(cfg, points[r["index"]], r, None)),
                 lambda i, message: land(i, point_row(cfg, points[i], None, message)))
    key = CRITERIA[criterion]
    out_sweeps: list[dict[str, Any]] = []
    i = 0
    for s in sweeps:
        rows = [r for r in results[i:i + len(s.points)] if r is not None]
        i += len(s.points)
        # Only a point whose mission finished can be the best: a run cut short by a fault has
        # small errors because it stopped early.
        scored = [(r[key], j) for j, r in enumerate(rows)
                  if r.get(key) is not None and r.get("outcome") == "finished"]
        out_sweeps.append({"name": s.name, "parameter": s.parameter, "fixed": s.fixed,
                           "points": rows, "best": min(scored)[1] if scored else None})
    return {
        "plant": plant_name, "rate_hz": cfg.controller.rate_hz,
        "design": cfg.controller.design, "pose_source": cfg.pose.source,
        "criterion": criterion, "criterion_key": key, "seed": seed, "executor": where,
        "points": len(points), "wall_s": time.perf_counter() - start, "sweeps": out_sweeps,
    }


def format_result(result: dict[str, Any]) -> str:
    """The sweeps as text tables, the best point of each marked with ``*``."""
    lines = [(f"plant {result['plant']}, {result['rate_hz']:g} Hz, {result['design']} design, "
              f"pose source {result['pose_source']}, criterion {result['criterion']} "
              f"({result['criterion_key']}), seed {result['seed']}")]
    for s in result["sweeps"]:
        fixed = ", ".join(f"{k} = {_fmt_opt(v)}" for k, v in s["fixed"].items())
        lines += ["", f"sweep {s['name']} ({s['parameter']}; {fixed})",
                  (f"  {'ζ':>6} {'g [1/m²]':>10} {'ωn floor':>9} {'max pos':>9} "
                   f"{'rms pos':>9} {'max head':>9} {'rms head':>9} {'settle':>7}"),
                  (f"  {'':>6} {'':>10} {'[1/s]':>9} {'[cm]':>9} {'[cm]':>9} {'[deg]':>9} "
                   f"{'[deg]':>9} {'[s]':>7}")]
        for j, r in enumerate(s["points"]):
            mark = "*" if j == s["best"] else " "
            head = f"{mark} {r['zeta']:>6g} {r['g']:>10.3g} {r['omega_n_floor_1_s']:>9g}"
            if r.get("error"):
                lines.append(f"{head}  refused: {r['error']}")
                continue
            settle = r["pos_err_settle_s"]
            lines.append(
                f"{head} {100 * r['max_pos_err_m']:>9.4f} {100 * r['rms_pos_err_m']:>9.4f} "
                f"{r['max_heading_err_deg']:>9.4f} {r['rms_heading_err_deg']:>9.4f} "
                f"{'never' if settle is None else f'{settle:.2f}':>7}"
                + ("" if r.get("outcome") == "finished" else
                   f"  ({r.get('outcome')}: {r.get('outcome_reason')})"))
    lines += ["", f"{result['points']} points in {result['wall_s']:.1f} s {result['executor']}"]
    return "\n".join(lines)


def _fmt_opt(v: float | None) -> str:
    return "the design's" if v is None else f"{v:g}"


#: Axis label of each swept parameter, with its unit.
PARAMETER_LABELS = {"zeta": "damping ratio ζ [1]", "g": "gain g [1/m²]",
                    "omega_n_floor_1_s": "ωn floor [1/s]"}
#: Axis label of each criterion's report key and the scale from the key's unit to the label's.
CRITERION_LABELS: dict[str, tuple[str, float]] = {
    "max_pos_err_m": ("max position error [cm]", 100.0),
    "rms_pos_err_m": ("RMS position error [cm]", 100.0),
    "max_heading_err_deg": ("max heading error [deg]", 1.0),
    "rms_heading_err_deg": ("RMS heading error [deg]", 1.0),
}


def tune_figure(result: dict[str, Any]) -> Figure:
    """The criterion against each sweep's parameter, one panel a sweep (matplotlib).

    Each axis names the unit it shows; the title names design, plant, rate and revision.
    """
    from matplotlib.figure import Figure  # noqa: PLC0415 (optional extra, lazily)

    from omr_fw.revision import figure_title  # noqa: PLC0415

    sweeps = result["sweeps"]
    key = result["criterion_key"]
    ylabel, scale = CRITERION_LABELS[key]
    fig = Figure(figsize=(4.5 * len(sweeps), 3.9))
    axes = fig.subplots(1, len(sweeps), squeeze=False)
    for ax, s in zip(axes[0], sweeps, strict=True):
        rows = [r for r in s["points"] if r.get(key) is not None]
        xs = [r[s["parameter"]] for r in rows]
        ax.plot(xs, [scale * r[key] for r in rows], "o-", color="tab:blue")
        paper = {"zeta": PAPER_ZETA, "g": PAPER_G}.get(s["parameter"])
        if paper is not None:
            ax.axvline(paper, color="tab:red", ls="--", lw=1, label="paper's choice")
            ax.legend()
        ax.set(xlabel=PARAMETER_LABELS[s["parameter"]], ylabel=ylabel,
               title=f"{s['name']} sweep")
        ax.grid(visible=True, alpha=0.3)
    fig.suptitle(figure_title(design=result["design"], plant=result["plant"],
                              rate_hz=result["rate_hz"]), fontsize=9)
    fig.tight_layout()
    return fig


def write_plot(result: dict[str, Any], path: str | Path) -> Path:
    """One PNG of :func:`tune_figure`; returns its path."""
    out = Path(path)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    tune_figure(result).savefig(out, dpi=110)
    return out


def points_as_dicts(sweeps: Sequence[Sweep]) -> list[dict[str, Any]]:
    """The planned points, for a dry run or a log."""
    return [{"sweep": s.name, **dataclasses.asdict(p)} for s in sweeps for p in s.points]
