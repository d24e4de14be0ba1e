"""The ``omr-fw`` command line: one module per sub-command in :mod:`omr_fw.commands`.

Like cantools' CLI, each sub-command module exposes ``add_subparser(subparsers)`` and is found by
listing the package, so adding a command means adding a module. Errors the user can cause
(:class:`~omr_fw.errors.OmrError`) print ``error: <what>, <where>`` and exit non-zero; ``--debug``
shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence
from typing import NoReturn

from omr_fw import __version__, commands
from omr_fw.errors import OmrError


class ArgumentParser(argparse.ArgumentParser):
    """argparse with the project's error format: ``error: <what>, <command>`` and exit 2."""

    def error(self, message: str) -> NoReturn:
        """Print the usage, then one ``error:`` line naming the command, and exit 2."""
        self.print_usage(sys.stderr)
        self.exit(2, f"error: {message}, {self.prog}\n")


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every sub-command found in :mod:`omr_fw.commands`."""
    parser = ArgumentParser(
        prog="omr-fw",
        description="Firmware for a four-wheel mecanum robot tracking a Bézier trajectory with "
                    "an LTV state-feedback controller over CAN.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an error instead of a one-line message")
    subparsers = parser.add_subparsers(title="commands", dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.add_subparser(subparsers)
    return parser


def run_parser(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> int:
    """Parse ``argv`` and run the chosen sub-command with the project's error handling.

    Shared by ``omr-fw`` and ``omr-hil``: an :class:`OmrError` prints its notes (the other
    problems of a refused configuration), then ``error: <what>, <where>``, and returns its exit
    code (``--debug`` re-raises it), Ctrl-C returns 130, a closed stdout
    is not an error.
    """
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        print(f"error: no command given, {parser.prog}", file=sys.stderr)
        return 2
    try:
        result: int = args.func(args)
    except OmrError as exc:
        if args.debug:
            raise
        for note in getattr(exc, "__notes__", ()):
            print(note, file=sys.stderr)
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # stdout closed early (`omr-fw ... | head`): not an error of ours.
        sys.stderr.close()
        return 0
    return result


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``omr-fw``; returns the process exit code."""
    return run_parser(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
