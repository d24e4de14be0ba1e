"""Which DBC is in use, and what the firmware checks in any DBC before it uses it.

Each modified DBC of the review (swapped W1/W2_SpeedCmd, a duplicated data ID, a duplicated
frame ID, a changed cycle time) is tried three ways: in place of the shipped file (refused by its
hash), named in ``[bus] dbc`` without or with the wrong hash (refused), and named with its hash
(refused by the invariants, or accepted where it breaks none).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path

import pytest

from omr_fw.cli import main
from omr_fw.config import BusConfig, load_config
from omr_fw.errors import ConfigError, ProtocolError, TablesError
from omr_fw.protocol import dbc as dbc_mod
from omr_fw.protocol.dbc import (
    SHIPPED_DBC_SHA256,
    dbc_identity_of,
    dbc_sha256_of,
    default_dbc_path,
    file_sha256,
    load_dbc,
    load_dbc_for,
)
from omr_fw.protocol.dbc_invariants import MAX_SOURCE_CYCLE_MS, dbc_problems
from omr_fw.tables import Tables, check_tables_dbc, read_tables, write_tables

SHIPPED_TEXT = default_dbc_path().read_text()


def swap_w1_w2(text: str) -> str:
    return (text.replace(" SG_ W1_SpeedCmd : 16|24", " SG_ W1_SpeedCmd : @@|24")
            .replace(" SG_ W2_SpeedCmd : 40|24", " SG_ W2_SpeedCmd : 16|24")
            .replace(" SG_ W1_SpeedCmd : @@|24", " SG_ W1_SpeedCmd : 40|24"))


def duplicate_data_id(text: str) -> str:
    return text.replace('BA_ "E2E_DataIDs" BO_ 402 "144,', 'BA_ "E2E_DataIDs" BO_ 402 "128,')


def duplicate_frame_id(text: str) -> str:
    return text.replace("BO_ 769 FwTelemetry", "BO_ 768 FwTelemetry")


def slow_feedback(text: str) -> str:
    return text.replace('BA_ "GenMsgCycleTime" BO_ 385 10;', 'BA_ "GenMsgCycleTime" BO_ 385 65535;')


def one_wheel_at_20_ms(text: str) -> str:
    return text.replace('BA_ "GenMsgCycleTime" BO_ 385 10;', 'BA_ "GenMsgCycleTime" BO_ 385 20;')


def all_wheels_at_20_ms(text: str) -> str:
    for fid in (385, 386, 387, 388):
        text = text.replace(f'BA_ "GenMsgCycleTime" BO_ {fid} 10;',
                            f'BA_ "GenMsgCycleTime" BO_ {fid} 20;')
    return text


BROKEN: dict[str, tuple[Callable[[str], str], str]] = {
    "swapped W1/W2_SpeedCmd": (swap_w1_w2, "MotorCmdA.W1_SpeedCmd is at bit 40"),
    "duplicated data ID": (duplicate_data_id, "E2E data ID 128 is used by both PoseA and PoseB"),
    "duplicated frame ID": (duplicate_frame_id,
                            "frame ID 0x300 is used by both FwStatus and FwTelemetry"),
    "changed cycle time": (slow_feedback, "WheelFb1: GenMsgCycleTime 65535 ms is outside 1..100"),
    "one wheel's cycle time": (one_wheel_at_20_ms, "must share one GenMsgCycleTime"),
}


def write_dbc(tmp_path: Path, text: str, name: str = "robot.dbc") -> tuple[Path, str]:
    path = tmp_path / name
    path.write_text(text)
    return path, hashlib.sha256(text.encode()).hexdigest()


def test_the_shipped_dbc_has_the_pinned_hash_and_keeps_every_invariant() -> None:
    assert file_sha256(default_dbc_path()) == SHIPPED_DBC_SHA256
    assert dbc_problems(load_dbc(), load_dbc()) == []
    db = load_dbc_for(BusConfig())
    ident = dbc_identity_of(db)
    assert ident is not None
    assert ident.shipped
    assert dbc_sha256_of(db) == SHIPPED_DBC_SHA256


@pytest.mark.parametrize("case", BROKEN)
def test_an_edited_shipped_dbc_is_refused_by_its_hash(case: str, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    edit, _ = BROKEN[case]
    path, digest = write_dbc(tmp_path, edit(SHIPPED_TEXT), "omr.dbc")
    monkeypatch.setattr(dbc_mod, "default_dbc_path", lambda: path)
    with pytest.raises(ProtocolError) as exc:
        load_dbc_for(BusConfig())
    assert exc.value.what.startswith("the shipped DBC was modified")
    assert digest in exc.value.what
    assert SHIPPED_DBC_SHA256 in exc.value.what
    assert exc.value.where == str(path)


@pytest.mark.parametrize("case", BROKEN)
def test_a_named_dbc_that_breaks_an_invariant_is_refused(case: str, tmp_path: Path) -> None:
    edit, message = BROKEN[case]
    path, digest = write_dbc(tmp_path, edit(SHIPPED_TEXT))
    with pytest.raises(ProtocolError) as exc:
        load_dbc_for(BusConfig(dbc=str(path), dbc_sha256=digest))
    assert message in exc.value.what
    assert exc.value.where == str(path)


def test_a_named_dbc_needs_its_hash(tmp_path: Path) -> None:
    path, digest = write_dbc(tmp_path, all_wheels_at_20_ms(SHIPPED_TEXT))
    with pytest.raises(ConfigError) as none:
        load_dbc_for(BusConfig(dbc=str(path)))
    assert none.value.where == "bus.dbc_sha256"
    assert digest in none.value.what  # the message gives the hash to pin
    with pytest.raises(ProtocolError) as wrong:
        load_dbc_for(BusConfig(dbc=str(path), dbc_sha256=SHIPPED_DBC_SHA256))
    assert digest in wrong.value.what
    with pytest.raises(ConfigError, match="64 hex digits"):
        load_dbc_for(BusConfig(dbc=str(path), dbc_sha256="abc"))


def test_a_named_dbc_that_keeps_the_invariants_is_used(tmp_path: Path) -> None:
    path, digest = write_dbc(tmp_path, all_wheels_at_20_ms(SHIPPED_TEXT))
    db = load_dbc_for(BusConfig(dbc=str(path), dbc_sha256=digest.upper()))
    assert db.get_message_by_name("WheelFb3").cycle_time == 20 <= MAX_SOURCE_CYCLE_MS
    ident = dbc_identity_of(db)
    assert ident is not None
    assert (ident.sha256, ident.shipped, ident.path) == (digest, False, str(path))


# ------------------------------------------------------------- the commands and the tables


def dbc_flags(path: Path, digest: str) -> list[str]:
    return ["--set", f"bus.dbc={path}", "--set", f'bus.dbc_sha256="{digest}"']


def test_config_check_and_bake_refuse_a_swapped_dbc(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    path, digest = write_dbc(tmp_path, swap_w1_w2(SHIPPED_TEXT))
    cfg_file = tmp_path / "robot.toml"
    cfg_file.write_text(f'[bus]\ndbc = "{path}"\ndbc_sha256 = "{digest}"\n')
    assert main(["config", "check", str(cfg_file)]) == ProtocolError.exit_code
    err = capsys.readouterr().err
    assert err.startswith("error: MotorCmdA.W1_SpeedCmd is at bit 40")
    assert str(path) in err
    assert len(err.strip().splitlines()) == 1
    tables = tmp_path / "t.omrt"
    assert main(["bake-tables", "-o", str(tables), "--config", str(cfg_file)]) == 4
    assert "W1_SpeedCmd" in capsys.readouterr().err
    assert not tables.exists()


@pytest.fixture(scope="module")
def shipped_tables(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("tables") / "t.omrt"
    assert main(["bake-tables", "-o", str(path)]) == 0
    return path


def test_the_bake_records_the_dbc_and_run_prints_it(shipped_tables: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    assert read_tables(shipped_tables).header["dbc_sha256"] == SHIPPED_DBC_SHA256
    capsys.readouterr()
    assert main(["tables", "info", str(shipped_tables)]) == 0
    assert f"DBC sha256 {SHIPPED_DBC_SHA256}" in capsys.readouterr().out.splitlines()
    assert main(["tables", "info", "--json", str(shipped_tables)]) == 0
    assert json.loads(capsys.readouterr().out)["dbc_sha256"] == SHIPPED_DBC_SHA256
    assert main(["run", "--tables", str(shipped_tables), "-i", "virtual",
                 "--duration", "0.05", "--blackbox", str(shipped_tables.parent / "bb.csv")]) == 0
    dbc_line = next(ln for ln in capsys.readouterr().err.splitlines()
                    if ln.startswith("  DBC:"))
    assert f"sha256 {SHIPPED_DBC_SHA256} (the shipped DBC" in dbc_line
    assert dbc_line.endswith(f"tables baked against {SHIPPED_DBC_SHA256}")


@pytest.mark.parametrize("command", ["run", "sim"])
def test_run_and_sim_refuse_tables_baked_against_another_dbc(
        shipped_tables: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        command: str) -> None:
    dbc_path, digest = write_dbc(tmp_path, all_wheels_at_20_ms(SHIPPED_TEXT))
    capsys.readouterr()
    extra = (["-i", "virtual", "--duration", "0.05", "--blackbox", str(tmp_path / "bb.csv")]
             if command == "run" else [])
    code = main([command, "--tables", str(shipped_tables), *extra,
                 *dbc_flags(dbc_path, digest)])
    assert code == TablesError.exit_code
    err = capsys.readouterr().err
    assert f"tables baked against DBC sha256 {SHIPPED_DBC_SHA256}" in err
    assert digest in err


def test_tables_without_a_dbc_hash_still_load_and_say_so(shipped_tables: Path,
                                                         tmp_path: Path) -> None:
    old = read_tables(shipped_tables)
    header = {k: v for k, v in old.header.items() if k != "dbc_sha256"}
    path = tmp_path / "old.omrt"
    write_tables(path, Tables(header, old.data))
    again = read_tables(path)
    assert "dbc_sha256" not in again.header
    check_tables_dbc(again, SHIPPED_DBC_SHA256, str(path))  # accepted
    with pytest.raises(TablesError, match="bake them again"):
        check_tables_dbc(old, "0" * 64, str(shipped_tables))


def test_sim_json_names_the_dbc(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--json", "--rate", "10"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["dbc_sha256"] == SHIPPED_DBC_SHA256


def test_a_named_dbc_is_what_sim_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path, digest = write_dbc(tmp_path, all_wheels_at_20_ms(SHIPPED_TEXT))
    cfg = load_config(None, [f"bus.dbc={path}", f'bus.dbc_sha256="{digest}"'])
    assert cfg.bus.dbc == str(path)
    assert main(["sim", "--json", "--rate", "10", *dbc_flags(path, digest)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["dbc_sha256"] == digest
