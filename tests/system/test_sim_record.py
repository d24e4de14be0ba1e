"""``omr-fw sim --record FILE.mcap``: the run read back with the ``mcap`` reader.

The file holds the topics in their schemas, one message per tick (or per running tick) stamped
k × the loop period in simulated time, every frame that went on the bus in both directions,
and tracking errors whose maximum is the report's; recording changes nothing on the bus.
"""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("foxglove")
from mcap.reader import make_reader

from tests.support.foxglove_pb import pose_in_frame, scene_entities

FAST = ("--rate", "10", "--plant", "ideal")
PERIOD_NS = 100_000_000


def read(path: Path) -> tuple[dict[str, str], dict[str, list[Any]]]:
    """Schema name per topic, and (log_time, message) per topic."""
    schemas: dict[str, str] = {}
    messages: dict[str, list[Any]] = defaultdict(list)
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert schema is not None
            schemas[channel.topic] = schema.name
            data = json.loads(message.data) if channel.message_encoding == "json" \
                else message.data
            messages[channel.topic].append((message.log_time, data))
    return schemas, messages


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    out = subprocess.run([sys.executable, "-m", "omr_fw.cli", "sim", *FAST, "--json",
                          "--record", str(path)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout), path


def test_the_topics_have_foxglove_schemas(recorded: Any) -> None:
    _, path = recorded
    schemas, _ = read(path)
    assert schemas == {
        "/firmware/pose": "foxglove.PoseInFrame", "/reference/pose": "foxglove.PoseInFrame",
        "/truth/pose": "foxglove.PoseInFrame", "/reference/path": "foxglove.SceneUpdate",
        "/firmware/log": "foxglove.Log", "/firmware/wheels": "omr.Wheels",
        "/firmware/errors": "omr.ControllerErrors", "/firmware/counters": "omr.Counters",
        "/firmware/state": "omr.State",
        "/truth/errors": "omr.TrackingErrors", "/can/frames": "omr.CanFrame",
        "/robot/scene": "foxglove.SceneUpdate", "/truth/scene": "foxglove.SceneUpdate",
        "/controller/gains": "omr.Gains"}


def test_one_message_per_tick_one_period_apart(recorded: Any) -> None:
    report, path = recorded
    _, msgs = read(path)
    for topic in ("/firmware/pose", "/truth/pose", "/firmware/wheels", "/firmware/counters",
                  "/firmware/state"):
        times = [t for t, _ in msgs[topic]]
        assert len(times) == report["ticks"], topic
        assert times == [k * PERIOD_NS for k in range(report["ticks"])], topic
    running = [t for t, _ in msgs["/truth/errors"]]
    assert len(running) == report["running_ticks"]
    assert all(b - a == PERIOD_NS for a, b in itertools.pairwise(running))
    assert len(msgs["/reference/path"]) == 1
    states = [m["state"] for _, m in msgs["/firmware/state"]]
    assert states.count("RUNNING") == report["running_ticks"]


def test_the_recorded_errors_give_the_reports_figures(recorded: Any) -> None:
    report, path = recorded
    _, msgs = read(path)
    errors = [m for _, m in msgs["/truth/errors"]]
    assert max(e["pos_err_m"] for e in errors) == report["max_pos_err_m"]
    assert max(e["heading_err_deg"] for e in errors) == report["max_heading_err_deg"]
    assert max(e["speed_err_m_s"] for e in errors) == report["max_speed_err_m_s"]
    assert max(e["yaw_rate_err_rad_s"] for e in errors) == report["max_yaw_rate_err_rad_s"]
    last = msgs["/firmware/counters"][-1][1]
    assert last["frames_rejected"] == report["frames_rejected"]
    assert last["rejected_by_reason"] == report["firmware_rejected"]


def test_every_frame_on_the_bus_is_recorded_in_both_directions(recorded: Any) -> None:
    report, path = recorded
    _, msgs = read(path)
    frames = [m for _, m in msgs["/can/frames"]]
    assert len(frames) == report["frames_tx"]
    senders = Counter(f["sender"] for f in frames)
    assert senders["Firmware"] == report["firmware_frames_tx"]
    assert sum(senders.values()) - senders["Firmware"] == report["emulator_frames_tx"]
    times = [t for t, _ in msgs["/can/frames"]]
    assert times == sorted(times)


def test_state_changes_are_logged(recorded: Any) -> None:
    _, path = recorded
    _, msgs = read(path)
    texts = [bytes(m) for _, m in msgs["/firmware/log"]]
    assert any(b"state RUNNING" in t for t in texts)
    assert b"state FINISHED" in texts[-1]


def test_recording_changes_nothing_on_the_bus(recorded: Any) -> None:
    report, _ = recorded
    out = subprocess.run([sys.executable, "-m", "omr_fw.cli", "sim", *FAST, "--json"],
                         capture_output=True, text=True, check=True)
    assert json.loads(out.stdout)["frames_sha256"] == report["frames_sha256"]


def test_without_the_extra_one_error_line(tmp_path: Path) -> None:
    code = ("import sys; sys.modules['foxglove'] = None\n"
            "from omr_fw.cli import main\n"
            f"sys.exit(main(['sim', '--rate', '10', '--plant', 'ideal', '--record', "
            f"{str(tmp_path / 'x.mcap')!r}]))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=False)
    assert res.returncode != 0
    errors = [line for line in res.stderr.splitlines() if line.startswith("error:")]
    assert errors == [("error: recording needs the Foxglove SDK: pip install "
                       "'omr-fw[telemetry]', --record")], res.stderr
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "x.mcap").exists()


def test_the_reference_pose_is_the_tables_row(recorded: Any) -> None:
    from omr_fw.bake import bake
    from omr_fw.config import Config, replace

    _, path = recorded
    _, msgs = read(path)
    cfg = replace(Config(), "controller", rate_hz=10.0)
    tables = bake(cfg)
    rows = {t: m["row"] for t, m in msgs["/firmware/errors"]}
    refs = msgs["/reference/pose"]
    assert len(refs) > 10
    for t, data in refs[:: max(1, len(refs) // 10)]:
        r = rows[t]
        x, y, phi = pose_in_frame(bytes(data))
        assert x == pytest.approx(float(tables.column("x_m")[r]), abs=1e-12)
        assert y == pytest.approx(float(tables.column("y_m")[r]), abs=1e-12)
        assert phi == pytest.approx(float(tables.column("phi_rad")[r]), abs=1e-9)


def test_an_unwritable_file_is_one_error_line(cli: Any, tmp_path: Path) -> None:
    where = tmp_path / "no-such-dir" / "x.mcap"
    res = cli("sim", *FAST, "--record", str(where))
    assert res.code == 2
    errors = [line for line in res.err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, res.err
    assert errors[0].startswith("error: cannot record to this file (")
    assert errors[0].endswith(f"), --record {where}")


def test_the_robot_is_drawn_at_its_pose_with_the_reference_as_a_ghost(recorded: Any) -> None:
    """At 10 Hz every tick has a scene: the estimate, the ghost on running ticks, the truth."""
    from omr_fw.config import Config

    report, path = recorded
    _, msgs = read(path)
    scenes = msgs["/robot/scene"]
    assert [t for t, _ in scenes] == [k * PERIOD_NS for k in range(report["ticks"])]
    rows = {t: m["row"] for t, m in msgs["/firmware/errors"]}
    poses = dict(msgs["/firmware/pose"])
    refs = dict(msgs["/reference/pose"])
    truths = dict(msgs["/truth/pose"])
    robot = Config().robot
    ghosts = 0
    for t, data in scenes[:: max(1, len(scenes) // 25)] + scenes[-1:]:
        entities = scene_entities(bytes(data))
        assert set(entities) == ({"robot", "reference"} if rows[t] >= 0 else {"robot"}), t
        me = entities["robot"]
        assert (me.frame_id, me.stamp_ns) == ("world", t)
        assert len(me.cubes) == 5                               # body, four wheels
        assert len(me.arrows) == 1                              # the heading
        (pose, size) = me.cubes[0]
        assert size[:2] == (robot.wheelbase_m, robot.track_width_m)
        assert pose == pytest.approx(pose_in_frame(bytes(poses[t])), abs=1e-12)
        assert me.arrows[0] == pytest.approx(pose, abs=1e-12)
        if "reference" in entities:
            ghosts += 1
            ghost = entities["reference"]
            assert ghost.cubes[0][0] == pytest.approx(pose_in_frame(bytes(refs[t])), abs=1e-12)
            assert max(ghost.cube_alphas) < 0.5 < min(me.cube_alphas)   # translucent
    assert ghosts > 10
    truth_scenes = msgs["/truth/scene"]
    assert len(truth_scenes) == report["ticks"]
    for t, data in truth_scenes[:: max(1, len(truth_scenes) // 10)]:
        entities = scene_entities(bytes(data))
        assert set(entities) == {"truth"}
        assert entities["truth"].cubes[0][0] == pytest.approx(
            pose_in_frame(bytes(truths[t])), abs=1e-12)


def test_the_wheels_sit_at_the_corners_of_the_footprint(recorded: Any) -> None:
    from omr_fw.config import Config

    _, path = recorded
    _, msgs = read(path)
    robot = Config().robot
    _, data = msgs["/robot/scene"][len(msgs["/robot/scene"]) // 3]
    (x, y, phi), _ = scene_entities(bytes(data))["robot"].cubes[0]
    corners = []
    for (wx, wy, wphi), size in scene_entities(bytes(data))["robot"].cubes[1:]:
        assert wphi == pytest.approx(phi, abs=1e-12)
        assert size[0] == pytest.approx(2 * robot.wheel_radius_m)
        c, s = math.cos(phi), math.sin(phi)
        corners.append((round(c * (wx - x) + s * (wy - y), 9),
                        round(-s * (wx - x) + c * (wy - y), 9)))
    half_l, half_d = robot.wheelbase_m / 2, robot.track_width_m / 2
    assert sorted(corners) == sorted((round(sx * half_l, 9), round(sy * half_d, 9))
                                     for sx in (1, -1) for sy in (1, -1))


def test_the_gains_are_the_tables_row(recorded: Any) -> None:
    from omr_fw.bake import bake
    from omr_fw.config import Config, replace

    report, path = recorded
    _, msgs = read(path)
    tables = bake(replace(Config(), "controller", rate_hz=10.0))
    rows = {t: m["row"] for t, m in msgs["/firmware/errors"]}
    gains = msgs["/controller/gains"]
    assert [t for t, _ in gains] == [t for t, r in sorted(rows.items()) if r >= 0]
    assert len(gains) >= report["running_ticks"]
    for t, g in gains:
        r = rows[t]
        assert (g["tick"], g["row"]) == (t // PERIOD_NS, r)
        assert [g["k1_1_s"], g["k2_1_s"], g["k3_1_s"]] == [
            float(tables.column(name)[r]) for name in ("k1_1_s", "k2_1_s", "k3_1_s")]
    assert len({g["k1_1_s"] for _, g in gains}) > 10          # K(t) varies along the path
