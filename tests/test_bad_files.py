"""Bad files, wherever the firmware and the simulator read them: one clear error each.

Truncated and corrupted tables, tables baked for another geometry or rate (refused with both
values), a DBC without a required message or of another protocol version, a configuration or
a plant with NaN. The commands print ``error: <what>, <where>`` and exit non-zero; the
firmware's constructor refuses what it cannot run with.
"""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

import can
import pytest

from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.errors import ProtocolError, TablesError
from omr_fw.protocol.dbc import default_dbc_path, load_dbc
from omr_fw.runtime.firmware import Firmware
from omr_fw.tables import Tables, tables_to_bytes


@cache
def baked(rate_hz: float = 10.0, *overrides: str) -> tuple[Config, Tables]:
    cfg = load_config(None, [f"controller.rate_hz={rate_hz}", *overrides])
    return cfg, bake(cfg)


def write(tmp_path: Path, name: str, data: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("command", ["sim", "run"])
def test_truncated_tables_are_refused_naming_the_file(cli, tmp_path: Path, command: str) -> None:
    image = tables_to_bytes(baked()[1])
    for size in (0, 10, 3000, len(image) - 1):
        path = write(tmp_path, f"t{size}.omrt", image[:size])
        rate = (["--set", "controller.rate_hz=10", "-i", "virtual", "-c", "bad-files"]
                if command == "run" else ["--rate", "10"])
        res = cli(command, *rate, "--tables", str(path))
        assert res.code == 3, res.err
        line = error_line(res.err)
        assert line.endswith(f", {path}")
        assert ("truncated" in line or "empty" in line or "corrupted" in line), line


def test_corrupted_tables_are_refused(cli, tmp_path: Path) -> None:
    image = bytearray(tables_to_bytes(baked()[1]))
    image[len(image) // 2] ^= 0x40                     # one bit in the data
    path = write(tmp_path, "flip.omrt", bytes(image))
    res = cli("sim", "--rate", "10", "--tables", str(path))
    assert res.code == 3
    assert "corrupted" in error_line(res.err)


def test_tables_for_another_geometry_are_refused_with_both_values(cli, tmp_path: Path) -> None:
    path = tmp_path / "r50.omrt"
    assert cli("bake-tables", "--rate", "10", "--set", "robot.wheel_radius_m=0.05", "-o",
               str(path)).code == 0
    res = cli("sim", "--rate", "10", "--tables", str(path))
    assert res.code == 3
    line = error_line(res.err)
    assert "robot.wheel_radius_m = 0.05 in the tables, 0.03 in the config" in line


@pytest.mark.parametrize("command", ["sim", "run"])
def test_tables_for_another_rate_are_refused_with_both_rates(cli, tmp_path: Path,
                                                             command: str) -> None:
    path = tmp_path / "r20.omrt"
    assert cli("bake-tables", "--rate", "20", "-o", str(path)).code == 0
    args = ["--rate", "10"] if command == "sim" else ["--set", "controller.rate_hz=10", "-i",
                                                       "virtual", "-c", "bad-rate"]
    res = cli(command, *args, "--tables", str(path))
    assert res.code == 3
    line = error_line(res.err)
    assert "20 Hz" in line
    assert "10 Hz" in line


def test_the_firmware_itself_refuses_tables_of_another_rate() -> None:
    cfg10, _ = baked(10.0)
    _, tables20 = baked(20.0)
    bus = can.Bus(interface="virtual", channel="bad-files-fw")
    try:
        with pytest.raises(TablesError) as exc:
            Firmware(cfg10, tables20, bus)
        assert "tables baked at 20 Hz, config runs at 10 Hz" in str(exc.value)
    finally:
        bus.shutdown()


def dbc_text() -> str:
    return default_dbc_path().read_text(encoding="utf-8")


def without_message(text: str, frame_id: int) -> str:
    """The DBC text with message ``frame_id`` and every line about it removed."""
    out = []
    skipping = False
    for line in text.splitlines():
        if line.startswith("BO_ "):
            skipping = line.startswith(f"BO_ {frame_id} ")
        elif not line.startswith(" SG_"):
            skipping = False
        if skipping or re.search(rf"\b(BO_|SG_) {frame_id}\b", line) or re.match(
                rf"VAL_ {frame_id} ", line):
            continue
        out.append(line)
    return "\n".join(out) + "\n"


@pytest.mark.parametrize(("frame_id", "name"), [(402, "PoseB"), (388, "WheelFb4"),
                                                 (16, "HostCommand"), (768, "FwStatus")])
def test_a_dbc_without_a_required_message_is_refused(tmp_path: Path, frame_id: int,
                                                     name: str) -> None:
    path = write(tmp_path, "less.dbc", without_message(dbc_text(), frame_id).encode())
    db = load_dbc(str(path))
    assert all(m.name != name for m in db.messages)
    cfg, tables = baked()
    bus = can.Bus(interface="virtual", channel=f"bad-dbc-{name}")
    try:
        with pytest.raises(ProtocolError) as exc:
            Firmware(cfg, tables, bus, db=db)
        assert name in str(exc.value)
    finally:
        bus.shutdown()


def test_a_dbc_of_another_version_is_refused_with_both_versions(tmp_path: Path) -> None:
    text = dbc_text().replace('BA_ "OmrDbcVersion" 2;', 'BA_ "OmrDbcVersion" 3;')
    path = write(tmp_path, "v3.dbc", text.encode())
    with pytest.raises(ProtocolError) as exc:
        load_dbc(str(path))
    assert exc.value.what == "DBC has OmrDbcVersion 3, this firmware speaks 2"
    assert exc.value.where == str(path)


def test_a_dbc_without_e2e_data_ids_is_refused(tmp_path: Path) -> None:
    text = "\n".join(line for line in dbc_text().splitlines()
                     if not line.startswith('BA_ "E2E_DataIDs" BO_ 401 ')) + "\n"
    db = load_dbc(str(write(tmp_path, "noe2e.dbc", text.encode())))
    cfg, tables = baked()
    bus = can.Bus(interface="virtual", channel="bad-dbc-e2e")
    try:
        with pytest.raises(ProtocolError) as exc:
            Firmware(cfg, tables, bus, db=db)
        assert "E2E_DataIDs" in exc.value.what
        assert "PoseA" in str(exc.value.where)
    finally:
        bus.shutdown()


def test_a_file_that_is_not_a_dbc_is_refused(tmp_path: Path) -> None:
    path = write(tmp_path, "junk.dbc", b'VERSION "x"\nBO_ 1 X: 8 Y\n'
                 b' SG_ a : 0|8@1+ (1,0) [0|255] "" Z\n SG_ a : 0|8@1+ (1,0) [0|255] "" Z\n')
    with pytest.raises(ProtocolError) as exc:
        load_dbc(str(path))
    assert "not a valid DBC" in exc.value.what


@pytest.mark.parametrize(("args", "where"), [
    (["--set", "controller.zeta=nan"], "controller.zeta"),
    (["--set", "monitor.slip_time_s=nan"], "monitor.slip_time_s"),
    (["--set", "plant.motor_lag_s=nan"], "plant.motor_lag_s"),
])
def test_nan_on_the_command_line_is_refused(cli, args: list[str], where: str) -> None:
    res = cli("sim", *args)
    assert res.code == 2
    line = error_line(res.err)
    assert "finite" in line
    assert where in line


def test_a_config_or_plant_file_with_nan_is_refused(cli, tmp_path: Path) -> None:
    cfg = write(tmp_path, "nan.toml", b"[monitor]\nrunaway_tolerance_rad_s = nan\n")
    res = cli("sim", "--config", str(cfg))
    assert res.code == 2
    assert error_line(res.err) == (f"error: expected a finite number, got nan, {cfg}: "
                                   f"monitor.runaway_tolerance_rad_s")
    plant = write(tmp_path, "plant.toml", b"[plant]\nwheel_slip = [0.0, nan, 0.0, 0.0]\n")
    res = cli("sim", "--plant", str(plant))
    assert res.code == 2
    assert "plant.wheel_slip" in error_line(res.err)
