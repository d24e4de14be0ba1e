"""The tables file: round trip, every corruption and truncation rejected, config matching."""

from __future__ import annotations

import json
import re
import struct
import subprocess
import sys
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from omr_fw.bake import bake
from omr_fw.config import Config, load_config, replace
from omr_fw.errors import TablesError
from omr_fw.tables import (
    COLUMN_NAMES,
    COLUMNS,
    FORMAT_VERSION,
    MAGIC,
    Tables,
    bake_hash,
    check_tables_match,
    default_tables_path,
    read_tables,
    tables_from_bytes,
    tables_to_bytes,
    write_tables,
)


def _small(n_rows: int = 3) -> Tables:
    rng = np.random.default_rng(7)
    header = {"rate_hz": 10.0, "columns": [{"name": n, "unit": u} for n, u, _ in COLUMNS],
              "note": "ζ test"}
    return Tables(header, rng.normal(size=(n_rows, len(COLUMNS))))


def _image(header: dict[str, Any], data: bytes, version: int = FORMAT_VERSION) -> bytes:
    """A file image with a correct CRC around any header and data (a buggy or foreign writer)."""
    text = json.dumps(header).encode()
    body = MAGIC + struct.pack("<II", version, len(text)) + text + data
    return body + struct.pack("<I", zlib.crc32(body))


@pytest.fixture(scope="module")
def baked() -> Tables:
    return bake(Config())


def test_round_trip_is_bit_exact(tmp_path: Path, baked: Tables) -> None:
    path = tmp_path / "t.omrt"
    write_tables(path, baked)
    back = read_tables(path)
    assert back.header == baked.header
    assert back.columns == COLUMN_NAMES
    assert np.array_equal(back.data.view(np.uint32), baked.data.view(np.uint32))
    assert tables_to_bytes(back) == path.read_bytes()
    assert back.rate_hz == 100.0
    assert back.n_rows == baked.n_rows
    assert back.duration_s == pytest.approx((back.n_rows - 1) / 100.0)


def test_layout_is_the_documented_one(baked: Tables) -> None:
    image = tables_to_bytes(baked)
    assert image[:8] == MAGIC
    version, head_len = struct.unpack_from("<II", image, 8)
    assert version == FORMAT_VERSION
    assert (16 + head_len) % 16 == 0
    header = json.loads(image[16:16 + head_len])
    assert [c["name"] for c in header["columns"]] == list(COLUMN_NAMES)
    data = np.frombuffer(image, "<f4", baked.n_rows * baked.n_cols, 16 + head_len)
    assert np.array_equal(data.reshape(baked.data.shape), baked.data)
    assert struct.unpack("<I", image[-4:])[0] == zlib.crc32(image[:-4])
    assert len(image) == 16 + head_len + 4 * baked.data.size + 4


def test_flat_view_and_columns(baked: Tables) -> None:
    mv = baked.flat()
    assert mv.format == "f"
    assert mv.ndim == 1
    assert len(mv) == baked.n_rows * baked.n_cols
    assert mv.readonly
    k, c = 1234, baked.col("k1_1_s")
    assert type(mv[k * baked.n_cols + c]) is float
    assert mv[k * baked.n_cols + c] == float(baked.data[k, c])
    assert np.array_equal(baked.column("omega_rad_s"), baked.data[:, 5])
    with pytest.raises(ValueError, match="read-only"):
        baked.data[0, 0] = 1.0
    with pytest.raises(TablesError, match="no column 'nope'"):
        baked.col("nope")


def test_every_flipped_byte_is_rejected() -> None:
    image = tables_to_bytes(_small())
    for i in range(len(image)):
        for mask in (0xFF, 1 << (i % 8)):
            bad = bytearray(image)
            bad[i] ^= mask
            with pytest.raises(TablesError):
                tables_from_bytes(bytes(bad), "small.omrt")


def test_every_truncation_is_rejected() -> None:
    image = tables_to_bytes(_small())
    for n in range(len(image)):
        with pytest.raises(TablesError) as info:
            tables_from_bytes(image[:n], "small.omrt")
        assert info.value.where == "small.omrt"
        if n >= 8:
            assert "truncated" in info.value.what, n


@settings(max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_flips_anywhere_in_a_full_table_are_rejected(baked: Tables, data: st.DataObject) -> None:
    image = bytearray(tables_to_bytes(baked))
    i = data.draw(st.integers(0, len(image) - 1), label="position")
    image[i] ^= data.draw(st.integers(1, 255), label="mask")
    with pytest.raises(TablesError, match=r"corrupted|truncated|trailing|not an omr-fw|version"):
        tables_from_bytes(bytes(image), "full.omrt")


@pytest.mark.parametrize(("image", "what"), [
    (b"", "empty file"),
    (b"hello, world\n" * 10, "not an omr-fw tables file"),
    (b"\x89PNG\r\n\x1a\n" + bytes(100), "not an omr-fw tables file"),
    (MAGIC + bytes(3), "truncated"),
])
def test_foreign_and_tiny_files(image: bytes, what: str) -> None:
    with pytest.raises(TablesError, match=what):
        tables_from_bytes(image, "x")


def test_appended_bytes_are_rejected() -> None:
    with pytest.raises(TablesError, match="trailing bytes"):
        tables_from_bytes(tables_to_bytes(_small()) + b"\0", "x")


def test_other_format_version_is_rejected() -> None:
    image = bytearray(tables_to_bytes(_small()))
    image[8:12] = struct.pack("<I", FORMAT_VERSION + 1)
    image[-4:] = struct.pack("<I", zlib.crc32(bytes(image[:-4])))
    with pytest.raises(TablesError, match=f"format version {FORMAT_VERSION + 1}"):
        tables_from_bytes(bytes(image), "x")


def _header(**changes: Any) -> dict[str, Any]:
    h = dict(_small().header)
    h.update(changes)
    return {k: v for k, v in h.items() if v is not None}


@pytest.mark.parametrize(("header", "what"), [
    (_header(rate_hz=0.0), "rate_hz must be a positive number"),
    (_header(rate_hz="fast"), "rate_hz"),
    (_header(n_rows=0), "n_rows must be a positive integer"),
    (_header(byte_order="big"), "little-endian float32"),
    (_header(columns=[{"name": n, "unit": ""} for n in COLUMN_NAMES[:-1]] + [
        {"name": "x", "unit": ""}]), "lacks the column"),
    (_header(columns=[{"name": "x_m", "unit": "m"}] * 15), "duplicate column"),
    (_header(n_cols=14), "column names for 14 columns"),
])
def test_bad_headers_with_a_good_crc(header: dict[str, Any], what: str) -> None:
    data = bytes(4 * header.get("n_rows", 3) * header.get("n_cols", 15))
    with pytest.raises(TablesError, match=what):
        tables_from_bytes(_image(header, data), "x")


def test_non_finite_data_with_a_good_crc() -> None:
    t = _small()
    data = t.data.copy()
    data[2, 4] = np.nan
    with pytest.raises(TablesError, match="non-finite value nan in column vy_m_s, row 2"):
        tables_from_bytes(_image(t.header, data.astype("<f4").tobytes()), "x")
    with pytest.raises(TablesError, match="non-finite"):
        Tables(t.header, data)


def test_read_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(TablesError, match="file not found") as info:
        read_tables(tmp_path / "none.omrt")
    assert info.value.where == str(tmp_path / "none.omrt")
    with pytest.raises(TablesError, match="is a directory"):
        read_tables(tmp_path)


def test_write_errors_name_the_file(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(TablesError, match="cannot write") as info:
        write_tables(blocker / "t.omrt", _small())
    assert info.value.where == str(blocker / "t.omrt")
    with pytest.raises(TablesError, match="is a directory"):
        write_tables(tmp_path, _small())
    write_tables(tmp_path / "new" / "dir" / "t.omrt", _small())  # parents are created
    assert sorted(p.name for p in (tmp_path / "new" / "dir").iterdir()) == ["t.omrt"]


def test_default_path(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("OMR_FW_TABLES", str(tmp_path / "mine.omrt"))
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert default_tables_path() == tmp_path / "mine.omrt"
    monkeypatch.delenv("OMR_FW_TABLES")
    assert default_tables_path() == tmp_path / "xdg" / "omr-fw" / "tables.omrt"
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    for xdg in ("", "relative/dir"):
        monkeypatch.setenv("XDG_DATA_HOME", xdg)
        assert default_tables_path() == tmp_path / "home/.local/share/omr-fw/tables.omrt"
    monkeypatch.delenv("XDG_DATA_HOME")
    assert default_tables_path() == tmp_path / "home/.local/share/omr-fw/tables.omrt"


RUNTIME_ONLY = ["bus.channel=can1", "bus.bitrate=250000", "timeouts.pose_timeout_s=0.5",
                "start.position_tolerance_m=0.5", "pose.source=odometry",
                "robot.encoder_counts_per_rev=1024", "limits.wheel_accel_limit_rad_s2=10"]
BAKE_RELEVANT = ["robot.wheel_radius_m=0.05", "robot.wheelbase_m=0.4",
                 "robot.track_width_m=0.3", "wheels.w2.direction=-1",
                 "wheels.w3.gear_ratio=2.0", "trajectory.speed_limit_m_s=0.5",
                 "trajectory.control_points_m=[[0, 0], [1, 1], [2, 0]]",
                 "controller.rate_hz=50", "controller.zeta=0.5", "controller.g=1e-5",
                 "controller.gain_fallback=critical", "limits.wheel_speed_limit_rad_s=40",
                 "controller.design=improved", "trajectory.heading_mode=constant",
                 "trajectory.time_scaling=profile", "controller.omega_n_floor_1_s=1",
                 "controller.lag_compensation_s=0.02", "controller.pose_delay_s=0.01",
                 "controller.hold_compensation=true"]


@pytest.mark.parametrize("override", RUNTIME_ONLY)
def test_hash_ignores_runtime_keys(override: str) -> None:
    assert bake_hash(load_config(None, [override])) == bake_hash(Config())


@pytest.mark.parametrize("override", BAKE_RELEVANT)
def test_hash_covers_bake_keys(override: str) -> None:
    assert bake_hash(load_config(None, [override])) != bake_hash(Config())


@pytest.fixture(scope="module")
def baked_10hz() -> Tables:
    return bake(replace(Config(), "controller", rate_hz=10.0))


def test_matching_tables_pass(baked_10hz: Tables) -> None:
    cfg = load_config(None, ["controller.rate_hz=10", "bus.channel=can1"])
    check_tables_match(baked_10hz, cfg, "t.omrt")


def test_rate_mismatch_names_both_rates(baked_10hz: Tables) -> None:
    with pytest.raises(TablesError, match="tables baked at 10 Hz, config runs at 100 Hz") as e:
        check_tables_match(baked_10hz, Config(), "t.omrt")
    assert e.value.where == "t.omrt"


def test_geometry_mismatch_names_both_values(baked_10hz: Tables) -> None:
    cfg = load_config(None, ["controller.rate_hz=10", "robot.wheel_radius_m=0.05",
                             "controller.zeta=0.5"])
    with pytest.raises(TablesError, match=re.escape(
            "another geometry: robot.wheel_radius_m = 0.03 in the tables, 0.05 in the config")):
        check_tables_match(baked_10hz, cfg, "t.omrt")


def test_other_key_mismatch_is_named(baked_10hz: Tables) -> None:
    cfg = load_config(None, ["controller.rate_hz=10", "controller.g=1e-5"])
    with pytest.raises(TablesError, match=re.escape("controller.g = 3e-05 in the tables, 1e-05")):
        check_tables_match(baked_10hz, cfg, "t.omrt")


def test_hash_is_the_last_word(baked_10hz: Tables) -> None:
    header = {k: v for k, v in baked_10hz.header.items() if k != "design"}
    stripped = Tables(header, baked_10hz.data)
    check_tables_match(stripped, replace(Config(), "controller", rate_hz=10.0), "t")
    cfg = load_config(None, ["controller.rate_hz=10", "controller.g=1e-5"])
    with pytest.raises(TablesError, match="config_hash sha256:"):
        check_tables_match(stripped, cfg, "t")


def test_reader_does_not_load_the_offline_maths() -> None:
    """Rule 1: the robot loads tables (and lists the CLI's commands) without the bake's maths."""
    code = ("import sys, omr_fw.tables, omr_fw.config_check, omr_fw.commands.bake_tables, "
            "omr_fw.commands.tables_cmd; "
            "bad = [m for m in sys.modules if m.startswith(('omr_fw.trajectory', "
            "'omr_fw.gains', 'omr_fw.bake', 'omr_fw.kinematics'))]; "
            "print(bad); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
