"""All cross-field checks of a configuration, including those that need the DBC.

Kept apart from :mod:`omr_fw.config` so that the config module itself depends on nothing but the
standard library: the checks here pull in the DBC (cycle times, bus load).
"""

from __future__ import annotations

from typing import Any

from omr_fw.config import Config, Problem, cross_check
from omr_fw.protocol.busload import bus_load, max_rate_hz
from omr_fw.protocol.dbc import source_cycles


def check_config(cfg: Config, db: Any) -> list[Problem]:
    """Every contradiction in ``cfg`` given the frame set of ``db``; empty when it is usable."""
    problems = cross_check(cfg, source_cycles(db))
    load = bus_load(db, cfg.controller.rate_hz, cfg.bus.bitrate)
    if load.fraction > 1.0:
        problems.append(Problem(
            "controller.rate_hz",
            f"{cfg.controller.rate_hz:g} Hz needs {load.fraction:.0%} of a "
            f"{cfg.bus.bitrate} bit/s bus; the highest rate that fits is "
            f"{max_rate_hz(db, cfg.bus.bitrate):.0f} Hz"))
    return problems
