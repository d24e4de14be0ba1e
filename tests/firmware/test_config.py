"""Configuration: paper defaults, round trip, every rejection names its key (CLI tests)."""

from __future__ import annotations

import dataclasses
import json
import tomllib
import typing
from pathlib import Path
from typing import Any

import pytest

from hil.plant_config import PlantConfig
from omr_fw.config import (
    PAPER_CONTROL_POINTS_M,
    Config,
    SourceCycles,
    load_config,
    render,
    resolve_timeouts,
)
from omr_fw.config_check import safety_problems
from omr_fw.errors import ConfigError
from omr_fw.protocol.dbc import default_dbc_path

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


def test_a_stop_that_waits_for_the_host_renders_as_the_word(tmp_path: Path) -> None:
    cfg = load_config(None, ['trajectory.waypoints=[[0, 0], [1, 0.5, "host"], [2, 0, 1.5]]',
                             "go_to_start.enabled=true"])
    text = render(cfg, CYCLES)
    assert 'waypoints = [[0.0, 0.0], [1.0, 0.5, "host"], [2.0, 0.0, 1.5]]' in text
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


# ---------------------------------------------------------------------------- safety bounds
# Monitors that a typo could switch off: every timeout, count and tolerance has a safe upper
# bound; beyond it a value is refused unless [unsafe] allow names its key.


def _leaves(cls: type[Any], prefix: str = "") -> list[tuple[str, Any, Any]]:
    """(dotted key, field, type) of every leaf of a schema dataclass tree."""
    out: list[tuple[str, Any, Any]] = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{prefix}.{f.name}" if prefix else f.name
        if dataclasses.is_dataclass(hints[f.name]):
            out.extend(_leaves(hints[f.name], key))
        else:
            out.append((key, f, hints[f.name]))
    return out


@pytest.mark.parametrize("cls", [Config, PlantConfig])
def test_every_timeout_and_count_has_an_upper_bound(cls: type[Any]) -> None:
    unbounded = []
    for key, f, tp in _leaves(cls):
        unit = f.metadata.get("unit", "")
        numeric = tp in (int, float, int | None, float | None) or tp == tuple[int, ...]
        if numeric and (unit in ("s", "ticks", "frames", "counts/rev") or tp in (int, int | None)) \
                and f.metadata.get("le") is None and f.metadata.get("safe_le") is None \
                and not f.metadata.get("choices") and key != "wheels.w1.direction" \
                and not key.endswith(".direction"):
            unbounded.append(key)
    assert unbounded == []


@pytest.mark.parametrize(("override", "key"), [
    ("timeouts.pose_timeout_s=1e300", "timeouts.pose_timeout_s"),
    ("timeouts.feedback_timeout_s=196", "timeouts.feedback_timeout_s"),
    ("timeouts.motor_cmd_timeout_s=60", "timeouts.motor_cmd_timeout_s"),
    ("monitor.send_error_ticks=4611686018427387904", "monitor.send_error_ticks"),
    ("monitor.send_error_ticks=1000", "monitor.send_error_ticks"),
    ("runtime.realtime_priority=99", "runtime.realtime_priority"),
    ("runtime.realtime_priority=50", "runtime.realtime_priority"),
    ("monitor.runaway_time_s=1e9", "monitor.runaway_time_s"),
    ("monitor.slip_tolerance_m_s=100", "monitor.slip_tolerance_m_s"),
    ("monitor.host_heartbeat_timeout_s=3600", "monitor.host_heartbeat_timeout_s"),
    ("pose.jump_margin_m=1e6", "pose.jump_margin_m"),
    ("pose.max_age_s=6.5", "pose.max_age_s"),
    ("runtime.arming_timeout_s=1e6", "runtime.arming_timeout_s"),
])
def test_config_check_refuses_values_beyond_their_bound(cli, tmp_path: Path, override: str,
                                                         key: str) -> None:
    path = tmp_path / "c.toml"
    path.write_text("")
    res = cli("config", "check", str(path), "--set", override)
    assert res.code == 2, res.err
    line = res.err.strip().splitlines()[-1]
    assert line.startswith("error: "), line
    assert line.endswith(f"{path} with --set: {key}"), line
    assert "at most" in line


@pytest.mark.parametrize(("override", "key"), [
    ("timeouts.pose_timeout_s=5", "timeouts.pose_timeout_s"),
    ("runtime.realtime_priority=80", "runtime.realtime_priority"),
    ("monitor.slip_tolerance_m_s=100", "monitor.slip_tolerance_m_s"),
])
def test_unsafe_allow_lifts_a_safety_bound_by_name(cli, tmp_path: Path, override: str,
                                                   key: str) -> None:
    path = tmp_path / "c.toml"
    path.write_text(f'[unsafe]\nallow = ["{key}"]\n')
    res = cli("config", "check", str(path), "--set", override)
    assert res.code == 0, res.err
    # another key's bound stays in force
    other = "pose.jump_margin_m=1e6" if key != "pose.jump_margin_m" else "pose.max_age_s=9"
    assert cli("config", "check", str(path), "--set", override, "--set", other).code == 2


def test_unsafe_allow_names_keys_with_a_safety_bound_only(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config(None, ['unsafe.allow=["controller.zeta"]'])
    assert "has no safety bound" in exc.value.what
    assert exc.value.where == "defaults with --set: unsafe.allow[0]"
    # hard bounds stay hard: the priority never goes beyond 99, the rate beyond 10 kHz
    with pytest.raises(ConfigError):
        load_config(None, ['unsafe.allow=["runtime.realtime_priority"]',
                           "runtime.realtime_priority=100"])


def test_resolved_timeouts_and_tick_counts_are_bounded() -> None:
    slow = SourceCycles(pose_s=0.01, feedback_s=65.535)   # GenMsgCycleTime 65535 ms
    problems = safety_problems(Config(), slow)
    assert [p.key for p in problems] == ["timeouts.feedback_timeout_s"]
    assert "196.605 s (automatic" in problems[0].reason
    allowed = load_config(None, ['unsafe.allow=["timeouts.feedback_timeout_s"]'])
    assert safety_problems(allowed, slow) == []
    # 100 ticks are 1 s at 100 Hz, 10 s at 10 Hz
    assert safety_problems(load_config(None, ["monitor.send_error_ticks=100"]), CYCLES) == []
    at10 = load_config(None, ["monitor.send_error_ticks=100", "controller.rate_hz=10"])
    assert [p.key for p in safety_problems(at10, CYCLES)] == ["monitor.send_error_ticks"]
    # automatic motor timeout at 2 Hz: ten periods, 5 s
    at2 = load_config(None, ["controller.rate_hz=2"])
    assert "timeouts.motor_cmd_timeout_s" in [p.key for p in safety_problems(at2, CYCLES)]


def _dbc_with_feedback_cycle(tmp_path: Path, ms: int) -> Path:
    text = default_dbc_path().read_text(encoding="utf-8")
    for frame_id in (385, 386, 387, 388):
        text = text.replace(f'BA_ "GenMsgCycleTime" BO_ {frame_id} 10;',
                            f'BA_ "GenMsgCycleTime" BO_ {frame_id} {ms};')
    path = tmp_path / "slow.dbc"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("command", ["run", "sim", "config"])
def test_a_dbc_cycle_time_of_65535_ms_is_refused(cli, tmp_path: Path, command: str,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """A DBC edited to a 65535 ms feedback cycle (a 196 s automatic timeout) never runs: in
    place of the shipped file its hash refuses it, named in the configuration with its hash
    the invariants refuse its cycle time."""
    import hashlib

    import omr_fw.protocol.dbc as dbc_module

    path = _dbc_with_feedback_cycle(tmp_path, 65535)
    tables = tmp_path / "t.omrt"
    assert cli("bake-tables", "--rate", "10", "-o", str(tables)).code == 0
    empty = tmp_path / "c.toml"
    empty.write_text("")
    argv = {"run": ["run", "-i", "virtual", "-c", "slow-dbc", "--set",
                    "controller.rate_hz=10", "--tables", str(tables), "--duration", "0.1"],
            "sim": ["sim", "--rate", "10", "--tables", str(tables)],
            "config": ["config", "check", str(empty)]}[command]
    monkeypatch.setattr(dbc_module, "default_dbc_path", lambda: path)
    dbc_module.load_dbc.cache_clear()
    try:
        res = cli(*argv)
    finally:
        monkeypatch.undo()
        dbc_module.load_dbc.cache_clear()
    assert res.code == 4, res.err
    assert "the shipped DBC was modified" in res.err.strip().splitlines()[-1], res.err
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    named = [f"bus.dbc={json.dumps(str(path))}", f"bus.dbc_sha256={json.dumps(digest)}"]
    if command == "config":
        empty.write_text(f'[bus]\ndbc = {json.dumps(str(path))}\ndbc_sha256 = "{digest}"\n')
        res = cli(*argv)
    else:
        res = cli(*argv, *(a for kv in named for a in ("--set", kv)))
    assert res.code == 4, res.err
    line = res.err.strip().splitlines()[-1]
    assert line.startswith("error: "), line
    assert "65535" in line, line


def _written(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_the_resolved_timeouts_are_bounded_at_any_loop_rate(cli, tmp_path: Path) -> None:
    """An automatic timeout resolved from loop periods is bounded like a set one: at 1 Hz five
    loop periods are a 5 s feedback timeout, refused."""
    config = _written(tmp_path / "slow.toml", "[controller]\nrate_hz = 1\n")
    res = cli("config", "check", str(config))
    assert res.code == 2, res.err
    line = res.err.strip().splitlines()[-1]
    assert line.startswith("error: "), line
    assert "automatic" in line, line


def test_a_flag_takes_the_bounds_of_its_key(cli) -> None:
    res = cli("sim", "--rate", "0.5")
    assert res.code == 2
    assert res.err.strip().splitlines()[-1].endswith(
        "at least 1 and at most 10000 (controller.rate_hz), got '0.5', --rate")
