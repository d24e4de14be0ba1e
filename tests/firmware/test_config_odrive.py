"""[motors] keys of the ODrive backend: node IDs per wheel, firmware line, input mode."""

from __future__ import annotations

from pathlib import Path

import pytest

from omr_fw.config import Config, load_config
from omr_fw.errors import ConfigError


def _load(tmp_path: Path, text: str) -> Config:
    path = tmp_path / "robot.toml"
    path.write_text(text, encoding="utf-8")
    return load_config(str(path))


def test_the_defaults_number_the_wheels_and_speak_firmware_06() -> None:
    m = Config().motors
    assert m.node_ids == (1, 2, 3, 4)
    assert m.odrive_firmware == "0.6"
    assert m.odrive_input_mode == "passthrough"


def test_odrive_keys_load_from_toml(tmp_path: Path) -> None:
    cfg = _load(tmp_path, '[motors]\nnode_ids = [5, 6, 7, 9]\n'
                          'odrive_firmware = "0.5"\nodrive_input_mode = "vel_ramp"\n')
    assert cfg.motors.node_ids == (5, 6, 7, 9)
    assert cfg.motors.odrive_firmware == "0.5"
    assert cfg.motors.odrive_input_mode == "vel_ramp"


@pytest.mark.parametrize(("text", "message"), [
    ("node_ids = [1, 2, 2, 4]", "each wheel needs its own node ID, got [1, 2, 2, 4]"),
    ("node_ids = [1, 2, 3, 64]", "motors.node_ids"),
    ("node_ids = [1, 2, 3]", "expected an array of 4 values, got 3"),
    ('odrive_firmware = "0.4"', "motors.odrive_firmware"),
    ('odrive_input_mode = "trap_traj"', "motors.odrive_input_mode"),
])
def test_bad_odrive_keys_are_named_errors(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, f"[motors]\n{text}\n")
    assert message in str(err.value)
