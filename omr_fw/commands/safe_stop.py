"""``omr-fw safe-stop``: zero setpoints and Motor disable on the bus, for when the firmware died.

The firmware stops the motors itself on SIGINT/SIGTERM; this is the backstop for when it could
not (killed, crashed, hung past systemd's TimeoutStopSec): systemd runs it as ``ExecStopPost=``.
The motors also stop by themselves when no valid setpoint set arrives within their command
timeout; this makes the stop immediate and explicit.

Each round sends both halves of a zero setpoint set (``MotorCmdA`` and ``MotorCmdB``, one
counter) and a ``MotorEnable`` frame with ``Motor_Enable = 0``, E2E-protected as the firmware's
frames are (the configured motor protocol's link builds them:
:func:`~omr_fw.protocol.motor_link.open_motor_link`, ``[motors] protocol``). It repeats
the round ``--repeat`` times, 10 ms apart: this sender's counters start at 0, wherever the dead
firmware's had got to, so a motor's counter check rejects the first frame of each message as a
wrong sequence (and, with AUTOSAR's resync, the next as syncing) and accepts the rest.

SIGINT/SIGTERM while the rounds go out do not cut them short: they are deferred until the last
round is sent (:func:`omr_fw.runtime.signals.run_uninterrupted`) and then only reported.

The configuration is read only for the ``[bus]`` and ``[motors]`` sections; a configuration that
does not load does not stop the stop: the flags and defaults open the bus, and the shipped
protocol's frames go out.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from omr_fw.commands._common import add_bus_args, add_config_args, config_from_args
from omr_fw.config import Config
from omr_fw.errors import BusError, ConfigError, OmrError, UsageError
from omr_fw.protocol.motor_link import MotorLink

#: Rounds sent by default: 2 may be rejected by a motor's counter check, 3 more get through.
DEFAULT_REPEAT = 5
#: Most rounds one call sends (10 s of frames at 10 ms): a safe stop is a burst, not a stream.
MAX_REPEAT = 1000
#: Time between two rounds [s].
INTERVAL_S = 0.010
#: How long one send may wait for room in the transmit queue [s].
SEND_TIMEOUT_S = 0.05
#: The four wheel speeds of a stop [rad/s].
ZERO_RAD_S = (0.0, 0.0, 0.0, 0.0)


def add_subparser(subparsers: Any) -> None:
    """Register ``safe-stop``."""
    parser = subparsers.add_parser(
        "safe-stop", help="send zero setpoints and Motor disable (systemd ExecStopPost=)",
        description="Send zero wheel setpoints (both halves) and Motor disable, E2E-protected, "
                    f"N times {INTERVAL_S * 1000:g} ms apart: the backstop for when the firmware "
                    "process died without stopping the motors.")
    add_bus_args(parser)
    add_config_args(parser)
    parser.add_argument("--repeat", type=int, default=DEFAULT_REPEAT, metavar="N",
                        help=f"rounds to send (default {DEFAULT_REPEAT}; a motor's counter "
                             "check may reject the first one or two of a new sender)")
    parser.set_defaults(func=_safe_stop)


@dataclass(frozen=True)
class StopReport:
    """What :func:`send_safe_stop` did: frames sent, frames that failed, and the last error."""

    sent: int
    failed: int
    last_error: str = ""


def send_safe_stop(bus: Any, link: MotorLink, repeat: int, interval_s: float = INTERVAL_S,
                   sleep: Callable[[float], None] = time.sleep) -> StopReport:
    """Send ``repeat`` rounds of zero setpoints and disarm frames through ``link``.

    A failed send (a full queue, bus-off) is counted and the rounds go on: a later frame may
    still get through, and each round is complete in itself.
    """
    import can

    sent = failed = 0
    last_error = ""
    for i in range(repeat):
        if i:
            sleep(interval_s)
        frames = (*link.setpoint_frames(ZERO_RAD_S), *link.disarm_frames())
        for frame_id, data in frames:
            msg = can.Message(arbitration_id=frame_id, data=bytes(data), is_extended_id=False)
            try:
                bus.send(msg, timeout=SEND_TIMEOUT_S)
            except can.CanError as exc:
                failed += 1
                last_error = str(exc)
            else:
                sent += 1
    return StopReport(sent=sent, failed=failed, last_error=last_error)


def _configured(args: argparse.Namespace) -> Config:
    try:
        return config_from_args(args)
    except ConfigError as exc:
        print(f"warning: the configuration does not load ({exc}); the bus is opened from the "
              "flags and defaults, the shipped protocol's frames are sent", file=sys.stderr)
        return Config()


def _safe_stop(args: argparse.Namespace) -> int:
    # Lazily: every command module is imported to build the parser; cantools is slow to load.
    from omr_fw.busio import open_bus
    from omr_fw.protocol.dbc import load_dbc, load_dbc_for
    from omr_fw.protocol.motor_link import open_motor_link
    from omr_fw.runtime.signals import run_uninterrupted

    if not 1 <= args.repeat <= MAX_REPEAT:
        raise UsageError(f"--repeat must be 1..{MAX_REPEAT}, got {args.repeat}", "--repeat")
    cfg = _configured(args)
    cfg_bus = cfg.bus
    try:
        db = load_dbc_for(cfg_bus)
    except OmrError as exc:  # the backstop still stops the motors of the shipped protocol
        print(f"warning: the configured DBC does not load ({exc}); sending the shipped "
              "protocol's frames", file=sys.stderr)
        db = load_dbc()
    link = open_motor_link(cfg.motors.protocol, db, cfg=cfg)
    bus = open_bus(args.interface, args.channel, args.bitrate, cfg_bus)
    channel = f"bus {bus.channel_info}"
    reports: list[StopReport] = []
    try:
        deferred = run_uninterrupted(
            lambda: reports.append(send_safe_stop(bus, link, args.repeat)), redeliver=False)
    finally:
        bus.shutdown()
    report = reports[-1]        # a restarted sequence: the last, complete one
    if deferred:
        names = ", ".join(signal.Signals(s).name for s in deferred)
        print(f"safe-stop: {names} arrived while sending; the stop was completed first",
              file=sys.stderr)
    total = report.sent + report.failed
    if report.failed:
        raise BusError(f"{report.failed} of {total} safe-stop frames could not be sent (last: "
                       f"{report.last_error})", channel)
    print(f"safe-stop: zero setpoints and Motor disable sent {args.repeat} times "
          f"({report.sent} frames) on {bus.channel_info}", file=sys.stderr)
    return 0
