"""The layering rules of docs/architecture.md, checked on what Python actually imports.

A Raspberry Pi loads baked tables and needs none of the offline maths, the emulator or the
plotting library: importing the on-target path must not pull them in, whatever a later change
adds to a module's imports.
"""

from __future__ import annotations

import subprocess
import sys

ON_TARGET = ("omr_fw.cli", "omr_fw.commands.run", "omr_fw.commands.safe_stop",
             "omr_fw.commands.host", "omr_fw.runtime.firmware", "omr_fw.tables",
             "omr_fw.controller", "omr_fw.busio", "omr_fw.doctor")
FORBIDDEN = ("omr_fw.trajectory", "omr_fw.gains", "omr_fw.bake", "hil", "matplotlib")


def test_the_on_target_path_loads_no_offline_maths_no_emulator_no_plots() -> None:
    code = ("import importlib, sys\n"
            f"for m in {ON_TARGET!r}: importlib.import_module(m)\n"
            f"print(sorted(m for m in sys.modules if m.split('.')[0] == 'hil' or "
            f"any(m == f or m.startswith(f + '.') for f in {FORBIDDEN!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]", f"the on-target path imports {out}"
