"""Deployment options for a real-time loop on Linux: each optional, each reported.

SCHED_FIFO priority, CPU affinity, ``gc.freeze()`` after start-up and ``mlockall``. On a
Raspberry Pi without the right limits (``LimitRTPRIO``, ``LimitMEMLOCK`` in the systemd unit, or
root) they fail; the loop still runs, and :func:`apply_deploy_options` says which did not apply
and why, so the user sees it at start-up instead of discovering jitter later.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
from dataclasses import dataclass

MCL_CURRENT = 1
MCL_FUTURE = 2


@dataclass(frozen=True)
class OptionResult:
    """One option: its name, whether it is in force, and a message for the start-up log."""

    name: str
    applied: bool
    message: str


def apply_deploy_options(*, realtime_priority: int, cpu_affinity: tuple[int, ...],
                         gc_freeze: bool, mlockall: bool) -> list[OptionResult]:
    """Apply the requested options; a failure becomes a result, never an exception."""
    results: list[OptionResult] = []
    if realtime_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(realtime_priority))
            results.append(OptionResult("realtime_priority", applied=True,
                                        message=f"SCHED_FIFO priority {realtime_priority}"))
        except (OSError, AttributeError) as exc:
            results.append(OptionResult(
                "realtime_priority", applied=False,
                message=f"SCHED_FIFO {realtime_priority} not allowed ({exc}); run as root or "
                        "set LimitRTPRIO in the systemd unit"))
    if cpu_affinity:
        try:
            os.sched_setaffinity(0, set(cpu_affinity))
            results.append(OptionResult("cpu_affinity", applied=True,
                                        message=f"pinned to CPU {sorted(cpu_affinity)}"))
        except (OSError, AttributeError, ValueError) as exc:
            results.append(OptionResult("cpu_affinity", applied=False,
                                        message=f"CPU affinity {list(cpu_affinity)} failed "
                                                f"({exc})"))
    if gc_freeze:
        gc.collect()
        gc.freeze()
        results.append(OptionResult("gc_freeze", applied=True,
                                    message=f"gc.freeze(): {gc.get_freeze_count()} objects "
                                            "moved out of the collector's reach"))
    if mlockall:
        results.append(_mlockall())
    return results


def _mlockall() -> OptionResult:
    libc_name = ctypes.util.find_library("c")
    if libc_name is None:
        return OptionResult("mlockall", applied=False, message="mlockall: no libc found")
    libc = ctypes.CDLL(libc_name, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        return OptionResult("mlockall", applied=False,
                            message=f"mlockall failed ({os.strerror(err)}); run as root or set "
                                    "LimitMEMLOCK=infinity in the systemd unit")
    return OptionResult("mlockall", applied=True, message="memory locked (mlockall)")
