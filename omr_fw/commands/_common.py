"""Options shared by several sub-commands, named as python-can's CLI names them."""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from omr_fw.config import Config, load_config, replace
from omr_fw.errors import UsageError

if TYPE_CHECKING:
    from omr_fw.config_check import Problem

#: Environment variable naming the configuration file when ``--config`` is not given.
CONFIG_ENV = "OMR_FW_CONFIG"
#: The deployed robot's configuration (written by ``deploy/install.sh``); used when neither
#: ``--config`` nor ``$OMR_FW_CONFIG`` names a file and it exists.
SYSTEM_CONFIG = Path("/etc/omr-fw/robot.toml")


def add_config_args(parser: argparse.ArgumentParser) -> None:
    """``--config FILE`` and repeatable ``--set SECTION.KEY=VALUE``."""
    parser.add_argument("--config", metavar="FILE",
                        help=f"robot and mission configuration (TOML); default: ${CONFIG_ENV}, "
                             f"else {SYSTEM_CONFIG} when it exists, else the paper's defaults")
    parser.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                        dest="overrides",
                        help="override one configuration key (repeatable), e.g. "
                             "--set controller.zeta=0.5")


def find_config(explicit: str | None) -> tuple[str | None, str]:
    """Which configuration file a command uses, and why: one rule for every sub-command.

    ``--config FILE``, else ``$OMR_FW_CONFIG``, else ``/etc/omr-fw/robot.toml`` when it exists,
    else None (the paper's defaults). A workstation's ``robot.toml`` is never picked up by
    itself: on the robot the deployed file wins unless a flag or the variable names another.
    Returns (path or None, where it came from).
    """
    if explicit is not None:
        return explicit, "--config"
    env = os.environ.get(CONFIG_ENV, "")
    if env:
        return env, f"${CONFIG_ENV}"
    if SYSTEM_CONFIG.is_file():
        return str(SYSTEM_CONFIG), "the system configuration"
    return None, "no --config, no $OMR_FW_CONFIG, no " + str(SYSTEM_CONFIG)


def resolve_config_arg(args: argparse.Namespace) -> str | None:
    """Apply :func:`find_config` to ``args.config`` once; ``args.config_source`` says why."""
    if not hasattr(args, "config_source"):
        args.config, args.config_source = find_config(args.config)
    return str(args.config) if args.config is not None else None


def describe_config(args: argparse.Namespace) -> str:
    """One line for start-up reports: the file in use and the rule that chose it."""
    resolve_config_arg(args)
    name = args.config if args.config is not None else "the paper's defaults"
    return f"{name} ({args.config_source})"


def config_from_args(args: argparse.Namespace) -> Config:
    """The effective configuration of ``--config`` (see :func:`find_config`) and ``--set``."""
    return load_config(resolve_config_arg(args), list(args.overrides))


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
    cfg = load_config(resolve_config_arg(args), list(args.overrides), design=args.design)
    if args.rate is not None:
        rate = flag_number(str(args.rate), "--rate", cfg, "controller", "rate_hz")
        cfg = replace(cfg, "controller", rate_hz=rate)
    return cfg


def flag_number(text: str, flag: str, cfg: Config, section: str, key: str) -> float:
    """Parse a flag's number and check it against the schema's bounds for ``section.key``.

    A flag that stands for a configuration key (``--rate`` for ``controller.rate_hz``) takes
    exactly the values the key takes, its safety bound included (lifted by ``[unsafe] allow``).
    """
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f"expected a number, got {text!r}", flag) from None
    field = next(f for f in dataclasses.fields(getattr(cfg, section)) if f.name == key)
    meta = field.metadata
    dotted = f"{section}.{key}"
    gt, ge = meta.get("gt"), meta.get("ge")
    le = meta.get("le")
    if meta.get("safe_le") is not None and dotted not in cfg.unsafe.allow:
        le = meta["safe_le"] if le is None else min(le, meta["safe_le"])
    limits = " and ".join(p for p in (f"greater than {gt:g}" if gt is not None else "",
                                      f"at least {ge:g}" if ge is not None else "",
                                      f"at most {le:g}" if le is not None else "") if p)
    if not math.isfinite(value) or (gt is not None and not value > gt) or (
            ge is not None and not value >= ge) or (le is not None and not value <= le):
        raise UsageError(f"expected a finite number{' ' + limits if limits else ''} "
                         f"({dotted}), got {text!r}", flag)
    return value


#: Largest noise seed: numpy's generators take any integer from 0, the seed is kept to 64 bits.
MAX_SEED = 2**64 - 1


def check_seed(seed: int, flag: str = "--seed") -> int:
    """A noise seed from 0 to :data:`MAX_SEED`; :class:`UsageError` naming ``flag`` otherwise."""
    if not 0 <= seed <= MAX_SEED:
        raise UsageError(f"must be an integer from 0 to 2**64 - 1, got {seed}", flag)
    return seed


def check_seconds(value: float | None, flag: str, *, low_s: float = 0.0, high_s: float,
                  zero_ok: bool = False) -> float | None:
    """A time flag: finite, above ``low_s`` (or equal to it with ``zero_ok``), at most ``high_s``.

    None (the flag not given) passes. Infinite or NaN seconds, or a time no clock or counter of
    ours can hold, is a :class:`UsageError` naming the flag.
    """
    if value is None:
        return None
    above = value >= low_s if zero_ok else value > low_s
    if not (math.isfinite(value) and above and value <= high_s):
        low = f"at least {low_s:g}" if zero_ok else f"more than {low_s:g}"
        raise UsageError(f"must be a number of seconds, {low} and at most {high_s:g}, got "
                         f"{value}", flag)
    return value


def check_problems(found: Sequence[Problem], where: Callable[[str], str]) -> None:
    """Refuse on the first error of ``found``, the others as its notes; print the warnings.

    The one format of every command's problems (:func:`omr_fw.config_check.refuse`).
    """
    from omr_fw.config_check import refuse  # the DBC's checks: not for `omr-fw --help`

    for line in refuse(found, where):
        print(line, file=sys.stderr)


def at_source(source: str) -> Callable[[str], str]:
    """The place of a config key in messages: ``SOURCE: key``."""
    return lambda key: f"{source}: {key}"
