"""Bake time of the paper's tables, and the bus load of the frame set from the DBC.

Why bake time matters: the tables are baked on a workstation, but a rate or gain change means a
bake, so it must stay interactive. The first call in a process is reported apart (imports and
caches); the figure compared with the goal is the median of the later calls.

Why the bus load is here: the bus is the physical limit of the loop rate. The figures are
:func:`omr_fw.protocol.busload.bus_load` (setpoints every tick, everything else at its DBC
cycle time, worst-case stuffing, 135 bits per 8-byte frame), the same numbers ``omr-fw run``
prints at start-up, with :func:`~omr_fw.protocol.busload.max_rate_hz` at 100 % and 70 %.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

from omr_fw.config import load_config
from omr_fw.config_check import BUS_LOAD_WARN_FRACTION
from omr_fw.protocol.busload import bus_load, frame_bits_worst_case, max_rate_hz
from omr_fw.protocol.dbc import load_dbc

RATES_HZ = (100.0, 1000.0)
BITRATES = (500_000, 1_000_000)


def bench_bake(repeat: int) -> dict[str, Any]:
    """Bake time [s] at 100 Hz and 1 kHz: the first call, then the median of ``repeat`` more."""
    from omr_fw.bake import bake  # noqa: PLC0415

    out: dict[str, Any] = {}
    for rate in RATES_HZ:
        cfg = load_config(None, [f"controller.rate_hz={rate}"])
        times = []
        rows = 0
        for _ in range(repeat + 1):
            t0 = time.perf_counter()
            tables = bake(cfg)
            times.append(time.perf_counter() - t0)
            rows = tables.n_rows
        out[f"{rate:g}"] = {"first_s": times[0], "median_s": statistics.median(times[1:]),
                            "rows": rows}
    return out


def bench_busload() -> dict[str, Any]:
    """Load of the frame set at 100 Hz / 1 kHz and 500 kbit/s / 1 Mbit/s, and the rate limits."""
    db = load_dbc()
    out: dict[str, Any] = {"frame_bits_8_bytes": frame_bits_worst_case(8), "cases": []}
    for bitrate in BITRATES:
        for rate in RATES_HZ:
            load = bus_load(db, rate, bitrate)
            out["cases"].append({
                "rate_hz": rate, "bitrate": bitrate, "fraction": load.fraction,
                "frames_per_s": load.frames_per_s, "bits_per_s": load.bits_per_s})
        out[f"max_rate_hz_{bitrate // 1000}k"] = max_rate_hz(db, bitrate)
        out[f"max_rate_hz_{bitrate // 1000}k_70pct"] = max_rate_hz(db, bitrate,
                                                                   BUS_LOAD_WARN_FRACTION)
    return out
