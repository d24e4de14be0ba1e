"""``omr-fw bake-tables``: compute the reference and the gains, write the tables file.

``--design paper|improved`` selects the controller design (``controller.design``) after the
config file and before ``--set``, as ``omr-fw sim --design`` does.

The offline maths (:mod:`omr_fw.bake`) is imported when the command runs, not when the CLI
lists its commands: ``omr-fw run`` on the robot builds the same parser and must not load it.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from omr_fw.commands._common import (
    add_config_args,
    check_problems,
    flag_number,
    resolve_config_arg,
)
from omr_fw.config import DESIGNS, load_config, replace
from omr_fw.config_check import problems
from omr_fw.protocol.dbc import load_dbc_for
from omr_fw.tables import TABLES_ENV, default_tables_path, write_tables

#: Flag -> (dest, section, key): shortcuts for the keys one tunes most.
FLAGS: dict[str, tuple[str, str, str]] = {
    "--rate": ("rate", "controller", "rate_hz"),
    "--zeta": ("zeta", "controller", "zeta"),
    "--g": ("g", "controller", "g"),
    "--vmax": ("vmax", "trajectory", "speed_limit_m_s"),
}


def add_subparser(subparsers: Any) -> None:
    """Register ``bake-tables``."""
    parser = subparsers.add_parser(
        "bake-tables", help="compute the reference and gains, write the tables file",
        description="Compute the reference trajectory, the desired velocities and the LTV "
                    "gains once, offline, and write them as float32 tables with a header and "
                    f"a CRC. Default output: ${TABLES_ENV}, else "
                    "$XDG_DATA_HOME/omr-fw/tables.omrt (~/.local/share when unset).")
    add_config_args(parser)
    parser.add_argument("--design", choices=DESIGNS,
                        help="controller design (controller.design; applied after --config, "
                             "before --set): paper reproduces the paper, improved adds a speed "
                             "profile from rest, lag and pose-delay compensation and gains "
                             "that correct at any speed")
    parser.add_argument("--rate", metavar="HZ", help="loop rate (controller.rate_hz)")
    parser.add_argument("--zeta", metavar="Z", help="damping ratio ζ (controller.zeta)")
    parser.add_argument("--g", metavar="G", help="gain scale g [1/m²] (controller.g)")
    parser.add_argument("--vmax", metavar="V",
                        help="speed limit [m/s] (trajectory.speed_limit_m_s)")
    parser.add_argument("-o", "--output", metavar="FILE",
                        help=f"tables file to write; default: {default_tables_path()}")
    parser.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from omr_fw.bake import bake_report

    cfg = load_config(resolve_config_arg(args), list(args.overrides), design=args.design)
    source = (args.config or "defaults") + (" with --set" if args.overrides else "")
    flagged: dict[str, str] = {"controller.design": "--design"} if args.design else {}
    for flag, (dest, section, key) in FLAGS.items():
        text = getattr(args, dest)
        if text is None:
            continue
        cfg = replace(cfg, section, **{key: flag_number(text, flag, cfg, section, key)})
        flagged[f"{section}.{key}"] = flag

    def key_where(key: str) -> str:
        return flagged.get(key) or f"{source}: {key}"

    check_problems(problems(cfg, load_dbc_for(cfg.bus)), key_where)
    out = Path(args.output) if args.output else default_tables_path()
    report = bake_report(cfg, key_where)
    write_tables(out, report.tables)
    print(f"wrote {out}")
    print(report.text())
    return 0
