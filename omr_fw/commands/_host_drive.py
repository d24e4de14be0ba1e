"""``omr-fw host drive``: drive the robot in velocity mode from a script or the keyboard.

With ``--for`` (and ``--vx``, ``--vy``, ``--omega``) it sends HostVelocity (vx, vy, Ω in the
robot frame) every ``--interval`` seconds (the frame's DBC cycle, 50 ms, by default) for
``--for`` seconds, then ends, and so does every other way out
(Ctrl-C, SIGTERM, a send error), with one zero HostVelocity and HostCommand Stop twice
(consecutive counters, as ``estop``). The firmware accepts the frames only with
``[drive] velocity_mode = true``; it clamps them to its ``[drive]`` limits, and stops the robot
by itself ``[drive] velocity_timeout_s`` after the last frame, so a dead script stops it too.
Without those flags (or with ``--keyboard``) the keys of the terminal drive it
(:mod:`omr_fw.commands._keyboard_drive`), with the same stop on every way out.

The schedule (:func:`drive_loop`) takes the clock and the wait as arguments, so tests run it
on a simulated clock.
"""

from __future__ import annotations

import argparse
import math
import signal
import time
from collections.abc import Callable
from typing import Any

from omr_fw.commands._host_hold import send_frame
from omr_fw.errors import UsageError
from omr_fw.protocol.dbc import cycle_time_s
from omr_fw.protocol.host_link import HostCommandTransmitter
from omr_fw.protocol.host_velocity import VELOCITY_MESSAGE, HostVelocityTransmitter
from omr_fw.runtime.signals import STOP_SIGNALS, signals_ignored, signals_interrupt

Frame = tuple[int, bytearray]
Send = Callable[[Frame, str], None]
#: Longest ``--for`` [s] (an hour; the deadman stops the robot whenever the script ends).
MAX_DRIVE_S = 3600.0
#: Largest ``--interval`` [s]: above the firmware's largest deadman every frame would be late.
MAX_INTERVAL_S = 0.5


def drive_loop(velocity_tx: HostVelocityTransmitter, command_tx: HostCommandTransmitter,
               velocity: tuple[float, float, float], *, duration_s: float, interval_s: float,
               send: Send, wait: Callable[[float], None], clock: Callable[[], float]) -> int:
    """Send ``velocity`` every ``interval_s`` for ``duration_s``; the stop frames always last.

    The frames go out on a fixed schedule from the first (a late wake-up sends one frame, not
    a burst). KeyboardInterrupt (Ctrl-C, SIGTERM turned into it by the CLI) ends it with 0.
    Returns the number of velocity frames sent before the stop.
    """
    t0 = clock()
    sent = 0
    next_s = t0
    try:
        while True:
            now = clock()
            if now - t0 >= duration_s:
                break
            if now >= next_s:
                send(velocity_tx.velocity_frame(*velocity), "velocity")
                sent += 1
                while next_s <= now:
                    next_s += interval_s
            wait(max(0.0, min(next_s, t0 + duration_s) - clock()))
    except KeyboardInterrupt:
        pass
    finally:
        with signals_ignored(STOP_SIGNALS):
            send(velocity_tx.velocity_frame(0.0, 0.0, 0.0), "velocity")
            for _ in range(2):
                send(command_tx.command_frame(command_tx.codes.stop), "Stop")
    return sent


def add_drive_parser(actions: Any, add_common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Register ``host drive``; ``add_common`` adds the bus and config flags."""
    sub = actions.add_parser(
        "drive", help="velocity mode: drive from the keyboard, or send a body velocity for "
                      "--for seconds; then stop",
        description=__doc__.split("\n\n")[1] if __doc__ else None)
    add_common(sub)
    sub.add_argument("--keyboard", action="store_true",
                     help="drive from the keys of the terminal (the default without --vx, "
                          "--vy, --omega and --for): arrows/WASD move, , and . turn, space "
                          "stops, +/- change the speed step, q/Esc/Ctrl-C quit")
    sub.add_argument("--vx", type=float, metavar="M_S",
                     help="script: forward velocity, robot frame [m/s] (default 0)")
    sub.add_argument("--vy", type=float, metavar="M_S",
                     help="script: sideways velocity, robot frame, left positive [m/s] "
                          "(default 0)")
    sub.add_argument("--omega", type=float, metavar="RAD_S",
                     help="script: yaw rate, counter-clockwise positive [rad/s] (default 0)")
    sub.add_argument("--for", dest="for_s", type=float, metavar="S",
                     help="script: seconds to drive; then a zero velocity and Stop")
    sub.add_argument("--interval", type=float, metavar="S",
                     help="seconds between frames (default: the DBC cycle of HostVelocity)")
    sub.add_argument("--counter", type=int, default=0, metavar="N",
                     help="E2E alive counter of the first frame of each message, 0..15")
    sub.set_defaults(func=_drive)


def _velocity_flag(value: float | None, flag: str) -> float:
    if value is None:
        return 0.0
    if not math.isfinite(value):
        raise UsageError(f"must be a finite number, got {value}", flag)
    return value


def _drive(args: argparse.Namespace) -> int:
    from omr_fw.busio import open_settings
    from omr_fw.commands._common import check_seconds
    from omr_fw.commands.host import bus_and_dbc_of

    script_flags = [f"--{name}" for name, value in (("vx", args.vx), ("vy", args.vy),
                    ("omega", args.omega), ("for", args.for_s)) if value is not None]
    if args.keyboard and script_flags:
        raise UsageError(f"--keyboard drives from the keys; {', '.join(script_flags)} "
                         "belong to the script form", "flag --keyboard")
    if not 0 <= args.counter < 16:
        raise UsageError(f"counter must be 0..15, got {args.counter}", "flag --counter")
    if not script_flags:
        from omr_fw.commands._keyboard_drive import run_keyboard

        check_seconds(args.interval, "flag --interval", high_s=MAX_INTERVAL_S)
        return run_keyboard(args, args.interval)
    if args.for_s is None:
        raise UsageError("the script form needs --for S (without --vx/--vy/--omega the keys "
                         "of the terminal drive)", "flag --for")
    velocity = (_velocity_flag(args.vx, "flag --vx"), _velocity_flag(args.vy, "flag --vy"),
                _velocity_flag(args.omega, "flag --omega"))
    check_seconds(args.for_s, "flag --for", high_s=MAX_DRIVE_S)
    check_seconds(args.interval, "flag --interval", high_s=MAX_INTERVAL_S)
    settings, db = bus_and_dbc_of(args)
    interval_s = args.interval if args.interval is not None else (
        cycle_time_s(db, VELOCITY_MESSAGE) or 0.05)
    velocity_tx = HostVelocityTransmitter(db, first_counter=args.counter)
    command_tx = HostCommandTransmitter(db, first_counter=args.counter)
    bus = open_settings(settings)

    def send(frame: Frame, what: str) -> None:
        send_frame(bus, frame, what, settings.where)

    try:
        with signals_interrupt((signal.SIGTERM,)):
            sent = drive_loop(velocity_tx, command_tx, velocity, duration_s=args.for_s,
                              interval_s=interval_s, send=send, wait=time.sleep,
                              clock=time.monotonic)
    finally:
        bus.shutdown()
    print(f"sent {sent} HostVelocity frames (vx={velocity[0]:g} m/s, vy={velocity[1]:g} m/s, "
          f"omega={velocity[2]:g} rad/s), then zero and Stop on {settings}", flush=True)
    return 0
