"""Print the pytest leg's split and the VM's figures for the end of ``.ci/run``.

usage: vm_figures.py FIGURES.json PYTEST_SECONDS

FIGURES.json is what tests/system/test_socketcan_vm.py wrote (empty when the VM leg did not run: it
was skipped, or vcan0 exists here). Line 1 is the pytest legs (host tests, VM leg); line 2 is the
VM's speed and headroom.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def say(line: str) -> None:
    """One line of .ci/run's output (a script, not the firmware's CLI: no logging setup)."""
    sys.stdout.write(line + "\n")


def main(figures_path: str, pytest_s: str) -> int:
    total = int(pytest_s)
    text = Path(figures_path).read_text(encoding="utf-8").strip() \
        if Path(figures_path).exists() else ""
    if not text:
        say(f"host pytest {total} s (no VM leg ran)")
        say("ci: VM: did not run (skipped, or vcan0 exists here: see pytest's output)")
        return 0
    f = json.loads(text)
    vm_s = round(f["total_s"])
    say(f"host pytest {total - vm_s} s, VM leg {vm_s} s")
    say(f"ci: VM: {f['summary']}")
    host = "/".join(f"{x:.4f}" for x in f["host_speed_s"] or ()) or "?"
    vm = " and ".join("/".join(f"{x:.4f}" for x in pair) for pair in f["vm_speed_s"]) or "?"
    say(f"ci: VM speed probe [s, python/syscalls]: host {host}, VM {vm}")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
