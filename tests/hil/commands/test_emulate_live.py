"""``omr-hil emulate --foxglove ADDR:PORT``: the emulator's topics live on loopback.

A WebSocket client (the ``websockets`` package) connects while the emulator runs against a
scripted firmware, subscribes to every channel it advertises and reads until the server stops:
the ground truth, the wheel speeds, the robot drawn at the true pose and every frame through
the emulator arrive, stamped in the emulator's simulated time. A port already served (a
firmware's live view on the same machine) is one ``error:`` line.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import socket
import threading
import uuid
from typing import Any

import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

from hil.cli import main
from tests.hil.test_cli import _drive
from tests.support.foxglove_pb import pose_in_frame, scene_entities
from tests.system.test_live_view import _watch_until_closed

TOPICS = {"/truth/pose", "/truth/motion", "/truth/scene", "/can/frames"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_emulate_serves_its_topics_live(capsys: pytest.CaptureFixture[str]) -> None:
    channel = f"hil-live-{uuid.uuid4().hex}"
    port = _free_port()
    url = f"ws://127.0.0.1:{port}"
    result: dict[str, Any] = {}
    client = threading.Thread(target=lambda: result.update(
        got=asyncio.run(_watch_until_closed(url))))
    stop = threading.Event()
    driver = threading.Thread(target=_drive, args=(channel, stop))
    client.start()
    driver.start()
    try:
        code = main(["emulate", "-i", "virtual", "--bus", channel, "--plant", "ideal",
                     "--duration", "1.5", "--foxglove", f"127.0.0.1:{port}"])
    finally:
        stop.set()
        driver.join()
        client.join(30)
    out = capsys.readouterr()
    assert code == 0, out.err
    assert f"serving Foxglove on {url}" in out.err.splitlines()
    assert any(line.startswith("recorded ") and line.endswith(f" truth samples to {url}")
               for line in out.err.splitlines()), out.err
    got = result["got"]
    assert set(got) == TOPICS
    motion = got["/truth/motion"]
    assert len(motion) > 20
    assert all(b - a == 10_000_000 for (a, _), (b, _) in itertools.pairwise(motion))
    assert max(json.loads(d)["wheel_rad_s"][0] for _, d in motion) > 1.0
    poses = dict(got["/truth/pose"])
    assert [t for t, _ in motion] == list(poses)
    scenes = got["/truth/scene"]
    assert scenes
    for t, data in scenes:
        entities = scene_entities(data)
        assert set(entities) == {"truth"}
        assert entities["truth"].cubes[0][0] == pytest.approx(pose_in_frame(poses[t]),
                                                              abs=1e-12)
    senders = {json.loads(d)["sender"] for _, d in got["/can/frames"]}
    assert {"Firmware", "PoseSource"} <= senders


def test_a_port_already_served_is_one_error_line(capsys: pytest.CaptureFixture[str]) -> None:
    """A firmware's live view on 8765 and an emulator asked for the same port: refused."""
    import foxglove

    server = foxglove.start_server(name="firmware", host="127.0.0.1", port=0,
                                   context=foxglove.Context())
    port = server.port
    try:
        code = main(["emulate", "-i", "virtual", "--bus", f"x-{uuid.uuid4().hex}",
                     "--duration", "0.1", "--foxglove", f"127.0.0.1:{port}"])
    finally:
        server.stop()
    err = capsys.readouterr().err
    assert code != 0
    assert [line for line in err.splitlines() if line.startswith("error:")] == [
        (f"error: port {port} is in use (another omr-fw or omr-hil serving Foxglove? a "
         f"firmware and an emulator on one machine need two ports, e.g. omr-hil emulate "
         f"--foxglove 127.0.0.1:8766), --foxglove 127.0.0.1:{port}")]
    assert "omr-hil: emulating" not in err          # refused before the bus was opened


def test_foxglove_without_the_extra_is_one_error_line(
        capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    import sys
    monkeypatch.setitem(sys.modules, "foxglove", None)
    code = main(["emulate", "-i", "virtual", "--bus", f"x-{uuid.uuid4().hex}", "--duration",
                 "0.1", "--foxglove", "127.0.0.1:0"])
    err = capsys.readouterr().err
    assert code != 0
    assert [line for line in err.splitlines() if line.startswith("error:")] == [
        "error: recording needs the Foxglove SDK: pip install 'omr-fw[telemetry]', --foxglove"]


def test_a_bad_address_is_one_error_line(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["emulate", "-i", "virtual", "--bus", f"x-{uuid.uuid4().hex}", "--duration",
                 "0.1", "--foxglove", "localhost"])
    err = capsys.readouterr().err
    assert code != 0
    assert [line for line in err.splitlines() if line.startswith("error:")] == [
        "error: not ADDR:PORT (for example 127.0.0.1:8765), --foxglove localhost"]
    assert "omr-hil: emulating" not in err
