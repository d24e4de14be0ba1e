"""``bench/hotspots.py`` runs: a short look (10 Hz, 12 simulated seconds) prints every part.

The script is run as a user runs it, in its own interpreter. It reaches the firmware and the
SIL only through their public names and ``run_sil``'s ``instrument`` hook, so a refactor that
renames an internal cannot break it silently; a change of the public surface it uses fails
here. Nothing here judges a figure: timings are the bench's to report, never a test's.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_hotspots_runs_briefly_and_prints_every_part() -> None:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "hotspots.py"), "--rate", "10", "--top", "3",
         "--runs", "1", "--calls", "50", "--sim-s", "12"],
        cwd=ROOT, capture_output=True, text=True, check=False, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout
    for heading in ("## cProfile of the firmware tick replay", "## Sectioned firmware tick",
                    "## Per-call costs behind the hot spots", "## cProfile of run_sil",
                    "## Sectioned lockstep loop", "## What-if run_sil wall times"):
        assert heading in out, heading
    # Every stage of the tick is timed, through its parts, and the instrumented SIL phases are.
    for line in ("sense    Inbox.feed", "judge    MotorMonitor.check",
                 "decide   StateMachine.step", "act      LtvController.step",
                 "publish  OmrMotorLink.setpoint_frames", "record   BlackBox.record",
                 "fw.tick", "emu.run_until", "of which plant integration (advance_to)",
                 "SIL bookkeeping"):
        assert line in out, line
    # The what-ifs that change no maths put the same frames on the bus as the baseline.
    for case in ("python-can deepcopy -> direct can.Message copy",
                 "deque lockstep bus instead of python-can virtual"):
        row = next(r for r in out.splitlines() if case in r)
        assert "frames identical" in row, row
