"""Go to start in SIL: from an offset start pose to the mission's start, then the mission.

The plant's start offset (``plant.start_offset_*``, the campaigns' knob) puts the robot away
from the start; the host on the rig's third node sends GoToStart, then Start. Everything on the
simulated clock; speeds and poses from the emulator's ground truth.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from typing import Any

import can
import pytest

from hil.angles import wrap_angle_rad
from hil.faults import Injection, parse_injection
from hil.plant_config import load_plant
from hil.sil import Rig
from omr_fw.bake import bake
from omr_fw.config import load_config
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.host_link import HostCommandTransmitter
from omr_fw.runtime.states import Fault, Refusal, State

DB = load_dbc()
#: The issue's tracking bars for a mission on the default plant.
BAR_M = 0.005
BAR_DEG = 0.2


class Field:
    """A rig whose robot stands at (dx, dy, dφ) from the start, in the start's frame."""

    def __init__(self, dx_m: float, dy_m: float, dphi_deg: float, *overrides: str,
                 inject: Sequence[Injection] = ()) -> None:
        self.cfg = load_config(None, ["controller.design=improved", "go_to_start.enabled=true",
                                      *overrides])
        plant = dataclasses.replace(load_plant("default"), start_offset_x_m=dx_m,
                                    start_offset_y_m=dy_m, start_offset_deg=dphi_deg)
        self.tables = bake(self.cfg)
        self.rig = Rig(self.cfg, plant, self.tables, with_node=True, inject=inject)
        self.tx = HostCommandTransmitter(DB)
        self.k = 0
        #: Largest ground-truth translational speed seen [m/s], and yaw rate [rad/s].
        self.top_m_s = 0.0
        self.top_rad_s = 0.0
        self.states: list[State] = []

    def send(self, code: int) -> None:
        fid, data = self.tx.command_frame(code)
        assert self.rig.bus_node is not None
        self.rig.bus_node.send(can.Message(arbitration_id=fid, data=bytes(data),
                                           is_extended_id=False))

    def run(self, ticks: int, until: State | None = None) -> None:
        for _ in range(ticks):
            self.rig.step(self.k)
            self.k += 1
            tr = self.rig.emu.truth
            self.top_m_s = max(self.top_m_s, math.hypot(tr.vx_m_s, tr.vy_m_s))
            self.top_rad_s = max(self.top_rad_s, abs(tr.omega_rad_s))
            state = self.rig.fw.sm.state
            if not self.states or self.states[-1] != state:
                self.states.append(state)
            if state == until:
                return

    def off_start(self) -> tuple[float, float]:
        """The ground truth's distance [m] and heading error [deg] to the start pose."""
        tr = self.rig.emu.truth
        x0, y0, phi0 = self.rig.start_pose
        return (math.hypot(tr.x_m - x0, tr.y_m - y0),
                abs(math.degrees(wrap_angle_rad(tr.phi_rad - phi0))))

    def close(self) -> None:
        self.rig.shutdown()


def test_go_to_start_reaches_the_start_slowly_then_the_mission_tracks_within_its_bars() -> None:
    f = Field(-0.8, 0.4, 40.0)
    try:
        f.run(100)                                  # pose and feedback fresh
        assert f.off_start()[0] > 0.85
        f.send(f.tx.codes.go_to_start)
        f.run(6000, until=State.IDLE)
        assert f.states[-4:] == [State.ARMED, State.GOING_TO_START, State.STOPPING, State.IDLE]
        dist_m, head_deg = f.off_start()
        assert dist_m <= f.cfg.start.position_tolerance_m
        assert head_deg <= f.cfg.start.heading_tolerance_deg
        assert dist_m <= BAR_M                      # arrived within the mission's bars
        assert head_deg <= BAR_DEG
        assert f.top_m_s <= f.cfg.go_to_start.speed_m_s * 1.001
        assert f.top_rad_s <= f.cfg.go_to_start.omega_rad_s * 1.001
        assert not f.rig.fw.enable_sent             # holds in IDLE, motors off, ready
        f.run(50)
        f.send(f.tx.codes.start)
        worst_m = worst_deg = 0.0
        cols = f.rig.cols
        for _ in range(f.tables.n_rows + 500):
            f.run(1)
            fw = f.rig.fw
            if fw.sm.state == State.RUNNING:
                tr = f.rig.emu.truth
                worst_m = max(worst_m, math.hypot(tr.x_m - cols["x_m"][fw.row],
                                                  tr.y_m - cols["y_m"][fw.row]))
                worst_deg = max(worst_deg, abs(math.degrees(wrap_angle_rad(
                    tr.phi_rad - cols["phi_rad"][fw.row]))))
            elif fw.sm.state not in (State.IDLE, State.ARMED):
                break
        assert f.rig.fw.sm.state == State.FINISHED
        assert f.rig.fw.sm.fault == Fault.NONE
        assert worst_m <= BAR_M
        assert worst_deg <= BAR_DEG
    finally:
        f.close()


def test_go_to_start_farther_than_the_limit_is_refused_and_nothing_moves() -> None:
    f = Field(2.2, 0.0, 0.0)
    try:
        f.run(100)
        f.send(f.tx.codes.go_to_start)
        f.run(200)
        assert f.rig.fw.sm.state == State.IDLE
        assert f.rig.fw.sm.refusal == Refusal.START_TOO_FAR
        assert f.top_m_s < 1e-6
        assert not f.rig.fw.enable_sent
    finally:
        f.close()


def test_stop_interrupts_go_to_start() -> None:
    f = Field(-0.8, 0.0, 0.0)
    try:
        f.run(100)
        f.send(f.tx.codes.go_to_start)
        f.run(300)
        assert f.rig.fw.sm.state == State.GOING_TO_START
        assert f.rig.robot_speed_m_s() > 0.05
        f.send(f.tx.codes.stop)
        f.run(100)
        assert f.rig.fw.sm.state == State.IDLE
        assert f.rig.fw.sm.fault == Fault.NONE
        assert not f.rig.fw.enable_sent
        assert f.rig.robot_speed_m_s() < 1e-3
        assert f.off_start()[0] > 0.3               # it stopped on the way
    finally:
        f.close()


@pytest.mark.parametrize(("loss", "fault"), [("pose-loss", Fault.POSE_TIMEOUT),
                                             ("feedback-loss", Fault.FEEDBACK_TIMEOUT)])
def test_a_source_lost_during_go_to_start_faults(loss: str, fault: Fault) -> None:
    f = Field(-0.8, 0.0, 0.0, inject=[parse_injection(f"{loss}:at=3,for=2")])
    try:
        f.run(100)
        f.send(f.tx.codes.go_to_start)
        f.run(150)                                  # 2.5 s: under way
        assert f.rig.fw.sm.state == State.GOING_TO_START
        f.run(100)                                  # the source is lost from 3 s
        assert f.rig.fw.sm.state == State.FAULT
        assert f.rig.fw.sm.fault == fault
        assert not f.rig.fw.enable_sent
    finally:
        f.close()


def test_a_host_that_falls_silent_during_go_to_start_faults_host_timeout() -> None:
    """The host deadman (``monitor.host_heartbeat_timeout_s``) acts on the way to the start."""
    f = Field(-0.8, 0.0, 0.0, "monitor.host_heartbeat_timeout_s=0.5")
    try:
        for _ in range(10):                         # the host keeps its heartbeat up
            f.send(f.tx.codes.heartbeat)
            f.run(10)
        f.send(f.tx.codes.go_to_start)
        for _ in range(15):                         # 1.5 s under way, host alive
            f.run(10)
            f.send(f.tx.codes.heartbeat)
        assert f.rig.fw.sm.state == State.GOING_TO_START
        moving_m_s = f.rig.robot_speed_m_s()
        assert moving_m_s > 0.05
        f.run(49)                                   # silent for less than the timeout
        assert f.rig.fw.sm.state == State.GOING_TO_START
        f.run(10)                                   # and past it
        assert f.rig.fw.sm.state == State.FAULT
        assert f.rig.fw.sm.fault == Fault.HOST_TIMEOUT
        assert not f.rig.fw.enable_sent
    finally:
        f.close()


@pytest.mark.parametrize(("overrides", "refusal"), [
    (("go_to_start.enabled=false",), Refusal.GO_TO_START_OFF),
    (("pose.source=odometry",), Refusal.NEEDS_ABSOLUTE_POSE)])
def test_go_to_start_off_or_on_odometry_is_refused(overrides: tuple[str, ...],
                                                   refusal: Refusal) -> None:
    f = Field(-0.5, 0.0, 0.0, *overrides)
    try:
        f.run(100)
        f.send(f.tx.codes.go_to_start)
        f.run(100)
        assert (f.rig.fw.sm.state, f.rig.fw.sm.refusal) == (State.IDLE, refusal)
        assert f.top_m_s < 1e-6
    finally:
        f.close()


OFFSET = ("--set", "plant.start_offset_x_m=-0.6", "--set", "plant.start_offset_y_m=0.3",
          "--set", "plant.start_offset_deg=-25")


def test_sim_go_to_start_reports_the_way_and_the_mission(cli: Any) -> None:
    res = cli("sim", "--go-to-start", "--design", "improved", "--set",
              "go_to_start.enabled=true", *OFFSET, "--json")
    assert res.code == 0, res.err
    report = json.loads(res.out)
    way = report["go_to_start"]
    assert way["outcome"] == "done"
    assert way["from_m"] == pytest.approx(math.hypot(0.6, 0.3), abs=1e-3)
    assert way["arrived_m"] <= BAR_M
    assert way["max_speed_m_s"] <= 0.1 * 1.001
    assert report["outcome"] == "finished"
    assert report["max_pos_err_m"] <= BAR_M
    assert report["max_heading_err_deg"] <= BAR_DEG


def test_sim_go_to_start_says_why_it_was_refused(cli: Any) -> None:
    res = cli("sim", "--go-to-start", "--set", "go_to_start.enabled=true", "--set",
              "plant.start_offset_x_m=-2.5")
    assert res.code != 0
    assert ("go to start: from 2.500 m, 0.0 deg off the start: refused start_too_far"
            in res.out.splitlines())
    assert res.err.strip().splitlines()[-1].startswith("error: ")
