"""The firmware's loop on the cia402 backend against the emulated drives, tick by tick.

The drives' velocity is the odometry (pose source odometry), so the loop runs the paper's path
open loop on the drives' ramps: what is checked is the arming, the faults and the exit.
"""

from __future__ import annotations

import itertools
import struct
from collections.abc import Iterator
from typing import Any

import can
import pytest

pytest.importorskip("canopen")

from bench.common import paper
from hil.cia402.drive import DriveSpec
from hil.cia402.emulator import Cia402Drives
from omr_fw.config import replace
from omr_fw.runtime.firmware import Firmware

_channels = itertools.count()
NODES = (1, 2, 3, 4)
_open: list[can.BusABC] = []


@pytest.fixture(autouse=True)
def _close_buses() -> Iterator[None]:
    yield
    while _open:
        _open.pop().shutdown()


def run_loop(ticks: int, *, fault_at: int = -1, stuck: bool = False,
             silent_from: int = -1) -> tuple[Any, Cia402Drives, list[tuple[int, bytes]]]:
    """``ticks`` of the loop; the firmware's frames as the drives' bus saw them."""
    base, tables = paper(100.0)
    cfg = replace(base, "motors", protocol="cia402")
    cfg = replace(cfg, "pose", source="odometry")
    channel = f"cia402-loop-{next(_channels)}"
    bus = can.Bus(interface="virtual", channel=channel)
    bus_emu = can.Bus(interface="virtual", channel=channel)
    _open.extend((bus, bus_emu))
    seen: list[tuple[int, bytes]] = []
    drives = Cia402Drives(bus_emu, [DriveSpec(n) for n in NODES])
    drives.boot()
    if stuck:       # node 4 never leaves switch on disabled
        drives.by_node[4].axes[0].controlword = lambda cw: False  # type: ignore[method-assign]
    fw = Firmware(cfg, tables, bus)
    with drives.serving():
        fw.motors.start_up(bus)  # type: ignore[attr-defined]
    while bus.recv(0.0) is not None:
        pass
    fw.request_autostart(at_start=True)
    period_ns = round(cfg.period_s * 1e9)
    recv = bus_emu.recv
    for k in range(ticks):
        if k == fault_at:
            drives.by_node[3].inject_fault(0, 0x2310)
        if k == silent_from:
            drives.by_node[2].node.set_data(0x1017, 0, b"\x00\x00", check_writable=False)
        drives.run_until(k * period_ns)
        fw.tick(k)
        while (msg := recv(0.0)) is not None:
            seen.append((msg.arbitration_id, bytes(msg.data)))
            drives.network.notify(msg.arbitration_id, msg.data, k * period_ns * 1e-9)
    return fw, drives, seen


def test_the_loop_arms_the_drives_and_runs_then_disables_on_exit() -> None:
    fw, drives, seen = run_loop(150)
    assert fw.sm.state.name == "RUNNING"
    assert all(d.axes[0].state == 4 for d in drives.drives)           # operation enabled
    assert max(abs(d.axes[0].velocity) for d in drives.drives) > 0.0
    assert (0x77F, b"\x05") in seen                                    # the firmware's heartbeat
    fw.shutdown()
    while (msg := drives.bus.recv(0.0)) is not None:
        drives.network.notify(msg.arbitration_id, msg.data, 0.0)
    assert all(d.axes[0].state == 1 and d.axes[0].velocity == 0.0 for d in drives.drives)


def test_a_drive_that_never_reaches_operation_enabled_is_a_named_refusal() -> None:
    fw, _, _ = run_loop(150, stuck=True)             # arming timeout 1 s = 100 ticks
    assert fw.sm.state.name == "IDLE"
    assert fw.sm.refusal.name == "MOTORS_NOT_ENABLED"
    assert "node 4: wheel 4 switch on disabled" in fw.motors.describe_not_enabled()


def test_the_arming_timeout_names_the_drive_and_its_state_in_the_run_messages() -> None:
    """``omr-fw run``'s last autostart line and its stop line say which drive, which state."""
    from omr_fw.commands.run import _never_started, stop_line

    fw, _, _ = run_loop(150, stuck=True)
    assert fw.status().not_enabled_detail == "node 4: wheel 4 switch on disabled"
    assert _never_started(fw) == ("the Start was refused (MOTORS_NOT_ENABLED: node 4: wheel 4 "
                                  "switch on disabled)")
    assert stop_line(fw, 0).endswith("; motors not enabled: node 4: wheel 4 switch on disabled")


def test_a_drive_fault_with_emcy_while_running_is_a_motor_fault() -> None:
    fw, _, seen = run_loop(150, fault_at=120)
    assert fw.sm.fault.name == "MOTOR_FAULT"
    assert "node 3 (wheel 3): EMCY error code 0x2310" in fw.motors.describe_fault()
    after = [struct.unpack("<Hi", d) for fid, d in seen[-20:] if fid == 0x203]
    assert after[-1] == (0, 0)                    # disable voltage, velocity 0


def test_a_lost_drive_heartbeat_while_running_is_a_motor_fault() -> None:
    fw, _, _ = run_loop(200, silent_from=120)
    assert fw.sm.fault.name == "MOTOR_FAULT"
    assert "node 2: wheel 2 switch on disabled, heartbeat lost" in (
        fw.motors.describe_not_enabled())

