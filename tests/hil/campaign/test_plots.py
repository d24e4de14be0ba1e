"""``omr-fw campaign --plot DIR``: the figures' data (axes, labels, points), not their pixels."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Any

import pytest

from hil.campaign.spec import load_campaign

pytest.importorskip("matplotlib")

from hil.campaign import plots
from omr_fw.revision import revision
from tests.support.figures import suptitle

SHORT = Path(__file__).resolve().parents[3] / "docs" / "campaigns" / "short.toml"
ERRORS = ("max_pos_err_m", "rms_pos_err_m", "max_heading_err_deg", "max_speed_err_m_s",
          "max_yaw_rate_err_rad_s")


def rows() -> list[dict[str, str]]:
    """Five runs of two designs, two of them failed, every error and knob column filled."""
    out = []
    for i, (design, failed) in enumerate([("paper", 0), ("paper", 1), ("paper", 0),
                                          ("improved", 1), ("improved", 0)]):
        row = {"index": str(i), "design": design, "failed": "true" if failed else "false",
               "rate_hz": "", "plant.motor_lag_s": repr(0.03 + 0.01 * i),
               "plant.wheel_slip": f"0.0 0.0{i} 0.01 0.02",
               "plant.pose_delay_s": repr(0.005 * i), "plant.start_offset_deg": "0.5"}
        row.update({col: repr(0.01 * (i + 1) * (k + 1)) for k, col in enumerate(ERRORS)})
        out.append(row)
    return out


def test_histograms_and_scatters_carry_the_runs_units_and_titles() -> None:
    camp = load_campaign(SHORT)
    figs = plots.figures(rows(), camp, commit="abc1234")
    assert set(figs) == ({"hist-paper.png", "hist-improved.png"}
                         | {f"{e}-vs-knobs-{d}.png" for e in ERRORS for d in ("paper", "improved")})
    hist = figs["hist-paper.png"]
    assert suptitle(hist) == "short: paper design, 3 runs (1 failed), revision abc1234"
    axes = hist.get_axes()
    assert [ax.get_xlabel() for ax in axes] == [
        "max_pos_err_m [m]", "rms_pos_err_m [m]", "max_heading_err_deg [deg]",
        "max_speed_err_m_s [m/s]", "max_yaw_rate_err_rad_s [rad/s]"]
    ax = axes[0]
    # two stacked histograms: the runs that did not fail, then the failed ones on top
    heights = [sum(p.get_height() for p in c) for c in ax.containers]
    assert heights[0] == 2
    assert heights[1] - heights[0] == 1 or heights[1] == 1
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["not failed (2)",
                                                                    "failed (1)"]
    scatter = figs["max_pos_err_m-vs-knobs-paper.png"]
    # every drawn knob (start_offset_deg is a choice: drawn too), none fixed
    axes = scatter.get_axes()
    assert [ax.get_xlabel() for ax in axes] == [
        "plant.motor_lag_s [s]", "plant.wheel_slip (mean of 4 wheels) [1]",
        "plant.pose_delay_s [s]", "plant.start_offset_deg [deg]"]
    assert all(ax.get_ylabel() == "max_pos_err_m [m]" for ax in axes)
    ok, failed = axes[0].collections
    assert ok.get_offsets().tolist() == [[0.03, 0.01], [0.05, 0.03]]
    assert failed.get_offsets().tolist() == [[0.04, 0.02]]
    assert tuple(failed.get_facecolor()[0][:3]) != tuple(ok.get_facecolor()[0][:3])
    slip_ok, _ = axes[1].collections
    assert slip_ok.get_offsets().tolist()[0] == pytest.approx([0.0075, 0.01])
    assert "improved design, 2 runs (1 failed)" in suptitle(figs[
        "max_pos_err_m-vs-knobs-improved.png"])
    # without a commit given, the code's revision (git describe, or the package version)
    assert suptitle(plots.figures(rows(), camp)["hist-paper.png"]).endswith(
        f"revision {revision()}")


def test_a_fixed_knob_is_not_plotted_and_a_drawn_rate_is() -> None:
    camp = load_campaign(SHORT)
    fixed = dataclasses.replace(camp, knobs=tuple(
        dataclasses.replace(k, dist=dataclasses.replace(k.dist, kind="fixed"))
        if k.key == "motor_lag_s" else k for k in camp.knobs))
    many = rows()
    for i, r in enumerate(many):
        r["rate_hz"] = "50.0" if i % 2 else "100.0"
    assert plots.knob_columns(fixed, many) == ["plant.wheel_slip", "plant.pose_delay_s",
                                               "plant.start_offset_deg", "rate_hz"]
    assert plots.unit("rate_hz") == "Hz"
    assert plots.unit("plant.wheel_accel_limit_rad_s2") == "rad/s^2"   # the plant's own
    assert plots.unit("max_yaw_rate_err_rad_s") == "rad/s"


def test_campaign_plot_writes_the_figures(tmp_path: Path, cli: Any) -> None:
    camp = tmp_path / "c.toml"
    camp.write_text(SHORT.read_text(encoding="utf-8").replace("runs = 6", "runs = 3"))
    res = cli("campaign", str(camp), "--workers", "0", "--plot", str(tmp_path / "plots"))
    assert res.code == 0, res.err
    written = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert "hist-paper.png" in written or "hist-improved.png" in written
    assert any(name.startswith("max_pos_err_m-vs-knobs-") for name in written)
    assert f"wrote {len(written)} plots to {tmp_path / 'plots'}" in res.err


def test_plot_without_matplotlib_says_how_to_install(tmp_path: Path, cli: Any,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    camp = tmp_path / "c.toml"
    camp.write_text(SHORT.read_text(encoding="utf-8"))
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    res = cli("campaign", str(camp), "--workers", "0", "--plot", str(tmp_path / "p"))
    assert res.code == 2
    assert res.err.strip() == "error: plots need matplotlib: pip install 'omr-fw[plot]', --plot"
    assert not camp.with_suffix(".results.csv").exists()
