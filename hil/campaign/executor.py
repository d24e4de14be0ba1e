"""Where the runs execute: the plain in-process loop, and what every executor offers.

Every executor (this one, :class:`hil.campaign.dask_executor.DaskExecutor`) takes the runs'
command lines and calls ``on_row(row)`` as each run finishes, in completion order, and
``on_error(index, message)`` for a run that raised or whose worker kept dying.
The loop needs no Dask: it is ``--workers 0``, and the baseline the executor's overhead is
measured against (``bench/campaign.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from hil.campaign import worker
from hil.campaign.sampling import RunSpec
from omr_fw.errors import OmrError

#: What the executors call as each run finishes, and for a run that could not finish.
OnRow = Callable[[dict[str, Any]], None]
OnError = Callable[[int, str], None]
#: The function that runs one command line (index, argv, tables bytes) → row.
RunFn = Callable[[int, tuple[str, ...], bytes], dict[str, Any]]


class LoopExecutor:
    """Every run one after the other in this process (``--workers 0``), tables cached by hash."""

    def __init__(self, run_fn: RunFn = worker.run_one) -> None:
        self.run_fn = run_fn

    def run(self, specs: Iterable[RunSpec], on_row: OnRow, on_error: OnError) -> None:
        """Run ``specs`` in order."""
        baked: dict[str, bytes] = {}
        for spec in specs:
            try:
                key = worker.bake_key(spec.argv)
                if key not in baked:
                    baked[key] = worker.bake_bytes(spec.argv)
                on_row(self.run_fn(spec.index, spec.argv, baked[key]))
            except OmrError as exc:
                on_error(spec.index, str(exc))

    def close(self) -> None:
        """Nothing to release."""
