"""``omr-hil slcan``: the emulated robot behind an emulated USB serial CAN adapter on a pty.

The first line of stdout is the terminal's path, so that ``omr-fw run -i slcan -c /dev/pts/N``
drives the emulated robot as it would a CANable on ``/dev/ttyACM0`` (:mod:`hil.slcan`).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import can

from hil.commands import _realtime
from hil.commands._common import load
from hil.slcan import DIALECTS, SlcanPtyBus
from omr_fw.config import Config
from omr_fw.errors import BusError, UsageError


def add_subparser(subparsers: Any) -> None:
    """Register ``slcan``."""
    parser = subparsers.add_parser(
        "slcan", help="run the emulator behind an emulated serial CAN adapter (slcan on a pty)",
        description="Emulate a USB serial CAN adapter speaking slcan (Lawicel) on a "
                    "pseudo-terminal, with the robot on its CAN side. The first line of stdout "
                    "is the terminal's path: omr-fw run -i slcan -c PATH. The emulated bus runs "
                    "at [bus] bitrate; the host must open the adapter at it.")
    parser.add_argument("--link", metavar="PATH",
                        help="also make PATH a symlink to the terminal (a stable name, removed "
                             "on exit)")
    parser.add_argument("--frame-log", metavar="FILE",
                        help="log every frame through the adapter, both ways, with python-can's "
                             "loggers (.log = candump -L format, .asc, .blf, .csv)")
    parser.add_argument("--dialect", choices=DIALECTS, default="canable",
                        help="whose answers to emulate: canable (the original CANable firmware: "
                             "only queries are answered) or lawicel (USBtin, CANUSB: CR/BEL for "
                             "every command, z/Z for every frame sent); default: canable")
    _realtime.add_realtime_args(parser)
    parser.set_defaults(func=_slcan)


def _slcan(args: argparse.Namespace) -> int:
    _realtime.check_realtime_args(args)
    loaded = load(args)
    cfg = loaded[0]
    frame_log = _open_frame_log(args.frame_log)
    try:
        bus = _realtime.run_until_stopped(args, loaded, lambda: _open_adapter(args, cfg, frame_log),
                                          lambda adapter: _announce(args, cfg, adapter))
    finally:
        if frame_log is not None:
            frame_log.stop()
    st = bus.stats
    print(f"adapter: {st.frames_to_host} frames to the host, {st.frames_from_host} from it, "
          f"{st.overrun_drops} dropped (host not reading), {st.bitrate_mismatch_drops} not "
          f"exchanged (wrong bitrate), {st.opens} opens, {st.refused} commands refused")
    return 0


def _open_adapter(args: argparse.Namespace, cfg: Config, frame_log: Any) -> SlcanPtyBus:
    try:
        return SlcanPtyBus(bus_bitrate=cfg.bus.bitrate, link=args.link, listener=frame_log,
                           dialect=args.dialect)
    except OSError as exc:
        where = args.link or "/dev/ptmx"
        raise BusError(f"cannot create the emulated adapter's terminal ({exc.strerror})",
                       where) from None


def _announce(args: argparse.Namespace, cfg: Config, bus: SlcanPtyBus) -> None:
    """The terminal's path first on stdout (what a script waits for), the command on stderr."""
    print(bus.tty_path, flush=True)
    print(f"omr-hil: slcan adapter ({args.dialect}) on {bus.tty_path}"
          + (f" (link {args.link})" if args.link else "")
          + f", CAN side at {cfg.bus.bitrate} bit/s: omr-fw run -i slcan -c "
          f"{args.link or bus.tty_path}", file=sys.stderr)


def _open_frame_log(path: str | None) -> Any:
    if path is None:
        return None
    try:
        return can.Logger(path)
    except (ValueError, OSError) as exc:
        raise UsageError(f"cannot log frames to this file ({exc})", f"--frame-log {path}") \
            from None
