"""``omr-hil emulate``: the emulator alone, in real time, on a python-can bus.

The bus is opened as ``omr-fw run`` opens it (:mod:`omr_fw.busio`: the ``-i/-c/-b`` flags, else
``[bus]``, else python-can's configuration, else socketcan), so that the emulator and the firmware
beside it on ``vcan0`` resolve the same flags and configuration to the same bus.
"""

from __future__ import annotations

import argparse
import errno
from typing import Any

import can

from hil.commands import _realtime
from hil.commands._common import load
from omr_fw.busio import NO_SOCKETCAN_HINT, BusSettings, open_settings, resolve_bus
from omr_fw.cli_options import add_bus_args
from omr_fw.doctor import probe_can_socket
from omr_fw.errors import BusError


def add_subparser(subparsers: Any) -> None:
    """Register ``emulate``."""
    parser = subparsers.add_parser("emulate", help="run the emulator in real time on a CAN bus")
    add_bus_args(parser)
    _realtime.add_realtime_args(parser)
    parser.set_defaults(func=_emulate)


def open_emulator_bus(settings: BusSettings) -> can.BusABC:
    """Open the resolved bus; on a machine without SocketCAN say what works instead.

    A kernel without ``AF_CAN`` is told apart before python-can tries (whose error would only
    say that the address family is not supported); every other failure is
    :func:`omr_fw.busio.open_settings`' :class:`BusError` with its hint.
    """
    if settings.interface == "socketcan":
        err = probe_can_socket(None)
        if err is not None and err.errno == errno.EAFNOSUPPORT:
            raise BusError(NO_SOCKETCAN_HINT, settings.where)
    return open_settings(settings)


def _emulate(args: argparse.Namespace) -> int:
    _realtime.check_realtime_args(args)
    loaded = load(args)
    cfg = loaded[0]
    _realtime.run_until_stopped(args, loaded, lambda: open_emulator_bus(
        resolve_bus(args.interface, args.channel, args.bitrate, cfg.bus)))
    return 0
