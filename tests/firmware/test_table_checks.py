"""Plausibility of table rows at load: the review's edited-but-CRC-valid tables are refused.

Tables are crafted by editing a baked table's array and writing it with the tables writer, so
the CRC is valid and the header (config hash included) is the bake's: only the row checks can
tell.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.errors import TablesError
from omr_fw.table_checks import check_tables_plausible
from omr_fw.tables import (
    Tables,
    check_tables_match,
    tables_from_bytes,
    tables_to_bytes,
    write_tables,
)

Edit = Callable[[Tables, np.ndarray], np.ndarray]


@cache
def baked(design: str, *overrides: str) -> tuple[Config, Tables]:
    cfg = load_config(None, list(overrides), design=design)
    return cfg, bake(cfg)


def crafted(t: Tables, edit: Edit) -> Tables:
    """``t`` with its rows edited, through the writer and the reader (CRC valid)."""
    data = np.array(t.data, dtype=np.float32)
    return tables_from_bytes(tables_to_bytes(Tables(t.header, edit(t, data))), "crafted")


def col(t: Tables, name: str) -> int:
    return t.col(name)


@pytest.mark.parametrize(("design", "overrides"), [
    ("paper", ()), ("improved", ()), ("paper", ("controller.rate_hz=10",)),
    ("improved", ("controller.rate_hz=10",)),
    ("improved", ("trajectory.heading_mode=constant",)),
    ("improved", ("wheels.w2.gear_ratio=2", "wheels.w2.direction=-1",
                  "limits.wheel_speed_limit_rad_s=60")),
])
def test_baked_tables_are_plausible(design: str, overrides: tuple[str, ...]) -> None:
    cfg, t = baked(design, *overrides)
    check_tables_plausible(t, cfg, "baked")


def negative_k3(t: Tables, d: np.ndarray) -> np.ndarray:
    d[:, col(t, "k3_1_s")] *= -1.0
    return d


def jump_5_m(t: Tables, d: np.ndarray) -> np.ndarray:
    d[len(d) // 2:, col(t, "x_m")] += 5.0
    return d


def ten_times_faster(_t: Tables, d: np.ndarray) -> np.ndarray:
    return d[::10].copy()


def swapped_feedforward(t: Tables, d: np.ndarray) -> np.ndarray:
    a, b = col(t, "vx_ff_m_s"), col(t, "vy_ff_m_s")
    d[:, [a, b]] = d[:, [b, a]]
    return d


def late_feedforward(t: Tables, d: np.ndarray) -> np.ndarray:
    """The compensation columns of another lag: 0.5 s behind."""
    for name in ("vx_ff_m_s", "vy_ff_m_s", "omega_ff_rad_s"):
        c = col(t, name)
        d[50:, c] = d[:-50, c].copy()
    return d


def huge_vx(t: Tables, d: np.ndarray) -> np.ndarray:
    d[100, col(t, "vx_m_s")] = 1e6
    return d


def doubled_k1(t: Tables, d: np.ndarray) -> np.ndarray:
    d[:, col(t, "k1_1_s")] *= 2.0
    return d


def wrong_wheel_column(t: Tables, d: np.ndarray) -> np.ndarray:
    d[:, col(t, "w3_ff_rad_s")] = d[:, col(t, "w4_ff_rad_s")]
    return d


def delayed_from_another_delay(t: Tables, d: np.ndarray) -> np.ndarray:
    d[:, col(t, "x_delayed_m")] = d[:, col(t, "x_m")]
    return d


@pytest.mark.parametrize(("design", "edit", "says"), [
    ("paper", negative_k3, "k3_1_s = -"),
    ("paper", jump_5_m, "the reference moves 4.99"),
    ("paper", ten_times_faster, "in one period"),
    ("improved", swapped_feedforward, "vx_ff_m_s"),
    ("improved", late_feedforward, "lag"),
    ("paper", huge_vx, "rad/s at wheel"),
    ("improved", doubled_k1, "the design"),
    ("paper", wrong_wheel_column, "w3_ff_rad_s"),
    ("improved", delayed_from_another_delay, "x_delayed_m"),
])
def test_the_reviews_tables_are_refused(design: str, edit: Edit, says: str) -> None:
    cfg, t = baked(design)
    bad = crafted(t, edit)
    check_tables_match(bad, cfg, "crafted")          # header and hash are the bake's
    with pytest.raises(TablesError, match="implausible rows") as err:
        check_tables_plausible(bad, cfg, "crafted")
    assert says in err.value.what
    assert err.value.where == "crafted"


@pytest.mark.parametrize("command", ["sim", "run"])
def test_sim_and_run_refuse_implausible_tables(command: str, cli: Any,
                                               tmp_path: Path) -> None:
    _, t = baked("paper")
    path = tmp_path / "t.omrt"
    write_tables(path, crafted(t, negative_k3))
    bus = ["-i", "virtual", "-c", "omr-test-implausible"] if command == "run" else []
    res = cli(command, "--tables", str(path), *bus)
    assert res.code != 0
    assert res.err.startswith("error: ")
    assert "implausible rows" in res.err
    assert str(path) in res.err
    assert "Traceback" not in res.err
