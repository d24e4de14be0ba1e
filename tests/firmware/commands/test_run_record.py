"""``omr-fw run --record FILE.mcap``: the firmware's topics in wall time, written off the loop.

The loop hands each tick to a bounded queue and a writer thread records it: a stalled writer
costs dropped ticks (counted, in the stop line), never a wait in the loop. Without the flag
nothing of the recorder is imported.
"""

from __future__ import annotations

import itertools
import json
import re
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import pytest

from tests.repo.test_layering import ON_TARGET
from tests.support.fake_nodes import FakeRobot

pytest.importorskip("foxglove")
from mcap.reader import make_reader

PERIOD_NS = 10_000_000          # the default 100 Hz
SETS = ("--set", "timeouts.pose_timeout_s=1.0", "--set", "timeouts.feedback_timeout_s=1.0",
        "--set", 'unsafe.allow=["monitor.slip_tolerance_m_s"]',
        "--set", "monitor.slip_tolerance_m_s=100")


@pytest.fixture(scope="module")
def tables_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from omr_fw.cli import main
    path = tmp_path_factory.mktemp("tables") / "t.omrt"
    assert main(["bake-tables", "-o", str(path)]) == 0
    return path


def run_recorded(cli: Any, tables: Path, tmp: Path, *extra: str) -> Any:
    channel = f"rec-{uuid.uuid4().hex}"
    robot = FakeRobot(channel).start()
    try:
        return cli("run", "-i", "virtual", "-c", channel, "--tables", str(tables),
                   "--autostart", "--duration", "1.5", "--blackbox", str(tmp / "bb.csv"),
                   *SETS, *extra)
    finally:
        robot.stop()


def test_the_firmwares_topics_one_period_apart_in_wall_time(cli: Any, tables_path: Path,
                                                            tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    before_ns = time.time_ns()
    res = run_recorded(cli, tables_path, tmp_path, "--record", str(path))
    assert res.code == 0, res.err
    stop = next(line for line in res.err.splitlines() if line.startswith("stopped at tick"))
    m = re.search(r"recorded (\d+) ticks to (\S+), dropped (\d+)$", stop)
    assert m is not None, stop
    written, dropped = int(m[1]), int(m[3])
    assert m[2] == str(path)
    ticks = int(re.match(r"stopped at tick (\d+)", stop)[1]) + 1  # type: ignore[index]
    assert written + dropped == ticks - int(re.search(r"overruns (\d+)", stop)[1])  # type: ignore[index]
    schemas: dict[str, str] = {}
    msgs: dict[str, list[Any]] = {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert schema is not None
            schemas[channel.topic] = schema.name
            msgs.setdefault(channel.topic, []).append(
                (message.log_time, json.loads(message.data)
                 if channel.message_encoding == "json" else message.data))
    assert schemas == {
        "/firmware/pose": "foxglove.PoseInFrame", "/reference/pose": "foxglove.PoseInFrame",
        "/reference/path": "foxglove.SceneUpdate", "/firmware/log": "foxglove.Log",
        "/firmware/wheels": "omr.Wheels", "/firmware/errors": "omr.ControllerErrors",
        "/firmware/counters": "omr.Counters", "/firmware/state": "omr.State",
        "/robot/scene": "foxglove.SceneUpdate", "/controller/gains": "omr.Gains"}
    times = [t for t, _ in msgs["/firmware/pose"]]
    assert len(times) == written
    assert all((b - a) > 0 and (b - a) % PERIOD_NS == 0 for a, b in itertools.pairwise(times))
    assert before_ns <= times[0] <= time.time_ns()
    ticks_recorded = [m["tick"] for _, m in msgs["/firmware/wheels"]]
    assert [(t - times[0]) // PERIOD_NS for t in times] == [k - ticks_recorded[0]
                                                            for k in ticks_recorded]
    # the robot was commanded: the recording saw the mission run, and the stop line's count
    assert any(abs(m["setpoint_rad_s"][0]) > 1.0 for _, m in msgs["/firmware/wheels"])
    assert any(b"state RUNNING" in bytes(m) for _, m in msgs["/firmware/log"])
    rejected = int(re.search(r"received frames rejected (\d+)", stop)[1])  # type: ignore[index]
    assert msgs["/firmware/counters"][-1][1]["frames_rejected"] == rejected
    # the scene and the gains at 25 Hz: every 4th tick of the 100 Hz loop, the same poses
    from tests.support.foxglove_pb import pose_in_frame, scene_entities
    tick_at = {t: m["tick"] for t, m in msgs["/firmware/wheels"]}
    pose_at = dict(msgs["/firmware/pose"])
    scene_ticks = [tick_at[t] for t, _ in msgs["/robot/scene"]]
    assert scene_ticks == [k for k in ticks_recorded if k % 4 == 0]
    for t, data in msgs["/robot/scene"]:
        assert scene_entities(bytes(data))["robot"].cubes[0][0] == pytest.approx(
            pose_in_frame(bytes(pose_at[t])), abs=1e-12)
    gains = msgs["/controller/gains"]
    assert gains
    assert all(g["tick"] % 4 == 0 and g["row"] >= 0 for _, g in gains)
    from omr_fw.tables import read_tables
    table = read_tables(tables_path)
    for _, g in gains:
        assert [g["k1_1_s"], g["k2_1_s"], g["k3_1_s"]] == [
            float(table.column(name)[g["row"]]) for name in ("k1_1_s", "k2_1_s", "k3_1_s")]


class _Blocked:
    """A recording whose writes wait until released: a writer stalled on a slow disk."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.ticks: list[int] = []

    def tick(self, t_ns: int, row: Any, st: Any) -> None:
        self.release.wait()
        self.ticks.append(t_ns)

    def close(self) -> None:
        pass


class _Fw:
    def __init__(self) -> None:
        from omr_fw.runtime.blackbox import FIELDS, BlackBox
        self.blackbox = BlackBox(4)
        self.blackbox.record([0.0] * len(FIELDS))


def test_a_stalled_writer_drops_ticks_and_the_loop_never_waits() -> None:
    from omr_fw.telemetry.background import TickRecorder

    rec = _Blocked()
    tr = TickRecorder(_Fw(), rec, period_ns=10, t0_ns=1000, capacity=3)
    done = threading.Event()

    def loop() -> None:
        for k in range(20):
            tr.submit(k, None)  # type: ignore[arg-type]
        done.set()

    threading.Thread(target=loop, daemon=True).start()
    assert done.wait(10.0), "submit waited for the stalled writer"
    assert tr.dropped >= 20 - 3 - 1
    rec.release.set()
    tr.close()
    assert tr.written + tr.dropped == 20
    assert rec.ticks == sorted(rec.ticks)
    assert rec.ticks[0] == 1000
    assert tr.describe("f.mcap") == f"recorded {tr.written} ticks to f.mcap, dropped {tr.dropped}"


def test_without_the_extra_one_error_line(cli: Any, tables_path: Path, tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "foxglove", None)
    res = run_recorded(cli, tables_path, tmp_path, "--record", str(tmp_path / "x.mcap"))
    assert res.code != 0
    errors = [line for line in res.err.splitlines() if line.startswith("error:")]
    assert errors == [("error: recording needs the Foxglove SDK: pip install "
                       "'omr-fw[telemetry]', --record")], res.err
    assert not (tmp_path / "x.mcap").exists()


def test_run_without_record_imports_no_recorder() -> None:
    code = ("import importlib, sys\n"
            f"for m in {ON_TARGET!r}: importlib.import_module(m)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'foxglove' "
            "or m.startswith('omr_fw.telemetry') or m.split('.')[0] == 'mcap'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"
