"""Run the emulator alone in real time, against a firmware in another process or on real CAN.

Absolute deadlines on a monotonic clock: step k ends at ``start + k·step``, never "sleep one
step" (which would drift by the loop's own cost). At each deadline the plant is integrated to
the simulated time ``k·step`` (publishing the frames due by then) and the command frames that
arrived during the step are applied, so a command waits at most one step (1 ms) before it acts.
When the process falls behind, the steps are caught up at once (simulated time keeps tracking
wall time) and counted as late.

The clock and the wait are injected, so the runner is tested on a fake clock.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from hil.emulator import NS_PER_S
from hil.odrive.emulator import AnyEmulator
from hil.truth_log import TruthLog

#: Default real-time step [s]: commands are applied within this of their arrival.
STEP_S = 0.001


@dataclass(frozen=True)
class RealtimeResult:
    """How a real-time run went."""

    steps: int
    late_steps: int
    simulated_s: float
    wall_s: float


def run_realtime(emulator: AnyEmulator, *, duration_s: float | None = None,
                 stop: threading.Event | None = None, step_s: float = STEP_S,
                 truth_log: TruthLog | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 wait: Callable[[float], object] | None = None) -> RealtimeResult:
    """Step ``emulator`` in real time until ``stop`` is set or ``duration_s`` has passed.

    ``wait(seconds)`` sleeps (default: ``stop.wait``, so a stop request ends the wait at once).
    ``truth_log`` gets a row each time the simulated time crosses a multiple of its period.
    """
    if not step_s > 0:
        raise ValueError(f"step must be positive, got {step_s}")
    stop = stop if stop is not None else threading.Event()
    wait = wait if wait is not None else stop.wait
    step_ns = round(step_s * NS_PER_S)
    end_ns = None if duration_s is None else round(duration_s * NS_PER_S)
    t0_ns = emulator.t_ns
    start = clock()
    k = 0
    steps = 0
    late = 0
    emulator.run_until(t0_ns)
    if truth_log is not None:
        truth_log.maybe_write(emulator.truth)
    while not stop.is_set():
        k += 1
        t_ns = t0_ns + k * step_ns
        if end_ns is not None and t_ns - t0_ns > end_ns:
            break
        delay = start + k * step_s - clock()
        if delay > 0:
            wait(delay)
            if stop.is_set():
                break
        elif delay < -step_s:
            late += 1
        emulator.run_until(t_ns)
        emulator.receive()
        steps += 1
        if truth_log is not None:
            truth_log.maybe_write(emulator.truth)
    return RealtimeResult(steps=steps, late_steps=late,
                          simulated_s=(emulator.t_ns - t0_ns) / NS_PER_S, wall_s=clock() - start)
