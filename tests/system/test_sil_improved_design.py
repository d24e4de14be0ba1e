"""The improved design through the lockstep SIL on the pinned default plant at 100 Hz: the
issue's bars, each with its tolerance, beside the paper's design on the same plant.

Every run goes through ``omr-fw sim --json`` with ``--set controller.design=improved`` (the
config key ``omr-fw run`` reads too), except the side-by-side one (:func:`hil.compare.compare`).
Each bar is asserted as the issue states it, and a tighter guard (about three times what the
run measures) catches a regression long before the bar would.
"""

from __future__ import annotations

import json
from functools import cache
from typing import Any

import pytest

from hil.compare import compare, format_compare
from hil.plant_config import load_plant
from omr_fw.config import load_config

IMPROVED = ("--set", "controller.design=improved")


@pytest.fixture
def sim(cli):
    def run(*sets: str) -> dict[str, Any]:
        args = ["sim", "--plant", "default", "--json", *IMPROVED]
        for s in sets:
            args += ["--set", s]
        res = cli(*args)
        assert res.code == 0, res.err
        report: dict[str, Any] = json.loads(res.out)
        assert report["final_state"] == "finished", report
        assert report["rate_hz"] == 100.0
        return report

    return run


@cache
def side_by_side() -> dict[str, Any]:
    return compare(load_config(), load_plant("default"), plant_name="default")


def test_paper_curve_improved_beside_the_paper_design() -> None:
    result = side_by_side()
    paper, imp = result["designs"]["paper"], result["designs"]["improved"]
    # The paper's design on this plant: the acceleration limit's v²/2a at the start.
    assert paper["max_pos_err_m"] == pytest.approx(0.0989, rel=0.05)
    assert paper["max_heading_err_deg"] == pytest.approx(1.22, rel=0.05)
    assert imp["max_pos_err_m"] <= 0.005                      # the bar: 0.5 cm
    assert imp["max_heading_err_deg"] <= 0.2                  # the bar: 0.2°
    assert imp["max_pos_err_m"] <= 0.0015                     # guard (measured 0.053 cm)
    assert imp["max_heading_err_deg"] <= 0.1                  # guard (measured 0.032°)
    assert imp["pos_err_settle_s"] == 0.0
    assert paper["pos_err_settle_s"] is None
    assert (paper["final_state"], imp["final_state"]) == ("finished", "finished")
    text = format_compare(result)
    for part in ("paper reports", "paper design", "improved design", "1.7", "0.3", "0.00048",
                 "5.6e-05", "never"):
        assert part in text, part


def test_offset_start_settles_below_1_cm_within_5_s(sim) -> None:
    r = sim("plant.start_offset_y_m=0.1", "plant.start_offset_deg=5")
    assert r["start_refusal"] == "none"
    assert r["max_pos_err_m"] == pytest.approx(0.1, rel=0.01)   # measured from the first tick
    assert r["pos_err_settle_s"] is not None
    assert r["pos_err_settle_s"] < 5.0                          # the bar
    assert r["pos_err_settle_s"] < 1.5                          # guard (measured 0.54 s)


@pytest.mark.parametrize(("scale", "guard_m"), [("1.03", 0.007), ("[1.03, 1, 1, 1]", 0.004)],
                         ids=["all-wheels", "wheel-1"])
def test_wheel_radius_error_with_the_pose_frame(sim, scale: str, guard_m: float) -> None:
    r = sim(f"plant.wheel_radius_scale={scale}")
    assert r["pose_source"] == "pose_frame"
    assert r["max_pos_err_m"] <= 0.017                          # the bar: the paper's 1.7 cm
    assert r["max_pos_err_m"] <= guard_m                        # guard (0.48 / 0.19 cm)


def test_constant_heading_within_the_tangent_limits(sim) -> None:
    r = sim("trajectory.heading_mode=constant")
    assert r["max_pos_err_m"] <= 0.005
    assert r["max_heading_err_deg"] <= 0.2
    assert r["max_pos_err_m"] <= 0.0015
    assert r["max_heading_err_deg"] <= 0.1
    assert "pos_err_settle_s" in r
