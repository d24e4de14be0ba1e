"""``--blackbox FILE.mcap``: the black box as MCAP, the rows of the CSV on Foxglove's topics.

Read back with the ``mcap`` reader: one message per row per topic, stamped tick × period, the
whole row equal to the CSV's; the file is created as the CSV is (never over a file or through
a link); ``run --blackbox X.mcap`` writes its exit dump so.
"""

from __future__ import annotations

import csv
import itertools
import json
import re
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("foxglove")
from mcap.reader import make_reader

from omr_fw.runtime.blackbox import FIELDS, BlackBox

PERIOD_NS = 10_000_000


def read(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, Any]]]]:
    schemas: dict[str, str] = {}
    got: dict[str, list[tuple[int, Any]]] = {}
    with path.open("rb") as f:
        for schema, ch, message in make_reader(f).iter_messages():
            assert schema is not None
            schemas[ch.topic] = schema.name
            got.setdefault(ch.topic, []).append(
                (message.log_time, json.loads(message.data)
                 if ch.message_encoding == "json" else message.data))
    return schemas, got


def filled_box() -> BlackBox:
    box = BlackBox(capacity=50)
    for k in range(70):                        # wrapped: ticks 20..69 remain
        row = [0.0] * len(FIELDS)
        row[0] = float(k)
        for i in range(1, len(FIELDS)):
            row[i] = 0.25 * k + i
        row[FIELDS.index("state")] = 2.0       # RUNNING
        row[FIELDS.index("fault")] = 0.0 if k < 60 else 2.0
        box.record(row)
    return box


def test_the_rows_of_the_csv_on_foxglove_topics(tmp_path: Path) -> None:
    box = filled_box()
    written = box.dump(tmp_path / "bb.mcap", PERIOD_NS)
    assert written == tmp_path / "bb.mcap"
    schemas, got = read(written)
    assert schemas == {"/firmware/pose": "foxglove.PoseInFrame", "/firmware/wheels": "omr.Wheels",
                       "/firmware/errors": "omr.ControllerErrors",
                       "/firmware/state": "omr.BlackBoxState", "/blackbox/row": "omr.BlackBoxRow"}
    with box.dump(tmp_path / "bb.csv").open() as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    assert [m for _, m in got["/blackbox/row"]] == rows
    for topic in schemas:
        assert [t for t, _ in got[topic]] == [int(r["tick"]) * PERIOD_NS for r in rows], topic
    states = [m for _, m in got["/firmware/state"]]
    assert {(s["state"], s["fault"]) for s in states} == {("RUNNING", "NONE"),
                                                          ("RUNNING", "FEEDBACK_TIMEOUT")}
    wheels = got["/firmware/wheels"][0][1]
    assert wheels["setpoint_rad_s"][0] == rows[0]["cmd_w1_rad_s"]
    assert wheels["feedback_rad_s"][3] == rows[0]["fb_w4_rad_s"]


def test_never_over_a_file_or_through_a_link(tmp_path: Path) -> None:
    box = filled_box()
    (tmp_path / "bb.mcap").write_bytes(b"keep")
    target = tmp_path / "elsewhere"
    (tmp_path / "bb-1.mcap").symlink_to(target)
    written = box.dump(tmp_path / "bb.mcap", PERIOD_NS)
    assert written == tmp_path / "bb-2.mcap"
    assert (tmp_path / "bb.mcap").read_bytes() == b"keep"
    assert not target.exists()
    assert len(read(written)[1]["/blackbox/row"]) == 50


def test_run_writes_its_exit_dump_as_mcap(cli: Any, tmp_path: Path) -> None:
    from tests.firmware.commands.test_run_record import run_recorded

    tables = tmp_path / "t.omrt"
    assert cli("bake-tables", "-o", str(tables)).code == 0
    res = run_recorded(cli, tables, tmp_path, "--blackbox", str(tmp_path / "exit.mcap"))
    assert res.code == 0, res.err
    _, got = read(tmp_path / "exit.mcap")
    ticks = [int(m["tick"]) for _, m in got["/blackbox/row"]]
    # Rows in tick order; a tick the loop skipped as an overrun (a loaded machine's real clock)
    # leaves a gap, and only the overruns the stop line counts may.
    overruns = int(re.search(r"overruns (\d+)", res.err)[1])  # type: ignore[index]
    steps = [b - a for a, b in itertools.pairwise(ticks)]
    assert all(step >= 1 for step in steps), ticks
    assert sum(step - 1 for step in steps) <= overruns, (ticks, res.err)
    assert "RUNNING" in {m["state"] for _, m in got["/firmware/state"]}


def test_without_the_extra_one_error_line_before_the_run(cli: Any, tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from tests.firmware.commands.test_run_record import run_recorded

    tables = tmp_path / "t.omrt"
    assert cli("bake-tables", "-o", str(tables)).code == 0
    monkeypatch.setitem(sys.modules, "foxglove", None)
    res = run_recorded(cli, tables, tmp_path, "--blackbox", str(tmp_path / "exit.mcap"))
    assert res.code != 0
    assert [line for line in res.err.splitlines() if line.startswith("error:")] == [
        "error: recording needs the Foxglove SDK: pip install 'omr-fw[telemetry]', --blackbox"]
    assert "running" not in res.err
