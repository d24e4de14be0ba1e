"""A waypoint stop that waits for the host, in SIL on the simulated clock.

The mission (improved design, waypoints with ``[x, y, "host"]`` at the fourth) comes to rest at
that stop and holds in WAITING_AT_STOP, however long, until the host on the rig's third node
sends Resume; then it goes on from the same row and finishes within its tracking bars.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import can
import pytest

from hil.angles import wrap_angle_rad
from hil.plant_config import load_plant
from hil.sil import Rig
from omr_fw.bake import bake
from omr_fw.config import load_config
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.host_link import HostCommandTransmitter
from omr_fw.runtime.states import Fault, State

DB = load_dbc()
WAYPOINTS = '[[0, 0], [0.6, 0.15], [1.2, 0], [1.8, 0.3, "host"], [1.2, 0.7], [0.4, 0.6]]'
STOP = (1.8, 0.3)
BAR_M = 0.005
BAR_DEG = 0.2


class Mission:
    def __init__(self, *overrides: str) -> None:
        self.cfg = load_config(None, ["controller.design=improved",
                                      f"trajectory.waypoints={WAYPOINTS}", *overrides])
        self.tables = bake(self.cfg)
        self.rig = Rig(self.cfg, load_plant("default"), self.tables, with_node=True)
        self.tx = HostCommandTransmitter(DB)
        self.k = 0
        self.heartbeat_every = 0
        self.worst_m = self.worst_deg = 0.0

    def send(self, code: int) -> None:
        fid, data = self.tx.command_frame(code)
        assert self.rig.bus_node is not None
        self.rig.bus_node.send(can.Message(arbitration_id=fid, data=bytes(data),
                                           is_extended_id=False))

    def run(self, ticks: int, until: State | None = None) -> None:
        fw = self.rig.fw
        cols = self.rig.cols
        for _ in range(ticks):
            if self.heartbeat_every and self.k % self.heartbeat_every == 0:
                self.send(self.tx.codes.heartbeat)
            self.rig.step(self.k)
            self.k += 1
            if fw.sm.state == State.RUNNING:
                tr = self.rig.emu.truth
                self.worst_m = max(self.worst_m, math.hypot(tr.x_m - cols["x_m"][fw.row],
                                                            tr.y_m - cols["y_m"][fw.row]))
                self.worst_deg = max(self.worst_deg, abs(math.degrees(wrap_angle_rad(
                    tr.phi_rad - cols["phi_rad"][fw.row]))))
            if fw.sm.state == until:
                return

    def waiting(self) -> None:
        self.rig.fw.request_autostart()
        self.run(self.tables.n_rows + 300, until=State.WAITING_AT_STOP)
        assert self.rig.fw.sm.state == State.WAITING_AT_STOP


@pytest.fixture
def mission() -> Iterator[Mission]:
    m = Mission()
    yield m
    m.rig.shutdown()


def test_it_waits_at_the_stop_without_the_host_then_goes_on_and_finishes(
        mission: Mission) -> None:
    mission.waiting()
    fw, rig = mission.rig.fw, mission.rig
    (row,) = mission.tables.header["host_stop_rows"]
    assert fw.paused_row == row
    mission.run(1000)                                    # 10 s simulated, nothing sent
    assert fw.sm.state == State.WAITING_AT_STOP
    assert fw.enable_sent                                # holding
    assert rig.robot_speed_m_s() < 1e-3
    tr = rig.emu.truth
    assert math.hypot(tr.x_m - STOP[0], tr.y_m - STOP[1]) < BAR_M
    mission.send(mission.tx.codes.resume)
    mission.run(1)
    assert fw.sm.state == State.RUNNING
    assert fw.row == row
    mission.run(mission.tables.n_rows, until=State.FINISHED)
    assert fw.sm.state == State.FINISHED
    assert fw.sm.fault == Fault.NONE
    assert mission.worst_m <= BAR_M
    assert mission.worst_deg <= BAR_DEG


def test_stop_while_waiting_aborts(mission: Mission) -> None:
    mission.waiting()
    mission.run(200)
    mission.send(mission.tx.codes.stop)
    mission.run(5)
    assert mission.rig.fw.sm.state == State.IDLE
    assert not mission.rig.fw.enable_sent
    mission.run(300)
    assert mission.rig.fw.sm.state == State.IDLE          # the next Start begins at row 0


def test_the_host_deadman_while_waiting_faults_and_never_moves_the_robot() -> None:
    m = Mission("monitor.host_heartbeat_timeout_s=0.5")
    try:
        m.heartbeat_every = 10
        m.waiting()
        m.run(300)                                        # heartbeats: it just waits
        assert m.rig.fw.sm.state == State.WAITING_AT_STOP
        m.heartbeat_every = 0                             # the host goes silent
        tr = m.rig.emu.truth
        x0, y0 = tr.x_m, tr.y_m
        top = 0.0
        for _ in range(200):
            m.run(1)
            top = max(top, m.rig.robot_speed_m_s())
        assert (m.rig.fw.sm.state, m.rig.fw.sm.fault) == (State.FAULT, Fault.HOST_TIMEOUT)
        assert not m.rig.fw.enable_sent
        assert top < 1e-3
        tr = m.rig.emu.truth
        assert math.hypot(tr.x_m - x0, tr.y_m - y0) < 1e-4
    finally:
        m.rig.shutdown()
