"""``omr-fw run`` in a child process (run_fw_child.py) and the judge of how it stopped: zero
setpoints and disabled motors as the last frames on the bus."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent


def start_child(tables: Path, out: Path, *extra: str) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, str(HERE / "run_fw_child.py"), str(tables),
                             str(out), *extra], stderr=subprocess.PIPE, text=True, env=env)


def records(out: Path) -> list[tuple[float, str, dict[str, Any]]]:
    return [(t, n, v) for t, n, v in json.loads(out.read_text())]


def last_commands(recs: list[tuple[float, str, dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    return {name: values for _, name, values in recs}   # the last of each name wins


def assert_safe_stop(recs: list[tuple[float, str, dict[str, Any]]]) -> None:
    last = last_commands(recs)
    assert last["MotorCmdA"]["W1_SpeedCmd"] == 0
    assert last["MotorCmdA"]["W2_SpeedCmd"] == 0
    assert last["MotorCmdB"]["W3_SpeedCmd"] == 0
    assert last["MotorCmdB"]["W4_SpeedCmd"] == 0
    assert last["MotorEnable"]["Motor_Enable"] == 0
    # and the robot was really moving before: the stop is not vacuous
    assert any(abs(v["W1_SpeedCmd"]) > 10 for _, n, v in recs if n == "MotorCmdA")
    assert any(v["Motor_Enable"] == 1 for _, n, v in recs if n == "MotorEnable")


def wait_running(out_err: subprocess.Popen[str], seconds: float) -> None:
    time.sleep(seconds)
    assert out_err.poll() is None, out_err.communicate()[1]
