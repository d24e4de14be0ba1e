"""``omr-hil emulate --record FILE.mcap``: the emulator's ground truth, read back with ``mcap``.

Recorded beside ``--truth-log``: the same samples, at the same simulated times, with the same
values, on Foxglove's pose schema and a JSON motion topic; nothing of the firmware's topics.
"""

from __future__ import annotations

import itertools
import json
import threading
import uuid
from collections import Counter
from pathlib import Path

import pytest

pytest.importorskip("foxglove")
from mcap.reader import make_reader

from hil.cli import main
from tests.hil.test_cli import _drive
from tests.support.foxglove_pb import pose_in_frame, scene_entities


def test_emulate_records_the_truth_as_the_truth_log_has_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    channel = f"hil-rec-{uuid.uuid4().hex}"
    stop = threading.Event()
    driver = threading.Thread(target=_drive, args=(channel, stop))
    log, rec = tmp_path / "truth.csv", tmp_path / "truth.mcap"
    driver.start()
    try:
        code = main(["emulate", "-i", "virtual", "--bus", channel, "--plant", "ideal",
                     "--duration", "0.3", "--truth-log", str(log), "--record", str(rec)])
    finally:
        stop.set()
        driver.join()
    out = capsys.readouterr()
    assert code == 0, out.err
    rows = [[float(v) for v in line.split(",")] for line in log.read_text().splitlines()[1:]]
    assert f"recorded {len(rows)} truth samples to {rec}" in out.err
    schemas: dict[str, str] = {}
    got: dict[str, list[tuple[int, bytes]]] = {}
    with rec.open("rb") as f:
        for schema, ch, message in make_reader(f).iter_messages():
            assert schema is not None
            schemas[ch.topic] = schema.name
            got.setdefault(ch.topic, []).append((message.log_time, message.data))
    assert schemas == {"/truth/pose": "foxglove.PoseInFrame", "/truth/motion": "omr.TruthMotion",
                       "/truth/scene": "foxglove.SceneUpdate", "/can/frames": "omr.CanFrame"}
    times = [t for t, _ in got["/truth/motion"]]
    assert times == [round(r[0] * 1e9) for r in rows]
    assert [t for t, _ in got["/truth/pose"]] == times
    assert all(b - a == 10_000_000 for a, b in itertools.pairwise(times))
    for (_, data), r in zip(got["/truth/motion"], rows, strict=True):
        m = json.loads(data)
        assert [m["vx_m_s"], m["vy_m_s"], m["omega_rad_s"], *m["wheel_rad_s"]] == \
            pytest.approx(r[4:], rel=1e-8, abs=1e-12)
    assert max(json.loads(d)["wheel_rad_s"][0] for _, d in got["/truth/motion"]) > 1.0
    # every frame through the emulator: the driver's commands and its own feedback
    frames = [json.loads(d) for _, d in got["/can/frames"]]
    senders = Counter(f["sender"] for f in frames)
    stats = dict(line.split(": ", 1) for line in out.out.splitlines() if ": " in line)
    assert senders["Firmware"] == int(stats["cmd_frames_received"]) > 0
    assert sum(senders.values()) - senders["Firmware"] == int(stats["frames_sent"]) > 0
    assert all(set(f) == {"id", "extended", "dlc", "data", "sender"} for f in frames)
    stamps = [t for t, _ in got["/can/frames"]]
    assert stamps == sorted(stamps)
    assert stamps[-1] <= times[-1] + 10_000_000
    # the robot drawn at the true pose, every 4th sample (25 Hz)
    poses = dict(got["/truth/pose"])
    scenes = got["/truth/scene"]
    assert [t for t, _ in scenes] == times[::4]
    for t, data in scenes:
        entities = scene_entities(data)
        assert set(entities) == {"truth"}
        assert entities["truth"].cubes[0][0] == pytest.approx(pose_in_frame(poses[t]),
                                                              abs=1e-12)


def test_record_without_the_extra_is_one_error_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    import sys
    monkeypatch.setitem(sys.modules, "foxglove", None)
    code = main(["emulate", "-i", "virtual", "--bus", f"x-{uuid.uuid4().hex}", "--duration",
                 "0.1", "--record", str(tmp_path / "t.mcap")])
    err = capsys.readouterr().err
    assert code != 0
    assert [line for line in err.splitlines() if line.startswith("error:")] == [
        "error: recording needs the Foxglove SDK: pip install 'omr-fw[telemetry]', --record"]
    assert not (tmp_path / "t.mcap").exists()
