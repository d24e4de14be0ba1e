"""The example paths bake and track on the default plant with the improved design, within the
issue's bars (0.5 cm, 0.2°), through ``omr-fw sim --json`` (lockstep SIL, simulated clock).

Each bar is asserted as the issue states it, with a tighter guard (a few times what the run
measures) that catches a regression long before the bar would.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture
def sim(cli):
    def run(name: str) -> dict[str, Any]:
        res = cli("sim", "--plant", "default", "--design", "improved", "--config",
                  str(EXAMPLES / name), "--json")
        assert res.code == 0, res.err
        report: dict[str, Any] = json.loads(res.out)
        assert report["outcome"] == "finished", report
        return report

    return run


@pytest.mark.parametrize(("name", "guard_m", "guard_deg"), [
    ("paper.toml", 0.0015, 0.1),              # measured 0.053 cm, 0.032°
    ("figure-eight.toml", 0.0015, 0.1),       # measured 0.053 cm, 0.030°
    ("rounded-rectangle.toml", 0.0015, 0.18),  # measured 0.058 cm, 0.141°
    ("waypoints.toml", 0.0015, 0.1),          # measured 0.052 cm, 0.030°
])
def test_example_path_tracks_within_the_bars(sim, name: str, guard_m: float,
                                             guard_deg: float) -> None:
    report = sim(name)
    assert report["max_pos_err_m"] <= 0.005                   # the bar: 0.5 cm
    assert report["max_heading_err_deg"] <= 0.2               # the bar: 0.2°
    assert report["max_pos_err_m"] <= guard_m
    assert report["max_heading_err_deg"] <= guard_deg
    assert report["final_speed_m_s"] == 0.0
