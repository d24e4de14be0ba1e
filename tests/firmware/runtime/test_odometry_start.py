"""Start without an absolute pose: only the operator's StartAtStartPose places the robot.

With ``pose.source = "odometry"`` the firmware cannot know where the robot stands. A plain
Start is refused there (NeedsStartAtStartPose, however often it is sent); StartAtStartPose, the
operator's assertion, seeds the estimate at the start pose. With a pose source the assertion
does not override the measured pose.
"""

from __future__ import annotations

import math
from functools import cache
from typing import Any

import can
import pytest

from hil.faults import parse_injection
from hil.plant_config import load_plant
from hil.sil import Rig, honest_at_start
from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.protocol.codec import build_codecs
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.host_link import HostCommandTransmitter
from omr_fw.runtime.states import Refusal, State
from omr_fw.tables import Tables

DB = load_dbc()
CODECS = build_codecs(DB)


@cache
def setup(source: str) -> tuple[Config, Tables]:
    cfg = load_config(None, [f"pose.source={source}"])
    return cfg, bake(cfg)


class Session:
    """A rig with a host node, stepped tick by tick."""

    def __init__(self, source: str, *plant_overrides: str, inject: str = "") -> None:
        cfg, tables = setup(source)
        self.rig = Rig(cfg, load_plant("default", list(plant_overrides)), tables,
                       with_node=True, inject=[parse_injection(inject)] if inject else [])
        self.tx = HostCommandTransmitter(DB, CODECS)
        self.k = 0
        self.steps(30)

    def steps(self, n: int) -> None:
        for _ in range(n):
            self.rig.step(self.k)
            self.k += 1

    def send(self, name: str) -> None:
        code = {v: c for c, v in self.tx.codes.names.items()}[name]
        fid, data = self.tx.command_frame(code)
        assert self.rig.bus_node is not None
        self.rig.bus_node.send(can.Message(arbitration_id=fid, data=bytes(data),
                                           is_extended_id=False))
        self.steps(20)          # longer than monitor.host_command_interval_s (10 ticks)


@pytest.mark.parametrize("offset_m", [0.0, 5.0])
def test_a_plain_start_without_a_pose_is_refused_every_time(offset_m: float) -> None:
    """The review's cases, no pose frame on the bus: at the start the first Start was refused
    FarFromStart, and a second one was accepted from anywhere (5 m off: the path's shape
    driven 5 m away)."""
    s = Session("odometry", f"plant.start_offset_x_m={offset_m}",
                inject="pose-loss:at=0,for=100")
    try:
        fw = s.rig.fw
        for _ in range(3):
            s.send("Start")
            assert fw.sm.state == State.IDLE
            assert fw.sm.refusal == Refusal.NEEDS_START_AT_START_POSE
            assert not fw.enable_sent
    finally:
        s.rig.shutdown()


def test_start_at_start_pose_runs_the_mission_from_the_start() -> None:
    s = Session("odometry")
    try:
        fw = s.rig.fw
        s.send("StartAtStartPose")
        assert fw.sm.state == State.RUNNING
        s.steps(300)
        tr = s.rig.emu.truth
        assert math.hypot(fw.est.x_m - tr.x_m, fw.est.y_m - tr.y_m) < 0.05
        assert math.hypot(fw.ctrl.e_xr_m, fw.ctrl.e_yr_m) < 0.2
    finally:
        s.rig.shutdown()


def test_a_fresh_pose_sample_must_agree_with_the_assertion() -> None:
    s = Session("odometry", "plant.start_offset_x_m=5")
    try:
        s.send("StartAtStartPose")
        assert s.rig.fw.sm.state == State.IDLE
        assert s.rig.fw.sm.refusal == Refusal.FAR_FROM_START
    finally:
        s.rig.shutdown()


def test_without_a_pose_the_assertion_is_all_there_is() -> None:
    """What this cannot stop: an operator who asserts the start pose wrongly. The robot then
    drives the path's shape from where it stands (SECURITY.md)."""
    s = Session("odometry", "plant.start_offset_x_m=5", inject="pose-loss:at=0,for=100")
    try:
        s.send("StartAtStartPose")
        assert s.rig.fw.sm.state == State.RUNNING
    finally:
        s.rig.shutdown()


def test_with_a_pose_source_the_assertion_does_not_override_the_pose() -> None:
    s = Session("pose_frame", "plant.start_offset_x_m=5")
    try:
        fw = s.rig.fw
        for name in ("StartAtStartPose", "Start", "StartAtStartPose"):
            s.send(name)
            assert fw.sm.state == State.IDLE
            assert fw.sm.refusal == Refusal.FAR_FROM_START
    finally:
        s.rig.shutdown()


def test_autostart_with_the_assertion_starts_in_odometry_mode() -> None:
    cfg, tables = setup("odometry")
    for at_start, want in ((True, State.RUNNING), (False, State.IDLE)):
        rig = Rig(cfg, load_plant("default"), tables)
        try:
            rig.fw.request_autostart(at_start=at_start)
            for k in range(100):
                rig.step(k)
            assert rig.fw.sm.state == want
        finally:
            rig.shutdown()


def test_the_simulation_asserts_the_start_only_when_it_is_true() -> None:
    cfg = Config()
    assert honest_at_start(cfg, load_plant("default"))
    assert honest_at_start(cfg, load_plant("default", ["plant.start_offset_y_m=0.1"]))
    assert not honest_at_start(cfg, load_plant("default", ["plant.start_offset_x_m=5"]))
    assert not honest_at_start(cfg, load_plant("default", ["plant.start_offset_deg=20"]))


def test_host_start_at_start_sends_start_at_start_pose(cli: Any) -> None:
    channel = "omr-test-host-start-at-start"
    with can.Bus(interface="virtual", channel=channel) as listener:
        result = cli("host", "start", "--at-start", "-i", "virtual", "-c", channel)
        assert result.code == 0, result.err
        assert "StartAtStartPose" in result.out
        m = listener.recv(timeout=1.0)
    assert m is not None
    msg = DB.get_message_by_name("HostCommand")
    assert msg.decode(bytes(m.data), decode_choices=True)["Host_Command"] == "StartAtStartPose"


def test_run_autostart_without_a_pose_needs_the_assertion(cli: Any) -> None:
    res = cli("run", "-i", "virtual", "-c", "x", "--autostart", "--set",
              "pose.source=odometry")
    assert res.code == 2
    assert res.err.startswith("error: ")
    assert "--assume-at-start" in res.err
    res = cli("run", "-i", "virtual", "-c", "x", "--assume-at-start")
    assert res.code == 2
    assert "--autostart" in res.err
