"""A motor backend's tick and SIL/floor ratio, measured as the own protocol's are.

The method is :mod:`bench.tick`'s and :mod:`bench.sil`'s, given what a backend changes: the
configuration (and tables) the SIL ran with, and the IDs the firmware sends (its own frames and
the backend's), which decide the message type each captured frame is replayed as. Each backend
module (:mod:`bench.odrive`, :mod:`bench.cia402`) captures its SIL and hands it here.
"""

from __future__ import annotations

import gc
import statistics
from typing import Any

from bench import sil, tick
from bench.common import Capture, us_stats

PLANT = "default"


def replay_running_ns(cap: Capture, setup: tuple[Any, Any], fw_ids: frozenset[int],
                      max_ticks: int | None = None) -> list[int]:
    """Each running tick's ``Firmware.tick`` time [ns] on the captured frames, checked bit-exact.

    :func:`bench.tick.replay` on the backend's ``setup`` (configuration, tables); ``max_ticks``
    stops early.
    """
    r = tick.replay(cap, max_ticks=max_ticks, setup=setup, fw_ids=fw_ids)
    return [dt for dt, running in zip(r.tick_ns, r.running, strict=True) if running]


def sil_wall_s(cap: Capture, setup: tuple[Any, Any]) -> float:
    """One timed SIL run (its report's ``wall_s``), checked to put the captured frames out."""
    from hil.plant_config import load_plant  # noqa: PLC0415
    from hil.sil import run_sil  # noqa: PLC0415

    cfg, tables = setup
    gc.collect()
    report = run_sil(cfg, load_plant(PLANT), tables, plant_name=PLANT).report
    assert report["frames_sha256"] == cap.report["frames_sha256"], \
        "the timed SIL run put other frames on the bus than the captured one"
    return float(report["wall_s"])


def bench_backend(cap: Capture, setup: tuple[Any, Any], fw_ids: frozenset[int], *, runs: int,
                  passes: int) -> dict[str, Any]:
    """Tick over ``passes`` replays, and ``runs`` SIL runs each followed by a floor run."""
    run_ns: list[int] = []
    for _ in range(passes):
        run_ns += replay_running_ns(cap, setup, fw_ids)
    walls: list[float] = []
    floors: list[float] = []
    for _ in range(runs):
        walls.append(sil_wall_s(cap, setup))
        floors.append(sil.floor_s(cap, fw_ids))
    ticks = int(cap.report["ticks"])
    return {
        "rate_hz": cap.rate_hz,
        "tick_running": us_stats(run_ns),
        "passes": passes,
        "frames_in_per_tick": sum(len(t.rx) for t in cap.ticks) / ticks,
        "frames_out_per_tick": sum(len(t.tx) for t in cap.ticks) / ticks,
        "sil_wall_s": statistics.median(walls),
        "sil_wall_s_all": walls,
        "sil_us_per_tick": 1e6 * statistics.median(walls) / ticks,
        "floor_s_all": floors,
        "floor_us_per_tick": 1e6 * statistics.median(floors) / ticks,
        "sil_floor_ratio": statistics.median(w / f for w, f in zip(walls, floors, strict=True)),
        "runs": runs,
        "final_state": cap.report["final_state"],
        "frames_sha256": cap.report["frames_sha256"],
    }
