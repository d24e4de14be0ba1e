"""The plant options of every ``omr-hil`` sub-command that builds an emulator, and their loading.

``--set`` takes ``plant.KEY=VALUE`` for the plant and any other ``SECTION.KEY=VALUE`` for the
robot configuration, as ``omr-fw`` does; ``--rate`` stands for ``controller.rate_hz`` and takes
the values that key takes.
"""

from __future__ import annotations

import argparse

from hil.plant_config import NAMED_PLANTS, PlantConfig, load_plant, validate_plant
from omr_fw.cli_options import flag_number
from omr_fw.config import Config, load_config


def add_plant_args(parser: argparse.ArgumentParser) -> None:
    """``--config``, ``--plant``, repeatable ``--set`` and ``--rate``."""
    parser.add_argument("--config", metavar="FILE",
                        help="robot configuration (TOML); default: the paper's robot")
    parser.add_argument("--plant", default="default", metavar="|".join(NAMED_PLANTS) + "|FILE",
                        help="named plant or plant file with a [plant] table (default: default)")
    parser.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                        dest="overrides", help="override a plant knob (plant.KEY=VALUE) or a "
                        "configuration key (repeatable)")
    parser.add_argument("--rate", type=float, metavar="HZ",
                        help="the firmware's loop rate (resolves the motor timeout); default: "
                             "controller.rate_hz of the configuration")


def load(args: argparse.Namespace) -> tuple[Config, PlantConfig, float]:
    """The configuration, the plant and the firmware's loop rate [Hz] the options give.

    A plant that does not fit the rate is a :class:`ConfigError` naming the plant (file or
    name, and whether ``--set`` changed it) and the knob, its other problems as notes.
    """
    overrides = list(args.overrides)
    cfg = load_config(args.config, overrides)
    plant = load_plant(args.plant, overrides)
    rate = cfg.controller.rate_hz
    if args.rate is not None:
        rate = flag_number(str(args.rate), "--rate", cfg, "controller", "rate_hz")
    validate_plant(plant, rate, cfg=cfg, source=_source(args))
    return cfg, plant, rate


def _source(args: argparse.Namespace) -> str:
    name = str(args.plant)
    where = f"plant {name}" if name in NAMED_PLANTS else name
    return f"{where} with --set" if any(o.startswith("plant.") for o in args.overrides) else where
