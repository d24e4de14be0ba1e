"""``--workers`` and ``--scheduler``: where ``omr-fw campaign`` and ``omr-fw tune`` run their runs.

One set of flags and one choice of executor for both commands, so a tune's grid points and a
campaign's runs execute the same way. This module is imported when the commands register their
flags, on every ``omr-fw`` start: the executors (the SIL, Dask) load only in
:func:`make_executor`.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from typing import TYPE_CHECKING, TextIO

from omr_fw.errors import UsageError

if TYPE_CHECKING:
    from hil.campaign.executor import Executor

#: Most worker processes of a local cluster.
MAX_WORKERS = 256
#: Local workers when ``--workers`` is not given and Dask is installed: one per core here.
DEFAULT_WORKERS = 2


def add_executor_args(parser: argparse.ArgumentParser, unit: str) -> None:
    """``--workers N`` and ``--scheduler ADDRESS``; ``unit`` names what runs (run, point)."""
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help=f"worker processes of a local Dask cluster on 127.0.0.1 (the "
                             f"campaign extra; default {DEFAULT_WORKERS} where Dask is "
                             f"installed, otherwise every {unit} in this process); 0 runs "
                             f"every {unit} in this process, without Dask")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help=f"run the {unit}s on the Dask cluster of this scheduler instead "
                             f"(its workers with this project installed)")


def dask_installed() -> bool:
    """Whether the campaign extra's ``distributed`` can be imported."""
    return importlib.util.find_spec("distributed") is not None


def resolve_workers(workers: int | None, scheduler: str | None, unit: str,
                    out: TextIO | None = None) -> int:
    """``--workers`` as given (checked), or its default: Dask's workers where it is installed.

    A core install (no campaign extra) runs in this process and says so on ``out`` (stderr),
    so a command that works without Dask never needs a flag to work; an explicit ``--workers N``
    without Dask stays an error (:func:`make_executor`).
    """
    if workers is not None:
        check_workers(workers)
        return workers
    if scheduler is not None or dask_installed():
        return DEFAULT_WORKERS
    print(f"note: Dask is not installed (pip install 'omr-fw[campaign]' for worker "
          f"processes): every {unit} runs in this process", file=out or sys.stderr)
    return 0


def check_workers(workers: int) -> None:
    """``--workers`` from 0 to :data:`MAX_WORKERS`."""
    if not 0 <= workers <= MAX_WORKERS:
        raise UsageError(f"expected 0 to {MAX_WORKERS} workers, got {workers}", "--workers")


def make_executor(workers: int, scheduler: str | None) -> Executor:
    """The loop for ``--workers 0`` without a scheduler, else Dask (a clear error without it)."""
    from hil.campaign.executor import LoopExecutor  # noqa: PLC0415 (the SIL, lazily)

    check_workers(workers)
    if scheduler is None and workers == 0:
        return LoopExecutor()
    try:
        from hil.campaign.dask_executor import DaskExecutor  # noqa: PLC0415 (optional extra)
    except ImportError as exc:
        raise UsageError(f"Dask is not installed ({exc}): pip install 'omr-fw[campaign]', or "
                         f"--workers 0 to run in this process", "--workers") from None
    try:
        return DaskExecutor(workers=workers, scheduler=scheduler)
    except OSError as exc:
        raise UsageError(f"cannot reach the Dask scheduler ({exc})",
                         f"--scheduler {scheduler}") from None
