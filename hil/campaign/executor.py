"""Where the runs execute: the plain in-process loop, what every executor offers, which to use.

Every executor (this one, :class:`hil.campaign.dask_executor.DaskExecutor`) takes the runs'
command lines and calls ``on_row(row)`` as each run finishes, in completion order, and
``on_error(index, message)`` for a run that raised or whose worker kept dying: a run's own
error (an :class:`~omr_fw.errors.OmrError`, a refused design) gives the same message on every
executor, so a result does not depend on where it ran. The loop needs no Dask: it is
``--workers 0``, and the baseline the executor's overhead is measured against
(``bench/campaign.py``). ``omr-fw campaign`` and ``omr-fw tune`` pick theirs from the same
flags (:mod:`hil.campaign.flags`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any, Protocol

from hil.campaign import worker
from hil.campaign.sampling import RunSpec
from omr_fw.errors import OmrError

#: What the executors call as each run finishes, and for a run that could not finish.
OnRow = Callable[[dict[str, Any]], None]
OnError = Callable[[int, str], None]
#: The function that runs one command line (index, argv, tables bytes) → row.
RunFn = Callable[[int, tuple[str, ...], bytes], dict[str, Any]]


class Executor(Protocol):
    """Runs command lines, reporting each run's row or error (module docstring)."""

    def run(self, specs: Iterable[RunSpec], on_row: OnRow, on_error: OnError) -> None:
        """Run every spec."""

    def close(self) -> None:
        """Release the workers."""


class LoopExecutor:
    """Every run one after the other in this process (``--workers 0``).

    The tables of each configuration are baked once for the executor's life, as on Dask.
    """

    def __init__(self, run_fn: RunFn = worker.run_one) -> None:
        self.run_fn = run_fn
        self._baked: dict[str, bytes] = {}
        self._keys: dict[tuple[str, ...], str] = {}

    def run(self, specs: Iterable[RunSpec], on_row: OnRow, on_error: OnError) -> None:
        """Run ``specs`` in order."""
        baked = self._baked
        for spec in specs:
            try:
                key = worker.bake_key(spec.argv, self._keys)
                if key not in baked:
                    baked[key] = worker.bake_bytes(spec.argv)
                on_row(self.run_fn(spec.index, spec.argv, baked[key]))
            except OmrError as exc:
                on_error(spec.index, str(exc))

    def close(self) -> None:
        """Nothing to release."""
