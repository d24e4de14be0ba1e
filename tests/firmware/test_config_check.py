"""config_check's own cross-checks of ``[go_to_start]``."""

from __future__ import annotations

import pytest

from omr_fw.config import load_config
from omr_fw.config_check import go_to_start_problems, problems
from omr_fw.errors import ConfigError
from omr_fw.protocol.dbc import load_dbc


def test_the_defaults_have_no_go_to_start_problem() -> None:
    assert go_to_start_problems(load_config(None)) == []


@pytest.mark.parametrize(("override", "key"), [
    ("go_to_start.max_distance_m=0.1", "go_to_start.max_distance_m"),
    ("go_to_start.arrive_tolerance_m=0.3", "go_to_start.arrive_tolerance_m"),
    ("go_to_start.arrive_tolerance_deg=11", "go_to_start.arrive_tolerance_deg"),
    ("go_to_start.gain_1_s=10", "go_to_start.gain_1_s"),
    ("go_to_start.speed_m_s=1.0", "go_to_start.speed_m_s"),
])
def test_each_contradiction_is_named(override: str, key: str) -> None:
    extra = ["controller.rate_hz=10"] if "gain" in override else []
    extra += ["limits.wheel_speed_limit_rad_s=20"] if "speed_m_s" in override else []
    cfg = load_config(None, [override, *extra])
    found = problems(cfg, load_dbc())
    assert [p.key for p in found if p.key.startswith("go_to_start.")] == [key]


@pytest.mark.parametrize("override", ["go_to_start.speed_m_s=0", "go_to_start.max_distance_m=-1",
                                      "go_to_start.enabled=2"])
def test_bad_values_are_refused_by_key(override: str) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config(None, [override])
    assert "go_to_start." in str(exc.value.where)
