"""The firmware tick of another commit beside the working tree's, in one run, interleaved.

``python bench/run.py --tick-against REV``. These machines change speed by a factor of two within
minutes, so two trees timed minutes apart cannot be compared. Here the two are timed in turns, as
subprocesses of one run: each round times REV and the working tree once each (the order swapped
from round to round, so that a drift in the machine's speed favours neither), and gives one
ratio, the working tree's running-tick p50 over REV's. The figure is the median ratio over the
rounds (``tick_ratio_vs_<REV>``; above 1: the working tree is slower).

Both trees run the same benchmark code: this tree's ``bench/tick.py`` as a script, started with
``python -P`` (the script's directory is not put on ``sys.path``) and ``PYTHONPATH`` naming the
tree measured, so that the firmware, the SIL and the capture are that tree's, and the replay loop
and its timer are the same for both. Each tree replays its own SIL capture (made once per run);
the report says whether the two captures hold the same frames. REV is checked out with ``git
worktree add --detach`` into a temporary directory and removed afterwards.

Where valgrind is installed, callgrind counts the instructions of the same window of running
ticks in both trees (:data:`COUNT_WINDOW`; ``--toggle-collect=builtin_breakpoint``, see
:func:`bench.tick.replay`; ``PYTHONHASHSEED=0``): a figure the machine's speed does not move
(``tick_ir_ratio_vs_<REV>``).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from bench.common import REPO_ROOT

#: The tick benchmark both trees run (this tree's, whatever REV's says).
WORKER = Path(__file__).resolve().parent / "tick.py"
#: Ticks counted by callgrind: [first, end), all running in the paper run at 100 Hz.
COUNT_WINDOW = (200, 1200)
#: The C function around each counted tick (``breakpoint()``; nothing else calls it).
TOGGLE_FUNCTION = "builtin_breakpoint"


class TickAgainstError(Exception):
    """The comparison cannot be made: an unknown revision, a failing worker, git missing."""


def _git(*args: str) -> str:
    try:
        res = subprocess.run(["git", "-C", str(REPO_ROOT), *args], capture_output=True,
                             text=True, timeout=120, check=False)
    except (OSError, subprocess.SubprocessError) as exc:
        raise TickAgainstError(f"git {' '.join(args)} failed: {exc}") from None
    if res.returncode != 0:
        raise TickAgainstError(f"git {' '.join(args)}: {res.stderr.strip() or res.returncode}")
    return res.stdout.strip()


def resolve(rev: str) -> str:
    """The full commit hash ``rev`` names in this repository."""
    try:
        return _git("rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}")
    except TickAgainstError:
        raise TickAgainstError(f"--tick-against {rev}: not a commit of {REPO_ROOT}") from None


@contextlib.contextmanager
def checkout(commit: str, parent: Path) -> Iterator[Path]:
    """``commit`` checked out (detached) in a worktree under ``parent``, removed afterwards."""
    tree = parent / f"tree-{commit[:12]}"
    _git("worktree", "add", "--detach", "--quiet", str(tree), commit)
    try:
        yield tree
    finally:
        with contextlib.suppress(TickAgainstError):
            _git("worktree", "remove", "--force", str(tree))


def _env(tree: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree)
    env["PYTHONHASHSEED"] = "0"
    return env


def _worker(tree: Path, capture: Path, args: list[str],
            prefix: list[str] | None = None) -> dict[str, Any]:
    """Run the worker on ``tree``; its JSON line, checked to come from that tree's firmware."""
    cmd = [*(prefix or []), sys.executable, "-P", str(WORKER), "--capture", str(capture), *args]
    res = subprocess.run(cmd, cwd=tree, env=_env(tree), capture_output=True, text=True,
                         check=False)
    if res.returncode != 0:
        tail = "\n".join(res.stderr.strip().splitlines()[-8:])
        raise TickAgainstError(f"the tick worker failed on {tree} (exit {res.returncode}):\n"
                               f"{tail}")
    out: dict[str, Any] = json.loads(res.stdout.strip().splitlines()[-1])
    if Path(out["omr_fw"]) != (tree / "omr_fw").resolve():
        raise TickAgainstError(f"the worker for {tree} imported the firmware from "
                               f"{out['omr_fw']}")
    return out


def callgrind_total(path: Path) -> int:
    """The instruction total of a callgrind output file (its ``totals:`` or ``summary:`` line)."""
    for line in path.read_text().splitlines():
        if line.startswith(("totals:", "summary:")):
            return int(line.split()[1])
    raise TickAgainstError(f"{path}: no totals line")


def count_per_tick(tree: Path, capture: Path, out_dir: Path) -> dict[str, Any]:
    """Instructions per tick over :data:`COUNT_WINDOW` of ``tree``, counted by callgrind."""
    first, end = COUNT_WINDOW
    out_file = out_dir / f"callgrind.{tree.name}.out"
    prefix = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out_file}",
              "--collect-atstart=no", f"--toggle-collect={TOGGLE_FUNCTION}"]
    res = _worker(tree, capture, ["--count", str(first), str(end)], prefix)
    total = callgrind_total(out_file)
    if total == 0:
        raise TickAgainstError(f"callgrind counted nothing in {TOGGLE_FUNCTION} (a Python "
                               "without its symbols?)")
    return {"ir_per_tick": total / res["counted_ticks"], "ticks": res["counted_ticks"],
            "running": res["counted_running"]}


def compare(rev: str, rounds: int, *, max_ticks: int | None = None, callgrind: bool = True,
            progress: Callable[[str], None] = lambda _s: None) -> dict[str, Any]:
    """Time REV's tick and the working tree's in ``rounds`` interleaved pairs (see the module)."""
    commit = resolve(rev)
    extra = [] if max_ticks is None else ["--max-ticks", str(max_ticks)]
    with tempfile.TemporaryDirectory(prefix="omr-tick-against-") as tmp_name:
        tmp = Path(tmp_name)
        with checkout(commit, tmp) as rev_tree:
            trees = {"rev": rev_tree, "work": REPO_ROOT}
            caps = {k: tmp / f"{k}.capture.pickle" for k in trees}
            p50: dict[str, list[float]] = {"rev": [], "work": []}
            sha: dict[str, str] = {}
            for i in range(rounds):
                order = ("rev", "work") if i % 2 == 0 else ("work", "rev")
                for k in order:
                    progress(f"tick {k} ({rev if k == 'rev' else 'working tree'}), round "
                             f"{i + 1} of {rounds}")
                    out = _worker(trees[k], caps[k], extra)
                    p50[k].append(out["running"]["p50"])
                    sha[k] = out["frames_sha256"]
            ratios = [w / r for w, r in zip(p50["work"], p50["rev"], strict=True)]
            res: dict[str, Any] = {
                "rev": rev, "commit": commit, "rounds": rounds, "max_ticks": max_ticks,
                "p50_us_rev": p50["rev"], "p50_us_work": p50["work"], "ratios": ratios,
                "ratio_median": statistics.median(ratios),
                "same_frames": sha["rev"] == sha["work"],
                "callgrind": None,
            }
            if callgrind and shutil.which("valgrind"):
                counts = {}
                for k in ("rev", "work"):
                    progress(f"callgrind {k}, ticks {COUNT_WINDOW[0]}..{COUNT_WINDOW[1] - 1}")
                    counts[k] = count_per_tick(trees[k], caps[k], tmp)
                res["callgrind"] = {
                    "window": list(COUNT_WINDOW),
                    "ir_per_tick_rev": counts["rev"]["ir_per_tick"],
                    "ir_per_tick_work": counts["work"]["ir_per_tick"],
                    "ratio": counts["work"]["ir_per_tick"] / counts["rev"]["ir_per_tick"],
                    "running_rev": counts["rev"]["running"],
                    "running_work": counts["work"]["running"],
                }
            elif callgrind:
                res["callgrind"] = "valgrind not installed"
    return res
