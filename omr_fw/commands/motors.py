"""``omr-fw motors``: bring-up tools for the motor controllers, on either motor protocol.

``scan`` lists which controllers answer (state, errors) and which configured wheels are
missing; ``test`` spins one wheel slowly and checks its direction and speed against the
configuration; ``identify`` fits each wheel's lag and acceleration limit to a speed step and
prints the configuration lines. ``test`` and ``identify`` move the wheels: they refuse to run
without ``--i-am-on-blocks``. Whatever ends them (the end, an error, SIGINT or SIGTERM), they
send zero setpoints and disarm before exiting (:mod:`omr_fw.bringup.driver`).
"""

from __future__ import annotations

import argparse
import signal
import sys
from types import FrameType
from typing import Any

from omr_fw.commands._common import (
    add_bus_args,
    add_config_args,
    check_seconds,
    config_from_args,
    flag_number,
)
from omr_fw.config import Config
from omr_fw.errors import MotorCheckError, UsageError

#: Longest scan, spin or step [s].
MAX_SECONDS = 60.0
BLOCKS_FLAG = "--i-am-on-blocks"


def add_subparser(subparsers: Any) -> None:
    """Register ``motors`` and its three sub-commands."""
    parser = subparsers.add_parser(
        "motors", help="bring-up tools for the motor controllers: scan, test, identify",
        description="Bring-up tools for real motor controllers, on the configured motor "
                    "protocol ([motors] protocol).")
    sub = parser.add_subparsers(title="motors commands", dest="motors_command",
                                metavar="COMMAND")
    parser.set_defaults(func=lambda _args: _no_command(parser))

    scan = sub.add_parser("scan", help="list the controllers that answer, with state and errors",
                          description="Listen (and ask, where the protocol allows) for the "
                                      "motor controllers; exit 10 when a configured wheel's "
                                      "controller is missing.")
    _common_args(scan)
    scan.add_argument("--for", dest="duration", type=float, default=1.0, metavar="S",
                      help="listen for S seconds (default 1)")
    scan.set_defaults(func=_scan)

    test = sub.add_parser("test", help="spin one wheel slowly and check direction and gear",
                          description="Spin one wheel slowly for a moment, then disarm; report "
                                      "whether its measured direction and speed match the "
                                      "configuration, naming the key to change.")
    _common_args(test)
    test.add_argument("--wheel", type=int, required=True, choices=(1, 2, 3, 4), metavar="N",
                      help="wheel 1..4")
    _blocks_arg(test)
    test.add_argument("--speed", default="2", metavar="RAD_S",
                      help="wheel speed forward [rad/s] (default 2)")
    test.add_argument("--for", dest="duration", type=float, default=2.0, metavar="S",
                      help="spin for S seconds (default 2)")
    test.set_defaults(func=_test)

    ident = sub.add_parser("identify", help="fit each wheel's lag and acceleration limit",
                           description="A speed step per wheel; fits the first-order lag and "
                                       "the acceleration limit and prints the configuration "
                                       "lines (controller.lag_compensation_s, "
                                       "limits.wheel_accel_limit_rad_s2).")
    _common_args(ident)
    ident.add_argument("--wheel", default="all", metavar="N|all",
                       help="wheel 1..4 or all (default all)")
    _blocks_arg(ident)
    ident.add_argument("--speed", default="10", metavar="RAD_S",
                       help="step size [rad/s] (default 10)")
    ident.add_argument("--step", dest="step_s", type=float, default=1.0, metavar="S",
                       help="seconds up and seconds down per wheel (default 1)")
    ident.set_defaults(func=_identify)


def _common_args(parser: argparse.ArgumentParser) -> None:
    add_bus_args(parser)
    add_config_args(parser)


def _blocks_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(BLOCKS_FLAG, dest="on_blocks", action="store_true",
                        help="confirm that the robot stands on blocks, every wheel free")


def _no_command(parser: argparse.ArgumentParser) -> int:
    parser.print_help(sys.stderr)
    raise UsageError("no motors command given (scan, test or identify)", "omr-fw motors")


def _require_blocks(args: argparse.Namespace, what: str) -> None:
    if not args.on_blocks:
        raise UsageError(f"refusing to {what}: the wheels turn, so the robot must stand on "
                         "blocks with every wheel off the ground; add --i-am-on-blocks to "
                         "confirm it does", f"omr-fw motors {args.motors_command}")


def _speed(args: argparse.Namespace, cfg: Config) -> float:
    speed = flag_number(args.speed, "--speed", cfg, "limits", "wheel_speed_limit_rad_s")
    limit = cfg.limits.wheel_speed_limit_rad_s
    if speed > limit:
        raise UsageError(f"{speed:g} rad/s is above limits.wheel_speed_limit_rad_s = {limit:g}",
                         "--speed")
    return speed


def _scan(args: argparse.Namespace) -> int:
    from omr_fw.bringup.scan import Scan, render

    check_seconds(args.duration, "--for", high_s=MAX_SECONDS)
    cfg = config_from_args(args)
    res: list[Any] = []

    def run(driver: Any) -> None:
        scan = Scan(driver, args.duration)
        driver.run(scan)
        res.append(scan.result())

    code = _with_driver(args, cfg, run)
    if code:
        return code
    result = res[0]
    print(f"motors scan: {cfg.motors.protocol} protocol, {result.listened_s:g} s")
    for line in render(result):
        print(line)
    if result.missing:
        raise MotorCheckError(f"no frame from wheel {', '.join(map(str, result.missing))} in "
                              f"{result.listened_s:g} s (is it powered, on this bus, at this "
                              "bitrate and node ID?)", "motors scan")
    return 0


def _test(args: argparse.Namespace) -> int:
    from omr_fw.bringup.spin import SpinTest, ask_seen

    _require_blocks(args, f"spin wheel {args.wheel}")
    check_seconds(args.duration, "--for", high_s=MAX_SECONDS)
    cfg = config_from_args(args)
    speed = _speed(args, cfg)
    res: list[Any] = []

    def run(driver: Any) -> None:
        spin = SpinTest(driver, cfg, args.wheel, speed, args.duration)
        driver.run(spin)
        res.append((spin, spin.result))

    code = _with_driver(args, cfg, run)
    if code:
        return code
    spin, result = res[0]
    _print_cleared(spin.arming.cleared)
    findings = list(result.findings)
    for f in findings:
        _print_finding(f)
    if any(not f.checked for f in findings) and sys.stdin.isatty():
        seen = ask_seen(result, cfg.wheels.as_tuple()[args.wheel - 1], input)
        if seen is not None:
            _print_finding(seen)
            findings.append(seen)
    if not all(f.ok for f in findings):
        first = next(f for f in findings if not f.ok)
        fix = f"; set {first.key} = {first.value}" if first.key else ""
        raise MotorCheckError(first.text + fix, f"motors test --wheel {args.wheel}")
    return 0


def _identify(args: argparse.Namespace) -> int:
    from omr_fw.bringup.identify import Identify, config_lines

    if args.wheel == "all":
        wheels: tuple[int, ...] = (1, 2, 3, 4)
    elif args.wheel in ("1", "2", "3", "4"):
        wheels = (int(args.wheel),)
    else:
        raise UsageError(f"expected 1, 2, 3, 4 or all, got {args.wheel!r}", "--wheel")
    _require_blocks(args, "step the wheels")
    check_seconds(args.step_s, "--step", high_s=MAX_SECONDS)
    cfg = config_from_args(args)
    speed = _speed(args, cfg)
    fits: list[Any] = []

    def run(driver: Any) -> None:
        ident = Identify(driver, wheels, speed, args.step_s)
        driver.run(ident)
        fits.extend(ident.fits)
        _print_cleared(ident.arming.cleared)

    code = _with_driver(args, cfg, run)
    if code:
        return code
    for f in fits:
        print(f"wheel {f.wheel}: lag {f.fit.tau_s * 1000:.1f} ms, acceleration "
              f"{f.fit.accel_rad_s2:.3g} rad/s^2, dead time {f.fit.dead_time_s * 1000:.1f} ms "
              f"(step {f.commanded_rad_s:g} rad/s, {f.samples} samples, residual "
              f"{f.fit.rms_rad_s:.3g} rad/s)")
    lines, notes = config_lines(fits)
    for note in notes:
        print(f"note: {note}")
    print("# paste into the robot's configuration:")
    for line in lines:
        print(line)
    return 0


def _print_finding(f: Any) -> None:
    print(("ok      " if f.ok and f.checked else "WATCH   " if f.ok else "WRONG   ") + f.text)
    if f.key:
        print(f"        set {f.key} = {f.value}")


def _print_cleared(cleared: list[str]) -> None:
    if cleared:
        print(f"note: cleared the faults latched before arming: {'; '.join(cleared)}")


def _with_driver(args: argparse.Namespace, cfg: Config, body: Any) -> int:
    """Open the link and the bus, run ``body(driver)`` with SIGINT/SIGTERM asking to stop.

    Returns 128 + the signal's number when one stopped the run (the motors stopped first).
    """
    from omr_fw.bringup.driver import MotorDriver, StopRequestedError
    from omr_fw.busio import open_bus
    from omr_fw.protocol.dbc import load_dbc_for
    from omr_fw.protocol.motor_link import open_motor_link
    from omr_fw.runtime.clock import RealTimeClock

    db = load_dbc_for(cfg.bus)
    link = open_motor_link(cfg.motors.protocol, db, cfg=cfg)
    bus = open_bus(args.interface, args.channel, args.bitrate, cfg.bus)
    driver = MotorDriver(bus, link, RealTimeClock(cfg.period_s), cfg.period_s)

    def request_stop(signum: int, _frame: FrameType | None) -> None:
        driver.stop_requested = signum

    old_int = signal.signal(signal.SIGINT, request_stop)
    old_term = signal.signal(signal.SIGTERM, request_stop)
    try:
        body(driver)
    except StopRequestedError:
        name = signal.Signals(driver.stop_requested).name
        print(f"motors: stopped by {name}; zero setpoints and disarm sent", file=sys.stderr)
        return 128 + driver.stop_requested
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
        bus.shutdown()
    if driver.send_errors:
        print(f"warning: {driver.send_errors} frames could not be sent (last: "
              f"{driver.last_send_error})", file=sys.stderr)
    return 0
