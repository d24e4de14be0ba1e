"""The SIL through the cia402 backend and the emulated CiA 402 drives on the plant's wheels.

Both profiles (generic, one axis per node; zlac8015d, two axes per node) fly the paper's path
on the default plant and track as the own protocol does; the firmware's SDO start-up runs
against the emulated drives before the loop, as ``omr-fw run`` does.
"""

from __future__ import annotations

import math
import subprocess
import sys
from typing import Any

import pytest

pytest.importorskip("canopen")

from bench.common import paper
from hil.cia402.plant_side import Cia402Emulator
from hil.plant_config import load_plant
from hil.sil import run_sil
from omr_fw.bake import bake
from omr_fw.config import Config, load_config, replace
from omr_fw.tables import Tables

#: The zlac8015d drives on nodes 4 and 5 (the RPDO2 of nodes 1-3, 0x301-0x303, are the
#: firmware's FwTelemetry, FwPose and FwVelocity).
ZLAC = {"cia402_node_ids": (4, 4, 5, 5), "cia402_profiles": ("zlac8015d",) * 4}
PROFILES = {"generic": {}, "zlac8015d": ZLAC}
#: The tracking figures of ``omr-fw sim --json``.
FIGURES = ("rms_pos_err_m", "max_pos_err_m", "rms_heading_err_deg", "max_heading_err_deg")
_own: dict[str, dict[str, Any]] = {}


def _design(design: str) -> tuple[Config, Tables]:
    if design == "paper":
        return paper(100.0)
    cfg = load_config(None, ["controller.rate_hz=100", "controller.design=improved"])
    return cfg, bake(cfg)


def _own_report(design: str, cfg: Config, tables: Tables) -> dict[str, Any]:
    if design not in _own:
        _own[design] = run_sil(cfg, load_plant("default"), tables, stop_after_s=40.0).report
    return _own[design]


@pytest.mark.parametrize("profile", sorted(PROFILES))
@pytest.mark.parametrize("design", ["paper", "improved"])
def test_tracking_through_cia402_is_within_ten_percent_of_the_own_protocol(
        design: str, profile: str) -> None:
    cfg, tables = _design(design)
    own = _own_report(design, cfg, tables)
    c = replace(cfg, "motors", protocol="cia402", **PROFILES[profile])
    seen: list[Any] = []
    rep = run_sil(c, load_plant("default"), tables, stop_after_s=40.0,
                  observer=lambda _k, _fw, emu: seen.append(emu) if not seen else None).report
    assert isinstance(seen[0], Cia402Emulator)
    assert rep["final_state"] == own["final_state"] == "running"
    for key in FIGURES:
        assert rep[key] == pytest.approx(own[key], rel=0.10), key
    assert rep["frames"]["balanced"]
    assert rep["frames_sha256"] != own["frames_sha256"]


@pytest.mark.parametrize("profile", sorted(PROFILES))
@pytest.mark.parametrize("design", ["paper", "improved"])
def test_the_whole_rpm_target_costs_no_tracking_on_a_noise_free_plant(
        design: str, profile: str) -> None:
    """The ideal plant follows its targets at once: the drive unit's rounding is all that shows.

    It has no acceleration limit either, so the ZLAC8015D's ramp (100 ms by default) would be
    the only one and is made 1 ms here. Nor has it a speed loop to smooth the one-unit steps
    of the carried rounding error: each wheel's angle may lag or lead the exact command by half
    a unit for a tick, which turns the robot by up to ``0.5 unit T r / (lx + ly)`` (0.003 deg
    here), as much as the paper's design's whole maximum heading error on this plant
    (0.015 deg). The maximum heading error may differ by that much.
    """
    cfg, tables = _design(design)
    plant = load_plant("ideal")
    own = run_sil(cfg, plant, tables, stop_after_s=40.0).report
    extra = {"cia402_profile_accel": 1} if profile == "zlac8015d" else {}
    rep = run_sil(replace(cfg, "motors", protocol="cia402", **PROFILES[profile], **extra),
                  plant, tables, stop_after_s=40.0).report
    for key in FIGURES[:3]:
        assert rep[key] == pytest.approx(own[key], rel=0.10), key
    r = cfg.robot
    unit_rad_s = 2.0 * math.pi / 60.0 / min(w.gear_ratio for w in cfg.wheels.as_tuple())
    half_unit_deg = math.degrees(0.5 * unit_rad_s * cfg.period_s * r.wheel_radius_m
                                 / (0.5 * (r.wheelbase_m + r.track_width_m)))
    key = "max_heading_err_deg"
    assert abs(rep[key] - own[key]) <= max(0.10 * own[key], half_unit_deg), key


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_the_firmware_configures_the_drives_by_sdo_before_the_loop(profile: str) -> None:
    cfg, tables = paper(100.0)
    c = replace(cfg, "motors", protocol="cia402", **PROFILES[profile])
    seen: list[Cia402Emulator] = []

    def first(k: int, _fw: Any, emu: Any) -> None:
        if k == 0:
            seen.append(emu)
    rep = run_sil(c, load_plant("default"), tables, stop_after_s=3.0, observer=first).report
    emu = seen[0]
    for d in emu.drives.drives:
        assert d.get(0x6061) == 3                         # profile velocity, read back
        assert d.get(0x1016, 1) == 127 << 16 | 300        # consumes the firmware's heartbeat
        assert d.get(0x1017) == 100
        assert d.nmt_state == "OPERATIONAL"
    start_up = rep["frames"]["start_up"]
    assert start_up["drives_received"] > 50
    assert start_up["drives_sent"] > 50
    assert rep["frames"]["balanced"]
    assert rep["final_state"] == "running"


def test_the_drive_feedback_the_loop_uses_is_one_tick_old() -> None:
    """SYNC after the tick's RPDOs: the TPDOs it samples are read at the next tick."""
    cfg, tables = paper(100.0)
    rep = run_sil(replace(cfg, "motors", protocol="cia402"), load_plant("default"), tables,
                  stop_after_s=3.0).report
    age = rep["cia402"]
    assert age["feedback_ticks"] > 250
    assert age["feedback_age_min_s"] == age["feedback_age_max_s"] == pytest.approx(0.01)


def test_the_sil_runs_the_cia402_backend_from_the_command_line() -> None:
    """It takes the backend (a fault that does not apply to it is what stops this run)."""
    res = subprocess.run([sys.executable, "-m", "omr_fw.cli", "sim", "--set",
                          "motors.protocol=cia402", "--inject", "drive-error"],
                         capture_output=True, text=True, check=False)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines()[-1] == (
        "error: fault drive-error applies to motors.protocol = odrive only, not cia402, "
        "--inject drive-error")
