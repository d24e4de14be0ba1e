"""Which robot.toml a command uses: --config, else $OMR_FW_CONFIG, else /etc, else defaults.

On the robot the file exists twice (the workstation's copy and /etc/omr-fw/robot.toml); the rule
must be the same for every sub-command and the start-up report must name the file it chose.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from omr_fw.cli import main
from omr_fw.commands import _common


def write(path: Path, zeta: float) -> Path:
    path.write_text(f"[controller]\nzeta = {zeta}\n")
    return path


@pytest.fixture
def system_config(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A stand-in for /etc/omr-fw/robot.toml (not created: each test writes it when needed)."""
    path = tmp_path / "etc" / "robot.toml"
    path.parent.mkdir()
    monkeypatch.setattr(_common, "SYSTEM_CONFIG", path)
    monkeypatch.delenv(_common.CONFIG_ENV, raising=False)
    return path


def shown_zeta(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    assert main(["config", "show", *argv]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("zeta ="))
    return line.split("#")[0].split("=")[1].strip()


def test_defaults_without_any_file(system_config: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    assert _common.find_config(None)[0] is None
    assert shown_zeta(capsys) == "0.19"


def test_the_system_file_is_used_when_it_exists(system_config: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    write(system_config, 0.31)
    assert _common.find_config(None) == (str(system_config), "the system configuration")
    assert shown_zeta(capsys) == "0.31"


def test_the_variable_wins_over_the_system_file(system_config: Path, tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    write(system_config, 0.31)
    env_file = write(tmp_path / "env.toml", 0.42)
    monkeypatch.setenv(_common.CONFIG_ENV, str(env_file))
    assert _common.find_config(None) == (str(env_file), "$OMR_FW_CONFIG")
    assert shown_zeta(capsys) == "0.42"


def test_the_flag_wins_over_everything(system_config: Path, tmp_path: Path,
                                       monkeypatch: pytest.MonkeyPatch,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    write(system_config, 0.31)
    monkeypatch.setenv(_common.CONFIG_ENV, str(write(tmp_path / "env.toml", 0.42)))
    flag = write(tmp_path / "flag.toml", 0.53)
    assert _common.find_config(str(flag)) == (str(flag), "--config")
    assert shown_zeta(capsys, "--config", str(flag)) == "0.53"


def test_a_missing_named_file_is_an_error_not_a_fallback(
        system_config: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    write(system_config, 0.31)
    monkeypatch.setenv(_common.CONFIG_ENV, str(tmp_path / "missing.toml"))
    assert main(["config", "show"]) != 0
    err = capsys.readouterr().err
    assert err.startswith("error:")
    assert "missing.toml" in err


def test_the_start_up_line_names_the_file_and_the_rule(system_config: Path) -> None:
    write(system_config, 0.31)
    args = argparse.Namespace(config=None, overrides=[])
    assert _common.describe_config(args) == f"{system_config} (the system configuration)"
    args = argparse.Namespace(config=None, overrides=[])
    system_config.unlink()
    assert _common.describe_config(args).startswith("the paper's defaults (no --config")


def test_bake_run_and_doctor_follow_the_same_rule(system_config: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    from omr_fw.config import Config, load_config
    from omr_fw.errors import TablesError
    from omr_fw.tables import check_tables_match, read_tables
    write(system_config, 0.31)
    out = tmp_path / "t.omrt"
    assert main(["bake-tables", "-o", str(out)]) == 0
    check_tables_match(read_tables(out), load_config(system_config), "baked")
    with pytest.raises(TablesError):
        check_tables_match(read_tables(out), Config(), "baked")
    assert main(["run", "--tables", str(out), "-i", "virtual", "--duration", "0.05",
                 "--blackbox", str(tmp_path / "bb.csv")]) == 0
    err = capsys.readouterr().err
    assert f"  config: {system_config} (the system configuration)" in err.splitlines()
    main(["doctor", "--tables", str(out), "--json"])  # the machine's checks may fail here
    report = json.loads(capsys.readouterr().out)
    assert report["config"] == str(system_config)
    tables = next(c for c in report["checks"] if c["name"] == "tables")
    assert tables["status"] == "ok"
    assert "matches the configuration" in tables["finding"]
