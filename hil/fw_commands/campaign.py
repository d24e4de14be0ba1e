"""``omr-fw campaign CAMPAIGN.toml``: many SIL runs over a spread of plants and faults.

Each run is one ``omr-fw sim`` command line drawn from the campaign file and its index
(:mod:`hil.campaign`); the runs execute on Dask ``distributed`` (the ``campaign`` extra): a local
cluster of ``--workers`` processes bound to 127.0.0.1, or the cluster at ``--scheduler``
(its workers with this project installed), or in this process with ``--workers 0``. Every
finished run is appended to the results table at once, so a stopped campaign started again
runs only what is missing; where pyarrow is installed a Parquet snapshot of the table is kept
beside it (:mod:`hil.campaign.parquet`). The report: failure rate with its Wilson interval,
quantiles of the errors, the worst runs with their replay commands (``--json``: one line), and
with ``--plot DIR`` the figures of :mod:`hil.campaign.plots`.

Exit 0 when every run has its row (failed missions are results, not errors); 1 with an
``error:`` line when runs raised or their workers kept dying (they are not in the table: running
the campaign again retries them).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from hil.campaign.flags import add_executor_args, make_executor, resolve_workers
from omr_fw.errors import ConfigError, OmrError, UsageError


def add_subparser(subparsers: Any) -> None:
    """Register ``campaign``."""
    parser = subparsers.add_parser(
        "campaign", help="run a robustness campaign: many SIL runs, on Dask or in-process",
        description="Draw every run of a campaign file (plant knobs, designs, rates, faults), "
                    "run them as omr-fw sim runs on a Dask cluster and report the failure "
                    "rate and the worst runs with the commands that replay them.")
    parser.add_argument("campaign", metavar="CAMPAIGN.toml", help="the campaign file")
    add_executor_args(parser, "run")
    parser.add_argument("--results", metavar="FILE",
                        help="the results table (CSV; default: CAMPAIGN.results.csv beside "
                             "the campaign file); an existing one is resumed. With pyarrow "
                             "installed (the parquet extra) also a Parquet snapshot of it "
                             "beside it (FILE with .parquet), rewritten at checkpoints")
    parser.add_argument("--plot", metavar="DIR",
                        help="write PNG plots of the results (error histograms, each error "
                             "against each drawn knob) into DIR (the plot extra)")
    parser.add_argument("--json", action="store_true",
                        help="print the summary as one JSON object on one line of stdout")
    parser.set_defaults(func=_campaign)


def _campaign(args: argparse.Namespace) -> int:
    from hil.campaign import parquet
    from hil.campaign.report import format_summary, summarise
    from hil.campaign.results import ResultsTable
    from hil.campaign.sampling import run_spec
    from hil.campaign.spec import load_campaign

    args.workers = resolve_workers(args.workers, args.scheduler, "run")
    if args.plot:
        try:
            import matplotlib as mpl  # noqa: F401
        except ImportError:
            raise UsageError("plots need matplotlib: pip install 'omr-fw[plot]'", "--plot") \
                from None
    camp = load_campaign(args.campaign)
    path = args.results or str(Path(args.campaign).with_suffix(".results.csv"))
    table = ResultsTable(path, camp.sha256)
    snapshots = parquet.Snapshots(parquet.parquet_path(path)) if parquet.available() else None
    done = table.done()
    specs = [run_spec(camp, i) for i in range(camp.runs) if i not in done]
    by_index = {s.index: s for s in specs}
    _check_runs(specs, camp.path)
    errors: list[tuple[int, str]] = []
    progress = _Progress(camp.runs, len(done),
                         sum(r["failed"] == "true" for r in table.rows.values()))

    def on_row(row: dict[str, Any]) -> None:
        spec = by_index[int(row["index"])]
        full = {**spec.params, **row, "command": spec.command()}
        table.append(full)
        progress.add(bool(row["failed"]))
        if snapshots is not None and snapshots.due():   # sort only for a snapshot written
            snapshots.write(table.columns, table.ordered())

    def on_error(index: int, message: str) -> None:
        errors.append((index, message))
        progress.add(failed=False, lost=True)

    if specs:
        executor = make_executor(args.workers, args.scheduler)
        try:
            executor.run(specs, on_row, on_error)
        finally:
            executor.close()
            progress.end()
            if snapshots is not None:
                snapshots.write(table.columns, table.ordered())
    rows = table.ordered()
    if snapshots is not None and not specs:
        snapshots.write(table.columns, rows)
    summary = summarise(rows, camp.runs)
    summary["results"] = path
    summary["parquet"] = None if snapshots is None else str(snapshots.path)
    if args.plot:
        from hil.campaign.plots import write_plots

        written = write_plots(rows, camp, args.plot)
        summary["plots"] = [str(p) for p in written]
        print(f"wrote {len(written)} plots to {args.plot}", file=sys.stderr)
    print(json.dumps(summary, sort_keys=True) if args.json else format_summary(summary))
    if errors:
        index, message = sorted(errors)[0]
        sys.stdout.flush()
        print(f"error: {len(errors)} runs did not finish (not in the table; run the campaign "
              f"again to retry them), first run {index}: {message}, {camp.path}",
              file=sys.stderr)
        return 1
    return 0


def _check_runs(specs: list[Any], where: str) -> None:
    """Every run's command line builds (config, plant, injections) before any run starts."""
    from hil.campaign.worker import build
    from hil.faults import parse_injection

    for spec in specs:
        try:
            parsed, _, _ = build(spec.argv)
            for text in parsed.inject:
                parse_injection(text)
        except OmrError as exc:
            raise ConfigError(f"run {spec.index} ({exc.where}): {exc.what}", where) from None


class _Progress:
    """``runs done/total, failures, time left`` on stderr (a rewritten line on a terminal).

    Time left is the mean wall time of the runs finished in this process times the runs left.
    """

    def __init__(self, total: int, done: int, failures: int, *, stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.total = total
        self.done = done
        self.failures = failures
        self.lost = 0
        self.started = done
        self.clock = clock
        self.t0 = clock()
        self.stream = sys.stderr if stream is None else stream
        self.tty = self.stream.isatty()
        self.step = max(1, total // 20)

    def add(self, failed: bool, *, lost: bool = False) -> None:
        """One run finished (or was lost)."""
        if lost:
            self.lost += 1
        else:
            self.done += 1
            self.failures += failed
        finished = self.done + self.lost - self.started
        left = self.total - self.done - self.lost
        eta_s = (self.clock() - self.t0) / finished * left
        line = (f"campaign: {self.done}/{self.total} runs, {self.failures} failed"
                f"{f', {self.lost} lost' if self.lost else ''}, {eta_s:.0f} s left")
        if self.tty:
            self.stream.write("\r" + line + "\x1b[K")       # erase what a longer line left
        elif finished % self.step == 0 or left == 0:
            self.stream.write(line + "\n")
        self.stream.flush()

    def end(self) -> None:
        """End the rewritten line."""
        if self.tty:
            self.stream.write("\n")
