"""Plant knobs: the named plants, files, overrides, and every rejection naming its key."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest

from hil.plant_config import (
    IDEAL,
    NAMED_PLANTS,
    PlantConfig,
    describe_knobs,
    knobs,
    load_plant,
    render_plant,
    resolve_encoder,
    resolve_motor_timeout_s,
    validate_plant,
)
from omr_fw.config import Config, TimeoutsConfig, load_config
from omr_fw.errors import ConfigError

REQUIRED = ("motor_lag_s", "wheel_accel_limit_rad_s2", "wheel_speed_limit_rad_s",
            "encoder_counts_per_rev", "speed_noise_rad_s", "pose_noise_m", "pose_noise_deg",
            "pose_delay_s", "cmd_latency_s", "wheel_radius_scale", "start_offset_x_m",
            "start_offset_y_m", "start_offset_deg", "motor_timeout_s", "wheel_slip")


def test_default_plant_is_pinned() -> None:
    p = load_plant("default")
    assert p == PlantConfig()
    assert (p.motor_lag_s, p.wheel_accel_limit_rad_s2, p.wheel_speed_limit_rad_s) == (
        0.05, 60.0, 30.0)
    assert (p.encoder_counts_per_rev, p.speed_noise_rad_s) == (None, 0.02)  # auto: the robot's
    assert (p.pose_noise_m, p.pose_noise_deg, p.pose_delay_s) == (0.001, 0.05, 0.01)
    assert (p.wheel_slip, p.wheel_radius_scale, p.cmd_latency_s) == ((0.0,), (1.0,), 0.0)
    assert p.motor_timeout_s is None
    assert resolve_motor_timeout_s(p, 100.0) == pytest.approx(0.1)
    assert resolve_motor_timeout_s(p, 50.0) == pytest.approx(0.2)  # 10 loop periods
    assert resolve_motor_timeout_s(p, 1000.0) == pytest.approx(0.1)


def test_ideal_plant_has_no_imperfection() -> None:
    p = load_plant("ideal")
    assert p == IDEAL == NAMED_PLANTS["ideal"]
    assert p.motor_lag_s == p.wheel_accel_limit_rad_s2 == p.wheel_speed_limit_rad_s == 0.0
    assert p.encoder_counts_per_rev == 0
    assert p.speed_noise_rad_s == p.pose_noise_m == p.pose_noise_deg == 0.0
    assert p.pose_delay_s == p.cmd_latency_s == 0.0
    assert p.per_wheel("wheel_slip") == (0.0,) * 4
    assert p.per_wheel("wheel_radius_scale") == (1.0,) * 4


def test_every_knob_is_documented_with_unit_and_meaning() -> None:
    listed = {k.key: k for k in knobs()}
    assert set(REQUIRED) <= set(listed)
    for key in REQUIRED:
        assert listed[key].meaning, key
    assert listed["motor_lag_s"].unit == "s"
    assert listed["motor_lag_s"].default == "0.05"
    assert listed["motor_lag_s"].ideal == "0"
    assert listed["motor_timeout_s"].default == "auto"
    text = describe_knobs()
    for key in listed:
        assert key in text


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "plant.toml"
    path.write_text(text)
    return path


def test_file_takes_default_for_missing_keys_and_one_or_four_values(tmp_path: Path) -> None:
    path = _write(tmp_path, "[plant]\nmotor_lag_s = 0.02\nwheel_radius_scale = 1.01\n"
                            "wheel_slip = [0.0, 0.1, 0.0, 0.05]\nmotor_timeout_s = \"auto\"\n")
    p = load_plant(path)
    assert p == dataclasses.replace(PlantConfig(), motor_lag_s=0.02, wheel_radius_scale=(1.01,),
                                    wheel_slip=(0.0, 0.1, 0.0, 0.05))
    assert p.per_wheel("wheel_radius_scale") == (1.01,) * 4


@pytest.mark.parametrize(("text", "key", "what"), [
    ("[plant]\nmotor_lag = 0.02\n", "plant.motor_lag", "unknown key"),
    ("[plant]\nmotor_lag_s = \"slow\"\n", "plant.motor_lag_s", "expected a number"),
    ("[plant]\nmotor_lag_s = nan\n", "plant.motor_lag_s", "finite"),
    ("[plant]\npose_noise_m = -0.1\n", "plant.pose_noise_m", "at least 0"),
    ("[plant]\nencoder_counts_per_rev = 40.5\n", "plant.encoder_counts_per_rev", "integer"),
    ("[plant]\nwheel_radius_scale = [1.0, 1.0]\n", "plant.wheel_radius_scale", "one value or four"),
    ("[plant]\nwheel_slip = [0.0, 1.5, 0.0, 0.0]\n", "plant.wheel_slip[1]", "at most"),
    ("[plant]\nmotor_timeout_s = 0\n", "plant.motor_timeout_s", "greater than 0"),
    ("[plant]\nmax_delta = 16\n", "plant.max_delta", "at most 15"),
    ("[robot]\nwheel_radius_m = 0.03\n", "robot", "unknown table"),
])
def test_bad_files_name_file_and_key(tmp_path: Path, text: str, key: str, what: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError, match=what) as exc:
        load_plant(path)
    assert exc.value.where == f"{path}: {key}"


def test_unreadable_files_are_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found") as exc:
        load_plant(tmp_path / "missing.toml")
    assert exc.value.where == str(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_plant(_write(tmp_path, "[plant\n"))


def test_overrides_apply_to_named_plants_and_files(tmp_path: Path) -> None:
    p = load_plant("ideal", ["plant.motor_lag_s=0.1", "plant.wheel_slip=[0, 0, 0.1, 0]",
                             "controller.zeta=0.5"])
    assert p == dataclasses.replace(IDEAL, motor_lag_s=0.1, wheel_slip=(0.0, 0.0, 0.1, 0.0))
    f = load_plant(_write(tmp_path, "[plant]\nmotor_timeout_s = 0.3\n"),
                   ["plant.motor_timeout_s=auto"])
    assert f.motor_timeout_s is None


@pytest.mark.parametrize(("override", "key", "what"), [
    ("plant.lag=0.1", "plant.lag", "unknown key"),
    ("plant.max_delta=2.5", "plant.max_delta", "expected an integer"),
    ("plant.pose_delay_s=7", "plant.pose_delay_s", "at most 6.5"),
    ("plant.motor_lag_s=inf", "plant.motor_lag_s", "finite"),
])
def test_bad_overrides_name_the_key(override: str, key: str, what: str) -> None:
    with pytest.raises(ConfigError, match=what) as exc:
        load_plant("default", [override])
    assert exc.value.where == f"plant default with --set: {key}"


def test_validate_timeout_against_loop_rate_and_command_cycle() -> None:
    fast = dataclasses.replace(PlantConfig(), motor_timeout_s=0.015)
    with pytest.raises(ConfigError, match="two loop periods") as exc:
        validate_plant(fast, 100.0)
    assert exc.value.where == "plant.motor_timeout_s"
    with pytest.raises(ConfigError, match="two MotorCmdA cycles"):
        validate_plant(fast, 1000.0)  # 2 ms of loop, but the DBC cycle is 10 ms
    validate_plant(dataclasses.replace(PlantConfig(), motor_timeout_s=0.02), 100.0)
    validate_plant(PlantConfig(), 10.0)  # auto: 1 s at 10 Hz


def test_auto_timeout_follows_the_config_when_it_says() -> None:
    cfg = Config(timeouts=TimeoutsConfig(motor_cmd_timeout_s=0.25))
    assert resolve_motor_timeout_s(PlantConfig(), 100.0, cfg) == 0.25
    assert resolve_motor_timeout_s(dataclasses.replace(PlantConfig(), motor_timeout_s=0.5),
                                   100.0, cfg) == 0.5


def test_encoder_must_count_what_the_firmware_thinks() -> None:
    plant = dataclasses.replace(PlantConfig(), encoder_counts_per_rev=2048)
    with pytest.raises(ConfigError, match="mis-scaled") as exc:
        validate_plant(plant, 100.0, cfg=Config())
    assert exc.value.where == "plant.encoder_counts_per_rev"
    validate_plant(IDEAL, 100.0, cfg=Config())  # 0 = exact, at the config's resolution


@pytest.mark.parametrize("cpr", [1024, 4096, 1 << 20])
def test_the_default_plant_counts_the_robots_encoder(cpr: int) -> None:
    """Counts per revolution are a fact of the robot: every named plant follows the config."""
    cfg = load_config(None, [f"robot.encoder_counts_per_rev={cpr}"])
    for name, exact in (("default", False), ("ideal", True)):
        plant = load_plant(name)
        validate_plant(plant, 100.0, cfg=cfg)
        assert resolve_encoder(plant, cfg) == (cpr, exact)
    auto = load_plant("ideal", ["plant.encoder_counts_per_rev=auto"])
    assert auto.encoder_counts_per_rev is None
    assert resolve_encoder(auto, cfg) == (cpr, False)
    assert f"(automatic: {cpr} counts/rev" in render_plant(PlantConfig(), 0.1, cfg)


@pytest.mark.parametrize("name", sorted(NAMED_PLANTS))
def test_rendered_plant_loads_back(tmp_path: Path, name: str) -> None:
    plant = dataclasses.replace(NAMED_PLANTS[name], wheel_slip=(0.0, 0.1, 0.0, 0.0))
    text = render_plant(plant, 0.1)
    assert "[plant]" in text
    assert "automatic: 0.1 s" in text
    tomllib.loads(text)
    assert load_plant(_write(tmp_path, text)) == plant
