"""The ``omr-hil`` command line: run the emulator alone in real time, or show its plant.

    omr-hil emulate [-i INTERFACE] --bus CHANNEL [-b BITRATE] [--config FILE]
                    [--plant ideal|default|FILE] [--set plant.KEY=VALUE ...] [--seed N]
                    [--truth-log FILE.csv] [--duration S]
    omr-hil slcan [--link PATH] [--frame-log FILE.log] [--dialect canable|lawicel]
                  [the options of emulate but the bus ones]
    omr-hil plant [--plant ...] [--set ...] [--list]
    omr-hil soak [--hours H | --minutes M] [--rate HZ] [--seed N] [--json]

One module per sub-command in :mod:`hil.commands`, as :mod:`omr_fw.commands` has for
``omr-fw``; this module only builds the parser and dispatches. ``slcan`` puts the emulated robot
behind an emulated USB serial CAN adapter (:mod:`hil.slcan`) on a pseudo-terminal and prints the
terminal's path as the first line of stdout, so that ``omr-fw run -i slcan -c /dev/pts/N``
drives it as it would a CANable on ``/dev/ttyACM0``.

Errors the user can cause print ``error: <what>, <where>`` and exit non-zero (``--debug`` shows
the traceback instead). ``--set`` takes ``plant.KEY=VALUE`` for the plant and any other
``SECTION.KEY=VALUE`` for the robot configuration, as ``omr-fw`` does.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from hil.commands import emulate, plant, slcan, soak
from omr_fw import __version__
from omr_fw.cli import ArgumentParser, run_parser

#: The sub-commands in the order ``omr-hil --help`` lists them.
COMMANDS = (emulate, slcan, soak, plant)


def build_parser() -> argparse.ArgumentParser:
    """The ``omr-hil`` parser."""
    parser = ArgumentParser(
        prog="omr-hil", description="Emulator of the omr-fw robot's motor controllers, body and "
        "pose source on a CAN bus.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an error instead of a one-line message")
    sub = parser.add_subparsers(title="commands", dest="command", metavar="COMMAND")
    for command in COMMANDS:
        command.add_subparser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``omr-hil``; returns the process exit code (errors as ``omr-fw`` reports them)."""
    return run_parser(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
