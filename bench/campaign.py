"""Campaign throughput: a plain loop of ``run_sil`` calls, the in-process executor, Dask 1 and 2.

``python bench/campaign.py [--runs N] [--repeats R]`` (also part of ``bench/run.py``). Every
way runs the same runs: the first N of ``docs/campaigns/short.toml`` (the campaign the tests
run: both designs, every kind of draw, a fault in half of the runs), baking the tables of each
distinct configuration once per pass (two: one per design). What makes the figures fair:

* the 1- and 2-worker figures come from the same executor, a local Dask cluster of N worker
  processes, one cluster at a time, each started and warmed up by a pass of its own (imports,
  the first tables decoded) before its clock starts;
* the tables are baked before any clock starts (each executor keeps its baked tables, as a
  campaign does over its runs), so every figure times the runs alone;
* the plain loop is the same runs with nothing around them: each run's configuration, plant,
  injections and tables built beforehand, then one ``run_sil`` call per run;
* R interleaved repeats (plain loop, in-process executor, 1 worker, 2 workers, the order
  rotated each repeat), so a change in what else the machine runs lands on every way alike;
  the figures are the medians, and each repeat is in ``repeats`` with the 1-minute load
  average when it started;
* every run is timed inside the worker too (wall and the worker thread's CPU time): a run's
  wall time above its CPU time is time it waited for a core, which on a 2-core machine means
  other processes (``waited_s_per_run``); the workers' busy fraction (``busy``: run wall time
  summed over the runs / (pass wall time × workers)) is what the executor leaves of the time.

``campaign_scaling`` is 2 workers over 1; ``executor_overhead_s_per_run`` is (Dask 1 worker -
plain loop) / runs of wall time, ``loop_executor_overhead_s_per_run`` the same for the
in-process executor; ``executor_overhead_cpu_s_per_run_N`` the executor's CPU time per run
(N workers), which the rest of the machine barely changes, and ``quiet_scaling_from_cpu``
(:func:`quiet_scaling`) the scaling those CPU times give on a machine with nothing else to do.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

_HERE = Path(__file__).resolve().parent
if str(_HERE.parent) not in sys.path:
    sys.path.insert(0, str(_HERE.parent))

from hil.campaign import worker  # noqa: E402
from hil.campaign.executor import LoopExecutor  # noqa: E402
from hil.campaign.sampling import RunSpec, run_spec  # noqa: E402
from hil.campaign.spec import load_campaign  # noqa: E402

#: The campaign every way runs (the tests' campaign).
SHORT = _HERE.parent / "docs" / "campaigns" / "short.toml"
WAYS = ("plain", "loop", "dask_1", "dask_2")


def timed_run(index: int, argv: tuple[str, ...], tables: bytes) -> dict[str, Any]:
    """:func:`hil.campaign.worker.run_one`, with the run's wall and CPU time in the worker."""
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    row = worker.run_one(index, argv, tables)
    row["bench_wall_s"] = time.perf_counter() - wall0
    row["bench_cpu_s"] = time.thread_time() - cpu0
    return row


def specs_of(runs: int) -> list[RunSpec]:
    """The first ``runs`` runs of :data:`SHORT` (drawn as the campaign draws them)."""
    camp = dataclasses.replace(load_campaign(SHORT), runs=runs)
    return [run_spec(camp, i) for i in range(runs)]


def warm_up(specs: list[RunSpec], workers: int) -> list[RunSpec]:
    """A first run of every configuration (its bake) and two runs a worker (their imports)."""
    first: dict[str, RunSpec] = {}
    for spec in specs:
        first.setdefault(worker.bake_key(spec.argv), spec)
    return list(first.values()) + specs[:2 * workers]


def plain_loop(specs: list[RunSpec]) -> dict[str, Any]:
    """One ``run_sil`` call per run, timed; everything else (the bakes too) done beforehand."""
    from hil.faults import parse_injection  # noqa: PLC0415
    from hil.sil import run_sil  # noqa: PLC0415
    from omr_fw.bake import bake  # noqa: PLC0415
    from omr_fw.tables import bake_hash  # noqa: PLC0415

    built = []
    tables: dict[str, Any] = {}
    for spec in specs:
        args, cfg, plant = worker.build(spec.argv)
        key = bake_hash(cfg)
        if key not in tables:
            tables[key] = bake(cfg)
        built.append((cfg, plant, tables[key], args.seed,
                      [parse_injection(t) for t in args.inject]))
    cpu0 = time.process_time()
    t0 = time.perf_counter()
    for cfg, plant, tab, seed, inject in built:
        run_sil(cfg, plant, tab, seed=seed, inject=inject)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    return {"wall_s": wall, "cpu_s_per_run": cpu / len(specs),
            "waited_s_per_run": (wall - cpu) / len(specs)}


def _workers_cpu_s(executor: Any) -> float:
    """CPU seconds the executor's worker processes have used (0 for the in-process loop)."""
    client = getattr(executor, "client", None)
    return 0.0 if client is None else float(sum(client.run(time.process_time).values()))


def executor_pass(executor: Any, specs: list[RunSpec], workers: int) -> dict[str, Any]:
    """One pass of ``specs`` on ``executor``: wall time, the runs' own times, the CPU around them.

    ``overhead_cpu_s_per_run``: CPU time of this process (client and, for a local cluster, the
    scheduler) and of the workers, less the runs' own CPU time, per run: what the executor
    costs, whatever else the machine runs.
    """
    rows: list[dict[str, Any]] = []
    errors: list[tuple[int, str]] = []
    workers_cpu0 = _workers_cpu_s(executor)
    cpu0 = time.process_time()
    t0 = time.perf_counter()
    executor.run(specs, rows.append, lambda i, m: errors.append((i, m)))
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    workers_cpu = _workers_cpu_s(executor) - workers_cpu0
    if errors or len(rows) != len(specs):
        raise RuntimeError(f"{len(errors)} runs failed, first {sorted(errors)[:1]}")
    run_wall = sum(r["bench_wall_s"] for r in rows)
    run_cpu = sum(r["bench_cpu_s"] for r in rows)
    return {"wall_s": wall, "run_wall_s_per_run": run_wall / len(rows),
            "run_cpu_s_per_run": run_cpu / len(rows),
            "waited_s_per_run": (run_wall - run_cpu) / len(rows),
            "busy": run_wall / (wall * workers),
            "overhead_cpu_s_per_run": (cpu + workers_cpu - run_cpu) / len(rows),
            "client_cpu_s_per_run": cpu / len(rows)}


def _cluster_pass(workers: int, specs: list[RunSpec], out: dict[str, Any]) -> dict[str, Any]:
    """One timed pass on a local cluster of its own, started and warmed up off the clock.

    One cluster at a time: an idle second cluster would spend this process's CPU (its
    scheduler) and the cores (its workers and nannies) during the other's pass.
    """
    from hil.campaign.dask_executor import DaskExecutor  # noqa: PLC0415

    t0 = time.perf_counter()
    ex = DaskExecutor(workers=workers, run_fn=timed_run)
    try:
        executor_pass(ex, warm_up(specs, workers), workers)          # not timed
        out.setdefault(f"startup_s_{workers}", []).append(time.perf_counter() - t0)
        return executor_pass(ex, specs, workers)
    finally:
        ex.close()


def bench_campaign(runs: int = 24, repeats: int = 3) -> dict[str, Any]:
    """Runs per minute of each way, medians of ``repeats`` interleaved passes (module doc)."""
    import cloudpickle  # noqa: PLC0415 (with distributed: the campaign extra)

    specs = specs_of(runs)
    out: dict[str, Any] = {"runs": runs, "repeats": [], "loadavg_start": os.getloadavg(),
                           "cores": os.cpu_count()}
    logging.getLogger("distributed").setLevel(logging.ERROR)     # the clusters' closing chatter
    # the workers cannot import bench/: timed_run travels by value
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    loop = LoopExecutor(run_fn=timed_run)
    try:
        executor_pass(loop, warm_up(specs, 1), 1)
        plain_loop(specs[:2])
        for r in range(repeats):
            order = WAYS[r % len(WAYS):] + WAYS[:r % len(WAYS)]
            rep: dict[str, Any] = {"order": list(order), "loadavg_1min": os.getloadavg()[0]}
            for way in order:
                if way == "plain":
                    rep[way] = plain_loop(specs)
                elif way == "loop":
                    rep[way] = executor_pass(loop, specs, 1)
                else:
                    rep[way] = _cluster_pass(int(way[-1]), specs, out)
            rep["scaling"] = rep["dask_1"]["wall_s"] / rep["dask_2"]["wall_s"]
            rep["quiet_scaling_from_cpu"] = quiet_scaling(rep["dask_1"], rep["dask_2"])
            out["repeats"].append(rep)
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    median = {way: statistics.median(rep[way]["wall_s"] for rep in out["repeats"])
              for way in WAYS}
    out["plain_s"], out["loop_s"] = median["plain"], median["loop"]
    out["wall_s_1"], out["wall_s_2"] = median["dask_1"], median["dask_2"]
    out["campaign_runs_per_min_loop"] = 60.0 * runs / median["plain"]
    out["campaign_runs_per_min_loop_executor"] = 60.0 * runs / median["loop"]
    out["campaign_runs_per_min_1"] = 60.0 * runs / median["dask_1"]
    out["campaign_runs_per_min_2"] = 60.0 * runs / median["dask_2"]
    out["campaign_scaling"] = median["dask_1"] / median["dask_2"]
    out["executor_overhead_s_per_run"] = (median["dask_1"] - median["plain"]) / runs
    out["loop_executor_overhead_s_per_run"] = (median["loop"] - median["plain"]) / runs
    for n in (1, 2):
        out[f"executor_overhead_cpu_s_per_run_{n}"] = statistics.median(
            rep[f"dask_{n}"]["overhead_cpu_s_per_run"] for rep in out["repeats"])
    out["quiet_scaling_from_cpu"] = statistics.median(
        rep["quiet_scaling_from_cpu"] for rep in out["repeats"])
    out["loadavg_end"] = os.getloadavg()
    return out


def quiet_scaling(one: dict[str, Any], two: dict[str, Any]) -> float:
    """The scaling the passes' CPU times give on 2 cores with nothing else running.

    Per run, a worker spends its run's CPU time and its share of the executor's (``w``), this
    process its client's and scheduler's (``c``). One worker: the runs follow each other, this
    process on the other core, ``max(w, c)`` a run. Two workers: two runs at a time, but all of
    it on two cores: ``max(w / 2, c, (w + c) / 2)``. A model from measured CPU seconds, which
    other processes do not change (much): what a quiet machine would show.
    """
    def split(p: dict[str, Any]) -> tuple[float, float]:
        client = p["client_cpu_s_per_run"]
        return p["run_cpu_s_per_run"] + p["overhead_cpu_s_per_run"] - client, client

    w1, c1 = split(one)
    w2, c2 = split(two)
    return max(w1, c1) / max(w2 / 2, c2, (w2 + c2) / 2)


def main(argv: list[str] | None = None) -> int:
    """Print the figures as one JSON line."""
    p = argparse.ArgumentParser(prog="python bench/campaign.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=24, help="runs per pass (default 24)")
    p.add_argument("--repeats", type=int, default=3,
                   help="interleaved passes of every way (default 3)")
    args = p.parse_args(argv)
    if args.runs < 4:
        p.error(f"--runs must be at least 4, got {args.runs}")
    if args.repeats < 1:
        p.error(f"--repeats must be at least 1, got {args.repeats}")
    print(json.dumps(bench_campaign(args.runs, args.repeats), separators=(",", ":")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
