"""``omr-fw sim --plot``'s figures, read back from their axes (not their pixels).

A run of the rounded rectangle at 50 Hz on the default plant with a feedback loss injected:
the path figure must show the path's marks (each segment's control polygon, the start, the
end), the actual path with its headings, and markers where the fault was injected and where it
latched, at the true poses an observer of the run saw at those ticks. A geared run with mirrored
motors checks that wheels.png draws setpoint, feedback and truth in one unit at the wheel.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("matplotlib")   # the plot extra

from hil import plots
from hil.faults import parse_injection
from hil.plant_config import load_plant
from hil.sil import SilResult, run_sil
from omr_fw.bake import bake
from omr_fw.config import load_config
from omr_fw.revision import revision
from omr_fw.runtime.states import State
from tests.support.figures import by_gid, suptitle, xy

ROOT = Path(__file__).resolve().parents[2]
RR = ROOT / "examples" / "rounded-rectangle.toml"


class Watcher:
    """The true pose at every tick, and the first tick the firmware was in Fault."""

    def __init__(self) -> None:
        self.poses: dict[int, tuple[float, float]] = {}
        self.fault_tick: int | None = None

    def __call__(self, k: int, fw: Any, emu: Any) -> None:
        x, y, *_ = emu.pose_and_velocity()
        self.poses[k] = (x, y)
        if self.fault_tick is None and fw.status().state == State.FAULT:
            self.fault_tick = k


@pytest.fixture(scope="module")
def faulted() -> tuple[Any, Any, SilResult, Watcher]:
    cfg = load_config(str(RR), ["controller.rate_hz=50"])
    tables = bake(cfg)
    watch = Watcher()
    result = run_sil(cfg, load_plant("default"), tables, plant_name="default",
                     record_series=True, observer=watch,
                     inject=[parse_injection("feedback-loss:at=10,for=1")])
    return cfg, tables, result, watch


def test_the_path_figure_marks_where_the_fault_was_injected_and_latched(faulted) -> None:
    cfg, tables, result, watch = faulted
    series = result.series
    assert series is not None
    (entry,) = result.report["faults"]
    assert entry["fault"] == "feedback_timeout"
    fig = plots.path_figure(series, plots.run_context(cfg, tables, "default"))
    ax = fig.axes[0]
    period_s = 1.0 / 50.0
    (injected,) = by_gid(ax, "injection")
    k_inj = round(entry["injected_at_s"] / period_s)
    np.testing.assert_allclose(xy(injected)[0], watch.poses[k_inj], atol=1e-12)
    (label,) = by_gid(ax, "injection-label")
    assert label.get_text() == f"feedback-loss ({entry['injected_at_s']:.2f} s)"
    (latched,) = by_gid(ax, "fault")
    assert watch.fault_tick is not None
    assert watch.fault_tick * period_s == pytest.approx(result.report["fault_at_s"])
    np.testing.assert_allclose(xy(latched)[0], watch.poses[watch.fault_tick], atol=1e-12)
    (label,) = by_gid(ax, "fault-label")
    assert label.get_text() == f"feedback_timeout ({result.report['fault_at_s']:.2f} s)"
    # The robot had left the start: the marks are not at the origin by accident.
    assert np.hypot(*xy(latched)[0]) > 1.0


def test_the_path_figure_has_the_path_marks_and_both_headings(faulted) -> None:
    cfg, tables, result, _ = faulted
    series = result.series
    segments = tomllib.loads(RR.read_text())["trajectory"]["segments_m"]
    fig = plots.path_figure(series, plots.run_context(cfg, tables, "default"))
    ax = fig.axes[0]
    polygons = by_gid(ax, "control-polygon")
    assert [xy(p).tolist() for p in polygons] == [[list(map(float, pt)) for pt in seg]
                                                  for seg in segments]
    (start,) = by_gid(ax, "start")
    np.testing.assert_allclose(xy(start)[0], segments[0][0], atol=1e-6)
    (end,) = by_gid(ax, "end")
    np.testing.assert_allclose(xy(end)[0], segments[-1][-1], atol=1e-9)
    assert len(by_gid(ax, "join")) == len(segments) - 1
    (actual,) = by_gid(ax, "actual")
    np.testing.assert_allclose(xy(actual), np.column_stack([series.x_m, series.y_m]))
    (ref_arrows,) = by_gid(ax, "heading")
    (act_arrows,) = by_gid(ax, "heading-actual")
    assert len(ref_arrows.X) == 24
    # The run stopped at the fault: arrows along the part it drove, each on an actual pose
    # and pointing along its heading.
    assert 0 < len(act_arrows.X) < 24
    poses = np.column_stack([series.x_m, series.y_m, series.phi_rad])
    for x, y, u, v in zip(act_arrows.X, act_arrows.Y, act_arrows.U, act_arrows.V, strict=True):
        k = int(np.argmin(np.hypot(poses[:, 0] - x, poses[:, 1] - y)))
        assert np.hypot(poses[k, 0] - x, poses[k, 1] - y) < 1e-9
        assert np.arctan2(v, u) == pytest.approx(
            np.arctan2(np.sin(poses[k, 2]), np.cos(poses[k, 2])), abs=1e-6)


def test_every_figure_is_titled_with_design_plant_rate_and_revision(faulted,
                                                                    tmp_path: Path) -> None:
    cfg, tables, result, _ = faulted
    ctx = plots.run_context(cfg, tables, "default")
    expected = f"improved design, plant default, 50 Hz, {revision()}"
    assert ctx.title == expected
    for name, draw in plots.FIGURES.items():
        assert suptitle(draw(result.series, ctx)) == expected, name
    written = plots.write_plots(result.series, tmp_path, ctx)
    assert sorted(p.name for p in written) == sorted(plots.FIGURES)
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in written)


def test_sim_plot_titles_its_figures_from_the_command_line(cli, tmp_path: Path,
                                                           monkeypatch) -> None:
    seen: list[tuple[Any, Any]] = []
    real = plots.write_plots

    def keep(series, directory, ctx):
        seen.append((series, ctx))
        return real(series, directory, ctx)

    monkeypatch.setattr(plots, "write_plots", keep)
    res = cli("sim", "--plant", "ideal", "--rate", "10", "--design", "paper", "--plot",
              str(tmp_path))
    assert res.code == 0, res.err
    ((series, ctx),) = seen
    assert ctx.title == f"paper design, plant ideal, 10 Hz, {revision()}"
    # A finished mission: the robot's heading arrows stand at the rows the reference's do.
    ax = plots.path_figure(series, ctx).axes[0]
    (ref_arrows,) = by_gid(ax, "heading")
    (act_arrows,) = by_gid(ax, "heading-actual")
    assert len(series.t_s) == len(ctx.reference)
    assert len(ref_arrows.X) == len(act_arrows.X) == 24
    x_m, y_m = np.asarray(series.x_m), np.asarray(series.y_m)
    for i in range(24):
        # The row of the i-th actual arrow (the pose it stands on; the path may be closed, so
        # the rows are found from the actual poses, which never repeat exactly) ...
        (rows,) = np.nonzero(np.hypot(x_m - act_arrows.X[i], y_m - act_arrows.Y[i]) < 1e-9)
        assert len(rows) >= 1
        # ... is the row the i-th reference arrow stands on.
        assert any(np.hypot(*(ctx.reference[k, :2] - (ref_arrows.X[i], ref_arrows.Y[i])))
                   < 1e-9 for k in rows), i


def test_wheels_are_in_rad_s_at_the_wheel_whatever_the_gear() -> None:
    gears, directions = (19.2, 1.0, 51.0, 100.0), (1, -1, 1, -1)
    sets = [f"wheels.w{n}.{key}={value}" for n, g, d in zip((1, 2, 3, 4), gears, directions,
                                                             strict=True)
            for key, value in (("gear_ratio", g), ("direction", d))]
    cfg = load_config(None, [*sets, "controller.rate_hz=50"])
    result = run_sil(cfg, load_plant("default"), bake(cfg), record_series=True,
                     stop_after_s=6.0)
    series = result.series
    assert series is not None
    assert len(series.t_s) > 100
    fig = plots.wheels_figure(series, plots.run_context(cfg, bake(cfg), "default"))
    cmd = np.asarray(series.wheel_cmd_rad_s)
    for i, ax in enumerate(fig.axes):
        assert ax.get_ylabel() == "wheel speed ω [rad/s, at the wheel]"
        (setpoint,) = by_gid(ax, "setpoint")
        (feedback,) = by_gid(ax, "feedback")
        (actual,) = by_gid(ax, "actual")
        np.testing.assert_allclose(setpoint.get_ydata(), cmd[:, i])
        np.testing.assert_allclose(setpoint.get_xdata(), series.t_s)
        # Same unit: the traces follow each other (a shaft speed would be gear times larger,
        # a mirrored motor's of the other sign).
        fb, act = np.asarray(feedback.get_ydata()), np.asarray(actual.get_ydata())
        assert np.max(np.abs(cmd[:, i])) > 5.0
        assert np.mean(np.abs(act - cmd[:, i])) < 1.0, i
        assert np.mean(np.abs(fb - act)) < 0.2, i
