"""``omr-fw motors`` on the command line: refusals, flag checks, exit codes, the signal stop."""

from __future__ import annotations

import itertools
import os
import signal
import threading
from collections.abc import Callable

import can
import pytest

from omr_fw.protocol.dbc import load_dbc
from tests.conftest import CliResult

_channels = itertools.count()


@pytest.mark.parametrize("argv", [["test", "--wheel", "1"], ["identify"],
                                  ["identify", "--wheel", "3"]])
def test_moving_commands_refuse_without_the_blocks_confirmation(
        cli: Callable[..., CliResult], argv: list[str]) -> None:
    res = cli("motors", *argv, "-i", "virtual", "-c", "omr-motors-cli-refuse")
    assert res.code == 2
    assert res.err.startswith("error: refusing to ")
    assert "on blocks" in res.err
    assert "--i-am-on-blocks" in res.err
    assert res.err.count("\n") == 1


def test_speed_above_the_configured_limit_is_refused(cli: Callable[..., CliResult]) -> None:
    res = cli("motors", "test", "--wheel", "1", "--i-am-on-blocks", "--speed", "31")
    assert res.code == 2
    assert res.err == ("error: 31 rad/s is above limits.wheel_speed_limit_rad_s = 30, "
                       "--speed\n")


@pytest.mark.parametrize(("argv", "where"), [
    (["identify", "--wheel", "5", "--i-am-on-blocks"], "--wheel"),
    (["test", "--wheel", "1", "--i-am-on-blocks", "--speed", "fast"], "--speed"),
    (["test", "--wheel", "1", "--i-am-on-blocks", "--for", "0"], "--for"),
    (["scan", "--for", "nan"], "--for"),
])
def test_bad_flags_are_one_error_line(cli: Callable[..., CliResult], argv: list[str],
                                      where: str) -> None:
    res = cli("motors", *argv)
    assert res.code == 2
    assert res.err.startswith("error: ")
    assert res.err.rstrip().endswith(where)


def test_scan_of_an_empty_bus_names_the_missing_wheels(cli: Callable[..., CliResult]) -> None:
    res = cli("motors", "scan", "-i", "virtual", "-c", "omr-motors-cli-empty", "--for", "0.1")
    assert res.code == 10
    assert res.out.count("MISSING") == 4
    assert res.err == ("error: no frame from wheel 1, 2, 3, 4 in 0.1 s (is it powered, on this "
                       "bus, at this bitrate and node ID?), motors scan\n")


def test_sigterm_during_a_test_zeroes_and_disarms(cli: Callable[..., CliResult]) -> None:
    """SIGTERM while waiting for the motors to arm: the last frames out are the safe stop."""
    channel = f"omr-motors-cli-sig-{next(_channels)}"
    listener = can.Bus(interface="virtual", channel=channel)
    timer = threading.Timer(0.4, os.kill, (os.getpid(), signal.SIGTERM))
    timer.start()
    try:
        res = cli("motors", "test", "--wheel", "2", "--i-am-on-blocks", "-i", "virtual", "-c",
                  channel)
        frames = []
        while (msg := listener.recv(timeout=0)) is not None:
            frames.append(msg)
    finally:
        timer.cancel()
        listener.shutdown()
    assert res.code == 128 + signal.SIGTERM
    assert "stopped by SIGTERM; zero setpoints and disarm sent" in res.err
    db = load_dbc()
    last = [(db.get_message_by_frame_id(m.arbitration_id).name,
             db.decode_message(m.arbitration_id, m.data, decode_choices=False))
            for m in frames[-9:]]
    assert [name for name, _ in last] == ["MotorCmdA", "MotorCmdB", "MotorEnable"] * 3
    for name, values in last:
        if name == "MotorEnable":
            assert values["Motor_Enable"] == 0
        else:
            assert all(v == 0 for k, v in values.items() if k.endswith("SpeedCmd"))
    # it had armed: the stop is not just the idle frames of the sync phase
    enables = [db.decode_message(m.arbitration_id, m.data, decode_choices=False)["Motor_Enable"]
               for m in frames
               if db.get_message_by_frame_id(m.arbitration_id).name == "MotorEnable"]
    assert 1 in enables
