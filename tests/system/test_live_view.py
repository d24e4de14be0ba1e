"""``--foxglove [ADDR:PORT]``: the recording's topics live over Foxglove's WebSocket protocol.

A client on loopback (the ``websockets`` package) connects to ``omr-fw sim --foxglove
--realtime``, reads the server's advertisement, subscribes to every channel and checks the
messages: the same topics and schemas as a recording, stamped in simulated time one period
apart, the path re-sent to a client that joins mid-run, and the run paced to real time.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import re
import struct
import subprocess
import sys
import time
from collections import defaultdict
from typing import Any

import pytest

pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets")

PERIOD_NS = 100_000_000         # --rate 10
TOPICS = {
    "/firmware/pose": "foxglove.PoseInFrame", "/reference/pose": "foxglove.PoseInFrame",
    "/truth/pose": "foxglove.PoseInFrame", "/reference/path": "foxglove.SceneUpdate",
    "/firmware/log": "foxglove.Log", "/firmware/wheels": "omr.Wheels",
    "/firmware/errors": "omr.ControllerErrors", "/firmware/counters": "omr.Counters",
    "/firmware/state": "omr.State", "/truth/errors": "omr.TrackingErrors",
    "/can/frames": "omr.CanFrame", "/robot/scene": "foxglove.SceneUpdate",
    "/truth/scene": "foxglove.SceneUpdate", "/controller/gains": "omr.Gains"}
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


async def _watch(url: str, listen_s: float) -> tuple[dict[int, dict[str, Any]],
                                                    dict[str, list[tuple[int, bytes]]], float]:
    """Advertised channels by id, (stamp, payload) per topic, and the wall time listened."""
    channels: dict[int, dict[str, Any]] = {}
    got: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS) as ws:
        deadline = time.monotonic() + 10.0
        while len(channels) < len(TOPICS) and time.monotonic() < deadline:
            msg = await asyncio.wait_for(ws.recv(), 10.0)
            if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
                for ch in json.loads(msg)["channels"]:
                    channels[ch["id"]] = ch
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": cid, "channelId": cid} for cid in channels]}))
        start = time.monotonic()
        while time.monotonic() - start < listen_s:
            msg = await asyncio.wait_for(ws.recv(), 10.0)
            if isinstance(msg, bytes) and msg[0] == 0x01:        # message data
                sub, stamp_ns = struct.unpack_from("<IQ", msg, 1)
                got[channels[sub]["topic"]].append((stamp_ns, msg[13:]))
        return channels, got, time.monotonic() - start


@pytest.fixture(scope="module")
def live() -> Any:
    proc = subprocess.Popen([sys.executable, "-m", "omr_fw.cli", "sim", "--rate", "10",
                             "--plant", "ideal", "--foxglove", "127.0.0.1:0", "--realtime"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        url = ""
        for line in proc.stderr:
            m = re.match(r"serving Foxglove on (ws://127\.0\.0\.1:\d+)$", line.strip())
            if m:
                url = m[1]
                break
        assert url, "no serving line"
        time.sleep(0.5)                                  # join mid-run, after the first tick
        yield asyncio.run(_watch(url, 3.0))
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_every_topic_is_advertised_with_its_schema(live: Any) -> None:
    channels, _, _ = live
    assert {ch["topic"]: ch["schemaName"] for ch in channels.values()} == TOPICS
    encodings = {ch["topic"]: ch["encoding"] for ch in channels.values()}
    assert encodings["/firmware/pose"] == "protobuf"
    assert encodings["/firmware/wheels"] == "json"


def test_messages_one_period_apart_in_simulated_time(live: Any) -> None:
    _, got, _ = live
    wheels = [(t, json.loads(data)) for t, data in got["/firmware/wheels"]]
    assert len(wheels) >= 10
    ticks = [m["tick"] for _, m in wheels]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))
    assert [t for t, _ in wheels] == [k * PERIOD_NS for k in ticks]
    assert ticks[0] > 0                                   # the client joined mid-run
    stamps = [t for t, _ in got["/firmware/pose"]]
    assert stamps == [t for t, _ in wheels]
    errors = [json.loads(data) for _, data in got["/firmware/errors"]]
    assert [m["tick"] for m in errors] == ticks
    assert all(len(m["setpoint_rad_s"]) == 4 and len(m["feedback_rad_s"]) == 4
               for _, m in wheels)
    states = {json.loads(data)["state"] for _, data in got["/firmware/state"]}
    assert states <= {"IDLE", "RUNNING"}
    assert states
    frames = [json.loads(data) for _, data in got["/can/frames"]]
    assert frames
    assert all(set(f) == {"id", "extended", "dlc", "data", "sender"} for f in frames)


def test_a_client_joining_mid_run_gets_the_path(live: Any) -> None:
    _, got, _ = live
    assert len(got["/reference/path"]) == 1
    stamp, _ = got["/reference/path"][0]
    assert stamp > 0                                      # re-sent for this client


def test_paced_to_real_time(live: Any) -> None:
    """Unpaced, the run's 1421 ticks pass in well under the 3 s listened; paced, ~30 do."""
    _, got, listened_s = live
    ticks = len(got["/firmware/wheels"])
    assert ticks <= listened_s * 1e9 / PERIOD_NS + 5
    assert all(b - a == PERIOD_NS for a, b in itertools.pairwise(
        t for t, _ in got["/firmware/wheels"]))


def test_a_bad_address_is_one_error_line(cli: Any) -> None:
    res = cli("sim", "--rate", "10", "--plant", "ideal", "--foxglove", "localhost")
    assert res.code != 0
    errors = [line for line in res.err.splitlines() if line.startswith("error:")]
    assert errors == ["error: not ADDR:PORT (for example 127.0.0.1:8765), --foxglove localhost"]


def test_realtime_needs_foxglove(cli: Any) -> None:
    res = cli("sim", "--rate", "10", "--plant", "ideal", "--realtime")
    assert res.code != 0
    assert [line for line in res.err.splitlines() if line.startswith("error:")] == [
        "error: only with --foxglove (it paces the live view), --realtime"]


def test_the_default_address_is_loopback() -> None:
    from omr_fw.telemetry.live import parse_address
    assert parse_address("") == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_address("[::1]:0") == ("::1", 0)


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def _watch_until_closed(url: str) -> dict[str, list[tuple[int, bytes]]]:
    """Retry until the server is up, subscribe to everything, read until it stops."""
    deadline = time.monotonic() + 20.0
    while True:
        try:
            ws = await websockets.connect(url, subprotocols=SUBPROTOCOLS)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.05)
    got: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    channels: dict[int, str] = {}
    try:
        while True:
            msg = await asyncio.wait_for(ws.recv(), 20.0)
            if isinstance(msg, str):
                body = json.loads(msg)
                if body["op"] == "advertise":
                    new = {ch["id"]: ch["topic"] for ch in body["channels"]}
                    channels.update(new)
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": cid, "channelId": cid} for cid in new]}))
            elif msg[0] == 0x01:
                sub, stamp_ns = struct.unpack_from("<IQ", msg, 1)
                got[channels[sub]].append((stamp_ns, msg[13:]))
    except websockets.ConnectionClosed:
        return got


def test_run_serves_the_firmwares_topics_live(cli: Any, tmp_path: Any) -> None:
    import threading

    from tests.firmware.commands.test_run_record import run_recorded

    tables = tmp_path / "t.omrt"
    assert cli("bake-tables", "-o", str(tables)).code == 0
    port = _free_port()
    url = f"ws://127.0.0.1:{port}"
    result: dict[str, Any] = {}
    client = threading.Thread(target=lambda: result.update(
        got=asyncio.run(_watch_until_closed(url))))
    client.start()
    res = run_recorded(cli, tables, tmp_path, "--foxglove", f"127.0.0.1:{port}")
    client.join(30)
    assert res.code == 0, res.err
    assert f"  foxglove: serving on {url}" in res.err.splitlines()
    stop = next(line for line in res.err.splitlines() if line.startswith("stopped at tick"))
    m = re.search(rf"recorded (\d+) ticks to {url}, dropped (\d+)$", stop)
    assert m is not None, stop
    got = result["got"]
    wheels = [(t, json.loads(data)) for t, data in got["/firmware/wheels"]]
    assert len(wheels) > 10
    ticks = [w["tick"] for _, w in wheels]
    assert all(b > a for a, b in itertools.pairwise(ticks))
    assert all((b - a) == 10_000_000 * (kb - ka) for (a, _), (b, _), ka, kb in zip(
        wheels, wheels[1:], ticks, ticks[1:], strict=False))
    assert any(abs(w["setpoint_rad_s"][0]) > 1.0 for _, w in wheels)
    assert "RUNNING" in {json.loads(d)["state"] for _, d in got["/firmware/state"]}
    assert set(got) <= set(TOPICS)
    assert "/truth/pose" not in got


def _panels(node: Any) -> list[str]:
    return [node] if isinstance(node, str) else _panels(node["first"]) + _panels(node["second"])


def test_the_layout_reads_only_topics_and_fields_that_are_sent(live: Any) -> None:
    """docs/foxglove-layout.json: every panel laid out, every message path in a message sent."""
    from pathlib import Path
    layout = json.loads((Path(__file__).parents[2] / "docs" / "foxglove-layout.json")
                        .read_text())
    assert sorted(_panels(layout["layout"])) == sorted(layout["configById"])
    _, got, _ = live
    paths = [s["value"] for cfg in layout["configById"].values() for s in cfg.get("paths", [])]
    shown = set(layout["configById"]["3D!path"]["topics"])
    shown.add(layout["configById"]["Log!log"]["topicToRender"])
    assert shown <= set(TOPICS)
    assert {"/robot/scene", "/truth/scene"} <= shown          # the robot drawn, and the truth
    assert {TOPICS[t] for t in shown if t.endswith("/scene")} == {"foxglove.SceneUpdate"}
    assert all(got[t] for t in layout["configById"]["3D!path"]["topics"])
    gains = [s["value"] for s in layout["configById"]["Plot!gains"]["paths"]]
    assert gains == [f"/controller/gains.k{i}_1_s" for i in (1, 2, 3)]
    assert len(paths) > 10
    for path in paths:
        topic, _, field = path.partition(".")
        assert TOPICS[topic].startswith("omr."), path        # a JSON topic: read it back
        value: Any = json.loads(got[topic][-1][1])
        for part in re.findall(r"[^.\[\]]+", field):
            value = value[int(part)] if part.isdigit() else value[part]
        assert isinstance(value, (int, float, str)), path
