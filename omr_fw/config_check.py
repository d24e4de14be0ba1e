"""All cross-field checks of a configuration, including those that need the DBC.

Kept apart from :mod:`omr_fw.config` so that the config module itself depends on nothing but the
standard library: the checks here pull in the DBC (cycle times, bus load).
"""

from __future__ import annotations

import math
from typing import Any

from omr_fw.config import Config, Problem, cross_check
from omr_fw.errors import DesignError
from omr_fw.protocol.busload import bus_load, max_rate_hz
from omr_fw.protocol.dbc import source_cycles


def check_config(cfg: Config, db: Any, with_trajectory: bool = True) -> list[Problem]:
    """Every contradiction in ``cfg`` given the frame set of ``db``; empty when it is usable.

    ``with_trajectory=False`` skips :func:`check_trajectory` (the robot, which loads baked
    tables, neither needs nor loads the trajectory maths).
    """
    problems = cross_check(cfg, source_cycles(db))
    load = bus_load(db, cfg.controller.rate_hz, cfg.bus.bitrate)
    if load.fraction > 1.0:
        problems.append(Problem(
            "controller.rate_hz",
            f"{cfg.controller.rate_hz:g} Hz needs {load.fraction:.0%} of a "
            f"{cfg.bus.bitrate} bit/s bus; the highest rate that fits is "
            f"{max_rate_hz(db, cfg.bus.bitrate):.0f} Hz"))
    if with_trajectory:
        problems.extend(check_trajectory(cfg))
    return problems


def check_trajectory(cfg: Config) -> list[Problem]:
    """The wheel-speed limit against what the trajectory needs at its speed limit.

    The trajectory maths is imported here, not at module level, so the on-target path that
    imports this module does not load it.
    """
    from omr_fw.bake import wheel_speed_demand_rad_s  # noqa: PLC0415 (offline maths, lazily)

    try:
        need = wheel_speed_demand_rad_s(cfg)
    except DesignError as exc:
        return [Problem(exc.where or "trajectory.control_points_m", exc.what)]
    limit = cfg.limits.wheel_speed_limit_rad_s
    if need <= limit:
        return []
    vmax = cfg.trajectory.speed_limit_m_s
    return [Problem(
        "limits.wheel_speed_limit_rad_s",
        f"{limit:g} rad/s is below the {need:.4g} rad/s the trajectory needs at its speed "
        f"limit of {vmax:g} m/s (trajectory.speed_limit_m_s); at this wheel limit the speed "
        f"limit can be at most {math.floor(vmax * limit / need * 1e4) / 1e4:g} m/s")]
