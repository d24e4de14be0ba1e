"""The options and flag checks that command lines outside the firmware package share with it.

``omr-fw sim`` and ``omr-fw tune`` live on the emulator's side (:mod:`hil.fw_commands`, found
through the ``omr_fw.commands`` entry points) and ``omr-hil`` has commands of its own; they take
``--config``/``--set``, ``--rate``, ``--seed`` and the bus flags as the firmware's commands do,
and must read and check them by the same rules, and print a configuration's problems the same
way (``check_problems``). These names are that shared surface, kept
stable for them; the code lives with the firmware's own sub-commands
(``omr_fw/commands/_common.py``), which use it directly.
"""

from __future__ import annotations

from omr_fw.commands._common import (
    add_bus_args,
    add_config_args,
    check_problems,
    check_seconds,
    check_seed,
    config_with_design_and_rate,
    flag_number,
)

__all__ = [
    "add_bus_args",
    "add_config_args",
    "check_problems",
    "check_seconds",
    "check_seed",
    "config_with_design_and_rate",
    "flag_number",
]
