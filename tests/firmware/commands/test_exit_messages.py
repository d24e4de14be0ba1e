"""Messages that say what happened and what to do: autostart, the bake's refusal, no SocketCAN."""

from __future__ import annotations

import errno
import itertools
import threading
import time
from pathlib import Path
from typing import Any

import can
import pytest

from tests.support.fake_nodes import FakeRobot

_channels = itertools.count()
WAITING_FOR_ALL = ("autostart: waiting for a fresh pose (PoseA/PoseB; none accepted yet) and "
                   "wheel feedback (WheelFb1, WheelFb2, WheelFb3, WheelFb4; none accepted yet)")


@pytest.fixture(scope="module")
def tables_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from omr_fw.cli import main
    path = tmp_path_factory.mktemp("tables") / "t.omrt"
    assert main(["bake-tables", "-o", str(path)]) == 0
    return path


def run_args(tables: Path, channel: str, tmp_path: Path, duration_s: float) -> list[str]:
    return ["run", "-i", "virtual", "-c", channel, "--tables", str(tables), "--autostart",
            "--duration", str(duration_s), "--blackbox", str(tmp_path / "bb.csv"),
            "--set", "timeouts.pose_timeout_s=1.0", "--set", "timeouts.feedback_timeout_s=1.0",
            "--set", 'unsafe.allow=["monitor.slip_tolerance_m_s"]',
            "--set", "monitor.slip_tolerance_m_s=100"]


def test_autostart_says_what_it_waits_for_and_why_it_never_started(
        cli: Any, tables_path: Path, tmp_path: Path) -> None:
    res = cli(*run_args(tables_path, f"omr-wait-{next(_channels)}", tmp_path, 0.3))
    assert res.code == 0, res.err
    lines = res.err.strip().splitlines()
    assert lines.count(WAITING_FOR_ALL) == 1              # once, not every tick
    assert lines[-1] == "autostart: never started: still waiting for " + \
        WAITING_FOR_ALL.removeprefix("autostart: waiting for ")


def test_autostart_says_when_what_it_waits_for_changes(cli: Any, tables_path: Path,
                                                       tmp_path: Path) -> None:
    """The robot comes up 0.5 s after the firmware: the wait ends, the mission starts."""
    channel = f"omr-wait-{next(_channels)}"
    robots: list[FakeRobot] = []
    timer = threading.Timer(0.5, lambda: robots.append(FakeRobot(channel).start()))
    timer.start()
    try:
        res = cli(*run_args(tables_path, channel, tmp_path, 2.5))
    finally:
        timer.cancel()
        for robot in robots:
            robot.stop()
    assert res.code == 0, res.err
    lines = res.err.strip().splitlines()
    assert lines.count(WAITING_FOR_ALL) == 1
    assert not any("never started" in line for line in lines)
    # it started (the fake robot's pose stands still: later states vary, IDLE is not one)
    stop_line = next(line for line in lines if line.startswith("stopped at tick"))
    assert "state IDLE" not in stop_line, res.err


def test_autostart_names_a_refused_start(cli: Any, tables_path: Path, tmp_path: Path) -> None:
    channel = f"omr-wait-{next(_channels)}"
    robot = FakeRobot(channel, pose=(5.0, 5.0, 0.0)).start()
    try:
        time.sleep(0.1)
        res = cli(*run_args(tables_path, channel, tmp_path, 0.6))
    finally:
        robot.stop()
    assert res.code == 0, res.err
    assert res.err.strip().splitlines()[-1] == \
        "autostart: never started: the Start was refused (FAR_FROM_START)"


@pytest.mark.parametrize("points", ["[[0, 0], [3, 0]]", "[[0, 0], [1, 1], [2, -1], [3, 0]]"])
def test_the_bake_refusal_names_the_improved_design_first(cli: Any, tmp_path: Path,
                                                          points: str) -> None:
    cfg = tmp_path / "path.toml"
    cfg.write_text(f"[trajectory]\ncontrol_points_m = {points}\n")
    res = cli("bake-tables", "--config", str(cfg), "-o", str(tmp_path / "t.omrt"))
    assert res.code == 3
    ways = res.err.split("ways out: ", 1)[1]
    assert ways.startswith("first the improved design")
    assert ways.index("--design improved") < ways.index("ζ >= 1")
    # and the way out works
    res = cli("bake-tables", "--config", str(cfg), "--design", "improved", "-o",
              str(tmp_path / "t.omrt"))
    assert res.code == 0, res.err


def no_af_can(*_args: Any, **_kwargs: Any) -> can.BusABC:
    raise OSError(errno.EAFNOSUPPORT, "Address family not supported by protocol")


def assert_suggests_what_works(err: str) -> None:
    assert "-i slcan" in err
    assert "udp_multicast" in err
    assert "unshare -n" in err
    assert "omr-fw sim" in err
    assert "-i virtual" not in err          # one process only: a firmware on it sits idle


def test_run_without_socketcan_suggests_what_works(cli: Any, tables_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(can, "Bus", no_af_can)
    res = cli("run", "-i", "socketcan", "-c", "can0", "--tables", str(tables_path))
    assert res.code == 5
    assert_suggests_what_works(res.err)


def test_omr_hil_without_socketcan_suggests_what_works(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import hil.cli
    import hil.commands.emulate

    monkeypatch.setattr(hil.commands.emulate, "probe_can_socket",
                        lambda _channel: OSError(errno.EAFNOSUPPORT, "no AF_CAN"))
    assert hil.cli.main(["emulate", "-i", "socketcan", "-c", "can0", "--duration", "0.1"]) == 5
    assert_suggests_what_works(capsys.readouterr().err)


@pytest.mark.parametrize("argv", [
    ["config", "check", "robot\x1e.toml"],        # a line separator in a file name
    ["config", "check", "a\nb.toml"],
    ["bake-tables", "--set", "controller.rate_hz=\x1b[2J"],   # an escape sequence
    ["run", "--bogus=\u2028"],
])
def test_what_the_user_typed_is_quoted_on_one_error_line(cli: Any, argv: list[str]) -> None:
    res = cli(*argv)
    assert res.code != 0
    lines = res.err.splitlines()      # str.splitlines splits at \x1e, \u2028 and the like too
    assert lines[-1].startswith("error: "), res.err
    assert lines[-1].isprintable(), lines[-1]
