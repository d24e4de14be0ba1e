"""Velocity mode in SIL: a scripted host drives, the emulator's ground truth moves as commanded.

The host sends HostVelocity every 50 ms (its DBC cycle) from the rig's third node; the truth is
the emulator's plant, which the firmware never sees.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from functools import cache

import can
import pytest

from hil.plant_config import load_plant
from hil.sil import Rig
from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.host_velocity import HostVelocityTransmitter
from omr_fw.runtime.states import Fault, State
from omr_fw.tables import Tables

DB = load_dbc()
ON = "drive.velocity_mode=true"
#: Ticks between two HostVelocity frames (50 ms at 100 Hz).
EVERY = 5


@cache
def setup(*overrides: str) -> tuple[Config, Tables]:
    cfg = load_config(None, list(overrides))
    return cfg, bake(cfg)


class Drive:
    """A rig with a host that sends one velocity until ``until_tick``, then falls silent."""

    def __init__(self, *overrides: str) -> None:
        self.cfg, tables = setup(*overrides)
        self.rig = Rig(self.cfg, load_plant("default"), tables, with_node=True)
        self.tx = HostVelocityTransmitter(DB)
        self.k = 0

    def run(self, ticks: int, velocity: tuple[float, float, float] | None) -> None:
        rig = self.rig
        for _ in range(ticks):
            if velocity is not None and self.k % EVERY == 0:
                fid, data = self.tx.velocity_frame(*velocity)
                assert rig.bus_node is not None
                rig.bus_node.send(can.Message(arbitration_id=fid, data=bytes(data),
                                              is_extended_id=False))
            rig.step(self.k)
            self.k += 1

    def settle(self) -> None:
        """Let pose and feedback become fresh before the host starts."""
        self.run(20, None)

    @property
    def state(self) -> State:
        return self.rig.fw.sm.state


@pytest.fixture
def drive() -> Iterator[Drive]:
    d = Drive(ON)
    yield d
    d.rig.shutdown()


def test_the_truth_moves_forward_as_commanded_and_stops_after_the_deadman(drive: Drive) -> None:
    drive.settle()
    x0, y0, phi0 = (drive.rig.emu.truth.x_m, drive.rig.emu.truth.y_m,
                    drive.rig.emu.truth.phi_rad)
    drive.run(150, (0.2, 0.0, 0.0))
    assert drive.state == State.VELOCITY
    tr = drive.rig.emu.truth
    assert tr.vx_m_s == pytest.approx(0.2, abs=0.01)
    assert tr.vy_m_s == pytest.approx(0.0, abs=0.005)
    assert tr.omega_rad_s == pytest.approx(0.0, abs=0.01)
    last_frame_tick = drive.k - EVERY
    timeout_ticks = round(drive.cfg.drive.velocity_timeout_s / drive.cfg.period_s)
    stopping_at = -1
    for _ in range(150):
        drive.run(1, None)
        if stopping_at < 0 and drive.state == State.STOPPING:
            stopping_at = drive.k - 1
    assert stopping_at - last_frame_tick == timeout_ticks + 1
    assert drive.state == State.IDLE
    assert drive.rig.fw.sm.fault == Fault.NONE
    assert drive.rig.robot_speed_m_s() < 1e-3
    tr = drive.rig.emu.truth
    dx, dy = tr.x_m - x0, tr.y_m - y0
    # 1.5 s at 0.2 m/s, a 0.4 s ramp up (0.5 m/s²), 0.2 s of deadman, a short ramp down.
    assert math.hypot(dx, dy) == pytest.approx(0.2 * 1.5 - 0.04 + 0.2 * 0.2, abs=0.03)
    along = math.atan2(dy, dx) - phi0
    assert abs(math.remainder(along, math.tau)) < math.radians(1.0)
    assert abs(tr.phi_rad - phi0) < math.radians(0.5)


def test_a_rotation_turns_the_truth_by_the_commanded_angle(drive: Drive) -> None:
    drive.settle()
    phi0 = drive.rig.emu.truth.phi_rad
    drive.run(200, (0.0, 0.0, 0.5))
    assert drive.rig.emu.truth.omega_rad_s == pytest.approx(0.5, abs=0.02)
    drive.run(100, None)
    assert drive.state == State.IDLE
    # 2 s at 0.5 rad/s less the 0.25 s ramp up (2 rad/s²), plus the deadman's 0.2 s.
    turned = drive.rig.emu.truth.phi_rad - phi0
    assert turned == pytest.approx(0.5 * 2.0 - 0.5 * 0.25 / 2 + 0.5 * 0.2, abs=0.05)


def test_requests_beyond_the_limits_are_clamped(drive: Drive) -> None:
    drive.settle()
    limit = drive.cfg.drive.max_speed_m_s
    peak = 0.0
    for _ in range(20):
        drive.run(10, (3.0, 3.0, 0.0))
        tr = drive.rig.emu.truth
        peak = max(peak, math.hypot(tr.vx_m_s, tr.vy_m_s))
    assert drive.state == State.VELOCITY
    assert peak == pytest.approx(limit, abs=0.01)
    tr = drive.rig.emu.truth
    assert tr.vx_m_s == pytest.approx(tr.vy_m_s, abs=0.005)    # direction kept


def test_the_wheel_limit_saturates_jointly() -> None:
    d = Drive(ON, "drive.max_speed_m_s=3.0", "drive.max_omega_rad_s=6.0",
              "drive.accel_m_s2=10.0", "drive.alpha_rad_s2=50.0")
    try:
        d.settle()
        d.run(200, (3.0, 0.0, 3.0))
        assert d.state == State.VELOCITY
        cmd = d.rig.fw.cmd_rad_s
        limit = d.cfg.limits.wheel_speed_limit_rad_s
        assert max(abs(c) for c in cmd) == pytest.approx(limit)
        vx, _vy, om = d.rig.fw.velocity.body
        assert om / vx == pytest.approx(1.0, rel=1e-6)     # the requested ratio kept
    finally:
        d.rig.shutdown()


def test_with_velocity_mode_off_frames_are_rejected_and_nothing_moves() -> None:
    d = Drive()
    try:
        d.settle()
        d.run(100, (0.2, 0.0, 0.0))
        assert d.state == State.IDLE
        assert d.rig.fw.enable_sent is False
        assert d.rig.fw.inbox.counters["unhandled_id"] == 100 // EVERY
        assert d.rig.robot_speed_m_s() < 1e-6
    finally:
        d.rig.shutdown()


def test_a_replayed_frame_does_not_keep_the_robot_moving(drive: Drive) -> None:
    drive.settle()
    drive.run(50, (0.2, 0.0, 0.0))
    assert drive.state == State.VELOCITY
    fid, data = drive.tx.velocity_frame(0.2, 0.0, 0.0)
    rig = drive.rig
    assert rig.bus_node is not None
    for _ in range(30):
        rig.bus_node.send(can.Message(arbitration_id=fid, data=bytes(data),
                                      is_extended_id=False))
        drive.run(EVERY, None)
    assert drive.state == State.IDLE
    assert rig.fw.inbox.counters["repeated"] >= 28
    assert rig.fw.sm.fault == Fault.NONE
