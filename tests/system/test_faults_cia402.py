"""Faults on the cia402 backend in the SIL: the drive-side ones of CiA 402 and the shared ones.

Each injection must get the reaction its catalogue entry expects (``as_expected``), judged by
the same tracker as the other backends' faults.
"""

from __future__ import annotations

import re
from typing import Any

import pytest

pytest.importorskip("canopen")

from bench.common import paper
from hil.faults import applicable, parse_injection
from hil.faults.roles import roles_of
from hil.plant_config import load_plant
from hil.sil import Rig, run_sil
from omr_fw.config import replace
from omr_fw.errors import UsageError

ZLAC = {"cia402_node_ids": (4, 4, 5, 5), "cia402_profiles": ("zlac8015d",) * 4}


def _run(text: str, profile: dict[str, Any] | None = None, stop_s: float = 12.0
         ) -> dict[str, Any]:
    cfg, tables = paper(100.0)
    c = replace(cfg, "motors", protocol="cia402", **(profile or {}))
    return run_sil(c, load_plant("default"), tables, inject=[parse_injection(text)],
                   stop_after_s=stop_s).report


@pytest.mark.parametrize(("text", "fault"), [
    ("drive-not-enabled", "motors_not_enabled"),
    ("drive-fault:at=8,wheel=3", "motor_fault"),
    ("fw-heartbeat-loss:at=8", "motor_fault"),
    ("drive-heartbeat-loss:at=8,wheel=2", "motor_fault"),
    ("drive-reset:at=8,wheel=4", "motor_fault"),
])
def test_a_cia402_drive_fault_gets_its_expected_reaction(text: str, fault: str) -> None:
    rep = _run(text)
    entry = rep["faults"][0]
    assert entry["fault"] == entry["expected_fault"] == fault
    assert entry["as_expected"] is True, entry["reaction"]
    assert rep["frames"]["balanced"]


@pytest.mark.parametrize(("profile", "want"), [
    ({}, "node 3: wheel 3 switch on disabled"),
    # One controlword for both axes: the other axis waits for the one that cannot go on.
    (ZLAC, "node 5: wheel 3 switch on disabled, wheel 4 ready to switch on")])
def test_the_sim_report_names_the_drive_that_never_enabled(profile: dict[str, Any],
                                                           want: str) -> None:
    rep = _run("drive-not-enabled:wheel=3", profile)
    assert rep["start_refusal_detail"] == want
    assert f"(motors_not_enabled: {want})" in rep["outcome_reason"]


def test_a_lost_firmware_heartbeat_stops_the_drives_by_themselves() -> None:
    rep = _run("fw-heartbeat-loss:at=8")
    entry = rep["faults"][0]
    assert "motors: command timeout at 8.2" in entry["reaction"]      # the 300 ms consumer
    assert entry["counts"]["dropped_tx"] >= 2


def test_a_zlac_node_fault_stops_both_its_wheels() -> None:
    rep = _run("drive-fault:at=8,wheel=2", ZLAC)
    assert rep["faults"][0]["as_expected"] is True
    assert rep["final_state"] == "fault"


@pytest.mark.parametrize("text", ["pose-jump:at=8", "motor-stuck:at=8,wheel=1",
                                  "overrun:at=8,late=0.1", "wheel-feedback-loss:at=8,wheel=2",
                                  "send-error:at=8", "bus-silent:at=8"])
def test_the_shared_faults_act_on_cia402_as_on_the_other_backends(text: str) -> None:
    assert _run(text)["faults"][0]["as_expected"] is True


@pytest.mark.parametrize("text", ["cmd-loss:at=8", "cmd-delay:at=8,delay=0.2"])
def test_lost_or_late_commands_take_the_sync_with_them(text: str) -> None:
    """No SYNC, no TPDO: the feedback goes stale before the drives' heartbeat consumer trips."""
    entry = _run(text)["faults"][0]
    assert entry["fault"] == entry["expected_fault"] == "feedback_timeout"
    assert entry["as_expected"] is True, entry["reaction"]


CIA402_ONLY = {"drive-not-enabled", "drive-fault", "fw-heartbeat-loss", "drive-heartbeat-loss",
               "drive-reset"}
SHARED = {"pose-loss", "pose-stuck", "pose-jump", "motor-stuck", "motor-runaway", "wheel-slip",
          "overrun", "feedback-loss", "wheel-feedback-loss", "cmd-loss", "cmd-delay", "send-error",
          "bus-silent", "cmd-replay", "cmd-corrupt", "cmd-reorder", "garbage"}


def test_every_shared_fault_applies_to_cia402_and_the_odrive_ones_are_refused_by_name() -> None:
    assert set(applicable("cia402")) == CIA402_ONLY | SHARED
    assert "drive-fault" not in applicable("odrive")
    cfg, tables = paper(100.0)
    c = replace(cfg, "motors", protocol="cia402")
    with pytest.raises(UsageError, match=re.escape("fault drive-error applies to "
                                                   "motors.protocol = odrive only, not "
                                                   "cia402")):
        Rig(c, load_plant("default"), tables, inject=[parse_injection("drive-error")])


PROFILES = {"generic": {}, "zlac8015d": ZLAC}


@pytest.mark.parametrize("profile", sorted(PROFILES))
@pytest.mark.parametrize(("text", "fault"), [
    # Applied undetected: the drives follow setpoints a tick old, no fault.
    ("cmd-replay:at=8", None),
    ("cmd-replay:at=8,seen=0", None),
    ("cmd-replay:at=8,lag=5,seen=0", None),
    ("cmd-reorder:at=8", None),
    # Applied undetected: a flipped controlword enable bit takes a drive out of operation
    # enabled, and its next statusword is a MotorFault.
    ("cmd-corrupt:at=8", "motor_fault"),
    ("cmd-corrupt:at=8,bits=3", "motor_fault"),
])
def test_replayed_reordered_and_corrupted_rpdos_get_their_expected_reaction(
        text: str, fault: str | None, profile: str) -> None:
    rep = _run(text, PROFILES[profile])
    entry = rep["faults"][0]
    assert entry["expected_fault"] == entry["fault"] == fault, entry["reaction"]
    assert entry["as_expected"] is True, entry["reaction"]
    assert rep["outcome"] == "faults_as_expected"
    assert rep["frames"]["balanced"]


def test_the_firmware_ignores_another_nodes_frames_on_the_drives_cob_ids() -> None:
    """A replay by another node: the firmware sees RPDOs it did not send, and only counts them."""
    rep = _run("cmd-replay:at=8,seen=1")
    assert rep["faults"][0]["counts"]["firmware_rejected"] > 300
    assert rep["final_state"] == "running"


def test_a_short_cmd_corrupt_is_unjudged() -> None:
    """Fewer ticks than it takes an enable bit to flip but for one chance in a million."""
    entry = _run("cmd-corrupt:at=8,for=0.1")["faults"][0]
    assert entry["as_expected"] is None
    assert entry["expected_fault"] is None


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_garbage_is_unjudged_and_the_drives_survive_malformed_frames(profile: str) -> None:
    """Random frames, NMT and SDO requests of every length among them: nothing crashes.

    Chance decides whether one lands on a drive's PDO, heartbeat or EMCY ID with its length:
    whatever it causes must be a stop the firmware reports, never a run that dies.
    """
    rep = _run("garbage:at=8,for=3,load=0.5", PROFILES[profile])
    entry = rep["faults"][0]
    assert entry["as_expected"] is None
    assert entry["counts"]["firmware_rejected"] > 1000
    assert rep["final_state"] in ("running", "fault")
    if rep["final_state"] == "fault":
        assert entry["fault"] is not None
        assert entry["stop_latency_s"] is not None


def test_the_roles_are_the_drives_cob_ids() -> None:
    cfg, tables = paper(100.0)
    rig = Rig(replace(cfg, "motors", protocol="cia402", **ZLAC), load_plant("default"), tables)
    try:
        roles = roles_of(rig.emu, rig.db)
    finally:
        rig.shutdown()
    assert roles.protocol == "cia402"
    assert roles.heartbeat_ids == (0x704, 0x704, 0x705, 0x705)
    assert roles.firmware_heartbeat_id == 0x77F
    assert {0x184, 0x284, 0x384, 0x084, 0x704} <= roles.feedback_ids[0]
    assert {0x000, 0x080, 0x77F, 0x204, 0x304, 0x205} <= roles.command_ids
