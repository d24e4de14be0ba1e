"""The firmware's read port: one immutable snapshot, and the overrun count with one owner.

``run``, the SIL, the soak and the benches read the firmware only through
:meth:`~omr_fw.runtime.firmware.Firmware.status`. The overruns a late loop causes are counted by
the firmware from the jumps in its own tick index, whoever drives it: FwTelemetry and the
snapshot carry that count without the caller setting anything.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache

import can
import pytest

from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.protocol.dbc import cycle_time_s, load_dbc
from omr_fw.runtime.firmware import Firmware
from omr_fw.runtime.states import Fault, State
from omr_fw.runtime.status import FirmwareStatus
from omr_fw.tables import Tables

DB = load_dbc()
TELEMETRY_ID = DB.get_message_by_name("FwTelemetry").frame_id


@cache
def paper_10hz() -> tuple[Config, Tables]:
    cfg = load_config(None, ["controller.rate_hz=10"])
    return cfg, bake(cfg)


@contextmanager
def firmware() -> Iterator[tuple[Firmware, can.BusABC]]:
    """A firmware on a virtual bus and a second node on it that sees what it sends."""
    cfg, tables = paper_10hz()
    channel = f"status-{uuid.uuid4().hex}"
    bus = can.Bus(interface="virtual", channel=channel)
    node = can.Bus(interface="virtual", channel=channel)
    try:
        yield Firmware(cfg, tables, bus), node
    finally:
        bus.shutdown()
        node.shutdown()


def telemetry_overruns(node: can.BusABC) -> list[int]:
    """Fw_Overruns of every FwTelemetry frame waiting at ``node``."""
    out = []
    while (msg := node.recv(0.0)) is not None:
        if msg.arbitration_id == TELEMETRY_ID:
            out.append(int(DB.decode_message(TELEMETRY_ID, msg.data)["Fw_Overruns"]))
    return out


def test_status_is_an_immutable_snapshot_of_the_last_tick() -> None:
    with firmware() as (fw, _node):
        fw.tick(0)
        first = fw.status()
        assert isinstance(first, FirmwareStatus)
        assert (first.tick, first.state, first.fault, first.row) == (0, State.IDLE, Fault.NONE,
                                                                     -1)
        assert first.cmd_rad_s == (0.0, 0.0, 0.0, 0.0)
        assert first.frames_tx == fw.frames_tx > 0
        with pytest.raises(AttributeError):
            first.state = State.RUNNING  # type: ignore[misc]
        first.rejected_by_reason["bad_crc"] = 99      # a copy: the firmware's count is untouched
        fw.tick(1)
        second = fw.status()
        assert second.tick == 1
        assert first.tick == 0
        assert second.frames_tx > first.frames_tx
        assert second.rejected_by_reason.get("bad_crc", 0) == 0


def test_skipped_ticks_are_the_overruns_telemetry_and_status_report() -> None:
    with firmware() as (fw, node):
        every = max(1, round((cycle_time_s(DB, "FwTelemetry") or 0.0) / fw.period_s))
        fw.tick(0)
        assert telemetry_overruns(node) == [0]
        late = 4 * every                              # ticks 1 .. late-1 never ran
        fw.tick(late)
        assert fw.status().overruns == late - 1
        assert telemetry_overruns(node) == [late - 1]


def test_a_late_first_tick_counts_the_ticks_it_missed() -> None:
    """As the real-time clock does: a first wake-up three periods late missed ticks 0..2."""
    with firmware() as (fw, _node):
        fw.tick(3)
        assert fw.status().overruns == 3


def test_pose_and_body_velocity_frames_carry_the_estimate() -> None:
    """FwPose and FwVelocity, as a CAN tool decodes them, say where the robot is."""
    from hil.plant_config import load_plant
    from hil.sil import run_sil

    cfg, tables = paper_10hz()
    pose_id = DB.get_message_by_name("FwPose").frame_id
    vel_id = DB.get_message_by_name("FwVelocity").frame_id
    every = max(1, round((cycle_time_s(DB, "FwPose") or 0.0) * cfg.controller.rate_hz))
    listener: list[can.BusABC] = []
    seen: list[tuple[int, dict[str, float], dict[str, float], tuple[float, ...]]] = []

    def instrument(rig: object) -> None:
        listener.append(can.Bus(interface="virtual", channel=rig.channel))  # type: ignore[attr-defined]

    def observe(k: int, fw: Firmware, _emu: object) -> None:
        frames: dict[int, dict[str, float]] = {}
        while (msg := listener[0].recv(0.0)) is not None:
            if msg.arbitration_id in (pose_id, vel_id):
                frames[msg.arbitration_id] = DB.decode_message(msg.arbitration_id, msg.data)
        st = fw.status()
        if frames:
            seen.append((k, frames[pose_id], frames[vel_id],
                         (st.x_m, st.y_m, st.phi_rad, *fw.est.body)))

    try:
        run_sil(cfg, load_plant("ideal"), tables, observer=observe, instrument=instrument,
                stop_after_s=20.0)
    finally:
        listener[0].shutdown()
    assert [k for k, *_ in seen] == list(range(0, seen[-1][0] + 1, every))
    for _k, pose, vel, (x, y, phi, vx, vy, om) in seen:
        assert (pose["Fw_PoseX"], pose["Fw_PoseY"], pose["Fw_PosePhi"]) == pytest.approx(
            (x, y, phi), abs=6e-4)
        assert (vel["Fw_Vx"], vel["Fw_Vy"], vel["Fw_Omega"]) == pytest.approx(
            (vx, vy, om), abs=6e-4)
    xs = [p["Fw_PoseX"] for _, p, _, _ in seen]
    ys = [p["Fw_PoseY"] for _, p, _, _ in seen]
    assert max(xs) - min(xs) + max(ys) - min(ys) > 0.5     # the robot moved, the frames show it
    assert max(abs(v["Fw_Vx"]) + abs(v["Fw_Vy"]) for _, _, v, _ in seen) > 0.05


@pytest.mark.parametrize("name", ["FwPose", "FwVelocity"])
def test_the_pose_frames_are_own_ids_another_node_cannot_send(name: str) -> None:
    """An E2E-valid FwPose/FwVelocity from elsewhere is another node's frame, counted so."""
    from tests.firmware.runtime.test_monitors import CODECS, rig_idle

    rig = rig_idle()
    try:
        assert rig.bus_node is not None
        codec = CODECS[name]
        data = bytes(codec.encode([0.0] * len(codec.signals), 5))
        rig.bus_node.send(can.Message(arbitration_id=codec.frame_id, data=data,
                                      is_extended_id=False))
        rig.step(30)
        assert rig.fw.own_id_frames == 1
    finally:
        rig.shutdown()
