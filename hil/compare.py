"""The paper's design and the improved one on the same plant, side by side (``sim --compare``).

Why a comparison and not two runs by hand: the designs must differ in nothing but
``controller.design`` (same plant, seed, rate, path and pose source), and the paper's reported
figures belong next to both, so the reader sees what reproduces the paper and what goes
beyond it.
"""

from __future__ import annotations

from typing import Any

from hil.plant_config import PlantConfig
from hil.sil import run_sil
from omr_fw.bake import bake
from omr_fw.config import DESIGNS, Config, with_design

#: What the paper reports (section "Simulation results", Ts not stated) (docs/derivation.md).
PAPER_REPORTED: dict[str, float] = {
    "max_pos_err_m": 0.017,
    "max_heading_err_deg": 0.3,
    "max_speed_err_m_s": 0.00048,
    "max_yaw_rate_err_rad_s": 0.000056,
}

#: Rows of the table: (label, report key, unit, scale to the unit).
ROWS: tuple[tuple[str, str, str, float], ...] = (
    ("max position error", "max_pos_err_m", "cm", 100.0),
    ("RMS position error", "rms_pos_err_m", "cm", 100.0),
    ("max heading error", "max_heading_err_deg", "deg", 1.0),
    ("RMS heading error", "rms_heading_err_deg", "deg", 1.0),
    ("max speed error", "max_speed_err_m_s", "m/s", 1.0),
    ("max yaw-rate error", "max_yaw_rate_err_rad_s", "rad/s", 1.0),
    ("settled below 1 cm", "pos_err_settle_s", "s", 1.0),
    ("mission time", "mission_s", "s", 1.0),
)


def compare(cfg: Config, plant: PlantConfig, *, seed: int = 0, plant_name: str = "custom",
            designs: tuple[str, ...] = DESIGNS) -> dict[str, Any]:
    """Bake and run ``cfg`` under each design on ``plant``; JSON-ready.

    Returns ``{"plant", "seed", "rate_hz", "paper_reported", "designs": {name: report}}``;
    each report is :func:`hil.sil.run_sil`'s plus ``mission_s`` (the tables' duration).
    The designs are switched with :func:`omr_fw.config.with_design`, so a key the caller set
    explicitly (another ζ, a heading mode, a pose source) applies to both.
    """
    reports: dict[str, dict[str, Any]] = {}
    for name in designs:
        here = with_design(cfg, name)
        tables = bake(here)
        report = dict(run_sil(here, plant, tables, seed=seed, plant_name=plant_name).report)
        report["mission_s"] = tables.duration_s
        report["design"] = name
        reports[name] = {k: float(v) if isinstance(v, float) else v for k, v in report.items()}
    return {"plant": plant_name, "seed": seed, "rate_hz": cfg.controller.rate_hz,
            "paper_reported": dict(PAPER_REPORTED), "designs": reports}


def format_compare(result: dict[str, Any]) -> str:
    """The comparison as a table: the paper's reported figures, then each design's run."""
    designs = result["designs"]
    names = list(designs)
    width = 14

    def cell(v: Any, scale: float) -> str:
        return "—" if v is None else f"{v * scale:.4g}"

    head = f"{'':24}{'paper reports':>{width}}" + "".join(
        f"{n + ' design':>{width + 2}}" for n in names)
    lines = [f"plant {result['plant']}, {result['rate_hz']:g} Hz, seed {result['seed']}", head]
    for label, key, unit, scale in ROWS:
        reported = result["paper_reported"].get(key)
        line = f"{label + f' [{unit}]':24}{cell(reported, scale):>{width}}"
        for n in names:
            value = designs[n].get(key)
            if key == "pos_err_settle_s" and value is None:
                line += f"{'never':>{width + 2}}"
            else:
                line += f"{cell(value, scale):>{width + 2}}"
        lines.append(line)
    states = ", ".join(f"{n}: {designs[n]['final_state']}" for n in names)
    lines.append(f"final state {states}")
    return "\n".join(lines)
