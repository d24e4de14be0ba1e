"""``omr-fw bake-tables`` and ``omr-fw tables info|export``: outputs, defaults, every bad input."""

from __future__ import annotations

import csv
import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from omr_fw.tables import FORMAT_VERSION, read_tables

CSV_HEADER = "t_s,x_m,y_m,phi_rad,vx_m_s,vy_m_s,omega_rad_s,k1,k2,k3"


@pytest.fixture(autouse=True)
def _isolated_default_location(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Never touch the user's real default tables file."""
    monkeypatch.delenv("OMR_FW_TABLES", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))


@pytest.fixture(scope="module")
def table_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 10 Hz bake of the paper (1410 rows: 1409 periods), written once through the CLI."""
    from omr_fw.cli import main
    path = tmp_path_factory.mktemp("tables") / "paper10.omrt"
    assert main(["bake-tables", "--rate", "10", "-o", str(path)]) == 0
    return path


def assert_error(res, *parts: str) -> None:
    assert res.code != 0, res
    assert res.err.startswith("error: "), res.err
    for part in parts:
        assert part in res.err, (part, res.err)
    assert "Traceback" not in res.err
    assert res.out == ""


def test_bake_prints_where_and_a_summary(cli, tmp_path: Path) -> None:
    out = tmp_path / "t.omrt"
    res = cli("bake-tables", "-o", str(out))
    assert res.code == 0, res.err
    lines = res.out.splitlines()
    assert lines[0] == f"wrote {out}"
    summary = lines[1]
    for part in ("14085 rows at 100 Hz", "ρ 2.787…14.645 m", "bound 0.0001746",
                 "on 0 rows", "K1 0.00449…0.0328", "max wheel speed 20.64 rad/s", "Baked in"):
        assert part in summary, part
    assert read_tables(out).n_rows == 14085


def test_info_json_is_one_line_with_the_figures(cli, table_file: Path) -> None:
    res = cli("tables", "info", str(table_file), "--json")
    assert res.code == 0, res.err
    assert res.out.count("\n") == 1
    info = json.loads(res.out)
    assert info["n_rows"] == 1410
    assert info["rate_hz"] == 10.0
    assert info["duration_s"] == pytest.approx(140.9)
    assert (info["zeta"], info["g"], info["v_max_m_s"]) == (0.19, 3e-5, 0.6)
    assert f"{info['g_bound']:.4g}" == "0.0001746"
    assert round(info["rho_min_m"], 3) == 2.787
    assert round(info["rho_max_m"], 3) == 14.645
    assert info["fallback_rows"] == 0
    for key in ("k1_min_1_s", "k2_max_1_s", "k3_max_1_s", "max_wheel_speed_rad_s",
                "config_hash", "tool_version", "path_length_m"):
        assert key in info


def test_info_json_uses_null_for_an_infinite_radius(cli, tmp_path: Path) -> None:
    out = tmp_path / "line.omrt"
    res = cli("bake-tables", "--set", "trajectory.control_points_m=[[0, 0], [2, 0]]",
              "--zeta", "1", "--rate", "10", "-o", str(out))
    assert res.code == 0, res.err
    info = json.loads(cli("tables", "info", str(out), "--json").out)
    assert info["rho_min_m"] is None
    assert info["rho_max_m"] is None
    assert info["g_bound"] is None


def test_info_text(cli, table_file: Path) -> None:
    res = cli("tables", "info", str(table_file))
    assert res.code == 0, res.err
    assert "format version 1" in res.out
    assert "1410 rows at 10 Hz = 140.9 s" in res.out
    assert "k1_1_s          [1/s]" in res.out


def test_flags_override_the_config(cli, tmp_path: Path) -> None:
    out = tmp_path / "t.omrt"
    res = cli("bake-tables", "--rate", "20", "--zeta", "1", "--g", "1e-3", "--vmax", "0.3",
              "-o", str(out))
    assert res.code == 0, res.err
    h = read_tables(out).header
    assert (h["rate_hz"], h["zeta"], h["g"], h["v_max_m_s"]) == (20.0, 1.0, 1e-3, 0.3)
    assert round(h["min_duration_s"], 3) == round(2 * 140.8333, 3)


def test_default_location_and_info_without_a_file(cli, tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    res = cli("bake-tables", "--rate", "10")
    want = tmp_path / "xdg" / "omr-fw" / "tables.omrt"
    assert res.code == 0, res.err
    assert res.out.splitlines()[0] == f"wrote {want}"
    assert json.loads(cli("tables", "info", "--json").out)["n_rows"] == 1410
    mine = tmp_path / "env.omrt"
    monkeypatch.setenv("OMR_FW_TABLES", str(mine))
    assert cli("bake-tables", "--rate", "10").code == 0
    assert mine.exists()


def test_export_csv(cli, table_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "t.csv"
    res = cli("tables", "export", str(table_file), "--csv", str(out))
    assert res.code == 0, res.err
    text = out.read_text()
    first = text.splitlines()[0]
    assert first.startswith(CSV_HEADER + ",")
    assert first.split(",")[10:] == ["speed_m_s", "curvature_1_m", "w1_ff_rad_s",
                                     "w2_ff_rad_s", "w3_ff_rad_s", "w4_ff_rad_s"]
    rows = list(csv.reader(text.splitlines()[1:]))
    tables = read_tables(table_file)
    assert len(rows) == tables.n_rows
    values = np.array(rows, dtype=np.float64)
    np.testing.assert_array_equal(values[:, 0], np.arange(tables.n_rows) / 10.0)
    # Nine significant digits give every float32 back exactly.
    assert np.array_equal(values[:, 1:10].astype(np.float32), tables.data[:, :9])


def test_export_to_stdout(cli, table_file: Path) -> None:
    res = cli("tables", "export", str(table_file), "--csv", "-")
    assert res.code == 0, res.err
    assert res.out.splitlines()[0].startswith(CSV_HEADER)
    assert len(res.out.splitlines()) == 1411


def _damaged(table_file: Path, tmp_path: Path, kind: str) -> Path:
    image = bytearray(table_file.read_bytes())
    if kind == "corrupted":
        image[len(image) // 2] ^= 0x10
    elif kind == "truncated":
        del image[len(image) - 100:]
    elif kind == "version":
        image[8:12] = struct.pack("<I", FORMAT_VERSION + 1)
        image[-4:] = struct.pack("<I", zlib.crc32(bytes(image[:-4])))
    elif kind == "foreign":
        image = bytearray(b"[robot]\nwheel_radius_m = 0.03\n")
    elif kind == "empty":
        image = bytearray()
    path = tmp_path / f"{kind}.omrt"
    path.write_bytes(bytes(image))
    return path


@pytest.mark.parametrize(("kind", "what"), [
    ("corrupted", "corrupted: CRC-32"),
    ("truncated", "truncated"),
    ("version", f"format version {FORMAT_VERSION + 1}"),
    ("foreign", "not an omr-fw tables file"),
    ("empty", "empty file"),
])
@pytest.mark.parametrize("action", ["info", "export"])
def test_bad_tables_files(cli, table_file: Path, tmp_path: Path, kind: str, what: str, *,
                          action: str) -> None:
    path = _damaged(table_file, tmp_path, kind)
    argv = ["tables", action, str(path)] + (["--csv", str(tmp_path / "o.csv")]
                                            if action == "export" else [])
    res = cli(*argv)
    assert_error(res, what, str(path))
    assert res.code == 3


def test_missing_tables_file(cli, tmp_path: Path) -> None:
    missing = tmp_path / "none.omrt"
    assert_error(cli("tables", "info", str(missing)), "file not found", str(missing))
    assert_error(cli("tables", "info"), "file not found",
                 str(tmp_path / "xdg" / "omr-fw" / "tables.omrt"))
    assert_error(cli("tables", "export", str(missing), "--csv", "-"), "file not found")


def test_unwritable_csv(cli, table_file: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    out = blocker / "o.csv"
    assert_error(cli("tables", "export", str(table_file), "--csv", str(out)),
                 "cannot write the CSV", str(out))


@pytest.mark.parametrize(("flag", "value", "what"), [
    ("--rate", "0", "at least 1"),
    ("--rate", "-5", "at least 1"),
    ("--rate", "20000", "at most 10000"),
    ("--rate", "abc", "expected a number, got 'abc'"),
    ("--rate", "inf", "finite"),
    ("--zeta", "nan", "finite"),
    ("--zeta", "0", "greater than 0"),
    ("--g", "-1e-5", "greater than 0"),
    ("--vmax", "0", "greater than 0"),
    ("--vmax", "", "expected a number"),
])
def test_bad_flags(cli, tmp_path: Path, flag: str, value: str, what: str) -> None:
    out = tmp_path / "t.omrt"
    for argv in ([flag, value], [f"{flag}={value}"]):
        if value.startswith("-") and len(argv) == 2 and not value[1:].isdigit():
            continue  # argparse reads "-1e-5" as an option unless written --g=-1e-5
        res = cli("bake-tables", *argv, "-o", str(out))
        assert_error(res, what, repr(value), flag)
        assert res.code == 2
        assert not out.exists()


def test_rate_the_bus_cannot_carry(cli, tmp_path: Path) -> None:
    assert_error(cli("bake-tables", "--rate", "5000", "-o", str(tmp_path / "t")),
                 "highest rate that fits", "--rate")


def test_g_above_the_bound(cli, tmp_path: Path) -> None:
    out = tmp_path / "t.omrt"
    res = cli("bake-tables", "--g", "3e-4", "-o", str(out))
    assert_error(res, "above the eq. 20 bound", "largest admissible g is 0.0001746", "--g")
    assert not out.exists()


def test_straight_path_names_the_problem_and_the_ways_out(cli, tmp_path: Path) -> None:
    cfg = tmp_path / "line.toml"
    cfg.write_text("[trajectory]\ncontrol_points_m = [[0, 0], [3, 0]]\n")
    res = cli("bake-tables", "--config", str(cfg), "-o", str(tmp_path / "t.omrt"))
    assert_error(res, "straight line", "ways out", "ζ >= 1", 'gain_fallback = "critical"',
                 f"{cfg}: controller.zeta")
    res = cli("bake-tables", "--config", str(cfg), "--set", "controller.gain_fallback=critical",
              "-o", str(tmp_path / "t.omrt"))
    assert res.code == 0, res.err
    assert "fallback critical on 501 rows" in res.out


def test_wheel_speed_limit_names_the_key(cli, tmp_path: Path) -> None:
    res = cli("bake-tables", "--set", "limits.wheel_speed_limit_rad_s=15",
              "-o", str(tmp_path / "t.omrt"))
    assert_error(res, "20.64 rad/s", "15 rad/s", "limits.wheel_speed_limit_rad_s")


def test_config_check_reports_the_wheel_speed_limit(cli, tmp_path: Path) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[limits]\nwheel_speed_limit_rad_s = 15\n")
    res = cli("config", "check", str(cfg))
    assert_error(res, "20.64 rad/s", f"{cfg}: limits.wheel_speed_limit_rad_s")


def test_missing_config_file(cli, tmp_path: Path) -> None:
    missing = tmp_path / "nope.toml"
    assert_error(cli("bake-tables", "--config", str(missing)), "file not found", str(missing))


@pytest.mark.parametrize("target", ["file-parent", "directory"])
def test_unwritable_output(cli, tmp_path: Path, target: str) -> None:
    if target == "file-parent":
        (tmp_path / "file").write_text("x")
        out = tmp_path / "file" / "t.omrt"
        what = "is not a directory"
    else:
        out = tmp_path
        what = "is a directory"
    res = cli("bake-tables", "--rate", "10", "-o", str(out))
    assert_error(res, "cannot write the tables", what, str(out))
