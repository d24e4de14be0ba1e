"""The controller step alone (p50 / p99 / max over >= 100k steps) and its largest allocation.

Why per-call timing and not only a mean: a loop is judged by its tail, so every call is timed
with ``perf_counter_ns`` (the timer pair's own cost is measured and reported next to it). The
controller is built exactly as the firmware builds it (paper tables at 100 Hz, the configured
wheel-speed and rate limits); poses are the reference rows plus a few centimetres and degrees of
error, so the feedback terms and the heading rotation are exercised.

The allocation figure uses the method of ``tests/firmware/test_controller.py::allocation_profile``
(tracemalloc peak minus the traced size before each step, after a warm-up, first 10 calls after
the snapshot ignored), repeated here so the bench does not import the test suite.
"""

from __future__ import annotations

import gc
import time
import tracemalloc
from typing import Any

import numpy as np

from bench.common import paper, us_stats
from omr_fw.angles import wrap_angle_rad
from omr_fw.controller import LtvController
from omr_fw.kinematics import MecanumKinematics


def make_controller(rate_hz: float = 100.0) -> LtvController:
    """The controller as :class:`omr_fw.runtime.firmware.Firmware` builds it."""
    cfg, tables = paper(rate_hz)
    return LtvController(
        tables.data, tables.columns, MecanumKinematics.from_config(cfg),
        wheel_speed_limit_rad_s=cfg.limits.wheel_speed_limit_rad_s,
        setpoint_accel_limit_rad_s2=cfg.limits.setpoint_accel_limit_rad_s2,
        period_s=cfg.period_s, feedforward=cfg.controller.feedforward)


def step_inputs(n: int, rate_hz: float = 100.0, seed: int = 1) -> list[tuple[int, float, float,
                                                                              float]]:
    """``n`` (row, x, y, φ) near the reference: ±3 cm, ±3° (φ wrapped, as the estimator gives)."""
    _, tables = paper(rate_hz)
    rng = np.random.default_rng(seed)
    rows = np.arange(n) % tables.n_rows
    x = tables.column("x_m")[rows].astype(np.float64) + rng.uniform(-0.03, 0.03, n)
    y = tables.column("y_m")[rows].astype(np.float64) + rng.uniform(-0.03, 0.03, n)
    phi = tables.column("phi_rad")[rows].astype(np.float64) + np.radians(rng.uniform(-3, 3, n))
    return [(int(k), float(a), float(b), wrap_angle_rad(float(c)))
            for k, a, b, c in zip(rows, x, y, phi, strict=True)]


def timer_overhead_ns(n: int = 100_000) -> float:
    """Median cost of an empty ``perf_counter_ns`` pair [ns]: the floor of every sample."""
    pc = time.perf_counter_ns
    out = [0] * n
    for i in range(n):
        t0 = pc()
        out[i] = pc() - t0
    return float(np.median(out))


def bench_step(n_steps: int) -> dict[str, Any]:
    """Per-call step time over ``n_steps`` steps, plus a batch mean without per-call timers."""
    ctrl = make_controller()
    inputs = step_inputs(n_steps)
    step = ctrl.step
    for k, x, y, p in inputs[:2000]:       # warm-up: caches, float free list
        step(k, x, y, p)
    samples = [0] * n_steps
    pc = time.perf_counter_ns
    gc.collect()
    for i, (k, x, y, p) in enumerate(inputs):
        t0 = pc()
        step(k, x, y, p)
        samples[i] = pc() - t0
    t0 = pc()
    for k, x, y, p in inputs:
        step(k, x, y, p)
    batch_ns = (pc() - t0) / n_steps
    out = us_stats(samples)
    out["batch_mean_us"] = batch_ns / 1000.0
    out["timer_overhead_ns"] = timer_overhead_ns()
    return out


def allocation_profile(ctrl: LtvController, n_steps: int) -> tuple[int, int]:
    """Largest transient allocation of one step [B], and net growth in omr_fw/ over n steps [B].

    Same method as ``tests/firmware/test_controller.py::allocation_profile``.
    """
    table_rows = ctrl.n_rows
    poses = [(0.01 * (i % 7), -0.02 * (i % 5), 0.001 * (i % 11)) for i in range(64)]
    for i in range(200):                 # warm up: caches, free lists
        x, y, p = poses[i % 64]
        ctrl.step(i % table_rows, x, y, p)
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot()
        worst = 0
        for i in range(n_steps + 10):
            x, y, p = poses[i % 64]
            k = (1000 + 37 * i) % table_rows   # rows above 256: no small-int cache help
            base = tracemalloc.get_traced_memory()[0]
            tracemalloc.reset_peak()
            ctrl.step(k, x, y, p)
            peak = tracemalloc.get_traced_memory()[1] - base
            if i >= 10:                  # the first calls after a snapshot pay tracemalloc's own
                worst = max(worst, peak)
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    filt = [tracemalloc.Filter(inclusive=True, filename_pattern="*omr_fw/*")]
    growth = sum(stat.size_diff for stat in after.filter_traces(filt).compare_to(
        before.filter_traces(filt), "filename"))
    return worst, growth


def bench_alloc(n_steps: int) -> dict[str, int]:
    """The step's allocation figures on the paper's tables with the firmware's limits."""
    worst, growth = allocation_profile(make_controller(), n_steps)
    return {"alloc_peak_bytes": worst, "alloc_growth_bytes": growth, "steps": n_steps}
