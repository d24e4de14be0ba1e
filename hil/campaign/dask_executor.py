"""Campaign runs as Dask ``distributed`` tasks: a local cluster, or one at a scheduler address.

The tables of each distinct configuration are baked in one task whose result every run of that
configuration depends on (Dask moves the bytes to the workers that need them); the executor
holds that result while it lives, so a second batch of runs of the same configuration does not
bake again. When the worker running a task dies, the scheduler runs the task again elsewhere;
only after ``allowed_failures`` such deaths is the run reported lost (``KilledWorker``), never
silently dropped. A run's own error (:class:`~omr_fw.errors.OmrError`) is reported by its
message, as the in-process loop reports it. A local cluster binds 127.0.0.1 only and opens no
dashboard.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from typing import Any

import dask
from distributed import Client, LocalCluster, as_completed

from hil.campaign import worker
from hil.campaign.executor import OnError, OnRow, RunFn
from hil.campaign.sampling import RunSpec
from omr_fw.errors import OmrError

#: The scheduler's HTTP server (health and metrics routes, always started) on a free loopback
#: port, without the dashboard: a fixed port would collide with another campaign's cluster.
LOOPBACK_SCHEDULER = {"dashboard": False, "dashboard_address": "127.0.0.1:0"}
#: The workers' statistical profiler samples every task's stack every 10 ms and ships the
#: profiles to the scheduler; only the dashboard shows them, and on a campaign's short
#: pure-Python runs it costs about 10 ms of CPU a run, workers and scheduler together
#: (bench/campaign.py: executor_overhead_cpu_s_per_run). Off on a local cluster; a cluster at
#: --scheduler keeps its own workers' configuration.
QUIET_WORKERS = {"distributed.worker.profile.enabled": False}


class DaskExecutor:
    """Runs as Dask tasks on a local cluster of ``workers`` processes or at ``scheduler``."""

    def __init__(self, *, workers: int = 2, scheduler: str | None = None,
                 run_fn: RunFn = worker.run_one, allowed_failures: int | None = None) -> None:
        self.run_fn = run_fn
        settings: dict[str, Any] = dict(QUIET_WORKERS)
        if allowed_failures is not None:
            settings["distributed.scheduler.allowed-failures"] = allowed_failures
        self.cluster: Any = None
        if scheduler is None:
            # read while the scheduler and the workers start; nothing outlives this block
            with dask.config.set(settings):
                self.cluster = LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                    silence_logs=logging.ERROR, scheduler_kwargs=LOOPBACK_SCHEDULER)
            self.client = Client(self.cluster)
        else:
            self.client = Client(scheduler)
        self._bakes: dict[str, Any] = {}
        self._keys: dict[tuple[str, ...], str] = {}

    def run(self, specs: Iterable[RunSpec], on_row: OnRow, on_error: OnError) -> None:
        """Submit every run, then collect them as they finish."""
        bakes = self._bakes
        futures = {}
        for spec in specs:
            try:
                key = worker.bake_key(spec.argv, self._keys)
            except OmrError as exc:          # as the loop reports it
                on_error(spec.index, str(exc))
                continue
            if key not in bakes:
                bakes[key] = self.client.submit(worker.bake_bytes, spec.argv,
                                                key=f"omr-bake-{key}")
            fut = self.client.submit(self.run_fn, spec.index, spec.argv, bakes[key],
                                     key=f"omr-run-{spec.index}-{key[:16]}-{id(self)}",
                                     pure=False)
            futures[fut] = spec.index
        for fut in as_completed(list(futures)):
            index = futures[fut]
            try:
                on_row(fut.result())
            except OmrError as exc:          # the run's own error (a refused design): as the loop
                on_error(index, str(exc))
            except Exception as exc:  # a run's error or KilledWorker: reported, not fatal
                on_error(index, f"{type(exc).__name__}: {exc}")

    def close(self) -> None:
        """Close the client and the local cluster (if this executor started it)."""
        self._bakes.clear()
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()
