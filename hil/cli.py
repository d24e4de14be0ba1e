"""The ``omr-hil`` command line: run the emulator alone in real time, or show its plant.

    omr-hil emulate [-i INTERFACE] --bus CHANNEL [-b BITRATE] [--config FILE]
                    [--plant ideal|default|FILE] [--set plant.KEY=VALUE ...] [--seed N]
                    [--truth-log FILE.csv] [--duration S]
    omr-hil slcan [--link PATH] [--frame-log FILE.log] [--dialect canable|lawicel]
                  [the options of emulate but the bus ones]
    omr-hil plant [--plant ...] [--set ...] [--list]
    omr-hil soak [--hours H | --minutes M] [--rate HZ] [--seed N] [--json]

``slcan`` puts the emulated robot behind an emulated USB serial CAN adapter (:mod:`hil.slcan`)
on a pseudo-terminal and prints the terminal's path as the first line of stdout, so that
``omr-fw run -i slcan -c /dev/pts/N`` drives it as it would a CANable on ``/dev/ttyACM0``.

Errors the user can cause print ``error: <what>, <where>`` and exit non-zero (``--debug`` shows
the traceback instead). ``--set`` takes ``plant.KEY=VALUE`` for the plant and any other
``SECTION.KEY=VALUE`` for the robot configuration, as ``omr-fw`` does.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import socket
import sys
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TextIO

import can

from hil.emulator import Emulator, snapshot
from hil.plant_config import (
    NAMED_PLANTS,
    PlantConfig,
    describe_knobs,
    load_plant,
    render_plant,
    resolve_motor_timeout_s,
    validate_plant,
)
from hil.realtime import STEP_S, run_realtime
from hil.slcan import DIALECTS, SlcanPtyBus
from hil.soak import add_arguments as add_soak_arguments
from hil.soak import run_from_args as run_soak_from_args
from hil.truth_log import TruthLog
from omr_fw import __version__
from omr_fw.cli import ArgumentParser, run_parser
from omr_fw.commands._common import check_seed, flag_number
from omr_fw.config import Config, load_config
from omr_fw.errors import BusError, UsageError
from omr_fw.protocol.dbc import load_dbc_for


def nominal_start_pose(cfg: Config) -> tuple[float, float, float]:
    """Start of the configured Bézier path, the default nominal start pose.

    Its first control point, heading along the first distinct control point after it (the
    curve's tangent at u = 0).
    """
    points = cfg.trajectory.control_points_m
    x0, y0 = points[0]
    for x1, y1 in points[1:]:
        if (x1, y1) != (x0, y0):
            return (x0, y0, math.atan2(y1 - y0, x1 - x0))
    return (x0, y0, 0.0)


#: Largest |x| or |y| of ``--initial-pose`` [m]: within the pose frame's ±838.86 m.
MAX_START_OFFSET_M = 800.0


def open_bus(interface: str | None, channel: str, bitrate: int | None) -> Any:
    """A python-can bus, with a :class:`BusError` naming interface and channel on failure.

    No interface: python-can's own configuration, else socketcan (as the firmware does).
    """
    if not interface:
        try:
            interface = str(can.util.load_config().get("interface") or "socketcan")
        except can.CanInterfaceNotImplementedError:
            interface = "socketcan"
    where = f"interface {interface}, channel {channel}"
    if interface == "socketcan" and not _has_socketcan():
        raise BusError("this machine has no SocketCAN (the kernel lacks AF_CAN); to drive a "
                       "real firmware use a serial CAN adapter (-i slcan); for several processes "
                       "on this machine use -i udp_multicast inside a network namespace with "
                       "only loopback (unshare -n, then ip link set lo up); to simulate "
                       "firmware and emulator together use omr-fw sim", where)
    kwargs: dict[str, Any] = {"interface": interface, "channel": channel}
    if bitrate is not None:
        kwargs["bitrate"] = bitrate
    try:
        return can.Bus(**kwargs)
    except Exception as exc:  # python-can raises many types for an unopenable bus
        raise BusError(f"cannot open the bus ({exc})", where) from None


def _has_socketcan() -> bool:
    family = getattr(socket, "AF_CAN", None)
    if family is None:
        return False
    try:
        socket.socket(family, socket.SOCK_RAW, getattr(socket, "CAN_RAW", 1)).close()
    except OSError:
        return False
    return True


def _add_plant_args(parser: argparse.ArgumentParser) -> None:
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


def _add_realtime_args(parser: argparse.ArgumentParser) -> None:
    """Options of every sub-command that runs the emulator in real time."""
    _add_plant_args(parser)
    parser.add_argument("--seed", type=int, default=0, metavar="N",
                        help="noise seed (same seed, same frames; default 0)")
    parser.add_argument("--truth-log", metavar="FILE.csv",
                        help="write the ground truth every 10 ms of simulated time (one line "
                             "at a time, so it can be followed while running)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after this many seconds (default: until SIGINT/SIGTERM)")
    parser.add_argument("--initial-pose", type=float, nargs=3, metavar=("X_M", "Y_M", "PHI_DEG"),
                        help="nominal start pose; default: the start of the configured path")
    parser.add_argument("--step", type=float, default=STEP_S, metavar="S",
                        help=f"real-time step (default {STEP_S:g} s)")


def build_parser() -> argparse.ArgumentParser:
    """The ``omr-hil`` parser."""
    parser = ArgumentParser(
        prog="omr-hil", description="Emulator of the omr-fw robot's motor controllers, body and "
        "pose source on a CAN bus.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an error instead of a one-line message")
    sub = parser.add_subparsers(title="commands", dest="command", metavar="COMMAND")

    emulate = sub.add_parser("emulate", help="run the emulator in real time on a CAN bus")
    emulate.add_argument("-i", "--interface", metavar="INTERFACE",
                         help="python-can interface (virtual, slcan, socketcan, ...); default: "
                              "[bus] interface, else python-can's config, else socketcan")
    emulate.add_argument("-c", "--channel", "--bus", dest="channel", metavar="CHANNEL",
                         help="channel, e.g. vcan0, /dev/ttyACM0; default: [bus] channel")
    emulate.add_argument("-b", "--bitrate", type=int, metavar="BITRATE",
                         help="bitrate in bit/s; default: [bus] bitrate")
    _add_realtime_args(emulate)
    emulate.set_defaults(func=_emulate)

    slcan = sub.add_parser(
        "slcan", help="run the emulator behind an emulated serial CAN adapter (slcan on a pty)",
        description="Emulate a USB serial CAN adapter speaking slcan (Lawicel) on a "
                    "pseudo-terminal, with the robot on its CAN side. The first line of stdout "
                    "is the terminal's path: omr-fw run -i slcan -c PATH. The emulated bus runs "
                    "at [bus] bitrate; the host must open the adapter at it.")
    slcan.add_argument("--link", metavar="PATH",
                       help="also make PATH a symlink to the terminal (a stable name, removed "
                            "on exit)")
    slcan.add_argument("--frame-log", metavar="FILE",
                       help="log every frame through the adapter, both ways, with python-can's "
                            "loggers (.log = candump -L format, .asc, .blf, .csv)")
    slcan.add_argument("--dialect", choices=DIALECTS, default="canable",
                       help="whose answers to emulate: canable (the original CANable firmware: "
                            "only queries are answered) or lawicel (USBtin, CANUSB: CR/BEL for "
                            "every command, z/Z for every frame sent); default: canable")
    _add_realtime_args(slcan)
    slcan.set_defaults(func=_slcan)

    soak = sub.add_parser(
        "soak", help="soak the firmware: hours of simulated time, random faults, in lockstep",
        description="Run the firmware against the emulator in lockstep for hours of simulated "
                    "time, the mission repeated and random faults switched on and off; check "
                    "that the robot stops whenever a fault needs it, that every frame is "
                    "accounted for and that memory does not grow. Prints the figures and one "
                    "JSON line; exits 1 when a check failed.")
    add_soak_arguments(soak)
    soak.set_defaults(func=run_soak_from_args)

    plant = sub.add_parser("plant", help="print the effective plant as TOML, or list the knobs")
    _add_plant_args(plant)
    plant.add_argument("--list", action="store_true", help="list every knob with unit, value "
                       "in the named plants and meaning")
    plant.set_defaults(func=_plant)
    return parser


def _load(args: argparse.Namespace) -> tuple[Config, PlantConfig, float]:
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


def _plant(args: argparse.Namespace) -> int:
    if args.list:
        sys.stdout.write(describe_knobs())
        return 0
    cfg, plant, rate = _load(args)
    sys.stdout.write(render_plant(plant, resolve_motor_timeout_s(plant, rate, cfg), cfg))
    return 0


@contextmanager
def _stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """SIGINT and SIGTERM set ``stop`` (only the main thread may install handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(_signum: int, _frame: Any) -> None:
        stop.set()

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _open_truth_log(path: str | None) -> TextIO | None:
    if path is None:
        return None
    try:
        # Line-buffered: a test or a plot can follow the run while it goes on.
        return Path(path).open("w", encoding="utf-8", newline="", buffering=1)
    except OSError as exc:
        raise UsageError(f"cannot write the truth log ({exc.strerror})", path) from None


def _check_realtime_args(args: argparse.Namespace) -> None:
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"must be a positive number of seconds, got {args.duration}",
                         "--duration")
    if not (math.isfinite(args.step) and 0 < args.step <= 0.1):
        raise UsageError(f"must be in (0, 0.1] s, got {args.step}", "--step")
    check_seed(args.seed)
    if args.initial_pose is not None:
        for name, value, high in zip(("X_M", "Y_M", "PHI_DEG"), args.initial_pose,
                                     (MAX_START_OFFSET_M, MAX_START_OFFSET_M, 360.0),
                                     strict=True):
            if not (math.isfinite(value) and abs(value) <= high):
                raise UsageError(f"{name} must be a finite number from {-high:g} to {high:g}, "
                                 f"got {value}", "--initial-pose")


def _start_pose(args: argparse.Namespace, cfg: Config) -> tuple[float, float, float]:
    if args.initial_pose is not None:
        x, y, deg = args.initial_pose
        return (x, y, math.radians(deg))
    return nominal_start_pose(cfg)


def _emulate(args: argparse.Namespace) -> int:
    _check_realtime_args(args)
    cfg, plant, rate = _load(args)
    channel = args.channel or cfg.bus.channel
    bitrate = args.bitrate if args.bitrate is not None else cfg.bus.bitrate
    log_file = _open_truth_log(args.truth_log)
    try:
        bus = open_bus(args.interface or cfg.bus.interface or None, channel, bitrate)
        try:
            emulator = _serve(args, (cfg, plant, rate), bus, log_file)
        finally:
            bus.shutdown()
    finally:
        if log_file is not None:
            log_file.close()
    _print_final(emulator)
    return 0


def _slcan(args: argparse.Namespace) -> int:
    _check_realtime_args(args)
    cfg, plant, rate = _load(args)
    frame_log = _open_frame_log(args.frame_log)
    log_file = None
    try:
        log_file = _open_truth_log(args.truth_log)
        try:
            bus = SlcanPtyBus(bus_bitrate=cfg.bus.bitrate, link=args.link, listener=frame_log,
                              dialect=args.dialect)
        except OSError as exc:
            where = args.link or "/dev/ptmx"
            raise BusError(f"cannot create the emulated adapter's terminal ({exc.strerror})",
                           where) from None
        try:
            print(bus.tty_path, flush=True)
            print(f"omr-hil: slcan adapter ({args.dialect}) on {bus.tty_path}"
                  + (f" (link {args.link})" if args.link else "")
                  + f", CAN side at {cfg.bus.bitrate} bit/s: omr-fw run -i slcan -c "
                  f"{args.link or bus.tty_path}", file=sys.stderr)
            emulator = _serve(args, (cfg, plant, rate), bus, log_file)
        finally:
            bus.shutdown()
    finally:
        if log_file is not None:
            log_file.close()
        if frame_log is not None:
            frame_log.stop()
    _print_final(emulator)
    st = bus.stats
    print(f"adapter: {st.frames_to_host} frames to the host, {st.frames_from_host} from it, "
          f"{st.overrun_drops} dropped (host not reading), {st.bitrate_mismatch_drops} not "
          f"exchanged (wrong bitrate), {st.opens} opens, {st.refused} commands refused")
    return 0


def _open_frame_log(path: str | None) -> Any:
    if path is None:
        return None
    try:
        return can.Logger(path)
    except (ValueError, OSError) as exc:
        raise UsageError(f"cannot log frames to this file ({exc})", f"--frame-log {path}") \
            from None


def _serve(args: argparse.Namespace, loaded: tuple[Config, PlantConfig, float], bus: Any,
           log_file: TextIO | None) -> Emulator:
    """Run the emulator on ``bus`` in real time until a signal or ``--duration``.

    After the last step the commands that arrived meanwhile are applied, so that the final
    state printed (enabled or not, setpoints in force) includes a disable sent just before
    the stop.
    """
    cfg, plant, rate = loaded
    emulator = Emulator(cfg, plant, bus, rate_hz=rate, initial_pose=_start_pose(args, cfg),
                        seed=args.seed, db=load_dbc_for(cfg.bus))
    print(f"omr-hil: emulating on {bus.channel_info} (plant {args.plant}, seed "
          f"{args.seed}, motor timeout {emulator.motor_timeout_s:g} s); "
          f"{'Ctrl-C' if args.duration is None else f'{args.duration:g} s'} to stop",
          file=sys.stderr)
    stop = threading.Event()
    log = TruthLog(log_file) if log_file is not None else None
    with _stop_on_signals(stop):
        result = run_realtime(emulator, duration_s=args.duration, stop=stop,
                              step_s=args.step, truth_log=log)
        with contextlib.suppress(can.CanError, OSError):   # a dead bus: report what we have
            emulator.receive()
    print(f"simulated {result.simulated_s:.3f} s in {result.wall_s:.3f} s "
          f"({result.late_steps} late steps)")
    return emulator


def _print_final(emulator: Emulator) -> None:
    for key, value in snapshot(emulator.stats).items():
        print(f"{key}: {value}")
    sp = " ".join(f"{w:g}" for w in emulator.setpoints_rad_s)
    print(f"final: motors {'enabled' if emulator.enabled else 'disabled'}, setpoints in force "
          f"[rad/s]: {sp}")


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``omr-hil``; returns the process exit code (errors as ``omr-fw`` reports them)."""
    return run_parser(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
