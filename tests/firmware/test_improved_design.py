"""The improved design as configuration and tables: the preset, the resolved keys, the
compensation columns, the hash, the CLI (the SIL figures are in
tests/system/test_sil_improved_design.py)."""

from __future__ import annotations

import json
import math
import tomllib
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from omr_fw.bake import bake
from omr_fw.config import (
    IMPROVED_LAG_COMPENSATION_S,
    Config,
    effective,
    load_config,
    render,
    with_design,
)
from omr_fw.errors import ConfigError, TablesError
from omr_fw.tables import (
    COLUMN_NAMES,
    DELAYED_POSE_COLUMNS,
    FEEDFORWARD_COLUMNS,
    Tables,
    bake_hash,
    check_tables_match,
    read_tables,
)

TS = 0.01


@cache
def improved(*sets: str) -> Tables:
    return bake(load_config(None, list(sets), design="improved"))


# ------------------------------------------------------------------------------ config
def test_the_design_is_a_preset_and_paper_is_the_default() -> None:
    assert Config().controller.design == "paper"
    assert load_config().controller.zeta == 0.19
    cfg = load_config(None, design="improved")
    assert (cfg.controller.design, cfg.controller.zeta) == ("improved", 1.0)
    # A key the user sets wins over the preset, from a file or --set, before or after.
    assert load_config(None, ["controller.zeta=1.5"], design="improved").controller.zeta == 1.5
    assert load_config(None, ["controller.design=improved", "controller.zeta=2"]) \
        .controller.zeta == 2.0


def test_a_file_selects_the_design(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text("[controller]\ndesign = \"improved\"\n")
    cfg = load_config(path)
    assert cfg.controller.zeta == 1.0
    assert effective(cfg).time_scaling == "profile"
    assert load_config(path, design="paper").controller.zeta == 0.19    # --design wins


def test_effective_values_per_design_and_pose_source() -> None:
    paper = effective(Config())
    assert (paper.time_scaling, paper.omega_n_floor_1_s, paper.lag_compensation_s,
            paper.pose_delay_s, paper.hold_compensation) == ("uniform", 0.0, 0.0, 0.0, False)
    imp = effective(load_config(None, design="improved"))
    assert (imp.time_scaling, imp.omega_n_floor_1_s, imp.lag_compensation_s, imp.pose_delay_s,
            imp.hold_compensation) == ("profile", 4.0, IMPROVED_LAG_COMPENSATION_S, 0.01, True)
    for source in ("odometry", "both"):      # their estimate is already current
        assert effective(load_config(None, [f"pose.source={source}"], design="improved")) \
            .pose_delay_s == 0.0
    mixed = effective(load_config(None, ["trajectory.time_scaling=profile",
                                         "controller.pose_delay_s=0.02"]))
    assert (mixed.design, mixed.time_scaling, mixed.pose_delay_s, mixed.lag_compensation_s) == \
        ("paper", "profile", 0.02, 0.0)


def test_with_design_moves_preset_values_and_keeps_the_users() -> None:
    imp = with_design(Config(), "improved")
    assert (imp.controller.design, imp.controller.zeta) == ("improved", 1.0)
    assert with_design(imp, "paper") == Config()
    own = load_config(None, ["controller.zeta=0.5"])
    assert with_design(own, "improved").controller.zeta == 0.5
    with pytest.raises(ConfigError, match="one of paper, improved"):
        with_design(Config(), "fancy")


def test_config_show_resolves_the_automatic_keys(tmp_path: Path) -> None:
    cfg = load_config(None, ["pose.source=both"], design="improved")
    text = render(cfg)
    assert "# time_scaling = (automatic: profile, improved design)" in text
    assert "# omega_n_floor_1_s = (automatic: 4 1/s, improved design)" in text
    assert "# pose_delay_s = (automatic: 0 s, improved design with pose.source = both)" in text
    assert "# hold_compensation = (automatic: on, improved design)" in text
    assert tomllib.loads(text)["controller"]["design"] == "improved"
    path = tmp_path / "c.toml"
    path.write_text(text)
    assert load_config(path) == cfg


def test_config_show_with_the_design_key(cli) -> None:
    res = cli("config", "show", "--set", "controller.design=improved")
    assert res.code == 0, res.err
    assert tomllib.loads(res.out)["controller"]["zeta"] == 1.0
    assert "automatic: 0.05 s, improved design" in res.out


# ------------------------------------------------------------------------------ tables
def test_improved_tables_carry_the_compensation_columns() -> None:
    t = improved()
    extra = tuple(c[0] for c in (*DELAYED_POSE_COLUMNS, *FEEDFORWARD_COLUMNS))
    assert t.columns == (*COLUMN_NAMES, *extra)
    assert bake(Config()).columns == COLUMN_NAMES             # the paper's tables: unchanged
    h = t.header
    assert (h["controller_design"], h["time_scaling"], h["omega_n_floor_1_s"],
            h["lag_compensation_s"], h["pose_delay_s"], h["hold_compensation"]) == \
        ("improved", "profile", 4.0, 0.05, 0.01, True)
    assert h["design"]["effective"]["wheel_accel_limit_rad_s2"] == 60.0
    assert h["g_bound"] is None


def test_the_delayed_pose_is_the_reference_one_pose_delay_earlier() -> None:
    t = improved()                                            # 10 ms at 100 Hz: one row
    for name, late in (("x_m", "x_delayed_m"), ("y_m", "y_delayed_m"),
                       ("phi_rad", "phi_delayed_rad")):
        now, before = t.column(name), t.column(late)
        np.testing.assert_allclose(before[1:], now[:-1], atol=2e-6)
        assert before[0] == now[0]                             # at rest before the start


def test_the_feedforward_is_half_a_period_ahead_plus_tau_times_its_rate() -> None:
    """vx_ff(t_k) = vx(t_k + Ts/2) + τ dvx/dt, checked on the rows themselves."""
    t = improved()
    tau = IMPROVED_LAG_COMPENSATION_S
    for name, ff in (("vx_m_s", "vx_ff_m_s"), ("vy_m_s", "vy_ff_m_s"),
                     ("omega_rad_s", "omega_ff_rad_s")):
        v = t.column(name).astype(np.float64)
        want = 0.5 * (v[:-1] + v[1:]) + tau * np.diff(v) / TS
        got = t.column(ff).astype(np.float64)[:-1]
        err = np.abs(got - want)
        assert float(np.median(err)) < 1e-5
        assert np.count_nonzero(err > 1e-4) <= 12              # where the acceleration jumps
    # At rest, accelerating at 0.5 m/s²: V(Ts/2) + τ a.
    assert float(t.column("vx_ff_m_s")[0]) == pytest.approx((TS / 2 + tau) * 0.5, rel=1e-3)


def test_the_gains_correct_at_standstill() -> None:
    t = improved()
    assert t.column("speed_m_s")[0] == 0.0
    assert [float(t.column(k)[0]) for k in ("k1_1_s", "k2_1_s", "k3_1_s")] == [4.0, 4.0, 8.0]
    assert float(t.column("k2_1_s").min()) >= 4.0 - 0.25      # ωn ± |Ωd|, |Ωd| <= 0.22 rad/s


def test_hash_follows_what_the_design_makes_bake_relevant() -> None:
    base = load_config(None, design="improved")
    assert bake_hash(base) != bake_hash(Config())
    for override in ("limits.wheel_accel_limit_rad_s2=10", "pose.source=both",
                     "controller.lag_compensation_s=0.02"):
        assert bake_hash(load_config(None, [override], design="improved")) != bake_hash(base)
    # Set to what the design would choose anyway: the same tables.
    same = load_config(None, ["controller.pose_delay_s=0.01", "controller.omega_n_floor_1_s=4"],
                       design="improved")
    assert bake_hash(same) == bake_hash(base)
    assert bake_hash(load_config(None, ["pose.source=odometry"], design="improved")) == \
        bake_hash(load_config(None, ["pose.source=both"], design="improved"))


def test_tables_for_another_pose_source_are_refused() -> None:
    t = improved()
    check_tables_match(t, load_config(None, design="improved"), "t.omrt")
    with pytest.raises(TablesError, match=r"effective\.pose_delay_s = 0\.01 in the tables, 0"):
        check_tables_match(t, load_config(None, ["pose.source=both"], design="improved"),
                           "t.omrt")
    with pytest.raises(TablesError, match=r"controller\.design = \"improved\" in the tables"):
        check_tables_match(t, Config(), "t.omrt")


def test_tables_from_before_the_design_keys_are_refused_with_a_hint() -> None:
    t = bake(load_config(None, ["controller.rate_hz=10"]))
    header = dict(t.header)
    header["design"] = {k: v for k, v in header["design"].items() if k != "effective"}
    header["design"]["controller"] = {k: v for k, v in header["design"]["controller"].items()
                                      if k != "design"}
    old = Tables(header, t.data)
    with pytest.raises(TablesError, match=r"before controller\.design existed.*bake them again"):
        check_tables_match(old, load_config(None, ["controller.rate_hz=10"]), "old.omrt")


# ------------------------------------------------------------------------------ CLI
def test_bake_tables_design_flag(cli, tmp_path: Path) -> None:
    out = tmp_path / "imp.omrt"
    res = cli("bake-tables", "--design", "improved", "--rate", "10", "-o", str(out))
    assert res.code == 0, res.err
    assert "improved design: profile timing" in res.out
    t = read_tables(out)
    assert t.header["controller_design"] == "improved"
    assert "vx_ff_m_s" in t.columns
    info = json.loads(cli("tables", "info", str(out), "--json").out)
    assert (info["controller_design"], info["omega_n_floor_1_s"]) == ("improved", 4.0)


def test_bake_tables_refuses_a_floor_below_critical_damping(cli, tmp_path: Path) -> None:
    res = cli("bake-tables", "--design", "improved", "--zeta", "0.5", "-o",
              str(tmp_path / "t.omrt"))
    assert res.code == 3
    assert res.err.startswith("error: a floor on ωn")
    assert res.err.rstrip().endswith(", --zeta")
    res = cli("bake-tables", "--design", "fancy")
    assert res.code == 2
    assert "invalid choice" in res.err


def test_a_mixed_design_bakes() -> None:
    """The features are keys of their own: the paper's gains with the profile from rest."""
    t = bake(load_config(None, ["trajectory.time_scaling=profile", "controller.rate_hz=10"]))
    assert t.column("speed_m_s")[0] == 0.0
    assert t.columns == COLUMN_NAMES
    assert float(t.column("k1_1_s")[0]) == 0.0                # the paper's: nothing at V = 0
    assert math.isclose(t.header["zeta"], 0.19)
