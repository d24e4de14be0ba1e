"""The fault matrix on the ODrive backend: every fault that applies to a motor link, on the
simulated clock, plus the ODrive-specific ones (refused closed loop, latched drive error,
watchdog expiry, silent heartbeat).

100 Hz, the default plant, faults 5 s into the mission; each run ends two seconds after its
fault, as in ``tests/hil/test_faults.py``.
"""

from __future__ import annotations

import json
from functools import cache
from typing import Any

import pytest

from hil.faults import CATALOGUE, REGISTRY, Env, applicable, describe_faults, parse_injection
from hil.odrive.emulator import OdriveEmulator
from hil.plant_config import load_plant
from hil.sil import Rig, run_sil
from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.errors import UsageError
from omr_fw.protocol.odrive.motors import OdriveMotorLink
from omr_fw.runtime.firmware import Firmware
from omr_fw.tables import Tables

AT_S = 5.0
ODRIVE_ONLY = ("drive-refuses-closed-loop", "drive-error", "drive-watchdog", "heartbeat-silent")
#: Faults whose outcome on the ODrive backend depends on chance (no CRC, no counter).
UNJUDGED = ("cmd-corrupt", "garbage")


@cache
def setup(*overrides: str) -> tuple[Config, Tables]:
    cfg = load_config(None, ["controller.rate_hz=100", "motors.protocol=odrive", *overrides])
    return cfg, bake(cfg)


def run(text: str, *overrides: str, observer: Any = None) -> dict[str, Any]:
    cfg, tables = setup(*overrides)
    inj = parse_injection(text)
    r = run_sil(cfg, load_plant("default"), tables, inject=[inj], observer=observer,
                stop_after_s=inj.until_s + 2.0).report
    assert r["frames"]["balanced"], r["frames"]
    return r


def entry(r: dict[str, Any]) -> dict[str, Any]:
    (f,) = r["faults"]
    assert isinstance(f, dict)
    return f


def test_every_fault_but_none_of_the_own_protocols_applies_to_odrive() -> None:
    assert set(applicable("odrive")) == set(REGISTRY) | set(ODRIVE_ONLY)
    assert set(applicable("omr")) == set(REGISTRY)
    cia402_only = {n for n, s in CATALOGUE.items() if s.protocols == ("cia402",)}
    assert set(CATALOGUE) == set(REGISTRY) | set(ODRIVE_ONLY) | cia402_only


@pytest.mark.parametrize("name", list(applicable("odrive")))
def test_every_fault_on_odrive_reacts_as_documented(name: str) -> None:
    spec = CATALOGUE[name]
    text = name if spec.default_at_s < AT_S else f"{name}:at={AT_S}"
    r = run(text)
    f = entry(r)
    if name in UNJUDGED:
        assert f["as_expected"] is None, f
        assert r["final_state"] in ("running", "fault"), r["final_state"]
        return
    assert f["as_expected"] is True, f
    assert r["outcome"] == "faults_as_expected", r["outcome_reason"]
    if f["expected_stop"]:
        assert f["stop_latency_s"] is not None
        assert r["final_state"] == "fault"


@pytest.mark.parametrize("name", ODRIVE_ONLY)
def test_the_odrive_faults_react_the_same_on_firmware_0_5(name: str) -> None:
    text = name if name == "drive-refuses-closed-loop" else f"{name}:at={AT_S}"
    f = entry(run(text, 'motors.odrive_firmware="0.5"'))
    assert f["as_expected"] is True, f


# --------------------------------------------------------------------------- frame roles

def test_bus_faults_address_the_odrive_frames_by_role() -> None:
    cfg, tables = setup("motors.node_ids=[5, 6, 7, 9]")
    rig = Rig(cfg, load_plant("default"), tables)
    try:
        env: Env = rig.env
        assert env.roles.protocol == "odrive"
        assert env.feedback_ids[3] == frozenset({9 << 5 | 0x01, 9 << 5 | 0x09})
        assert env.roles.heartbeat_ids == tuple(n << 5 | 0x01 for n in (5, 6, 7, 9))
        # What the firmware sends is what cmd-loss and cmd-corrupt act on, and nothing else.
        assert env.command_ids == frozenset(rig.fw.motors.tx_frame_ids)
        assert env.pose_ids == frozenset(
            rig.db.get_message_by_name(n).frame_id for n in ("PoseA", "PoseB"))
    finally:
        rig.shutdown()


def test_cmd_loss_drops_the_odrive_commands_and_the_watchdog_stops_the_drives() -> None:
    r = run(f"cmd-loss:at={AT_S}")
    f = entry(r)
    # Four Set_Input_Vel a tick for the fault's 100 ticks (none of its arm repeats are due).
    assert f["counts"]["dropped_tx"] >= 400
    assert f["motor_timeout_at_s"] is not None
    assert f["fault"] == "motor_fault"
    assert r["motor_timeouts"] == 4


def test_wheel_feedback_loss_drops_that_drives_heartbeat_and_estimates() -> None:
    r = run(f"wheel-feedback-loss:at={AT_S},wheel=3")
    f = entry(r)
    assert f["fault"] == "feedback_timeout"
    assert f["counts"]["dropped_rx"] > 0


def test_a_corrupted_setpoint_is_applied_by_the_drive_undetected() -> None:
    """No CRC on CAN Simple: a flipped bit in Set_Input_Vel reaches the wheel's target."""
    applied: list[float] = []

    def observe(k: int, fw: Firmware, emu: Any) -> None:
        if round(AT_S * 100) <= k < round(AT_S * 100) + 100:
            applied.append(max(abs(t - c) for t, c in zip(emu.setpoints_rad_s, fw.cmd_rad_s,
                                                          strict=True)))

    r = run(f"cmd-corrupt:at={AT_S},bits=8", observer=observe)
    assert r["emulator_rejected"] == {"length": 0}
    # The drive targets differ from what the firmware commanded by more than float32 rounding.
    assert max(applied) > 1.0


def test_replays_and_reordering_are_taken_without_a_counter_check() -> None:
    for text in (f"cmd-replay:at={AT_S},seen=0,lag=3", f"cmd-reorder:at={AT_S}"):
        r = run(text)
        f = entry(r)
        assert f["as_expected"] is True, f
        assert f["fault"] is None
        assert r["emulator_rejected"] == {"length": 0}


# --------------------------------------------------------------------------- the ODrive faults

def test_a_drive_that_refuses_closed_loop_makes_the_start_refused() -> None:
    seen: list[OdriveEmulator] = []
    r = run("drive-refuses-closed-loop:wheel=2",
            observer=lambda _k, _fw, emu: seen.append(emu) if not seen else None)
    f = entry(r)
    assert r["running_ticks"] == 0
    assert r["start_refusal"] == "motors_not_enabled"
    assert f["fault"] == "motors_not_enabled"
    assert f["stop_latency_s"] is None
    assert r["outcome"] == "faults_as_expected"
    assert f["reaction"].startswith("firmware: Start refused (motors_not_enabled)")
    axes = seen[0].axes.axes
    assert axes[1].stats.refused > 0
    assert [a.stats.refused for i, a in enumerate(axes) if i != 1] == [0, 0, 0]


def test_a_refusal_while_driving_changes_nothing() -> None:
    f = entry(run(f"drive-refuses-closed-loop:at={AT_S}"))
    assert f["as_expected"] is True
    assert f["fault"] is None


@pytest.mark.parametrize(("error", "fw_line", "bits"), [
    ("motor", "0.6", 0x20), ("encoder", "0.6", 0x08), ("motor", "0.5", 0x40),
    ("encoder", "0.5", 0x100)])
def test_a_latched_drive_error_is_a_motor_fault_naming_the_drive(
        error: str, fw_line: str, bits: int) -> None:
    described: list[str] = []

    def observe(_k: int, fw: Firmware, _emu: Any) -> None:
        link = fw.motors
        assert isinstance(link, OdriveMotorLink)
        if link.motors_faulted() and not described:
            described.append(link.describe_fault())

    r = run(f"drive-error:at={AT_S + 0.03},wheel=4,error={error}",
            f'motors.odrive_firmware="{fw_line}"', observer=observe)
    f = entry(r)
    assert f["as_expected"] is True, f
    assert f["fault"] == "motor_fault"
    # The heartbeat after the error (100 ms cycle) carries it; the firmware faults in that tick.
    assert f["fault_at_s"] == pytest.approx(5.1)
    assert described == [f"wheel 4 (node 4): axis error 0x{bits:08X}, state IDLE"]
    assert r["motor_fault_detail"] == described[0]      # what the firmware took on the fault


def test_a_watchdog_expiry_latches_and_is_reported() -> None:
    r = run(f"drive-watchdog:at={AT_S + 0.05},wheel=2")
    f = entry(r)
    assert f["as_expected"] is True, f
    assert f["motor_timeout_at_s"] == pytest.approx(5.05)
    assert f["detected_by"] == "motors"
    assert r["motor_timeouts"] == 1


def test_a_silent_heartbeat_trips_after_three_cycles_and_a_short_one_does_not() -> None:
    cfg, _ = setup()
    f = entry(run(f"heartbeat-silent:at={AT_S},wheel=3"))
    assert f["fault"] == "motor_fault"
    # The last heartbeat came at 5.0 s: stale once more than 30 ticks behind the encoders.
    latency_ticks = round((f["fault_at_s"] - AT_S) / cfg.period_s)
    assert 20 <= latency_ticks <= 31
    f = entry(run(f"heartbeat-silent:at={AT_S},for=0.1"))
    assert f["as_expected"] is True
    assert f["fault"] is None


def test_an_odrive_only_fault_is_refused_on_the_own_protocol_by_name() -> None:
    cfg = load_config(None, ["controller.rate_hz=100"])
    with pytest.raises(UsageError) as exc:
        Rig(cfg, load_plant("default"), bake(cfg), inject=[parse_injection("drive-error")])
    assert exc.value.what == "fault drive-error applies to motors.protocol = odrive only, not omr"
    assert exc.value.where == "--inject drive-error"


def test_list_faults_marks_the_odrive_faults_and_their_reactions() -> None:
    text = describe_faults()
    for name in ODRIVE_ONLY:
        assert f"\n{name}  [plant]" in text
    assert "(odrive only)" in text
    assert "on odrive: no CRC: the drives apply every corrupted setpoint" in text


def test_sim_cli_injects_on_odrive(cli) -> None:
    res = cli("sim", "--set", "motors.protocol=odrive", "--inject",
              "drive-refuses-closed-loop", "--json")
    assert res.code == 0, res.err
    r = json.loads(res.out)
    assert r["outcome"] == "faults_as_expected"
    assert r["faults"][0]["fault"] == "motors_not_enabled"
    res = cli("sim", "--inject", "heartbeat-silent")
    assert res.code == 2
    assert res.err.splitlines()[-1] == ("error: fault heartbeat-silent applies to "
                                        "motors.protocol = odrive only, not omr, --inject "
                                        "heartbeat-silent")
