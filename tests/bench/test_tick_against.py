"""``bench/run.py --tick-against REV`` kept working: a tiny run, its errors, callgrind's window.

No speed is asserted: the figures are reported by the bench, never checked by tests.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from bench.tick_against import TOGGLE_FUNCTION, callgrind_total

ROOT = Path(__file__).resolve().parents[2]
RUN = ROOT / "bench" / "run.py"


def _git_checkout() -> bool:
    if shutil.which("git") is None:
        return False
    res = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "HEAD"],
                         capture_output=True, check=False)
    return res.returncode == 0


needs_git = pytest.mark.skipif(not _git_checkout(), reason="not a git checkout")


def _bench_worktrees() -> list[str]:
    """Worktrees of this repository that the bench checked out (in its temporary directory)."""
    listing = subprocess.run(["git", "-C", str(ROOT), "worktree", "list", "--porcelain"],
                             capture_output=True, text=True, check=True).stdout
    return [line for line in listing.splitlines()
            if line.startswith("worktree ") and "omr-tick-against-" in line]


@needs_git
def test_a_tiny_run_reports_the_ratio_and_leaves_no_worktree() -> None:
    before = _bench_worktrees()
    res = subprocess.run([sys.executable, str(RUN), "--tick-against", "HEAD", "--tick-rounds",
                          "1", "--tick-max-ticks", "150", "--no-callgrind"],
                         capture_output=True, text=True, timeout=600, check=False)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    ratio = out["tick_ratio_vs_HEAD"]
    assert math.isfinite(ratio)
    assert ratio > 0.0
    detail = out["details"]["tick_against"]["HEAD"]
    assert len(detail["p50_us_rev"]) == len(detail["p50_us_work"]) == 1
    assert detail["same_frames"] is True        # HEAD's firmware and SIL replay HEAD's frames
    assert "tick_ratio_vs_HEAD (median of 1)" in res.stdout
    assert _bench_worktrees() == before


@needs_git
def test_an_unknown_revision_is_a_one_line_error() -> None:
    res = subprocess.run([sys.executable, str(RUN), "--tick-against", "no-such-rev-0"],
                         capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines()[-1].startswith(
        "error: --tick-against no-such-rev-0: not a commit of ")


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
@pytest.mark.parametrize("calls", [0, 40])
def test_callgrind_counts_only_inside_breakpoint(tmp_path: Path, calls: int) -> None:
    """Work outside ``breakpoint()`` is not counted; each call of the hook is, alike."""
    script = ("import sys\n"
              "def work(n):\n"
              "    s = 0\n"
              "    for i in range(n):\n"
              "        s += i * i\n"
              "sys.breakpointhook = work\n"
              "work(200000)\n"                       # outside: must not count
              f"for _ in range({calls}):\n"
              "    breakpoint(5000)\n")
    counts = []
    for n in (1, 2):
        out = tmp_path / f"cg.{n}"
        subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                        "--collect-atstart=no", f"--toggle-collect={TOGGLE_FUNCTION}",
                        sys.executable, "-c", script.replace(f"range({calls})",
                                                             f"range({n * calls})")],
                       capture_output=True, timeout=300, check=True)
        counts.append(callgrind_total(out))
    if calls == 0:
        assert counts == [0, 0]
    else:
        assert counts[0] > 40 * 5000            # at least one instruction per loop step
        assert counts[1] == pytest.approx(2 * counts[0], rel=0.02)
