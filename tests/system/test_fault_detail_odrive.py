"""A MotorFault names the controller and its error: the SIL report, ``omr-fw sim``, the stop line.

The detail is the motor link's own report (:func:`omr_fw.protocol.motor_link.describe_fault`),
taken once, when the firmware latches the MotorFault; every other fault leaves it empty.
"""

from __future__ import annotations

import json
from functools import cache
from typing import Any

import pytest

from hil.faults import parse_injection
from hil.plant_config import load_plant
from hil.sil import Rig, run_sil
from omr_fw.bake import bake
from omr_fw.cli import main
from omr_fw.commands.run import stop_line
from omr_fw.config import Config, load_config
from omr_fw.protocol.motor_link import WheelReport, describe_fault
from omr_fw.tables import Tables


@cache
def setup(protocol: str) -> tuple[Config, Tables]:
    cfg = load_config(None, ["controller.rate_hz=100", f"motors.protocol={protocol}"])
    return cfg, bake(cfg)


def report(protocol: str, text: str) -> dict[str, Any]:
    cfg, tables = setup(protocol)
    inj = parse_injection(text)
    return run_sil(cfg, load_plant("default"), tables, inject=[inj],
                   stop_after_s=inj.until_s + 2.0).report


def test_a_drive_error_names_the_drive_its_node_and_the_error() -> None:
    r = report("odrive", "drive-error:at=5,wheel=2,error=motor")
    assert r["final_fault"] == "motor_fault"
    # ODrive 0.6's MOTOR_FAILED bit, as the emulator latched it; the axis dropped to IDLE.
    assert r["motor_fault_detail"] == "wheel 2 (node 2): axis error 0x00000020, state IDLE"


def test_a_watchdog_expiry_names_every_drive_whose_watchdog_latched() -> None:
    r = report("odrive", "cmd-loss:at=5,for=1")
    assert r["final_fault"] == "motor_fault"
    parts = r["motor_fault_detail"].split("; ")
    assert [p.split(":")[0] for p in parts] == [f"wheel {n} (node {n})" for n in (1, 2, 3, 4)]
    # 0.6 WATCHDOG_TIMER_EXPIRED (bit 24): the drives latched it themselves.
    assert all("axis error 0x01000000, state IDLE" in p for p in parts), parts


def test_a_silent_heartbeat_names_the_drive_and_how_stale() -> None:
    r = report("odrive", "heartbeat-silent:at=5,for=5,wheel=3")
    assert r["final_fault"] == "motor_fault"
    assert r["motor_fault_detail"].startswith("wheel 3 (node 3): heartbeat stale (")
    assert "last state CLOSED_LOOP_CONTROL" in r["motor_fault_detail"]


def test_the_own_protocol_names_the_wheels_that_report_cmd_timeout() -> None:
    r = report("omr", "cmd-loss:at=5,for=1")
    assert r["final_fault"] == "motor_fault"
    assert r["motor_fault_detail"] == "; ".join(
        f"wheel {n} (WheelFb{n} 0x18{n}): CmdTimeout" for n in (1, 2, 3, 4))


def test_a_stuck_wheel_is_the_loops_judgement_and_says_no_controller_reports_one() -> None:
    r = report("omr", "motor-stuck:at=5,for=5,wheel=2")
    assert r["final_fault"] == "motor_fault"
    assert r["motor_fault_detail"].startswith("no controller reports an error (wheel 1 ")
    assert "wheel 2 (WheelFb2 0x182) Enabled" in r["motor_fault_detail"]


@pytest.mark.parametrize("protocol", ["omr", "odrive"])
def test_another_fault_has_no_motor_fault_detail(protocol: str) -> None:
    r = report(protocol, "feedback-loss:at=5,for=1")
    assert r["final_fault"] == "feedback_timeout"
    assert r["motor_fault_detail"] == ""


def test_a_backend_without_describe_fault_falls_back_to_its_wheel_reports() -> None:
    class Link:
        def describe_wheel(self, wheel: int) -> WheelReport:
            return WheelReport(where=f"drive {wheel + 1}", heard=True, state="Off",
                               error="overcurrent" if wheel == 3 else "")
    assert describe_fault(Link()) == "wheel 4 (drive 4): overcurrent"   # type: ignore[arg-type]


def test_the_stop_line_of_omr_fw_run_ends_with_the_motor_fault() -> None:
    cfg, tables = setup("odrive")
    rig = Rig(cfg, load_plant("default"), tables,
              inject=[parse_injection("drive-error:at=3,for=5,wheel=4,error=encoder")])
    try:
        rig.fw.request_autostart(at_start=True)
        k = 0
        while rig.fw.sm.fault.name != "MOTOR_FAULT":
            rig.step(k)
            k += 1
            assert k < 1000, rig.fw.status()
        line = stop_line(rig.fw, 0)
    finally:
        rig.shutdown()
    assert "fault MOTOR_FAULT" in line
    assert line.endswith("; motor fault: wheel 4 (node 4): axis error 0x00000008, state IDLE")


def test_omr_fw_sim_prints_and_reports_the_motor_fault(
        capsys: pytest.CaptureFixture[str]) -> None:
    args = ["sim", "--rate", "100", "--set", "motors.protocol=odrive", "--inject",
            "drive-error:at=5,wheel=1"]
    main(args)
    text = capsys.readouterr().out
    assert "motor fault: wheel 1 (node 1): axis error 0x00000020, state IDLE" in text, text
    main([*args, "--json"])
    r = json.loads(capsys.readouterr().out)
    assert r["motor_fault_detail"] == "wheel 1 (node 1): axis error 0x00000020, state IDLE"
