"""Figures of a results table: where the errors lie, and which drawn knob the failures follow.

Per design, one figure of histograms (one panel per error metric, the failed runs stacked in
their own colour) and, per error metric, one figure of that error against each drawn knob (one
panel per knob, the failed runs in their own colour and marker). A per-wheel knob is plotted as
the mean of its four values. Every axis names its unit; every title names the campaign, the
design, the run count and the revision of the code that drew it (:mod:`omr_fw.revision`).
matplotlib (the ``plot`` extra) is imported by :func:`figures` only, and only its ``Figure``:
no pyplot state, nothing to close.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from hil.campaign.report import ERROR_COLUMNS
from hil.campaign.spec import Campaign
from hil.plant_config import PlantConfig
from omr_fw.revision import revision

#: Colours and markers of the runs that did not fail and of those that did.
OK_STYLE = {"color": "tab:blue", "marker": "o"}
FAILED_STYLE = {"color": "tab:red", "marker": "x"}
#: Units of a column by the end of its name, longest first.
_SUFFIX_UNITS = (("_rad_s2", "rad/s^2"), ("_rad_s", "rad/s"), ("_m_s", "m/s"), ("_deg", "deg"),
                 ("_hz", "Hz"), ("_m", "m"), ("_s", "s"))
_PLANT_UNITS = {f"plant.{f.name}": f.metadata.get("unit", "")
                for f in dataclasses.fields(PlantConfig)}


def unit(column: str) -> str:
    """The unit of a results column ("1" for a dimensionless one)."""
    if column in _PLANT_UNITS:
        return _PLANT_UNITS[column] or "1"
    return next((u for end, u in _SUFFIX_UNITS if column.endswith(end)), "1")


def knob_columns(camp: Campaign, rows: list[dict[str, str]]) -> list[str]:
    """The drawn knobs' columns: the plant knobs, and the rate when more than one is drawn."""
    out = [f"plant.{k.key}" for k in camp.knobs if k.dist.kind != "fixed"]
    if len({r.get("rate_hz", "") for r in rows}) > 1:
        out.append("rate_hz")
    return out


def _value(cell: str) -> float | None:
    """A cell as one number (a per-wheel cell: the mean of its four), None when empty."""
    parts = cell.split()
    return sum(float(p) for p in parts) / len(parts) if parts else None


def _label(column: str, rows: list[dict[str, str]]) -> str:
    wheels = any(len(r.get(column, "").split()) > 1 for r in rows)
    return f"{column}{' (mean of 4 wheels)' if wheels else ''} [{unit(column)}]"


def figures(rows: list[dict[str, str]], camp: Campaign,
            commit: str | None = None) -> dict[str, Any]:
    """File name → matplotlib Figure, for the rows (CSV text) of campaign ``camp``."""
    from matplotlib.figure import Figure  # noqa: PLC0415 (optional extra, lazily)

    commit = commit or revision()
    name = Path(camp.path).stem
    knobs = knob_columns(camp, rows)
    out: dict[str, Any] = {}
    for design in sorted({r["design"] for r in rows}):
        mine = [r for r in rows if r["design"] == design]
        k = sum(r["failed"] == "true" for r in mine)
        title = f"{name}: {design} design, {len(mine)} runs ({k} failed), revision {commit}"
        errors = [c for c in ERROR_COLUMNS if any(r.get(c, "") != "" for r in mine)]
        fig = Figure(figsize=(4.2 * len(errors), 3.6))
        axes = fig.subplots(1, len(errors), squeeze=False)
        for ax, col in zip(axes[0], errors, strict=True):
            split = [[v for r in mine if (r["failed"] == "true") == failed
                      and (v := _value(r.get(col, ""))) is not None] for failed in (False, True)]
            ax.hist(split, bins=20, stacked=True,
                    color=[OK_STYLE["color"], FAILED_STYLE["color"]],
                    label=[f"not failed ({len(split[0])})", f"failed ({len(split[1])})"])
            ax.set(xlabel=f"{col} [{unit(col)}]", ylabel="runs [1]")
            ax.legend(fontsize="small")
        fig.suptitle(title)
        fig.tight_layout()
        out[f"hist-{design}.png"] = fig
        for col in errors if knobs else []:
            fig = Figure(figsize=(4.2 * len(knobs), 3.6))
            axes = fig.subplots(1, len(knobs), squeeze=False)
            for ax, knob in zip(axes[0], knobs, strict=True):
                for failed, style in ((False, OK_STYLE), (True, FAILED_STYLE)):
                    pts = [(x, y) for r in mine if (r["failed"] == "true") == failed
                           and (x := _value(r.get(knob, ""))) is not None
                           and (y := _value(r.get(col, ""))) is not None]
                    ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=14,
                               label="failed" if failed else "not failed", **style)
                ax.set(xlabel=_label(knob, mine), ylabel=f"{col} [{unit(col)}]")
                ax.legend(fontsize="small")
            fig.suptitle(title)
            fig.tight_layout()
            out[f"{col}-vs-knobs-{design}.png"] = fig
    return out


def write_plots(rows: list[dict[str, str]], camp: Campaign, directory: str | Path) -> list[Path]:
    """Write :func:`figures` as PNG files into ``directory`` (made when missing)."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, fig in figures(rows, camp).items():
        fig.savefig(out / name, dpi=100)
        written.append(out / name)
    return written
