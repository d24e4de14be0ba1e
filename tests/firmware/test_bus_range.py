"""The bus carries every speed the configuration can command: gears 1..100, refusals that name why.

Wheel speeds go on the bus (the motor controllers apply gear and direction), so the DBC's
±83.88607 rad/s at 1e-5 rad/s holds whatever the gear; a limit beyond it, a coarser signal or an
encoder count that wraps within one feedback cycle is refused by ``config check``,
``bake-tables``, ``run`` and ``doctor`` alike (one check, :func:`check_bus_range`).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from omr_fw.config import load_config
from omr_fw.config_check import MAX_WHEEL_QUANTUM_RAD_S, check_bus_range, problems
from omr_fw.protocol.dbc import default_dbc_path, load_dbc

DB = load_dbc()
GEARS = [f"wheels.w{n}.gear_ratio={g}" for n, g in zip((1, 2, 3, 4), (1, 19.2, 100, 51),
                                                           strict=True)]
TOO_FAST = "limits.wheel_speed_limit_rad_s=90"


@pytest.mark.parametrize("gear", [1.0, 19.2, 100.0])
def test_every_gear_up_to_100_fits_at_the_largest_speed_the_bus_carries(gear: float) -> None:
    cfg = load_config(None, [f"wheels.w{n}.gear_ratio={gear}" for n in (1, 2, 3, 4)]
                      + ["limits.wheel_speed_limit_rad_s=83.88607"])
    assert check_bus_range(cfg, DB) == []


def test_a_limit_beyond_the_bus_range_names_the_speed_the_gear_and_the_range() -> None:
    problems = check_bus_range(load_config(None, [*GEARS, TOO_FAST]), DB)
    assert [p.key for p in problems] == ["limits.wheel_speed_limit_rad_s"]
    reason = problems[0].reason
    assert "90 rad/s at the wheel" in reason
    assert "gear ratio 100 of wheels.w3: 9000 rad/s at its motor shaft" in reason
    assert "[-83.88607, 83.88607] rad/s that W1_SpeedCmd of MotorCmdA carries" in reason
    assert "lower the limit to 83.88607 rad/s or less" in reason


def test_a_dbc_coarser_than_the_wheel_quantum_is_refused(tmp_path: Path) -> None:
    text = default_dbc_path().read_text().replace(
        "SG_ W4_Speed : 16|24@1- (1e-05,0) [-83.88607|83.88607]",
        "SG_ W4_Speed : 16|24@1- (0.0001,0) [-838.8607|838.8607]")
    path = tmp_path / "coarse.dbc"
    path.write_text(text)
    problems = check_bus_range(load_config(None, GEARS), load_dbc(str(path)))
    assert len(problems) == 1
    assert problems[0].reason.startswith("W4_Speed of WheelFb4 steps by 0.0001 rad/s")
    assert f"{MAX_WHEEL_QUANTUM_RAD_S:g} rad/s" in problems[0].reason


def test_an_encoder_count_that_wraps_within_a_feedback_cycle_is_refused() -> None:
    cfg = load_config(None, [*GEARS, "robot.encoder_counts_per_rev=2000000"])
    problems = check_bus_range(cfg, DB)
    assert [p.key for p in problems] == ["wheels.w3.gear_ratio"]  # w4 (51) still fits
    assert "gear ratio 100 at 30 rad/s" in problems[0].reason
    assert "per 10 ms WheelFb3 cycle" in problems[0].reason
    assert "8388608 that W3_Position (24 bits, wrapping)" in problems[0].reason


def test_problems_include_the_bus_range() -> None:
    found = problems(load_config(None, [TOO_FAST]), DB)
    assert "W1_SpeedCmd" in found[0].reason


@pytest.fixture
def too_fast_file(tmp_path: Path) -> Path:
    path = tmp_path / "robot.toml"
    path.write_text("[limits]\nwheel_speed_limit_rad_s = 90.0\n"
                    "[wheels.w3]\ncorner = \"front-right\"\ngear_ratio = 19.2\n")
    return path


def _assert_refused(res, where: str) -> None:
    assert res.code != 0
    last = res.err.strip().splitlines()[-1]
    assert last.startswith("error: 90 rad/s at the wheel (gear ratio 19.2 of wheels.w3")
    assert "83.88607" in last
    assert last.endswith(f"{where}: limits.wheel_speed_limit_rad_s")


def test_config_check_refuses_it(cli, too_fast_file: Path) -> None:
    _assert_refused(cli("config", "check", str(too_fast_file)), str(too_fast_file))


def test_bake_tables_refuses_it(cli, too_fast_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "t.omrt"
    res = cli("bake-tables", "--config", str(too_fast_file), "-o", str(out))
    _assert_refused(res, str(too_fast_file))
    assert not out.exists()


def test_run_refuses_it(cli, too_fast_file: Path, tmp_path: Path) -> None:
    res = cli("run", "-i", "virtual", "-c", "x", "--config", str(too_fast_file),
              "--tables", str(tmp_path / "none.omrt"))
    _assert_refused(res, str(too_fast_file))


def test_sim_refuses_it(cli, too_fast_file: Path) -> None:
    """The firmware itself refuses it, so no path into the loop clips a wheel on its own."""
    res = cli("sim", "--plant", "ideal", "--rate", "10", "--config", str(too_fast_file))
    assert res.code != 0
    assert "W1_SpeedCmd of MotorCmdA" in res.err.strip().splitlines()[-1]
