"""Bad files, wherever the firmware and the simulator read them: one clear error each.

Truncated and corrupted tables, tables baked for another geometry or rate (refused with both
values), a DBC without a required message or of another protocol version, a configuration or
a plant with NaN. The commands print ``error: <what>, <where>`` and exit non-zero; the
firmware's constructor refuses what it cannot run with.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import threading
import zlib
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

import can
import pytest

from hil.cli import main as hil_main
from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.errors import ProtocolError, TablesError
from omr_fw.files import TABLES_FILE_CAP_BYTES, TEXT_FILE_CAP_BYTES
from omr_fw.protocol.dbc import default_dbc_path, load_dbc
from omr_fw.runtime.firmware import Firmware
from omr_fw.tables import (
    _CRC,
    _PREAMBLE,
    FORMAT_VERSION,
    MAGIC,
    MAX_HEADER_BYTES,
    Tables,
    tables_to_bytes,
)
from tests.conftest import CliResult
from tests.support.dbc_text import without_message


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
    text = dbc_text().replace('BA_ "OmrDbcVersion" 4;', 'BA_ "OmrDbcVersion" 5;')
    path = write(tmp_path, "v5.dbc", text.encode())
    with pytest.raises(ProtocolError) as exc:
        load_dbc(str(path))
    assert exc.value.what == "DBC has OmrDbcVersion 5, this firmware speaks 4"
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


# ------------------------------------------------------------------------ files and flags refused
# Each of these is one `error:` line naming the file or flag and what is wrong, and a non-zero
# exit: never a traceback, a MemoryError or a hang.

#: Generous end of a hang: the refusals below take well under a second. Not a speed
#: requirement: a case that hangs (a FIFO opened for reading, a bake of 2000 control points, a
#: run of 1e9 simulated seconds) fails here instead of blocking the test run.
HANG_LIMIT_S = 120.0


def bounded(run: Callable[[], CliResult]) -> CliResult:
    """``run()`` in a thread; fails the test when it has not finished within HANG_LIMIT_S."""
    box: list[CliResult | BaseException] = []

    def target() -> None:
        try:
            box.append(run())
        except BaseException as exc:  # re-raised in the test's thread
            box.append(exc)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(HANG_LIMIT_S)
    assert not thread.is_alive(), f"still running after {HANG_LIMIT_S:g} s: a hang"
    if isinstance(box[0], BaseException):
        raise box[0]
    return box[0]


def refused(res: CliResult, *parts: str, code: int | None = None) -> str:
    """The one error line of a refused command, checked to contain every one of ``parts``."""
    assert res.code != 0, res.err
    if code is not None:
        assert res.code == code, res.err
    assert "Traceback" not in res.err
    line = error_line(res.err)
    assert res.err.strip().splitlines()[-1] == line, res.err
    for part in parts:
        assert part in line, line
    return line


def image_with_header(header_text: bytes, data: bytes = b"") -> bytes:
    """A tables image with this header text, its sizes and CRC consistent."""
    pad = -(_PREAMBLE.size + len(header_text)) % 16
    head = header_text + b" " * pad
    body = _PREAMBLE.pack(MAGIC, FORMAT_VERSION, len(head)) + head + data
    return body + _CRC.pack(zlib.crc32(body))


def tables_with(tmp_path: Path, key: str, value: Any) -> Path:
    tables = baked()[1]
    header = dict(tables.header)
    header[key] = value
    text = json.dumps(header).encode()
    return write(tmp_path, f"h_{key}.omrt",
                 image_with_header(text, tables.data.astype("<f4").tobytes()))


@pytest.mark.parametrize(("key", "value"), [
    ("max_wheel_speed_rad_s", "abc"), ("v_max_m_s", "fast"), ("path_length_m", [1]),
    ("g_bound", "x"), ("tool_version", 5), ("created", None), ("design", "paper"),
    ("config_hash", 3), ("fallback_rows", "none"), ("hold_compensation", "yes"),
    ("rate_hz", 10**400), ("duration_s", 10**400),
])
@pytest.mark.parametrize("command", ["info", "sim", "run"])
def test_tables_header_fields_of_the_wrong_type_are_refused(cli, tmp_path: Path, key: str,
                                                            value: Any, command: str) -> None:
    path = tables_with(tmp_path, key, value)
    argv = {"info": ["tables", "info", str(path)],
            "sim": ["sim", "--rate", "10", "--tables", str(path)],
            "run": ["run", "-i", "virtual", "-c", "bad-hdr", "--set", "controller.rate_hz=10",
                    "--tables", str(path), "--duration", "0.1"]}[command]
    refused(cli(*argv), "bad header", key, str(path), code=3)


def test_a_100k_deep_json_header_is_refused(cli, tmp_path: Path) -> None:
    path = write(tmp_path, "deep.omrt", image_with_header(b"[" * 100_000 + b"]" * 100_000))
    refused(cli("tables", "info", str(path)), "nested too deeply", str(path), code=3)


def test_a_header_longer_than_its_limit_is_refused(cli, tmp_path: Path) -> None:
    path = write(tmp_path, "long.omrt", image_with_header(b" " * (MAX_HEADER_BYTES + 16)))
    refused(cli("tables", "info", str(path)), "bad header", "limit", str(path), code=3)


@pytest.mark.parametrize("text", [
    "a = " + "[" * 5000 + "]" * 5000,
    "a = " + "{b = " * 3000 + "1" + "}" * 3000,
    "[controller]\nrate_hz = 1" + "0" * 5000,
])
def test_toml_nested_thousands_deep_or_with_huge_integers_is_refused(cli, tmp_path: Path,
                                                                      text: str) -> None:
    path = write(tmp_path, "deep.toml", (text + "\n").encode())
    refused(cli("config", "check", str(path)), "not usable TOML", str(path), code=2)
    refused(cli("sim", "--plant", str(path)), "not usable TOML", str(path), code=2)


def test_a_deep_set_value_is_refused(cli) -> None:
    res = cli("config", "show", "--set", "controller.zeta=" + "[" * 5000 + "]" * 5000)
    refused(res, "controller.zeta", "nested too deeply", "--set", code=2)


@pytest.mark.parametrize(("key", "what"), [
    ("controller.rate_hz", "expected a finite number, got an integer of 401 digits"),
    ("monitor.send_error_ticks", "must be at most 1000000, got an integer of 401 digits"),
    ("runtime.realtime_priority", "got an integer of 401 digits"),
])
def test_an_integer_of_10_to_the_400_is_refused(cli, tmp_path: Path, key: str,
                                                what: str) -> None:
    section, leaf = key.split(".")
    path = write(tmp_path, "big.toml", f"[{section}]\n{leaf} = 1{'0' * 400}\n".encode())
    refused(cli("config", "check", str(path)), what, f"{path}: {key}", code=2)


def test_a_negative_seed_is_refused(cli) -> None:
    refused(cli("sim", "--rate", "10", "--seed", "-1"), "from 0 to 2**64 - 1", "--seed",
            code=2)
    refused(cli("sim", "--rate", "10", "--seed", str(2**64)), "--seed", code=2)


@pytest.mark.parametrize(("inject", "what"), [
    ("pose-jump:dx=1e308", "dx must be <= 100"),
    ("pose-jump:dy=-1e308", "dy must be >= -100"),
    ("pose-jump:dphi=1e308", "dphi must be <= 360"),
    ("motor-runaway:speed=1e308", "speed must be <= 100"),
    ("pose-jump:at=1e9", "at must be <= 86400"),
    ("pose-jump:for=1e9", "for must be <= 86400"),
    ("pose-jump:at=1000", "after the end of the run"),
    ("pose-loss:at=100,for=100", "after the end of the run"),
])
def test_fault_parameters_beyond_their_bounds_are_refused(cli, inject: str, what: str) -> None:
    res = bounded(lambda: cli("sim", "--rate", "10", "--inject", inject))
    refused(res, what, f"--inject {inject}", code=2)


def test_run_duration_inf_is_refused(cli, tmp_path: Path) -> None:
    path = tmp_path / "t.omrt"
    path.write_bytes(tables_to_bytes(baked()[1]))
    for value in ("inf", "nan", "1e308"):
        res = cli("run", "-i", "virtual", "-c", "bad-duration", "--set",
                  "controller.rate_hz=10", "--tables", str(path), "--duration", value)
        refused(res, "must be a number of seconds", "--duration", code=2)


@pytest.mark.parametrize(("argv", "flag"), [
    (["start", "--interval", "inf"], "--interval"),
    (["start", "--interval", "nan"], "--interval"),
    (["watch", "--timeout", "inf"], "--timeout"),
])
def test_host_times_that_no_clock_holds_are_refused(cli, argv: list[str], flag: str) -> None:
    extra = ["--repeat", "2"] if argv[0] == "start" else []
    res = bounded(functools.partial(cli, "host", *argv, "-i", "virtual", "-c", "bad-host",
                                    *extra))
    refused(res, "must be a number of seconds", flag, code=2)


@pytest.fixture
def hil_cli(capsys: pytest.CaptureFixture[str]) -> Callable[..., CliResult]:
    def run(*argv: str) -> CliResult:
        try:
            code = hil_main(list(argv))
        except SystemExit as exc:
            code = int(exc.code or 0)
        captured = capsys.readouterr()
        return CliResult(code, captured.out, captured.err)

    return run


@pytest.mark.parametrize("pose", [["nan", "0", "0"], ["0", "inf", "0"], ["1e9", "0", "0"],
                                  ["0", "0", "1e308"]])
def test_emulate_initial_pose_not_finite_is_refused(hil_cli, pose: list[str]) -> None:
    res = hil_cli("emulate", "-i", "virtual", "-c", "bad-pose", "--duration", "0.1",
                  "--initial-pose", *pose)
    refused(res, "must be a finite number", "--initial-pose", code=2)


def test_emulate_seed_and_rate_are_checked(hil_cli) -> None:
    refused(hil_cli("emulate", "-i", "virtual", "-c", "bad-seed", "--duration", "0.1",
                    "--seed", "-1"), "--seed", code=2)
    refused(hil_cli("plant", "--rate", "20000"), "at most 10000", "--rate", code=2)


def test_sim_with_a_dbc_without_motorcmdb_is_refused(cli, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    import omr_fw.protocol.dbc as dbc_module

    frame_id = next(m.frame_id for m in load_dbc().messages if m.name == "MotorCmdB")
    path = write(tmp_path, "nob.dbc", without_message(dbc_text(), frame_id).encode())
    # In place of the shipped file, its hash refuses it first; named with its hash in the
    # configuration, the invariants refuse it, naming what is missing.
    monkeypatch.setattr(dbc_module, "default_dbc_path", lambda: path)
    load_dbc.cache_clear()
    try:
        refused(cli("sim", "--rate", "10"), "the shipped DBC was modified", code=4)
    finally:
        monkeypatch.undo()
        load_dbc.cache_clear()
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    refused(cli("sim", "--rate", "10", "--set", f"bus.dbc={json.dumps(str(path))}",
                "--set", f"bus.dbc_sha256={json.dumps(digest)}"), "MotorCmdB", code=4)


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom"])
def test_devices_as_tables_or_config_are_refused(cli, device: str) -> None:
    refused(cli("tables", "info", device), "not a regular file", device, code=3)
    refused(cli("config", "check", device), "not a regular file", device, code=2)
    refused(cli("sim", "--plant", device), "not a regular file", device, code=2)


def test_a_fifo_as_tables_config_or_plant_is_refused(cli, tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for argv, code in ((["tables", "info", str(fifo)], 3), (["config", "check", str(fifo)], 2),
                       (["sim", "--plant", str(fifo)], 2)):
        res = bounded(functools.partial(cli, *argv))
        refused(res, "not a regular file (a FIFO)", str(fifo), code=code)


def test_a_file_larger_than_its_cap_is_refused(cli, tmp_path: Path) -> None:
    path = tmp_path / "big.toml"
    with path.open("wb") as fh:
        fh.truncate(TEXT_FILE_CAP_BYTES + 1)     # sparse: no disk used
    refused(cli("config", "check", str(path)), "larger than the", str(path), code=2)
    big = tmp_path / "big.omrt"
    with big.open("wb") as fh:
        fh.truncate(TABLES_FILE_CAP_BYTES + 1)
    refused(cli("tables", "info", str(big)), "larger than the", str(big), code=3)
    refused(cli("config", "check", str(tmp_path)), "is a directory", code=2)


def test_a_blackbox_of_1e5_seconds_is_refused_by_config_check_and_run(cli, tmp_path: Path
                                                                       ) -> None:
    empty = write(tmp_path, "empty.toml", b"")
    refused(cli("config", "check", str(empty), "--set", "runtime.blackbox_s=1e5"),
            "at most 3600", "runtime.blackbox_s", code=2)
    # within the key's bound, beyond the preallocated ticks at the loop rate
    refused(cli("config", "check", str(empty), "--set", "runtime.blackbox_s=3000"),
            "more than the black box's 200000", "runtime.blackbox_s", code=2)
    path = tmp_path / "t.omrt"
    path.write_bytes(tables_to_bytes(baked()[1]))
    refused(cli("run", "-i", "virtual", "-c", "bad-bb", "--set", "controller.rate_hz=10",
                "--set", "runtime.blackbox_s=1e5", "--tables", str(path), "--duration", "0.1"),
            "runtime.blackbox_s", code=2)
    refused(cli("sim", "--set", "runtime.blackbox_s=3000"), "runtime.blackbox_s", code=2)


def test_2000_control_points_are_refused(cli, tmp_path: Path) -> None:
    points = ",".join(f"[{i * 0.01},{(i % 2) * 0.01}]" for i in range(2000))
    path = write(tmp_path, "cp.toml", f"[trajectory]\ncontrol_points_m = [{points}]\n".encode())
    res = bounded(lambda: cli("bake-tables", "--config", str(path), "-o",
                              str(tmp_path / "t.omrt")))
    refused(res, "at most 64 control points", f"{path}: trajectory", code=2)
    assert not (tmp_path / "t.omrt").exists()


def test_a_plant_integration_step_of_1e_12_is_refused(cli) -> None:
    res = bounded(lambda: cli("sim", "--rate", "10", "--set", "plant.integration_step_s=1e-12"))
    refused(res, "at least 0.0001", "plant.integration_step_s", code=2)


def test_sim_rate_past_the_schema_cap_is_refused(cli) -> None:
    res = bounded(lambda: cli("sim", "--rate", "20000"))
    refused(res, "at most 10000", "controller.rate_hz", "--rate", code=2)
    refused(cli("sim", "--set", "controller.rate_hz=20000"), "at most 10000", code=2)


@pytest.mark.parametrize("argv", [["bake-tables", "--rate", "1e-9"],
                                  ["bake-tables", "--set", "controller.rate_hz=1e-9"],
                                  ["sim", "--rate", "1e-9"]])
def test_a_rate_of_1e_9_hz_is_refused(cli, tmp_path: Path, argv: list[str]) -> None:
    out = tmp_path / "t.omrt"
    extra = ["-o", str(out)] if argv[0] == "bake-tables" else []
    refused(cli(*argv, *extra), "at least 1", "controller.rate_hz", code=2)
    assert not out.exists()
