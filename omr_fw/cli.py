"""The ``omr-fw`` command line: one module per sub-command.

Like cantools' CLI, each sub-command module exposes ``add_subparser(subparsers)``. The firmware's
own commands are found by listing :mod:`omr_fw.commands`, so adding one means adding a module.
Commands that live in another package (``sim`` and ``tune``, beside the emulator in
:mod:`hil.fw_commands`) are named in the :data:`COMMAND_GROUP` entry-point group of that
package's metadata (pyproject.toml) and imported the way python-can imports an interface: by
name, only when asked for, with a named error when it cannot be loaded. So the firmware package
never imports the emulator: ``omr-fw run`` loads no module of it, ``omr-fw sim`` loads only
``sim``'s, and ``omr-fw --help`` loads the small command modules to list them.

Errors the user can cause (:class:`~omr_fw.errors.OmrError`) print ``error: <what>, <where>``
and exit non-zero; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import pkgutil
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from omr_fw import __version__, commands
from omr_fw.errors import OmrError


def one_line(text: str) -> str:
    """``text`` with every character that would end or hide a terminal line escaped, as repr does.

    An error line quotes what the user typed or a file held; a control character or a line
    separator in it would split the one ``error:`` line or rewrite the terminal.
    """
    return "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in text)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with the project's error format: ``error: <what>, <command>`` and exit 2."""

    def error(self, message: str) -> NoReturn:
        """Print the usage, then one ``error:`` line naming the command, and exit 2."""
        self.print_usage(sys.stderr)
        self.exit(2, f"error: {one_line(message)}, {self.prog}\n")


#: Entry-point group of the sub-commands other packages add: name = command, value = the module
#: that exposes ``add_subparser`` (``sim = "hil.fw_commands.sim"``).
COMMAND_GROUP = "omr_fw.commands"


class CommandUnavailableError(OmrError):
    """A sub-command declared in :data:`COMMAND_GROUP` whose module cannot be imported."""


def plugin_commands() -> dict[str, importlib.metadata.EntryPoint]:
    """The sub-commands declared in :data:`COMMAND_GROUP` by the installed distributions.

    By name; where two distributions declare one name, the first found.
    """
    found: dict[str, importlib.metadata.EntryPoint] = {}
    for ep in importlib.metadata.entry_points(group=COMMAND_GROUP):
        found.setdefault(ep.name, ep)
    return found


def load_command(ep: importlib.metadata.EntryPoint) -> Any:
    """The module of one declared sub-command; :class:`CommandUnavailableError` if it is missing."""
    try:
        return ep.load()
    except ImportError as exc:
        how = "reinstall the package that declares it"
        if ep.dist is not None:
            dist = ep.dist.name
            how = f"it comes with {dist}: reinstall {dist} (pip install . in a checkout of it)"
        raise CommandUnavailableError(f"cannot load {ep.value} ({exc}); {how}",
                                      f"omr-fw {ep.name}") from exc


def _command_in(argv: Sequence[str]) -> str | None:
    """The sub-command ``argv`` names: its first word that is not an option (none take values)."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The top-level parser: the firmware's own sub-commands, then the declared ones.

    With ``argv`` naming a sub-command, only that one of the declared ones is imported; the
    others are listed by name (so a misspelt name still gets the full list of choices). With
    ``argv`` None or naming none (``omr-fw --help``), every declared one is imported to be
    listed with its help; one that cannot be is listed as unavailable.
    Raises :class:`CommandUnavailableError` when ``argv`` names a declared one that cannot load.
    """
    parser = ArgumentParser(
        prog="omr-fw",
        description="Firmware for a four-wheel mecanum robot tracking a Bézier trajectory with "
                    "an LTV state-feedback controller over CAN.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an error instead of a one-line message")
    subparsers = parser.add_subparsers(title="commands", dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if not info.name.startswith("_"):
            importlib.import_module(f"{commands.__name__}.{info.name}").add_subparser(subparsers)
    own = set(subparsers.choices)
    wanted = None if argv is None else _command_in(argv)
    for name, ep in sorted(plugin_commands().items()):
        if name in own:
            continue            # no package can put another `run` in the firmware's place
        if name == wanted:
            load_command(ep).add_subparser(subparsers)
        elif wanted is not None:
            subparsers.add_parser(name, help=f"(from {ep.value})")
        else:
            try:
                load_command(ep).add_subparser(subparsers)
            except CommandUnavailableError as exc:
                subparsers.add_parser(name, help=f"unavailable: {exc.what}")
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
        print(f"error: {one_line(str(exc))}", file=sys.stderr)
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
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser(args)
    except CommandUnavailableError as exc:
        if "--debug" in args:
            raise
        print(f"error: {one_line(str(exc))}", file=sys.stderr)
        return exc.exit_code
    return run_parser(parser, args)


if __name__ == "__main__":
    sys.exit(main())
