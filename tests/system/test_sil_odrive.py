"""The SIL through the ODrive backend and the ODrive emulator tracks as the own protocol does."""

from __future__ import annotations

import pytest

from bench.common import paper
from hil.odrive.emulator import OdriveEmulator
from hil.plant_config import load_plant
from hil.sil import run_sil
from omr_fw.bake import bake
from omr_fw.config import load_config, replace

#: Every tracking figure of the SIL report.
METRICS = ("rms_pos_err_m", "max_pos_err_m", "rms_heading_err_deg", "max_heading_err_deg",
           "max_speed_err_m_s", "max_yaw_rate_err_rad_s")


@pytest.mark.parametrize("design", ["paper", "improved"])
def test_tracking_through_odrive_is_within_ten_percent_of_the_own_protocol(design: str) -> None:
    cfg, tables = paper(100.0)
    if design == "improved":
        cfg = load_config(None, ["controller.rate_hz=100", "controller.design=improved"])
        tables = bake(cfg)
    plant = load_plant("default")
    own = run_sil(cfg, plant, tables, stop_after_s=40.0).report
    odrive_cfg = replace(cfg, "motors", protocol="odrive")
    seen: list[object] = []
    rep = run_sil(odrive_cfg, plant, tables, stop_after_s=40.0,
                  observer=lambda _k, _fw, emu: seen.append(emu) if not seen else None).report
    assert isinstance(seen[0], OdriveEmulator)
    assert rep["final_state"] == own["final_state"] == "running"
    # One seed, one pose-noise realisation on both sides: what differs is the feedback (the own
    # emulator's encoder quantisation and speed noise; ODrive's float estimates are exact) and
    # the start (arming waits for the closed-loop heartbeat, 100 ms). Measured: within 1 % on
    # every metric; the bound is 10 %; 5 % leaves room and still catches a backend or
    # emulator defect (another pose realisation alone moved the maxima by 20-30 %).
    for key in METRICS:
        assert rep[key] == pytest.approx(own[key], rel=0.05), (key, rep[key], own[key])
    assert rep["pos_err_settle_s"] == own["pos_err_settle_s"]
    assert 0 <= own["running_ticks"] - rep["running_ticks"] <= 10     # a heartbeat cycle
    assert rep["frames"]["balanced"]
    assert rep["frames_sha256"] != own["frames_sha256"]

