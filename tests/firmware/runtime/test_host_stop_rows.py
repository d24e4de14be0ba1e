"""The tables' ``host_stop_rows`` as the firmware takes them: ascending rows, or refused."""

from __future__ import annotations

import uuid
from functools import cache
from typing import Any

import can
import numpy as np
import pytest

from omr_fw.bake import bake
from omr_fw.config import load_config
from omr_fw.errors import TablesError
from omr_fw.runtime.firmware import Firmware, host_stop_rows
from omr_fw.tables import Tables


@cache
def host_stop_tables() -> Tables:
    cfg = load_config(None, ["controller.design=improved", "controller.rate_hz=20",
                             'trajectory.waypoints=[[0, 0], [0.5, 0.2, "host"], [1, 0]]'])
    return bake(cfg)


def with_rows(rows: Any) -> Tables:
    t = host_stop_tables()
    return Tables({**t.header, "host_stop_rows": rows}, np.asarray(t.data))


def test_the_bake_gives_one_row_inside_the_table() -> None:
    (row,) = host_stop_rows(host_stop_tables())
    assert 0 < row < host_stop_tables().n_rows


@pytest.mark.parametrize("rows", [[0], [10**6], [5, 3], [3, 3], ["7"], [2.0], [True], {"a": 1}])
def test_bad_rows_are_refused_naming_the_key(rows: Any) -> None:
    cfg = load_config(None, ["controller.design=improved", "controller.rate_hz=20",
                             'trajectory.waypoints=[[0, 0], [0.5, 0.2, "host"], [1, 0]]'])
    bus = can.Bus(interface="virtual", channel=f"hsr-{uuid.uuid4().hex}")
    try:
        with pytest.raises(TablesError) as exc:
            Firmware(cfg, with_rows(rows), bus)
        assert exc.value.what.startswith("host_stop_rows: expected ascending row numbers")
    finally:
        bus.shutdown()
