"""``omr-fw doctor``: check this machine for ``omr-fw run`` and say how to fix what is wrong.

The checks live in :mod:`omr_fw.doctor`; this module turns them into a table (or one JSON object
on one line with ``--json``, for scripts and the systemd journal) and an exit code: 0 when no
check failed, 1 when one did. Warnings do not fail: the firmware runs with them, with more
jitter or less margin.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from omr_fw.commands._common import add_config_args, resolve_config_arg
from omr_fw.doctor import FAIL, CheckResult, System, Target, counts, make_target, run_checks

#: How each status is shown in the table (failures stand out).
_LABELS = {"ok": "ok", "skip": "skip", "warn": "WARN", "fail": "FAIL"}


def add_subparser(subparsers: Any) -> None:
    """Register ``doctor``."""
    parser = subparsers.add_parser(
        "doctor", help="check this machine for `omr-fw run` (CAN link, limits, tables, ...)",
        description="Check what goes wrong on a Raspberry Pi before `omr-fw run`: the CAN "
                    "interface (exists, up, bitrate, txqueuelen, restart-ms, bus state), "
                    "opening the bus, real-time limits, CPU governor and throttling, the DBC, "
                    "the baked tables and the bus load; each finding comes with its fix. "
                    "Exit 0 when no check failed, 1 when one did (warnings do not fail).")
    parser.add_argument("--bus", "-c", "--channel", dest="channel", metavar="CHANNEL",
                        help="CAN interface to check, e.g. can0; default: [bus] channel")
    add_config_args(parser)
    parser.add_argument("--tables", metavar="FILE",
                        help="baked tables (default: $OMR_FW_TABLES, else "
                             "$XDG_DATA_HOME/omr-fw/tables.omrt)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object on one line instead of the table")
    parser.set_defaults(func=_doctor)


def make_system() -> System:
    """The machine to check: the real one (tests replace this function)."""
    return System()


def _doctor(args: argparse.Namespace) -> int:
    target = make_target(resolve_config_arg(args), args.overrides, args.channel, args.tables)
    results = run_checks(make_system(), target)
    if args.json:
        print(json.dumps(_report(target, results), ensure_ascii=False, separators=(",", ":")))
    else:
        print(_table(target, results))
    return 1 if any(r.status == FAIL for r in results) else 0


def _report(target: Target, results: list[CheckResult]) -> dict[str, Any]:
    n = counts(results)
    return {"ok": n[FAIL] == 0, "channel": target.channel,
            "interface": target.interface or "socketcan",
            "config": target.config_path, "tables": str(target.tables_path),
            "counts": n, "checks": [r.as_dict() for r in results]}


def _table(target: Target, results: list[CheckResult]) -> str:
    width = max(len(r.name) for r in results)
    head = (f"omr-fw doctor: {target.channel} ({target.interface or 'socketcan'}), config "
            f"{target.config_path or 'defaults'}, tables {target.tables_path}")
    lines = [head]
    for r in results:
        lines.append(f"  {_LABELS.get(r.status, r.status):<4}  {r.name:<{width}}  {r.finding}")
        if r.fix:
            lines.append(f"        {'':<{width}}  fix: {r.fix}")
    n = counts(results)
    lines.append(f"{n['fail']} failed, {n['warn']} warnings, {n['ok']} ok, "
                 f"{n['skip']} skipped")
    return "\n".join(lines)
