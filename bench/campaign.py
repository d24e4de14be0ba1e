"""Campaign throughput: runs per minute of the plain loop, and of Dask with 1 and 2 workers.

``python bench/campaign.py [--runs N]`` (also part of ``bench/run.py``). Every executor runs the
same campaign (:data:`CAMPAIGN`: the default plant's knobs spread, both designs, a 2.5 m
mission, a few seconds of robot time), timed from the first submitted run to the last row: the
local cluster's start-up and the workers' imports are timed apart. ``campaign_scaling`` is 2
workers over 1; the per-run overhead of the executor is (1-worker time - loop time) / runs. On
a machine shared with other jobs the scaling says as much about them as about Dask: the load
average is in the JSON.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

_HERE = Path(__file__).resolve().parent
if str(_HERE.parent) not in sys.path:
    sys.path.insert(0, str(_HERE.parent))

from hil.campaign.executor import LoopExecutor  # noqa: E402
from hil.campaign.sampling import RunSpec, run_spec  # noqa: E402
from hil.campaign.spec import load_campaign  # noqa: E402

CAMPAIGN = """\
[campaign]
runs = {runs}
seed = 1
designs = ["paper", "improved"]
set = ["trajectory.control_points_m=[[0,0],[1,0],[1.5,0.5],[1.5,1.5]]"]

[knobs.motor_lag_s]
dist = "uniform"
low = 0.025
high = 0.075

[knobs.wheel_slip]
dist = "uniform"
low = 0.0
high = 0.05
per_wheel = true

[knobs.pose_delay_s]
dist = "uniform"
low = 0.005
high = 0.015
"""


def _timed(executor: Any, specs: list[RunSpec]) -> float:
    """Seconds from submitting ``specs`` to the last row; every run must give its row."""
    rows: list[dict[str, Any]] = []
    errors: list[tuple[int, str]] = []
    t0 = time.perf_counter()
    executor.run(specs, rows.append, lambda i, m: errors.append((i, m)))
    wall = time.perf_counter() - t0
    assert not errors, errors
    assert len(rows) == len(specs)
    return wall


def bench_campaign(runs: int = 24) -> dict[str, Any]:
    """Runs per minute: plain loop, 1 and 2 Dask workers (local cluster on 127.0.0.1)."""
    from hil.campaign.dask_executor import DaskExecutor  # noqa: PLC0415

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.toml"
        path.write_text(CAMPAIGN.format(runs=runs))
        camp = load_campaign(path)
    specs = [run_spec(camp, i) for i in range(runs)]
    out: dict[str, Any] = {"runs": runs, "loadavg_start": os.getloadavg()}
    loop_s = _timed(LoopExecutor(), specs)
    out["loop_s"] = loop_s
    out["campaign_runs_per_min_loop"] = 60.0 * runs / loop_s
    for n in (1, 2):
        t0 = time.perf_counter()
        ex = DaskExecutor(workers=n)
        # every worker imports the SIL before the clock starts, as the loop's process has
        ex.client.run(importlib.import_module, "hil.campaign.worker")
        out[f"startup_s_{n}"] = time.perf_counter() - t0
        try:
            wall = _timed(ex, specs)
        finally:
            ex.close()
        out[f"wall_s_{n}"] = wall
        out[f"campaign_runs_per_min_{n}"] = 60.0 * runs / wall
    out["campaign_scaling"] = out["campaign_runs_per_min_2"] / out["campaign_runs_per_min_1"]
    out["executor_overhead_s_per_run"] = (out["wall_s_1"] - loop_s) / runs
    out["loadavg_end"] = os.getloadavg()
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the figures as one JSON line."""
    p = argparse.ArgumentParser(prog="python bench/campaign.py", description=__doc__)
    p.add_argument("--runs", type=int, default=24, help="runs per executor (default 24)")
    args = p.parse_args(argv)
    if args.runs < 2:
        p.error(f"--runs must be at least 2, got {args.runs}")
    print(json.dumps(bench_campaign(args.runs), separators=(",", ":")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
