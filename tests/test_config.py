"""Configuration: paper defaults, round trip, every rejection names its key (CLI tests)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from omr_fw.config import (
    PAPER_CONTROL_POINTS_M,
    Config,
    SourceCycles,
    load_config,
    render,
    resolve_timeouts,
)

CYCLES = SourceCycles(pose_s=0.01, feedback_s=0.01)


def test_defaults_are_the_paper() -> None:
    cfg = Config()
    assert cfg.robot.wheel_radius_m == 0.030
    assert cfg.robot.wheelbase_m == 0.316
    assert cfg.robot.track_width_m == 0.270
    assert cfg.trajectory.control_points_m == PAPER_CONTROL_POINTS_M
    assert len(PAPER_CONTROL_POINTS_M) == 14
    assert cfg.trajectory.speed_limit_m_s == 0.6
    assert (cfg.controller.zeta, cfg.controller.g, cfg.controller.rate_hz) == (0.19, 3e-5, 100.0)
    assert cfg.limits.wheel_speed_limit_rad_s == 30.0


def test_rendered_config_loads_back_identically(tmp_path: Path) -> None:
    cfg = load_config(None, ["controller.zeta=0.5", "wheels.w2.direction=-1",
                             "timeouts.pose_timeout_s=0.2"])
    text = render(cfg, CYCLES)
    tomllib.loads(text)  # valid TOML
    path = tmp_path / "c.toml"
    path.write_text(text)
    assert load_config(path) == cfg


@pytest.mark.parametrize(("rate", "pose_s", "fb_s", "motor_s"), [
    (10.0, 0.5, 0.5, 1.0),        # 5 loop periods dominate at a slow loop
    (100.0, 0.08, 0.05, 0.1),     # 3 cycles + age, 3 cycles, the 100 ms floor
    (1000.0, 0.08, 0.03, 0.1),    # at 1 kHz the source cycles dominate, not 5 ms
])
def test_automatic_timeouts_follow_rate_and_sources(rate: float, pose_s: float, fb_s: float,
                                                    motor_s: float) -> None:
    tmo = resolve_timeouts(load_config(None, [f"controller.rate_hz={rate}"]), CYCLES)
    assert tmo.pose_s == pytest.approx(pose_s)
    assert tmo.feedback_s == pytest.approx(fb_s)
    assert tmo.motor_cmd_s == pytest.approx(motor_s)
    assert tmo.pose_ticks == round(pose_s * rate)


def test_config_show_prints_loadable_toml(cli, tmp_path: Path) -> None:
    res = cli("config", "show")
    assert res.code == 0
    assert tomllib.loads(res.out)["controller"]["zeta"] == 0.19
    assert "automatic: 0.08 s = 8 ticks" in res.out


BAD = [
    ("[robot]\nwheel_radius_mm = 30\n", "robot.wheel_radius_mm", "unknown key"),
    ("[robto]\n", "robto", "unknown key"),
    ("[robot]\nwheel_radius_m = \"big\"\n", "robot.wheel_radius_m", "expected a number"),
    ("[robot]\nwheel_radius_m = nan\n", "robot.wheel_radius_m", "finite"),
    ("[controller]\nzeta = inf\n", "controller.zeta", "finite"),
    ("[robot]\nwheel_radius_m = 0\n", "robot.wheel_radius_m", "greater than 0"),
    ("[robot]\ntrack_width_m = -0.2\n", "robot.track_width_m", "greater than 0"),
    ("[trajectory]\ncontrol_points_m = [[0, 0]]\n", "trajectory", "at least two control points"),
    ("[trajectory]\ncontrol_points_m = [[0, 0], [1, nan]]\n", "trajectory.control_points_m[1][1]",
     "finite"),
    ("[trajectory]\ncontrol_points_m = [[0, 0], [1]]\n", "trajectory.control_points_m[1]",
     "array of 2"),
    ("[trajectory]\nheading_mode = \"sideways\"\n", "trajectory.heading_mode", "one of"),
    ("[wheels.w1]\ndirection = 2\n", "wheels.w1", "direction must be 1 or -1"),
    ("[wheels.w1]\ncorner = \"front-left\"\n", "wheels", "exactly one wheel"),
    ("[robot]\nencoder_counts_per_rev = 4096.5\n", "robot.encoder_counts_per_rev",
     "expected an integer"),
    ("[bus]\nbitrate = true\n", "bus.bitrate", "expected an integer"),
    ("robot = 3\n", "robot", "expected a table"),
    ("[timeouts]\npose_timeout_s = 0.015\n", "timeouts.pose_timeout_s", "two pose cycles"),
    ("[timeouts]\nfeedback_timeout_s = 0.01\n", "timeouts.feedback_timeout_s",
     "two feedback cycles"),
    ("[timeouts]\nmotor_cmd_timeout_s = 0.015\n", "timeouts.motor_cmd_timeout_s",
     "two loop periods"),
    ("[controller]\nrate_hz = 3000\n", "controller.rate_hz", "highest rate that fits"),
    ("[robot\n", "", "not valid TOML"),
    ("[controller]\ndesign = \"fancy\"\n", "controller.design", "one of paper, improved"),
    ("[controller]\nlag_compensation_s = -0.1\n", "controller.lag_compensation_s",
     "at least 0"),
    ("[controller]\nhold_compensation = 1\n", "controller.hold_compensation",
     "expected true or false"),
    ("[trajectory]\ntime_scaling = \"warp\"\n", "trajectory.time_scaling", "one of"),
    ("[trajectory]\naccel_limit_m_s2 = 0\n", "trajectory.accel_limit_m_s2", "greater than 0"),
    ("[trajectory]\nheading_schedule = [[0.5, 0], [0.2, 10]]\n", "trajectory",
     "path fractions must increase"),
    ("[trajectory]\nheading_schedule = [[1.5, 0]]\n", "trajectory", "must be in [0, 1]"),
    ("[trajectory]\nheading_mode = \"scheduled\"\n", "trajectory", "at least one"),
]


@pytest.mark.parametrize(("text", "key", "reason"), BAD)
def test_config_check_rejects_with_key_and_reason(cli, tmp_path: Path, text: str, key: str,
                                                  reason: str) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(text)
    res = cli("config", "check", str(path))
    assert res.code == 2, res
    assert res.err.startswith("error: ")
    assert reason in res.err
    assert str(path) in res.err
    assert f": {key}" in res.err or not key
    assert "Traceback" not in res.err


def test_config_check_accepts_a_good_file(cli, tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text("[controller]\nrate_hz = 1000\n[wheels.w3]\ncorner = \"front-right\"\n"
                    "direction = -1\ngear_ratio = 12.5\n")
    res = cli("config", "check", str(path))
    assert res.code == 0, res.err
    assert "ok" in res.out


def test_missing_config_file(cli, tmp_path: Path) -> None:
    res = cli("config", "show", "--config", str(tmp_path / "nope.toml"))
    assert res.code == 2
    assert "file not found" in res.err
    assert "nope.toml" in res.err


def test_bad_override(cli) -> None:
    res = cli("config", "show", "--set", "zeta=0.3")
    assert res.code == 2
    assert "SECTION.KEY=VALUE" in res.err
    res = cli("config", "show", "--set", "controller.zeta=-1")
    assert res.code == 2
    assert "controller.zeta" in res.err


def test_debug_shows_the_traceback(cli) -> None:
    from omr_fw.errors import ConfigError
    with pytest.raises(ConfigError):
        cli("--debug", "config", "show", "--set", "controller.zeta=-1")


def test_version_and_help(cli) -> None:
    from omr_fw import __version__
    res = cli("--version")
    assert res.code == 0
    assert __version__ in res.out
    res = cli("--help")
    assert res.code == 0
    assert "config" in res.out
