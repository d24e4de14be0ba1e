"""The figure of ``omr-fw path show --plot``, read back from its axes (not its pixels).

The expected marks come from the example's own text (its segments' control points and ends) and
from the figure eight's symmetry (both inflections at the crossing), not from the drawing code.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("matplotlib")   # the plot extra

from matplotlib.figure import Figure

from omr_fw.bake import bake, configured_path
from omr_fw.config import load_config
from omr_fw.path_plot import path_figure
from omr_fw.revision import revision
from omr_fw.trajectory.arclength import ArcLength
from omr_fw.trajectory.survey import inflections
from tests.support.figures import by_gid, suptitle, xy

ROOT = Path(__file__).resolve().parents[2]
RR = ROOT / "examples" / "rounded-rectangle.toml"
EIGHT = ROOT / "examples" / "figure-eight.toml"


def figure_of(config: Path, *sets: str, baked: bool = True) -> tuple[Figure, Any]:
    cfg = load_config(str(config), list(sets))
    path = configured_path(cfg)
    arc = ArcLength(path.curve)
    tables = bake(cfg) if baked else None
    fig = path_figure(path, arc, inflections(path.curve, arc), tables,
                      title=f"{cfg.controller.design} design, test title")
    return fig, tables


def test_every_segments_control_polygon_joins_start_end_and_headings() -> None:
    segments = tomllib.loads(RR.read_text())["trajectory"]["segments_m"]
    fig, tables = figure_of(RR)
    ax = fig.axes[0]
    polygons = by_gid(ax, "control-polygon")
    assert len(polygons) == len(segments) == 8
    for line, seg in zip(polygons, segments, strict=True):
        np.testing.assert_allclose(xy(line), np.array(seg, float), atol=1e-12)
        assert line.get_marker() == "o"
    joins = np.array([xy(j)[0] for j in by_gid(ax, "join")])
    np.testing.assert_allclose(joins, [seg[-1] for seg in segments[:-1]], atol=1e-9)
    (start,) = by_gid(ax, "start")
    np.testing.assert_allclose(xy(start)[0], [tables.column("x_m")[0],
                                              tables.column("y_m")[0]])
    np.testing.assert_allclose(xy(start)[0], segments[0][0], atol=1e-6)
    (end,) = by_gid(ax, "end")
    np.testing.assert_allclose(xy(end)[0], segments[-1][-1], atol=1e-9)
    (arrows,) = by_gid(ax, "heading")
    assert len(arrows.X) == 24
    # Each arrow stands on a row of the tables and points along that row's heading.
    rows = np.column_stack([tables.column(n) for n in ("x_m", "y_m", "phi_rad")])
    for x, y, u, v in zip(arrows.X, arrows.Y, arrows.U, arrows.V, strict=True):
        k = int(np.argmin(np.hypot(rows[:, 0] - x, rows[:, 1] - y)))
        assert np.hypot(rows[k, 0] - x, rows[k, 1] - y) < 1e-9
        assert np.arctan2(v, u) == pytest.approx(np.arctan2(np.sin(rows[k, 2]),
                                                            np.cos(rows[k, 2])), abs=1e-6)
    assert "test title" in suptitle(fig)


def test_inflections_of_the_figure_eight_are_at_its_crossing() -> None:
    fig, _ = figure_of(EIGHT)
    (bends,) = by_gid(fig.axes[0], "inflection")
    points = xy(bends)
    assert len(points) == 2
    np.testing.assert_allclose(points, np.zeros((2, 2)), atol=1e-3)


def test_a_refused_path_still_shows_its_marks_without_headings() -> None:
    segments = tomllib.loads(RR.read_text())["trajectory"]["segments_m"]
    fig, _ = figure_of(RR, 'controller.design="paper"', baked=False)
    ax = fig.axes[0]
    assert len(by_gid(ax, "control-polygon")) == 8
    assert by_gid(ax, "heading") == []
    (start,) = by_gid(ax, "start")
    np.testing.assert_allclose(xy(start)[0], segments[0][0], atol=1e-12)


def test_the_command_titles_the_figure_with_design_rate_and_revision(
        cli, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from omr_fw import path_plot

    drawn: list[Figure] = []
    real = path_plot.path_figure

    def keep(*args, **kwargs):
        fig = real(*args, **kwargs)
        drawn.append(fig)
        return fig

    monkeypatch.setattr(path_plot, "path_figure", keep)
    res = cli("path", "show", "--config", str(RR), "--set", "controller.rate_hz=50",
              "--plot", str(tmp_path / "rr.png"))
    assert res.code == 0, res.err
    (fig,) = drawn
    assert suptitle(fig) == f"improved design, no plant (path only), 50 Hz, {revision()}"
    assert (tmp_path / "rr.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
