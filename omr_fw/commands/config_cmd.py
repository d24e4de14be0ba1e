"""``omr-fw config show|check``: print the effective configuration or validate a file."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from omr_fw.commands._common import add_config_args, at_source, check_problems, config_from_args
from omr_fw.config import load_config, render
from omr_fw.config_check import problems
from omr_fw.protocol.dbc import load_dbc_for, source_cycles


def add_subparser(subparsers: Any) -> None:
    """Register ``config`` and its two actions."""
    parser = subparsers.add_parser("config", help="show or check a configuration")
    actions = parser.add_subparsers(title="actions", dest="action", metavar="ACTION",
                                    required=True)
    show = actions.add_parser("show", help="print the effective configuration as TOML")
    add_config_args(show)
    show.set_defaults(func=_show)
    check = actions.add_parser("check", help="validate a configuration file")
    check.add_argument("file", metavar="FILE", help="configuration file (TOML)")
    check.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                       dest="overrides", help="override one key before checking (repeatable)")
    check.set_defaults(func=_check)


def _show(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    db = load_dbc_for(cfg.bus)
    _raise_problems(cfg, db, args.config or "defaults")
    sys.stdout.write(render(cfg, source_cycles(db)))
    return 0


def _check(args: argparse.Namespace) -> int:
    cfg = load_config(args.file, list(args.overrides))
    _raise_problems(cfg, load_dbc_for(cfg.bus), args.file)
    print(f"{args.file}: ok")
    return 0


def _raise_problems(cfg: Any, db: Any, source: str) -> None:
    check_problems(problems(cfg, db, trajectory=True), at_source(source))
