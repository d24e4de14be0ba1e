"""CAN FD frames on a classic-CAN protocol: counted and never applied, on both sides of the bus.

A motor controller that also speaks CAN FD could take an FD frame on a setpoint ID for a
command, so for the firmware an E2E-valid FD frame on an ID it transmits is another node's frame
(BadFrames) like a classic one; the emulator's motor controllers refuse FD as the DBC's classic
frames require.
"""

from __future__ import annotations

import uuid

import can
import pytest

from omr_fw.bake import bake
from omr_fw.config import load_config
from omr_fw.protocol.e2e import RxStatus
from omr_fw.runtime.firmware import Firmware
from tests.support.scripted_firmware import MS, ScriptedFirmware, rig


def _as_fd(msg: can.Message) -> can.Message:
    return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, is_fd=True,
                       data=msg.data)


@pytest.mark.parametrize("name", ["MotorCmdA", "MotorEnable", "FwStatus"])
def test_an_e2e_valid_fd_frame_on_an_own_id_is_another_nodes_frame(name: str) -> None:
    cfg = load_config(None, ["controller.rate_hz=10"])
    channel = f"fd-{uuid.uuid4().hex}"
    other = can.Bus(interface="virtual", channel=channel)
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        fw = Firmware(cfg, bake(cfg), bus)
        spoofer = ScriptedFirmware(other, fw.db)
        other.send(_as_fd(spoofer.frame(name)))
        other.send(_as_fd(spoofer.frame(name, corrupt_crc=True)))   # not E2E-valid: no node
        fw.tick(0)
        assert fw.own_id_frames == 1
        assert fw.inbox.count(RxStatus.FD_FRAME) == 2
    finally:
        bus.shutdown()
        other.shutdown()


def test_the_emulator_counts_and_drops_fd_frames() -> None:
    with rig() as (emu, fw):
        emu.run_until(0)
        fw.drain()
        fw.bus.send(_as_fd(fw.frame("MotorEnable", Motor_Enable=1)))
        emu.receive()
        assert not emu.enabled
        assert emu.stats.fd_frames == 1
        assert emu.stats.other_frames == 1
        assert emu.stats.cmd_frames_received == 0
        fw.enable()                     # the classic frame after it is taken
        emu.receive()
        assert emu.enabled


def test_an_fd_setpoint_set_is_never_applied() -> None:
    with rig() as (emu, fw):
        emu.run_until(0)
        fw.drain()
        fw.enable()
        fw.send_set((1.0, 1.0, 1.0, 1.0))
        emu.receive()
        emu.run_until(10 * MS)
        sp = emu.setpoints_rad_s
        fw.bus.send(_as_fd(fw.frame("MotorCmdA", counter=1, W1_SpeedCmd=9.0, W2_SpeedCmd=9.0)))
        fw.bus.send(_as_fd(fw.frame("MotorCmdB", counter=1, W3_SpeedCmd=9.0, W4_SpeedCmd=9.0)))
        emu.receive()
        emu.run_until(20 * MS)
        assert emu.setpoints_rad_s == sp
        assert emu.stats.fd_frames == 2

