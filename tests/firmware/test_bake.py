"""The bake: golden figures of the paper's curve, straight and figure-eight paths, limits.

Golden figures (docs/derivation.md, "The reference") at the stated digits. Path length, T, speed
range, ρ range and the g bound come from the bake's dense, refined float64 evaluation (the
header); K ranges, max |Ωd| and the max wheel speed from the stored rows of the 100 Hz table.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from omr_fw import config_check
from omr_fw.bake import bake, wheel_speed_demand_rad_s
from omr_fw.config import Config, load_config, replace
from omr_fw.errors import DesignError
from omr_fw.kinematics import MecanumKinematics
from omr_fw.protocol.dbc import load_dbc
from omr_fw.tables import Tables, bake_hash, check_tables_match, summarize

STRAIGHT = ((0.0, 0.0), (2.0, 1.0))
FIGURE_EIGHT = ((0.0, 0.0), (3.0, 3.0), (3.0, -3.0), (-3.0, 3.0), (-3.0, -3.0), (0.0, 0.0))


def sig(x: float, digits: int) -> str:
    return f"{x:.{digits}g}"


@pytest.fixture(scope="module")
def paper() -> Tables:
    return bake(Config())


def test_golden_figures_of_the_papers_curve(paper: Tables) -> None:
    h, s = paper.header, summarize(paper)
    assert round(h["path_length_m"], 3) == 31.075
    assert round(h["min_duration_s"], 3) == 140.833
    assert (round(h["speed_min_m_s"], 4), round(h["speed_max_m_s"], 4)) == (0.1698, 0.6000)
    assert (round(h["rho_min_m"], 3), round(h["rho_max_m"], 3)) == (2.787, 14.645)
    assert sig(s["omega_abs_max_rad_s"], 3) == "0.0865"
    assert sig(h["g_bound"], 4) == "0.0001746"
    assert (sig(s["k1_min_1_s"], 3), sig(s["k1_max_1_s"], 3)) == ("0.00449", "0.0328")
    assert (sig(s["k2_min_1_s"], 3), sig(s["k2_max_1_s"], 3)) == ("4.91e-05", "0.000441")
    assert (sig(s["k3_min_1_s"], 3), sig(s["k3_max_1_s"], 3)) == ("0.00471", "0.0329")
    assert round(h["max_wheel_speed_rad_s"], 2) == 20.64
    assert h["fallback_rows"] == 0


def test_rows_and_the_end_of_the_path(paper: Tables) -> None:
    assert paper.rate_hz == 100.0
    assert paper.n_rows == 14085                       # ceil(140.8333 s × 100 Hz) + 1
    assert paper.duration_s == pytest.approx(140.84)
    last = paper.data[-1]
    assert (last[paper.col("x_m")], last[paper.col("y_m")]) == (0.0, 0.0)
    assert last[paper.col("phi_rad")] == pytest.approx(2 * math.pi, abs=1e-6)
    assert float(paper.column("speed_m_s").max()) <= np.float32(0.6)
    assert np.all(np.isfinite(paper.data))


def test_feedforward_wheel_speeds_are_eq1(paper: Tables) -> None:
    jac = MecanumKinematics.from_config(Config()).inverse_matrix()
    body = paper.data[:, [paper.col("vx_m_s"), paper.col("vy_m_s"),
                          paper.col("omega_rad_s")]].astype(np.float64)
    wheels = paper.data[:, [paper.col(f"w{i}_ff_rad_s") for i in range(1, 5)]]
    np.testing.assert_allclose(wheels, body @ jac.T, rtol=1e-6, atol=1e-5)
    assert float(np.abs(wheels).max()) == pytest.approx(paper.header["max_wheel_speed_rad_s"],
                                                        rel=1e-6)


def test_header_records_the_design(paper: Tables) -> None:
    h = paper.header
    assert h["config_hash"] == bake_hash(Config())
    assert (h["zeta"], h["g"], h["v_max_m_s"], h["gain_fallback"]) == (0.19, 3e-5, 0.6, "none")
    assert h["design"]["controller"]["rate_hz"] == 100.0
    assert h["design"]["trajectory"]["control_points_m"][1] == [6.5, 0.0]
    assert {c["name"]: c["unit"] for c in h["columns"]}["k1_1_s"] == "1/s"
    check_tables_match(paper, Config(), "paper")


def test_one_kilohertz_bake() -> None:
    t = bake(replace(Config(), "controller", rate_hz=1000.0))
    assert t.n_rows == 140835
    assert t.duration_s == pytest.approx(140.834)
    assert round(summarize(t)["k1_max_1_s"], 4) == 0.0328


@pytest.mark.parametrize("points", [STRAIGHT, FIGURE_EIGHT], ids=["straight", "figure-eight"])
def test_zero_curvature_without_a_way_out_is_refused(points: tuple[tuple[float, ...], ...]
                                                     ) -> None:
    cfg = replace(Config(), "trajectory", control_points_m=points, speed_limit_m_s=0.5)
    with pytest.raises(DesignError) as info:
        bake(cfg, lambda key: f"robot.toml: {key}")
    what = info.value.what
    assert "straight" in what
    assert "inflection" in what
    assert "ζ >= 1" in what
    assert 'controller.gain_fallback = "critical"' in what
    assert info.value.where == "robot.toml: controller.zeta"


@pytest.mark.parametrize("points", [STRAIGHT, FIGURE_EIGHT], ids=["straight", "figure-eight"])
@pytest.mark.parametrize(("zeta", "fallback"), [(1.0, "none"), (2.0, "none"),
                                                (0.19, "critical")])
def test_zero_curvature_bakes_with_a_way_out(points: tuple[tuple[float, ...], ...],
                                             zeta: float, fallback: str) -> None:
    cfg = replace(Config(), "trajectory", control_points_m=points, speed_limit_m_s=0.5)
    cfg = replace(cfg, "controller", zeta=zeta, gain_fallback=fallback)
    t = bake(cfg)
    assert np.all(np.isfinite(t.data))
    h = t.header
    assert h["rho_max_m"] is None
    assert (h["g_bound"] is None) == (zeta >= 1.0)
    k1, k2 = t.column("k1_1_s"), t.column("k2_1_s")
    assert np.all(k1 > 0)
    assert np.all(k2 > 0)
    if fallback == "critical":
        assert 0 < h["fallback_rows"] <= t.n_rows
        assert h["fallback_rows"] == int(np.count_nonzero(k1 == k2))
        if points == STRAIGHT:
            assert h["fallback_rows"] == t.n_rows
    else:
        assert h["fallback_rows"] == 0
    if points == STRAIGHT:
        assert h["rho_min_m"] is None
        assert h["zero_curvature"] == "the whole path is a straight line"
        np.testing.assert_array_equal(t.column("curvature_1_m"), 0.0)


def test_g_above_the_bound_names_the_largest_admissible_g() -> None:
    cfg = replace(Config(), "controller", g=1e-3)
    with pytest.raises(DesignError, match=r"largest admissible g is 0\.0001746") as info:
        bake(cfg, lambda key: "--g" if key == "controller.g" else key)
    assert info.value.where == "--g"
    t = bake(replace(cfg, "controller", gain_fallback="critical"))
    assert t.header["fallback_rows"] > 0


def test_standstill_rows_have_zero_gains() -> None:
    cfg = replace(Config(), "trajectory",
                  control_points_m=((0.0, 0.0), (0.0, 0.0), (2.0, 1.0), (3.0, 3.0), (3.0, 3.0)))
    t = bake(replace(cfg, "controller", zeta=1.0))
    assert np.all(np.isfinite(t.data))
    for row in (0, -1):
        assert t.data[row, t.col("speed_m_s")] == 0.0
        assert [t.data[row, t.col(k)] for k in ("k1_1_s", "k2_1_s", "k3_1_s")] == [0, 0, 0]


def test_wheel_speed_limit_is_checked() -> None:
    cfg = replace(Config(), "limits", wheel_speed_limit_rad_s=15.0)
    with pytest.raises(DesignError, match=r"needs 20.64 rad/s .* above the 15 rad/s limit"
                                          r".* 0.436 m/s or less") as info:
        bake(cfg)
    assert info.value.where == "limits.wheel_speed_limit_rad_s"


def test_config_check_reports_the_trajectory_wheel_speed() -> None:
    assert round(wheel_speed_demand_rad_s(Config()), 2) == 20.64
    cfg = load_config(None, ["limits.wheel_speed_limit_rad_s=15"])
    problems = config_check.check_trajectory(cfg)
    assert [p.key for p in problems] == ["limits.wheel_speed_limit_rad_s"]
    assert "15 rad/s" in problems[0].reason
    assert "20.64 rad/s" in problems[0].reason
    db = load_dbc()
    assert [p.key for p in config_check.problems(cfg, db, trajectory=True)] == [
        "limits.wheel_speed_limit_rad_s"]
    assert config_check.problems(cfg, db) == []
    assert config_check.problems(Config(), db, trajectory=True) == []


def test_config_check_reports_a_path_that_does_not_move() -> None:
    cfg = load_config(None, ["trajectory.control_points_m=[[1, 1], [1, 1]]"])
    problems = config_check.check_trajectory(cfg)
    assert [p.key for p in problems] == ["trajectory.control_points_m"]
    assert "zero length" in problems[0].reason


def test_geared_and_mirrored_motors() -> None:
    """w_ff are wheel speeds, as on the bus: the mounting changes only the motor-speed figure."""
    plain = bake(replace(Config(), "controller", rate_hz=10.0))
    cfg = load_config(None, ["controller.rate_hz=10", "wheels.w3.gear_ratio=12.5",
                             "wheels.w2.direction=-1"])
    geared = bake(cfg)
    for n in range(1, 5):
        np.testing.assert_array_equal(geared.column(f"w{n}_ff_rad_s"),
                                      plain.column(f"w{n}_ff_rad_s"))
    assert geared.header["max_wheel_speed_rad_s"] == plain.header["max_wheel_speed_rad_s"]
    w3_peak = float(np.max(np.abs(plain.column("w3_ff_rad_s"))))
    assert geared.header["max_motor_speed_rad_s"] == pytest.approx(
        max(12.5 * w3_peak, plain.header["max_motor_speed_rad_s"]), rel=1e-6)
    assert config_check.check_trajectory(cfg) == []


def test_a_bake_too_large_is_refused_before_allocating() -> None:
    cfg = load_config(None, ["controller.rate_hz=1000", "trajectory.speed_limit_m_s=1e-4"])
    with pytest.raises(DesignError, match="exceed the 20000000 a bake allows") as info:
        bake(cfg, lambda key: f"cfg: {key}")
    assert info.value.where == "cfg: controller.rate_hz"
