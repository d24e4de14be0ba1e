"""Traffic logs (``--log``) carry each frame's own time, its direction and the bus channel.

Read back with python-can's LogReader, decoded by ``cantools decode`` and parsed by
``cantools plot`` (its own timestamp parser, non-interactive backend): the setpoint frames of a
simulated run are exactly one loop period apart on simulated time from 0, sent frames are Tx
(``is_rx = False``), received ones Rx, and the channel is the bus's, not a writer's default.
"""

from __future__ import annotations

import io
import itertools
import re
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import can
import pytest

from hil.plant_config import load_plant
from hil.sil import Rig, run_sil
from omr_fw.bake import bake
from omr_fw.config import Config
from omr_fw.protocol.dbc import default_dbc_path, load_dbc

_channels = itertools.count()
RUN_S = 2.0


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, float]:
    """A simulated run's log (candump -L format), its channel and period."""
    path = tmp_path_factory.mktemp("log") / "sim.log"
    cfg = Config()
    channels: list[str] = []
    real_init = Rig.__init__

    def init(self: Rig, *args: Any, **kwargs: Any) -> None:
        real_init(self, *args, **kwargs)
        channels.append(self.channel)

    logger = can.Logger(str(path))
    mp = pytest.MonkeyPatch()
    mp.setattr(Rig, "__init__", init)
    try:
        run_sil(cfg, load_plant("default", []), bake(cfg), logger=logger, stop_after_s=RUN_S)
    finally:
        mp.undo()
        logger.stop()
    return path, channels[0], cfg.period_s


def frames_named(messages: list[can.Message], name: str) -> list[can.Message]:
    fid = load_dbc().get_message_by_name(name).frame_id
    return [m for m in messages if m.arbitration_id == fid]


def test_sim_log_read_back_with_python_can(sim_log: tuple[Path, str, float]) -> None:
    path, channel, period_s = sim_log
    messages = list(can.LogReader(str(path)))
    cmd = frames_named(messages, "MotorCmdA")
    assert len(cmd) == round(RUN_S / period_s) + 1        # one per tick, ticks 0..200
    assert all(not m.is_rx for m in cmd)
    assert [round(m.timestamp / period_s, 6) for m in cmd] == list(range(len(cmd)))
    gaps = {round(b.timestamp - a.timestamp, 9) for a, b in itertools.pairwise(cmd)}
    assert gaps == {period_s}
    fb = frames_named(messages, "WheelFb1")
    assert fb
    assert all(m.is_rx for m in fb)
    # received at the firmware's tick: on the simulated time base too
    assert all(abs(m.timestamp / period_s - round(m.timestamp / period_s)) < 1e-6 for m in fb)
    assert fb[-1].timestamp <= RUN_S + 1e-9
    assert {m.channel for m in messages} == {channel}


def test_cantools_decode_and_plot_see_the_timeline(sim_log: tuple[Path, str, float],
                                                   tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    import subprocess

    import cantools
    from cantools.subparsers import plot

    path, _, period_s = sim_log
    text = path.read_text()
    if int(cantools.__version__.split(".")[0]) < 40:
        # cantools 39 (the lowest supported) reads neither the direction python-can writes
        # after the data nor a channel name with '-' or '/' in it; newer versions read both,
        # and for them the log goes in as it is.
        text = re.sub(r" [RT]$", "", text, flags=re.M)
        text = re.sub(r"^(\(\S+\)) \S+ ", r"\1 can0 ", text, flags=re.M)
    out = subprocess.run([sys.executable, "-m", "cantools", "decode", str(default_dbc_path())],
                         input=text, capture_output=True, text=True, check=True).stdout
    assert "(0.010000)" in out
    assert "MotorCmdA(" in out
    assert "W1_SpeedCmd" in out
    seen: list[tuple[Any, int]] = []
    real_add: Any = plot.Plotter.add_msg

    def add_msg(self: Any, timestamp: Any, frame_id: int, data: bytes) -> None:
        seen.append((timestamp, frame_id))
        real_add(self, timestamp, frame_id, data)

    pytest.importorskip("matplotlib", reason="cantools plot needs matplotlib (the plot extra)")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setattr(plot.Plotter, "add_msg", add_msg)
    png = tmp_path / "w1.png"
    monkeypatch.setattr(sys, "argv", ["cantools", "plot", "-o", str(png),
                                      str(default_dbc_path()), "MotorCmdA.W1_SpeedCmd"])
    monkeypatch.setattr(sys, "stdin", io.StringIO(path.read_text()))
    main: Any = cantools._main
    main()
    assert png.stat().st_size > 0
    fid = load_dbc().get_message_by_name("MotorCmdA").frame_id
    xs = [t for t, f in seen if f == fid]
    assert xs[0] == 0.0
    assert {round(b - a, 9) for a, b in itertools.pairwise(xs)} == {period_s}


def test_run_log_has_send_times_direction_and_channel(cli: Any, tmp_path: Path) -> None:
    from omr_fw.cli import main

    tables = tmp_path / "t.omrt"
    assert main(["bake-tables", "-o", str(tables)]) == 0
    log = tmp_path / "run.log"
    channel = f"omr-log-test-{next(_channels)}"
    t0 = time.time()
    res = cli("run", "-i", "virtual", "-c", channel, "--tables", str(tables), "--duration",
              "0.5", "--log", str(log), "--blackbox", str(tmp_path / "bb.csv"))
    t1 = time.time()
    assert res.code == 0, res.err
    cmd = frames_named(list(can.LogReader(str(log))), "MotorCmdA")
    assert len(cmd) >= 10
    assert all(not m.is_rx and m.channel == channel for m in cmd)
    stamps = [m.timestamp for m in cmd]
    assert all(t0 <= t <= t1 for t in stamps)
    assert all(b > a for a, b in itertools.pairwise(stamps))     # each its own send time
    # the loop's period, seen through the log (median: robust to a stalled tick or two)
    assert statistics.median(b - a for a, b in itertools.pairwise(stamps)) == \
        pytest.approx(0.01, rel=0.5)
