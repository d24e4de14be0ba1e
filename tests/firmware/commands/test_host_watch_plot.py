"""``omr-fw host watch --plot``: the pose track drawn from FwPose frames on a virtual bus.

Frames are built with cantools (``fw_frame`` of test_host.py); the figure is drawn with the Agg
backend into a file, and the tests check the data model (the track's points, the reference) and
the artists drawn from it, not pixels. The redraw schedule is checked on a simulated clock.
"""

from __future__ import annotations

import _thread
import itertools
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from omr_fw.commands import _host_watch_plot as watch_plot
from omr_fw.commands._host_watch_plot import RedrawClock, WatchTrack
from omr_fw.revision import revision
from tests.firmware.commands.test_host import fw_frame, send_when_watched
from tests.support.figures import suptitle

ROOT = Path(__file__).resolve().parents[3]
RR = ROOT / "examples" / "rounded-rectangle.toml"
Cli = Callable[..., Any]
PNG = b"\x89PNG\r\n\x1a\n"
#: Poses on the DBC's grid (1 mm, 0.1 mrad), so they decode to the values sent.
POSES = [(0.001 * k, 0.002 * k - 0.5, 0.0001 * (300 * k - 1500)) for k in range(12)]


@pytest.fixture(autouse=True)
def no_outside_config(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """No CAN_* variables, ~/.canrc or $OMR_FW_CONFIG of the machine's."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG", "OMR_FW_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setattr(can, "rc", {})


@pytest.fixture
def channel(request: pytest.FixtureRequest) -> str:
    return f"omr-watch-plot-{request.node.name}"


@pytest.fixture
def plots(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """Every WatchPlot the command makes (the tests read its track and drawing)."""
    pytest.importorskip("matplotlib")
    made: list[Any] = []

    class Kept(watch_plot.WatchPlot):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(watch_plot, "WatchPlot", Kept)
    return made


def mission_frames() -> list[can.Message]:
    bad = fw_frame("FwPose", 5, Fw_PoseX=9.0, Fw_PoseY=9.0, Fw_PosePhi=0.0)
    bad.data[3] ^= 0xFF                                         # CRC fails: not on the track
    frames = [fw_frame("FwStatus", 0, Fw_State=2, Fw_FaultCode=0, Fw_StartRefusal=0,
                       Fw_DbcVersion=3, Fw_Tick=10),
              fw_frame("FwTelemetry", 0, Fw_PosErr=0.01, Fw_HeadingErr=0.1, Fw_Progress=50.0,
                       Fw_Overruns=0)]
    for k, (x, y, phi) in enumerate(POSES):
        frames.append(fw_frame("FwPose", k % 16, Fw_PoseX=x, Fw_PoseY=y, Fw_PosePhi=phi))
        if k == 4:
            frames.append(bad)
    frames.append(fw_frame("FwVelocity", 0, Fw_Vx=0.1, Fw_Vy=0.0, Fw_Omega=0.0))
    return frames


def test_the_file_holds_the_track_of_the_poses_and_the_configured_reference(
        cli: Cli, channel: str, tmp_path: Path, plots: list[Any]) -> None:
    from omr_fw.bake import bake
    from omr_fw.config import load_config

    frames = mission_frames()
    out = tmp_path / "watch.png"
    thread = send_when_watched(channel, frames)
    res = cli("host", "watch", "-i", "virtual", "-c", channel, "--count", str(len(frames)),
              "--timeout", "10", "--config", str(RR), "--plot", str(out))
    thread.join(5)
    assert res.code == 0, res.err
    assert out.read_bytes()[:8] == PNG
    assert not list(tmp_path.glob(".*.tmp"))                    # replaced whole, no leftovers
    (plot,) = plots
    track = plot.track
    np.testing.assert_allclose(np.array(track.poses), np.array(POSES), atol=1e-9)
    tables = bake(load_config(str(RR), []))
    ref = np.column_stack([tables.column("x_m"), tables.column("y_m")])
    np.testing.assert_allclose(np.array(track.reference_xy), ref)
    assert track.reference_source == "rounded-rectangle.toml"
    assert track.progress_pct == 50.0
    np.testing.assert_allclose(track.reference_point(), ref[round(0.5 * (len(ref) - 1))])
    assert (track.state, track.fault) == ("Running", "None")
    # The drawing shows that data: the track line, the heading at the last pose, the marker.
    drawing = plot._drawing
    np.testing.assert_allclose(drawing.track_line.get_xdata(), [p[0] for p in POSES])
    np.testing.assert_allclose(drawing.track_line.get_ydata(), [p[1] for p in POSES])
    arrow = drawing.heading
    x, y, phi = POSES[-1]
    assert (float(arrow.X[0]), float(arrow.Y[0])) == pytest.approx((x, y))
    assert math.atan2(arrow.V[0], arrow.U[0]) == pytest.approx(phi, abs=1e-6)
    np.testing.assert_allclose(drawing.ref_point.get_xdata(), [track.reference_point()[0]])
    assert drawing.ax.get_title().startswith("state Running, fault None, progress 50.0 %")
    assert plot.redraws >= 2                                    # the first and the last
    assert suptitle(drawing.fig) == ("omr-fw host watch: pose track (FwPose), "
                                     "rounded-rectangle.toml: improved design, 100 Hz, "
                                     f"{revision()}")


def test_without_a_configuration_file_no_reference_is_drawn(
        cli: Cli, channel: str, tmp_path: Path, plots: list[Any]) -> None:
    frames = mission_frames()
    thread = send_when_watched(channel, frames)
    res = cli("host", "watch", "-i", "virtual", "-c", channel, "--count", str(len(frames)),
              "--timeout", "10", "--plot", str(tmp_path / "w.png"))
    thread.join(5)
    assert res.code == 0, res.err
    (plot,) = plots
    assert plot.track.reference_xy is None
    assert plot.track.reference_point() is None
    assert len(plot.track.poses) == len(POSES)


def test_ctrl_c_writes_the_last_figure_and_exits_130(cli: Cli, channel: str, tmp_path: Path,
                                                     plots: list[Any]) -> None:
    frames = mission_frames()

    def interrupt_when_seen() -> None:
        # Ctrl-C only while the watch runs with every pose seen; never later, into other tests
        # (a watch that never gets there ends by its --timeout and fails the test).
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            if plots and len(plots[0].track.poses) == len(POSES):
                _thread.interrupt_main()
                return
            time.sleep(0.01)

    sender = send_when_watched(channel, frames)
    stopper = threading.Thread(target=interrupt_when_seen, daemon=True)
    stopper.start()
    res = cli("host", "watch", "-i", "virtual", "-c", channel, "--timeout", "20", "--plot",
              str(tmp_path / "w.png"), "--plot-every", "3600")
    sender.join(5)
    stopper.join(5)
    assert res.code == 130
    (plot,) = plots
    # --plot-every 3600: only the first redraw and the one at the exit, which drew every pose.
    assert plot.redraws == 2
    assert len(plot._drawing.track_line.get_xdata()) == len(POSES)
    assert (tmp_path / "w.png").read_bytes()[:8] == PNG


def test_sigint_ends_a_watching_process_without_a_traceback(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "w.png"
    env = {**os.environ, "HOME": str(tmp_path), "MPLBACKEND": "Agg"}
    env.pop("OMR_FW_CONFIG", None)
    proc = subprocess.Popen(
        [sys.executable, "-c", "import sys; from omr_fw.cli import main; sys.exit(main())",
         "host", "watch", "-i", "virtual", "-c", "omr-watch-sigint", "--plot", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 60.0
        while not out.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert out.exists(), proc.stderr.read() if proc.stderr else ""
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert err == ""
    assert out.read_bytes()[:8] == PNG


def test_redraws_come_at_most_five_times_a_second_on_a_simulated_clock() -> None:
    schedule = RedrawClock(0.2)
    # Frames every millisecond for 10 simulated seconds: one redraw per 0.2 s, the first at 0.
    due = [k for k in range(10_001) if schedule.due(k * 0.001)]
    assert len(due) == 51
    assert all(b - a == 200 for a, b in itertools.pairwise(due))
    idle = RedrawClock(1.0)
    assert [idle.due(t) for t in (0.0, 0.5, 0.99, 1.0, 1.5, 5.0)] == [
        True, False, False, True, False, True]


def test_a_slow_redraw_holds_the_next_ones_off_so_drawing_takes_a_quarter_at_most() -> None:
    schedule = RedrawClock(0.2)
    assert schedule.due(0.0)
    schedule.drew(0.3)                          # a slow machine: 0.3 s a redraw
    assert not schedule.due(1.1)
    assert schedule.due(1.2)                    # 0.3 s / 0.25
    schedule.drew(0.01)                         # fast again: back to --plot-every
    assert not schedule.due(1.3)
    assert schedule.due(1.4)


def test_the_plot_tells_the_schedule_how_long_it_drew(monkeypatch: pytest.MonkeyPatch,
                                                      tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    now = [0.0]
    plot = watch_plot.WatchPlot(WatchTrack(), tmp_path / "w.png", 0.2, lambda: now[0])
    real = plot.redraw

    def slow() -> bool:
        now[0] += 0.5                           # the simulated clock runs while it draws
        return real()

    monkeypatch.setattr(plot, "redraw", slow)
    starts: list[float] = []
    while now[0] < 10.0:
        if plot.redraws != len(starts):
            starts.append(now[0])
        plot.redraw_if_due()
        now[0] += 0.001
    # Each redraw took 0.5 s: they start 2 s apart, a quarter of the time drawing.
    gaps = np.diff(starts)
    assert len(starts) == 5
    np.testing.assert_allclose(gaps, 2.0, atol=0.002)


@pytest.mark.filterwarnings("ignore:FigureCanvasAgg is non-interactive")
def test_closing_the_window_ends_the_watch() -> None:
    # The window form's bookkeeping through pyplot, on Agg (no display here): a window the
    # user closed makes the next redraw say so, and the watch loop ends on it.
    plt = pytest.importorskip("matplotlib.pyplot")
    plot = watch_plot.WatchPlot(WatchTrack(), None, 0.2, lambda: 0.0)
    plot.track.add_pose(1.0, 2.0, 0.5)
    assert plot.redraw() is True
    assert plt.fignum_exists(plot._drawing.fig.number)
    plt.close(plot._drawing.fig)
    assert plot.redraw() is False
    plot.close()


def test_the_track_keeps_the_last_hour_of_poses() -> None:
    track = WatchTrack()
    for k in range(watch_plot.MAX_TRACK_POSES + 10):
        track.add_pose(float(k), 0.0, 0.0)
    assert len(track.poses) == watch_plot.MAX_TRACK_POSES
    assert track.poses[0][0] == 10.0


def test_a_long_track_is_drawn_thinned_to_its_latest_pose() -> None:
    poses = [(float(k), 0.0, 0.0) for k in range(watch_plot.MAX_TRACK_POSES)]
    drawn = watch_plot._thinned(poses, watch_plot.MAX_DRAWN_POSES)
    assert len(drawn) <= watch_plot.MAX_DRAWN_POSES
    assert (drawn[0], drawn[-1]) == (poses[0], poses[-1])
    assert watch_plot._thinned(poses[:10], 4) == [poses[0], poses[3], poses[6], poses[9]]
    assert watch_plot._thinned(poses[:11], 4) == [poses[0], poses[4], poses[8], poses[10]]
    assert watch_plot._thinned(poses[:3], 4) == poses[:3]


def test_the_reference_point_follows_progress_to_the_last_row() -> None:
    track = WatchTrack(reference_xy=[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)])
    assert track.reference_point() is None                      # no FwTelemetry yet
    for pct, x in ((0.0, 0.0), (49.0, 1.0), (100.0, 2.0), (120.0, 2.0), (-5.0, 0.0)):
        track.progress_pct = pct
        assert track.reference_point() == (x, 0.0)


def test_without_matplotlib_it_says_which_extra(cli: Cli, channel: str, tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    res = cli("host", "watch", "-i", "virtual", "-c", channel, "--plot", str(tmp_path / "x.png"))
    assert res.code == 2
    assert res.err.strip() == "error: plots need matplotlib: pip install 'omr-fw[plot]', --plot"


@pytest.mark.parametrize("case", [
    (("--plot", "w.png", "--plot-every", "0.1"),
     "error: must be 0.2 to 3600 seconds (at most 5 redraws a second), got 0.1, --plot-every"),
    (("--plot", "w.png", "--plot-every", "nan"),
     "error: must be 0.2 to 3600 seconds (at most 5 redraws a second), got nan, --plot-every"),
    (("--plot-every", "1",), "error: only with --plot, --plot-every"),
    (("--plot", "missing/w.png"),
     "error: cannot write the plot (No such file or directory), missing/w.png"),
])
def test_bad_plot_flags_are_one_error_line(cli: Cli, channel: str, tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch,
                                           case: tuple[tuple[str, ...], str]) -> None:
    pytest.importorskip("matplotlib")
    args, message = case
    monkeypatch.chdir(tmp_path)
    res = cli("host", "watch", "-i", "virtual", "-c", channel, *args)
    assert res.code == 2
    assert res.err.strip() == message
    assert not list(tmp_path.glob(".*.tmp"))


def test_a_window_without_a_display_names_the_file_form(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    env = {**os.environ, "HOME": str(tmp_path), "MPLBACKEND": "Agg"}
    done = subprocess.run(
        [sys.executable, "-c", "import sys; from omr_fw.cli import main; sys.exit(main())",
         "host", "watch", "-i", "virtual", "-c", "omr-watch-window", "--plot"],
        capture_output=True, text=True, env=env, timeout=60, check=False)
    assert done.returncode == 2
    assert done.stderr.strip() == ("error: no display for a window (matplotlib backend agg): "
                                   "give --plot FILE.png to write the figure to a file "
                                   "instead, --plot")
