"""``omr-hil plant``: the effective plant as TOML, or every knob with its meaning."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from hil.commands._common import add_plant_args, load
from hil.plant_config import describe_knobs, render_plant, resolve_motor_timeout_s


def add_subparser(subparsers: Any) -> None:
    """Register ``plant``."""
    parser = subparsers.add_parser(
        "plant", help="print the effective plant as TOML, or list the knobs")
    add_plant_args(parser)
    parser.add_argument("--list", action="store_true", help="list every knob with unit, value "
                        "in the named plants and meaning")
    parser.set_defaults(func=_plant)


def _plant(args: argparse.Namespace) -> int:
    if args.list:
        sys.stdout.write(describe_knobs())
        return 0
    cfg, plant, rate = load(args)
    sys.stdout.write(render_plant(plant, resolve_motor_timeout_s(plant, rate, cfg), cfg))
    return 0
