"""Running the emulator in real time on a bus: the options, the start pose, the loop, the report.

Shared by ``omr-hil emulate`` (any python-can bus) and ``omr-hil slcan`` (behind the emulated
serial adapter). SIGINT and SIGTERM end the run; so does ``--duration``.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TextIO, TypeVar

import can

from hil.cia402.plant_side import Cia402Emulator
from hil.commands._common import add_plant_args
from hil.emulator import Emulator, snapshot
from hil.odrive.emulator import AnyEmulator, OdriveEmulator, odrive_settings
from hil.plant_config import PlantConfig, resolve_motor_timeout_s
from hil.realtime import STEP_S, run_realtime
from hil.truth_log import TruthLog
from omr_fw.cli_options import check_seed
from omr_fw.config import Config
from omr_fw.errors import UsageError
from omr_fw.protocol.dbc import load_dbc_for
from omr_fw.telemetry.live import DEFAULT_ADDRESS, DEFAULT_HOST, EMULATOR_PORT

#: The bus a sub-command opens (a python-can bus, or the emulated adapter with its counters).
B = TypeVar("B", bound=can.BusABC)
#: Largest |x| or |y| of ``--initial-pose`` [m]: within the pose frame's ±838.86 m.
MAX_START_OFFSET_M = 800.0


def nominal_start_pose(cfg: Config) -> tuple[float, float, float]:
    """Start of the configured path, the default nominal start pose.

    Its first control point, heading along the first distinct control point after it (the
    curve's tangent at u = 0). Bézier segments or waypoints: the start of their path, heading
    along its first defined tangent.
    """
    if cfg.trajectory.segments_m or cfg.trajectory.waypoints:
        from omr_fw.bake import configured_path  # noqa: PLC0415 (offline maths, lazily)
        from omr_fw.trajectory.heading import start_tangent_rad  # noqa: PLC0415

        curve = configured_path(cfg).curve
        x, y = (float(v) for v in curve.evaluate([0.0])[0])
        return (x, y, start_tangent_rad(curve))
    points = cfg.trajectory.control_points_m
    x0, y0 = points[0]
    for x1, y1 in points[1:]:
        if (x1, y1) != (x0, y0):
            return (x0, y0, math.atan2(y1 - y0, x1 - x0))
    return (x0, y0, 0.0)


def add_realtime_args(parser: argparse.ArgumentParser) -> None:
    """Options of every sub-command that runs the emulator in real time."""
    add_plant_args(parser)
    parser.add_argument("--seed", type=int, default=0, metavar="N",
                        help="noise seed (same seed, same frames; default 0)")
    parser.add_argument("--truth-log", metavar="FILE.csv",
                        help="write the ground truth every 10 ms of simulated time (one line "
                             "at a time, so it can be followed while running)")
    parser.add_argument("--record", metavar="FILE.mcap",
                        help="record the ground truth (pose, body velocity, wheel speeds) "
                             "every 10 ms of simulated time as MCAP for Foxglove (needs "
                             "omr-fw[telemetry])")
    parser.add_argument("--foxglove", nargs="?", const="", metavar="ADDR:PORT",
                        help="serve the ground truth (pose, body velocity, wheel speeds, the "
                             "robot drawn at its pose) live over Foxglove's WebSocket "
                             f"protocol (default {DEFAULT_ADDRESS}; beside a firmware's "
                             f"--foxglove on the same machine give another port, e.g. "
                             f"{DEFAULT_HOST}:{EMULATOR_PORT}; needs omr-fw[telemetry])")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after this many seconds (default: until SIGINT/SIGTERM)")
    parser.add_argument("--initial-pose", type=float, nargs=3, metavar=("X_M", "Y_M", "PHI_DEG"),
                        help="nominal start pose; default: the start of the configured path")
    parser.add_argument("--step", type=float, default=STEP_S, metavar="S",
                        help=f"real-time step (default {STEP_S:g} s)")


def check_realtime_args(args: argparse.Namespace) -> None:
    """``--duration``, ``--step``, ``--seed`` and ``--initial-pose`` in range, else UsageError."""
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


def open_truth_log(path: str | None) -> TextIO | None:
    """The ``--truth-log`` file, line-buffered; a UsageError naming it when it cannot be made."""
    if path is None:
        return None
    try:
        # Line-buffered: a test or a plot can follow the run while it goes on.
        return Path(path).open("w", encoding="utf-8", newline="", buffering=1)
    except OSError as exc:
        raise UsageError(f"cannot write the truth log ({exc.strerror})", path) from None


def run_until_stopped(args: argparse.Namespace, loaded: tuple[Config, PlantConfig, float],
                      open_bus: Callable[[], B], announce: Callable[[B], None] | None = None
                      ) -> B:
    """Open the truth log, then the bus; :func:`serve` on it; print the final state.

    The truth log and the recording first: a file that cannot be written is refused before a
    bus (or an adapter's terminal) exists. ``announce(bus)`` runs once the bus is open, before
    the emulator starts. Whatever ends the run, the bus is shut down and the files closed.
    Returns the bus, for counters of its own.
    """
    log_file = open_truth_log(args.truth_log)
    recording = None
    try:
        recording = _open_recording(getattr(args, "record", None),
                                    getattr(args, "foxglove", None), loaded[0])
        bus = open_bus()
        try:
            if announce is not None:
                announce(bus)
            emulator = serve(args, loaded, bus, log_file, recording)
        finally:
            bus.shutdown()
    finally:
        if log_file is not None:
            log_file.close()
        if recording is not None:
            recording.close()
    if recording is not None:
        where = args.record if args.record is not None else recording.url
        print(f"recorded {recording.rows} truth samples to {where}", file=sys.stderr)
    print_final(emulator)
    return bus


def build_emulator(args: argparse.Namespace, loaded: tuple[Config, PlantConfig, float],
                   bus: Any) -> tuple[AnyEmulator, float]:
    """The plant side ``[motors] protocol`` names, and its motor command timeout [s].

    ``odrive``: four CAN Simple drives set up as the configuration expects them (node IDs,
    firmware), their watchdog at the plant's motor timeout; ``cia402``: the drives the
    configuration names, answering each frame on arrival (:mod:`hil.cia402.live`), whose
    command timeout is the heartbeat consumer time the firmware writes; else the own
    protocol's emulator.
    """
    cfg, plant, rate = loaded
    pose = _start_pose(args, cfg)
    if cfg.motors.protocol == "cia402":
        from hil.cia402.live import LiveCia402Emulator  # noqa: PLC0415 (needs the cia402 extra)

        return (LiveCia402Emulator(cfg, plant, bus, initial_pose=pose, seed=args.seed,
                                   db=load_dbc_for(cfg.bus)),
                cfg.motors.cia402_heartbeat_timeout_ms / 1000.0)
    if cfg.motors.protocol == "odrive":
        timeout_s = resolve_motor_timeout_s(plant, rate, cfg)
        return OdriveEmulator(cfg, plant, bus, initial_pose=pose, seed=args.seed,
                              db=load_dbc_for(cfg.bus),
                              settings=odrive_settings(cfg, timeout_s)), timeout_s
    emulator = Emulator(cfg, plant, bus, rate_hz=rate, initial_pose=pose, seed=args.seed,
                        db=load_dbc_for(cfg.bus))
    return emulator, emulator.motor_timeout_s


def _open_recording(path: str | None, foxglove: str | None, cfg: Config) -> Any:
    """The ``--record`` file and ``--foxglove`` server (:mod:`hil.truth_record`), or None.

    The address is announced as soon as the server listens (``serving Foxglove on ws://...``),
    before the bus is opened.
    """
    if path is None and foxglove is None:
        return None
    from omr_fw.telemetry.live import parse_address  # noqa: PLC0415

    serve = None if foxglove is None else parse_address(foxglove)
    from hil.truth_record import TruthRecording  # noqa: PLC0415 (the optional extra, lazily)
    from omr_fw.telemetry.scene import Footprint  # noqa: PLC0415

    recording = TruthRecording(path, Footprint.of(cfg), serve=serve)
    if recording.url:
        print(f"serving Foxglove on {recording.url}", file=sys.stderr, flush=True)
    return recording


def serve(args: argparse.Namespace, loaded: tuple[Config, PlantConfig, float], bus: Any,
          log_file: TextIO | None, recording: Any = None) -> AnyEmulator:
    """Run the emulator on ``bus`` in real time until a signal or ``--duration``.

    After the last step the commands that arrived meanwhile are applied, so that the final
    state printed (enabled or not, setpoints in force) includes a disable sent just before
    the stop.
    """
    tap = None
    if recording is not None:   # the recording's /can/frames: every frame through the emulator
        from hil.frame_tap import FrameTap  # noqa: PLC0415

        tap = FrameTap(bus, recording.frame)
    emulator, timeout_s = build_emulator(args, loaded, bus if tap is None else tap)
    if tap is not None:
        tap.attach(emulator)
    what = ("ODrive drives, " if isinstance(emulator, OdriveEmulator) else
            "CiA 402 drives, " if isinstance(emulator, Cia402Emulator) else "")
    print(f"omr-hil: emulating on {bus.channel_info} ({what}plant {args.plant}, seed "
          f"{args.seed}, motor timeout {timeout_s:g} s); "
          f"{'Ctrl-C' if args.duration is None else f'{args.duration:g} s'} to stop",
          file=sys.stderr)
    stop = threading.Event()
    log: Any = TruthLog(log_file) if log_file is not None else None
    if recording is not None:
        from hil.truth_record import BothLogs  # noqa: PLC0415

        log = BothLogs(log, recording)
    live = emulator if isinstance(emulator, contextlib.AbstractContextManager) else \
        contextlib.nullcontext()
    with _stop_on_signals(stop):
        with live:      # the cia402 drives' listener, stopped before the last receive
            result = run_realtime(emulator, duration_s=args.duration, stop=stop,
                                  step_s=args.step, truth_log=log)
        with contextlib.suppress(can.CanError, OSError):   # a dead bus: report what we have
            emulator.receive()
    print(f"simulated {result.simulated_s:.3f} s in {result.wall_s:.3f} s "
          f"({result.late_steps} late steps)")
    return emulator


def print_final(emulator: AnyEmulator) -> None:
    """The emulator's counters, then whether the motors are enabled and the setpoints."""
    for key, value in snapshot(emulator.stats).items():
        print(f"{key}: {value}")
    sp = " ".join(f"{w:g}" for w in emulator.setpoints_rad_s)
    print(f"final: motors {'enabled' if emulator.enabled else 'disabled'}, setpoints in force "
          f"[rad/s]: {sp}")


def _start_pose(args: argparse.Namespace, cfg: Config) -> tuple[float, float, float]:
    if args.initial_pose is not None:
        x, y, deg = args.initial_pose
        return (x, y, math.radians(deg))
    return nominal_start_pose(cfg)


def stop_handler(stop: threading.Event) -> Callable[[int, Any], None]:
    """A signal handler that sets ``stop`` from another thread, never from itself.

    The handler runs in the main thread between two bytecodes, possibly while that thread is
    inside ``stop.wait()`` holding the event's (non-reentrant) lock: setting the event there
    would wait for that lock for ever. A short-lived thread takes the lock once the main
    thread lets it go.
    """
    def handler(_signum: int, _frame: Any) -> None:
        threading.Thread(target=stop.set, name="omr-hil stop", daemon=True).start()

    return handler


@contextmanager
def _stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """SIGINT and SIGTERM set ``stop`` (only the main thread may install handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    handler = stop_handler(stop)
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
