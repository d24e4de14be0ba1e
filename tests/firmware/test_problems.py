"""Every problem of a configuration at once, in one format, from every command that checks one.

:func:`omr_fw.config_check.problems` collects; each command refuses on the first error and
names the others before it (``error: REASON, WHERE`` lines), so a file is fixed in one round.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from hil import cli as hil_cli
from hil.plant_config import PlantConfig, plant_problems, validate_plant
from omr_fw import doctor as d
from omr_fw.config import Config, load_config
from omr_fw.config_check import (
    BUS_LOAD_WARN_FRACTION,
    ERROR,
    WARNING,
    Problem,
    bus_load_problems,
    problems,
    refuse,
)
from omr_fw.errors import ConfigError
from omr_fw.protocol.busload import bus_load
from omr_fw.protocol.dbc import load_dbc

DB = load_dbc()
#: Two contradictions no single key shows: a pose timeout of less than two pose cycles, a path
#: tolerance inside the start tolerance.
TWO_PROBLEMS = ("[timeouts]\npose_timeout_s = 0.015\n"
                "[monitor]\npath_tolerance_m = 0.1\n")
POSE = "is shorter than two pose cycles"
PATH = "is not above start.position_tolerance_m"


@pytest.fixture
def two_problems(tmp_path: Path) -> Path:
    path = tmp_path / "robot.toml"
    path.write_text(TWO_PROBLEMS)
    return path


def error_lines(err: str) -> list[str]:
    return [line for line in err.strip().splitlines() if line.startswith("error: ")]


def assert_both_named(err: str, where: str) -> None:
    """Both problems as error lines naming the file and key; the first error is the last line."""
    lines = error_lines(err)
    assert any(POSE in line and line.endswith(f"{where}: timeouts.pose_timeout_s")
               for line in lines), err
    assert any(PATH in line and line.endswith(f"{where}: monitor.path_tolerance_m")
               for line in lines), err
    assert POSE in err.strip().splitlines()[-1]


def test_problems_collects_every_contradiction() -> None:
    cfg = load_config(None, ["timeouts.pose_timeout_s=0.015", "monitor.path_tolerance_m=0.1",
                             "limits.wheel_speed_limit_rad_s=90", "controller.rate_hz=3000"])
    keys = [p.key for p in problems(cfg, DB)]
    assert keys == ["timeouts.pose_timeout_s", "monitor.path_tolerance_m",
                    "limits.wheel_speed_limit_rad_s", "controller.rate_hz"]
    assert problems(Config(), DB) == []


def test_refuse_raises_the_first_error_with_the_others_as_notes() -> None:
    found = [Problem("a.b", "first warning", WARNING), Problem("c.d", "first error"),
             Problem("e.f", "second error")]
    with pytest.raises(ConfigError) as exc:
        refuse(found, lambda key: f"f.toml: {key}")
    assert (exc.value.what, exc.value.where) == ("first error", "f.toml: c.d")
    assert exc.value.__notes__ == ["warning: first warning, f.toml: a.b",
                                   "error: second error, f.toml: e.f"]
    assert refuse(found[:1], lambda key: key) == ["warning: first warning, a.b"]


def test_config_check_names_both_and_the_warning(cli, two_problems: Path) -> None:
    res = cli("config", "check", str(two_problems), "--set", "controller.rate_hz=1200")
    assert res.code == 2
    assert_both_named(res.err, str(two_problems))
    assert any(line.startswith("warning: 1200 Hz puts ") for line in res.err.splitlines())


def test_bake_tables_names_both(cli, two_problems: Path, tmp_path: Path) -> None:
    out = tmp_path / "t.omrt"
    res = cli("bake-tables", "--config", str(two_problems), "-o", str(out))
    assert res.code == 2
    assert_both_named(res.err, str(two_problems))
    assert not out.exists()


def test_run_names_both_before_it_looks_for_tables(cli, two_problems: Path,
                                                  tmp_path: Path) -> None:
    res = cli("run", "-i", "virtual", "-c", "x", "--config", str(two_problems),
              "--tables", str(tmp_path / "none.omrt"))
    assert res.code == 2
    assert_both_named(res.err, str(two_problems))


def test_sim_names_the_configs_and_the_plants_problems(cli, two_problems: Path) -> None:
    res = cli("sim", "--plant", "ideal", "--config", str(two_problems),
              "--set", "plant.motor_timeout_s=0.015", "--set", "plant.encoder_counts_per_rev=2048")
    assert res.code == 2
    assert_both_named(res.err, str(two_problems))
    lines = error_lines(res.err)
    assert any("two loop periods" in line and line.endswith("plant ideal: plant.motor_timeout_s")
               for line in lines), res.err
    assert any("mis-scaled" in line and line.endswith("plant.encoder_counts_per_rev")
               for line in lines), res.err


def test_plant_problems_are_all_collected() -> None:
    plant = dataclasses.replace(PlantConfig(), motor_timeout_s=0.015, encoder_counts_per_rev=2048)
    found = plant_problems(plant, 100.0, cfg=Config(), db=DB)
    assert [(p.key, p.severity) for p in found] == [
        ("plant.motor_timeout_s", ERROR), ("plant.motor_timeout_s", ERROR),
        ("plant.encoder_counts_per_rev", ERROR)]
    assert "two loop periods" in found[0].reason
    assert "two MotorCmdA cycles" in found[1].reason
    with pytest.raises(ConfigError, match="two loop periods") as exc:
        validate_plant(plant, 100.0, cfg=Config(), db=DB, source="p.toml")
    assert exc.value.where == "p.toml: plant.motor_timeout_s"
    assert len(exc.value.__notes__) == 2
    assert exc.value.__notes__[1].endswith("p.toml: plant.encoder_counts_per_rev")


def test_omr_hil_names_every_plant_problem(capsys: pytest.CaptureFixture[str]) -> None:
    code = hil_cli.main(["plant", "--set", "plant.motor_timeout_s=0.015",
                         "--set", "plant.encoder_counts_per_rev=2048"])
    err = capsys.readouterr().err
    assert code == 2
    lines = error_lines(err)
    assert len(lines) == 3, err
    assert lines[-1].endswith("plant default with --set: plant.motor_timeout_s")
    assert any(line.endswith("plant default with --set: plant.encoder_counts_per_rev")
               for line in lines)


def test_a_busy_bus_is_a_warning_everywhere(cli, tmp_path: Path) -> None:
    """Above 70 % of the bitrate: config check says so and goes on; run would too."""
    rate = 1200.0
    assert bus_load(DB, rate, 500000).fraction > BUS_LOAD_WARN_FRACTION
    path = tmp_path / "robot.toml"
    path.write_text(f"[controller]\nrate_hz = {rate}\n")
    res = cli("config", "check", str(path))
    assert res.code == 0, res.err
    assert res.err.startswith("warning: 1200 Hz puts ")
    assert "on a 500000 bit/s bus, above 70%: little room for retransmissions; " in res.err
    assert res.err.strip().endswith(f"{path}: controller.rate_hz")
    assert "ok" in res.out
    found = bus_load_problems(load_config(None, [f"controller.rate_hz={rate}"]), DB)
    assert [p.severity for p in found] == [WARNING]


def test_the_virtual_bus_has_no_load_limit(cli, tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text("[controller]\nrate_hz = 3000\n[bus]\ninterface = \"virtual\"\n")
    assert cli("config", "check", str(path)).code == 0


def test_run_judges_the_load_at_the_bitrate_flag_before_opening_the_bus(cli,
                                                                         tmp_path: Path) -> None:
    res = cli("run", "-i", "socketcan", "-c", "omr-none0", "-b", "100000",
              "--tables", str(tmp_path / "none.omrt"))
    assert res.code == 2
    last = res.err.strip().splitlines()[-1]
    assert last.startswith("error: 100 Hz needs ")
    assert "of a 100000 bit/s bus; the highest rate that fits is " in last
    assert last.endswith("defaults: controller.rate_hz")


def test_doctor_reports_a_warning_only_config_as_a_warning(tmp_path: Path) -> None:
    cfg = load_config(None, ["controller.rate_hz=1200"])
    tgt = d.Target(channel="can0", interface="", cfg=cfg, tables_path=tmp_path / "t.omrt")
    r = d.check_config_file(d.System(), tgt)  # reads no file of the machine
    assert r.status == d.WARN, r.finding
    assert "above 70%" in r.finding
