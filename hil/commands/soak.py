"""``omr-hil soak``: hours of simulated time in lockstep, random faults (:mod:`hil.soak`)."""

from __future__ import annotations

from typing import Any

from hil.soak import add_arguments, run_from_args


def add_subparser(subparsers: Any) -> None:
    """Register ``soak``: the options and the run of ``python -m hil.soak``."""
    parser = subparsers.add_parser(
        "soak", help="soak the firmware: hours of simulated time, random faults, in lockstep",
        description="Run the firmware against the emulator in lockstep for hours of simulated "
                    "time, the mission repeated and random faults switched on and off; check "
                    "that the robot stops whenever a fault needs it, that every frame is "
                    "accounted for and that memory does not grow. Prints the figures and one "
                    "JSON line; exits 1 when a check failed.")
    add_arguments(parser)
    parser.set_defaults(func=run_from_args)
