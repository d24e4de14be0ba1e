"""The ODrive CAN Simple backend: frames at byte level, feedback, enabled/faulted, and the loop.

Expected frames are built here with ``struct`` from ODrive's documented layout (not with the
firmware's packers); the loop tests run the real :class:`~omr_fw.runtime.firmware.Firmware` on
python-can's virtual bus against a scripted drive in the test.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import struct
from typing import Any

import can
import pytest

from omr_fw.config import Config, replace
from omr_fw.errors import ConfigError
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.e2e import RxStatus
from omr_fw.protocol.motor_link import MOTOR_PROTOCOLS, open_motor_link
from omr_fw.protocol.odrive.layout import load_odrive_dbc
from omr_fw.protocol.odrive.motors import OdriveMotorLink

NODES = (1, 2, 3, 4)
HEARTBEAT, ESTOP, SET_STATE, ENCODER, SET_MODE, SET_VEL, CLEAR = 1, 2, 7, 9, 0x0B, 0x0D, 0x18


def fid(node: int, cmd: int) -> int:
    return node << 5 | cmd


def beat(error: int, state: int) -> bytes:
    return struct.pack("<IB3x", error, state)


def estimates(pos_turns: float, vel_turns_s: float) -> bytes:
    return struct.pack("<ff", pos_turns, vel_turns_s)


def odrive_cfg(**motors: Any) -> Config:
    cfg = replace(Config(), "motors", protocol="odrive", **motors)
    wheels = cfg.wheels
    return dataclasses.replace(cfg, wheels=dataclasses.replace(
        wheels, w2=dataclasses.replace(wheels.w2, direction=-1, gear_ratio=4.0),
        w3=dataclasses.replace(wheels.w3, gear_ratio=10.0)))


def make_link(**motors: Any) -> OdriveMotorLink:
    link = open_motor_link("odrive", load_dbc(), None, odrive_cfg(**motors))
    assert isinstance(link, OdriveMotorLink)
    return link


def frames(seq: Any) -> list[tuple[int, bytes]]:
    return [(i, bytes(d)) for i, d in seq]


def test_odrive_is_a_configured_backend() -> None:
    assert "odrive" in MOTOR_PROTOCOLS
    link = make_link()
    assert link.frames_per_tick == 4
    assert link.per_tick_messages == tuple(f"Node{n}_Set_Input_Vel" for n in NODES)
    assert set(link.frame_ids) == {fid(n, c) for n in NODES for c in (HEARTBEAT, ENCODER)}


def test_setpoints_are_motor_turns_per_second_through_gear_and_direction() -> None:
    link = make_link()
    w = (2.0 * math.pi, 1.0, -3.0, 0.0)
    got = frames(link.setpoint_frames(w))
    turns = (1.0, 1.0 * 4.0 * -1 / (2 * math.pi), -3.0 * 10.0 / (2 * math.pi), 0.0)
    assert got == [(fid(n, SET_VEL), struct.pack("<ff", t, 0.0)) for n, t in zip(NODES, turns,
                                                                                 strict=True)]
    cantools_vel = load_odrive_dbc("0.6").get_message_by_name("Node2_Set_Input_Vel")
    assert got[1][1] == cantools_vel.encode({"Input_Vel": turns[1], "Input_Torque_FF": 0.0})


@pytest.mark.parametrize(("fw", "clear_payload"), [("0.6", b"\x00"), ("0.5", b"")])
def test_arm_disarm_and_clear_at_byte_level(fw: str, clear_payload: bytes) -> None:
    link = make_link(odrive_firmware=fw, node_ids=(5, 9, 33, 63), odrive_input_mode="vel_ramp")
    nodes = (5, 9, 33, 63)
    modes = [(fid(n, SET_MODE), struct.pack("<II", 2, 2)) for n in nodes]
    closed = [(fid(n, SET_STATE), struct.pack("<I4x", 8)) for n in nodes]
    idle = [(fid(n, SET_STATE), struct.pack("<I4x", 1)) for n in nodes]
    zero = [(fid(n, SET_VEL), struct.pack("<ff", 0.0, 0.0)) for n in nodes]
    clears = [(fid(n, CLEAR), clear_payload) for n in nodes]
    assert frames(link.arm_frames()) == modes + closed
    assert frames(link.arm_frames()) == closed          # a repeat: all four still idle
    for i, n in enumerate(nodes):
        assert link.accept(fid(n, HEARTBEAT), beat(0x800 if i == 1 else 0, 8 if i == 2 else 1),
                           0) == RxStatus.OK
    assert frames(link.arm_frames()) == [closed[0], closed[3]]   # not in closed loop nor error
    assert frames(link.disarm_frames()) == zero + idle
    assert frames(link.disarm_frames(clear_fault=True)) == clears + zero + idle
    assert frames(link.arm_frames(clear_fault=True)) == clears + modes + closed
    estops = [(fid(n, ESTOP), b"") for n in nodes]
    assert frames(link.disarm_frames(estop=True)) == estops + zero + idle
    assert frames(link.disarm_frames(clear_fault=True, estop=True)) == estops + zero + idle
    assert link.tx_lengths[fid(5, ESTOP)] == 0
    assert link.tx_lengths[fid(5, CLEAR)] == len(clear_payload)


def test_feedback_is_wheel_rad_s_and_motor_counts() -> None:
    link = make_link()
    assert link.accept(fid(2, ENCODER), estimates(2.5, 4.0), 7) == RxStatus.OK
    assert link.speed_rad_s[1] == pytest.approx(4.0 * 2 * math.pi / 4.0 * -1)
    assert link.position_counts[1] == round(2.5 * 4096)
    assert link.rx_tick == [-1, 7, -1, -1]
    assert link.accept(fid(3, ENCODER), estimates(-5000.25, 1.0), 8) == RxStatus.OK
    assert link.position_counts[2] == ((round(-5000.25 * 4096) + (1 << 23)) % (1 << 24)) - (
        1 << 23)                                           # wraps like W<n>_Position
    assert link.accept(fid(1, ENCODER), estimates(math.nan, 1.0), 9) == RxStatus.OUT_OF_RANGE
    assert link.accept(fid(1, ENCODER), estimates(0.0, math.inf), 9) == RxStatus.OUT_OF_RANGE
    assert link.accept(fid(1, ENCODER), b"\x00" * 7, 9) == RxStatus.BAD_LENGTH
    assert link.accept(fid(1, HEARTBEAT), b"", 9) == RxStatus.BAD_LENGTH
    assert link.accept(fid(7, ENCODER), estimates(0.0, 0.0), 9) == RxStatus.UNKNOWN_ID
    assert link.rx_tick == [-1, 7, 8, -1]


def test_enabled_needs_four_fresh_closed_loop_heartbeats_without_error() -> None:
    link = make_link()                       # 100 Hz loop, 100 ms heartbeat: stale after 30 ticks
    assert link.heartbeat_limit_ticks == 30
    assert not link.motors_enabled()
    for n in NODES[:3]:
        link.accept(fid(n, HEARTBEAT), beat(0, 8), 0)
    assert not link.motors_enabled()         # one drive never reported
    link.accept(fid(4, HEARTBEAT), beat(0, 8), 0)
    assert link.motors_enabled()
    assert not link.motors_faulted()
    for n in NODES:
        link.accept(fid(n, ENCODER), estimates(0.0, 0.0), 30)
    assert link.motors_enabled()
    link.accept(fid(1, ENCODER), estimates(0.0, 0.0), 31)
    assert not link.motors_enabled()         # the encoder goes on, the heartbeats stopped
    for n in NODES:
        link.accept(fid(n, HEARTBEAT), beat(0, 8), 31)
    assert link.motors_enabled()
    link.accept(fid(3, HEARTBEAT), beat(0x01000000, 1), 32)
    assert not link.motors_enabled()
    assert link.motors_faulted()
    assert link.describe_fault() == "wheel 3 (node 3): axis error 0x01000000, state IDLE"


def test_a_node_id_that_holds_the_firmwares_own_frames_is_refused() -> None:
    with pytest.raises(ConfigError) as err:
        make_link(node_ids=(0, 2, 3, 4))
    assert str(err.value) == ("node 0 owns IDs 0x000..0x01F, which hold this firmware's "
                              "HostCommand (0x010): the drive would take it for command 0x10; "
                              "choose another node ID, motors.node_ids")
    with pytest.raises(ConfigError, match=r"node 24 owns IDs 0x300\.\.0x31F"):
        make_link(node_ids=(1, 2, 3, 24))


def _peak_bytes(call: Any, arg: Any) -> int:
    """Peak traced memory above the start while ``call(arg)`` runs 1000 times."""
    import tracemalloc

    for _ in range(10):
        call(arg)
    tracemalloc.start()
    try:
        call(arg)
        base, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        for _ in range(1000):
            call(arg)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak - base


def test_setpoint_frames_allocate_nothing() -> None:
    """No more peak memory than a call that does nothing: no buffer, tuple or list per call."""
    link = make_link()
    w = [0.1, -0.2, 0.3, 4.0]
    extra = _peak_bytes(link.setpoint_frames, w) - _peak_bytes(len, w)
    assert extra < 56, extra            # an empty bytearray alone is 56 bytes


# -- the loop through the backend ------------------------------------------------------------

class ScriptedDrives:
    """Four axes that answer state requests (unless refusing) and report heartbeat and encoder."""

    def __init__(self, channel: str, *, refuse: bool = False) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.state = dict.fromkeys(NODES, 1)
        self.error = dict.fromkeys(NODES, 0)
        self.refuse = refuse
        self.vel = dict.fromkeys(NODES, 0.0)
        self.seen: list[tuple[int, bytes]] = []

    def answer(self, k: int) -> None:
        while (msg := self.bus.recv(0)) is not None:
            self.seen.append((msg.arbitration_id, bytes(msg.data)))
            node, cmd = msg.arbitration_id >> 5, msg.arbitration_id & 31
            if node in self.state and cmd == SET_STATE:
                want = struct.unpack_from("<I", msg.data)[0]
                if want == 1 or (not self.refuse and not self.error[node]):
                    self.state[node] = want
            if node in self.state and cmd == ESTOP:
                self.error[node] |= 0x02000000
                self.state[node] = 1
            if node in self.state and cmd == SET_VEL:   # a perfect velocity loop, when closed
                self.vel[node] = struct.unpack_from("<f", msg.data)[0]
        for n in NODES:
            self.bus.send(can.Message(arbitration_id=fid(n, ENCODER), is_extended_id=False,
                                      data=estimates(0.0, self.vel[n] if self.state[n] == 8
                                                     else 0.0)))
            if k % 10 == 0:
                self.bus.send(can.Message(arbitration_id=fid(n, HEARTBEAT), is_extended_id=False,
                                          data=beat(self.error[n], self.state[n])))


_channels = itertools.count()


def host_command(code: int, counter: int) -> can.Message:
    """A HostCommand frame as the host sends it (cantools and its E2E CRC, as tests/fake_nodes)."""
    from tests.support.fake_nodes import encode

    msg = load_dbc().get_message_by_name("HostCommand")
    return can.Message(arbitration_id=msg.frame_id, is_extended_id=False,
                       data=encode(msg, {"Host_Command": code}, counter))


def run_loop(drives_kw: dict[str, Any], ticks: int, fault_at: int = -1,
             estop_at: int = -1) -> tuple[Any, Any]:
    from bench.common import paper
    from omr_fw.runtime.firmware import Firmware

    base, tables = paper(100.0)
    cfg = replace(base, "motors", protocol="odrive")
    cfg = replace(cfg, "pose", source="odometry")
    channel = f"odrive-loop-{next(_channels)}"
    bus = can.Bus(interface="virtual", channel=channel)
    drives = ScriptedDrives(channel, **drives_kw)
    fw = Firmware(cfg, tables, bus)
    fw.request_autostart(at_start=True)       # odometry: the robot starts where the path does
    for k in range(ticks):
        if k == fault_at:
            drives.error[3] = 0x01000000
            drives.state[3] = 1
        if k == estop_at:
            drives.bus.send(host_command(3, 0))            # EmergencyStop
        drives.answer(k)
        fw.tick(k)
    return fw, drives


def test_the_loop_arms_the_drives_and_runs() -> None:
    fw, drives = run_loop({}, 100)
    assert fw.sm.state.name == "RUNNING"
    assert set(drives.state.values()) == {8}
    ids = {i for i, _ in drives.seen}
    assert {fid(n, SET_VEL) for n in NODES} <= ids
    assert {fid(n, SET_MODE) for n in NODES} <= ids
    fw.shutdown()
    drives.answer(100)
    tail = drives.seen[-8:]
    assert tail == ([(fid(n, SET_VEL), struct.pack("<ff", 0.0, 0.0)) for n in NODES]
                    + [(fid(n, SET_STATE), struct.pack("<I4x", 1)) for n in NODES])
    assert set(drives.state.values()) == {1}


def test_a_drive_that_refuses_closed_loop_is_a_named_refusal() -> None:
    fw, _ = run_loop({"refuse": True}, 150)           # arming timeout 1 s = 100 ticks
    assert fw.sm.state.name == "IDLE"
    assert fw.sm.refusal.name == "MOTORS_NOT_ENABLED"


def test_a_drive_error_while_running_is_a_motor_fault() -> None:
    fw, _ = run_loop({}, 150, fault_at=100)
    assert fw.sm.fault.name == "MOTOR_FAULT"
    assert fw.motors.motors_faulted()
    assert "wheel 3 (node 3): axis error 0x01000000" in fw.motors.describe_fault()


def test_an_emergency_stop_sends_estop_then_velocity_zero_and_idle() -> None:
    fw, drives = run_loop({}, 120, estop_at=100)
    assert fw.sm.state.name == "EMERGENCY_STOP"
    after = [f for f in drives.seen if f[0] >> 5 in NODES and f[0] & 31 in (ESTOP, SET_STATE)]
    first_estop = next(i for i, f in enumerate(after) if f[0] & 31 == ESTOP)
    assert after[first_estop:first_estop + 8] == (
        [(fid(n, ESTOP), b"") for n in NODES]
        + [(fid(n, SET_STATE), struct.pack("<I4x", 1)) for n in NODES])
    assert set(drives.error.values()) == {0x02000000}
