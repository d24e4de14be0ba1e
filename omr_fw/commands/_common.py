"""Options shared by several sub-commands, named as python-can's CLI names them."""

from __future__ import annotations

import argparse
import math

from omr_fw.config import Config, load_config, replace
from omr_fw.errors import UsageError


def add_config_args(parser: argparse.ArgumentParser) -> None:
    """``--config FILE`` and repeatable ``--set SECTION.KEY=VALUE``."""
    parser.add_argument("--config", metavar="FILE",
                        help="robot and mission configuration (TOML); default: the paper")
    parser.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                        dest="overrides",
                        help="override one configuration key (repeatable), e.g. "
                             "--set controller.zeta=0.5")


def config_from_args(args: argparse.Namespace) -> Config:
    """The effective configuration of ``--config`` and ``--set``."""
    return load_config(args.config, list(args.overrides))


def add_bus_args(parser: argparse.ArgumentParser) -> None:
    """``-i/--interface``, ``-c/--channel/--bus``, ``-b/--bitrate`` as in python-can's CLI."""
    parser.add_argument("-i", "--interface", metavar="INTERFACE",
                        help="python-can interface (socketcan, slcan, virtual, ...); default: "
                             "[bus] interface, else python-can's config, else socketcan")
    parser.add_argument("-c", "--channel", "--bus", dest="channel", metavar="CHANNEL",
                        help="channel, e.g. vcan0, can0, /dev/ttyACM0; default: [bus] channel")
    parser.add_argument("-b", "--bitrate", type=int, metavar="BITRATE",
                        help="bitrate in bit/s; default: [bus] bitrate")


def config_with_design_and_rate(args: argparse.Namespace) -> Config:
    """``--config``, then ``--design``, then ``--set``, then ``--rate`` (for sim and tune)."""
    cfg = load_config(args.config, list(args.overrides), design=args.design)
    if args.rate is not None:
        if not (math.isfinite(args.rate) and args.rate > 0):
            raise UsageError(f"must be a positive number of Hz, got {args.rate}", "--rate")
        cfg = replace(cfg, "controller", rate_hz=float(args.rate))
    return cfg
