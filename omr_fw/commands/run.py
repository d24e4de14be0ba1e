"""``omr-fw run``: the firmware on a CAN bus, in real time, until a signal stops it.

On target this is all that runs: it loads baked tables (never bakes: that is the workstation's
job), the DBC and the config, opens the bus as python-can does, prints what it is about to do
(config, tables header, bus load), then ticks on absolute deadlines. SIGINT, SIGTERM and any
exception end in :meth:`Firmware.shutdown`: zero setpoints and disable are sent, the traffic log
and the black box are closed, then it exits.

The first SIGINT/SIGTERM ends the loop at the next tick. A further one aborts the tick only when
the loop has not come round to its stop check for :data:`~omr_fw.reaction_times.STUCK_S` (a
tick stuck in Python code; :class:`~omr_fw.runtime.signals.StopRequest`), which still ends in
the shutdown, exit 130; two quick Ctrl-C presses just stop (exit 0). Once
the shutdown has begun, no signal can cut it short: :meth:`Firmware.shutdown` defers them until
zero setpoints, disable and the black box are out (:mod:`omr_fw.runtime.signals`), and this
command's handler then only records them.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import Any

from omr_fw.commands._common import (
    add_bus_args,
    add_config_args,
    at_source,
    check_problems,
    check_seconds,
    config_from_args,
    describe_config,
)
from omr_fw.config import Config, replace, resolve_timeouts
from omr_fw.config_check import problems, tables_problems
from omr_fw.errors import TablesError, UsageError
from omr_fw.protocol.busload import bus_load, motor_traffic
from omr_fw.protocol.dbc import (
    dbc_identity_of,
    dbc_sha256_of,
    dbc_version,
    load_dbc_for,
    source_cycles,
)
from omr_fw.runtime.signals import StopRequest

#: Longest ``--duration`` [s] (a year); without the flag the firmware runs until a signal.
MAX_DURATION_S = 365 * 86400.0


def add_subparser(subparsers: Any) -> None:
    """Register ``run``."""
    parser = subparsers.add_parser(
        "run", help="run the firmware on a CAN bus in real time",
        description="Run the controller loop on a CAN bus (SocketCAN by default) with baked "
                    "tables. Stops with zero setpoints and disabled motors on SIGINT/SIGTERM.")
    add_bus_args(parser)
    add_config_args(parser)
    parser.add_argument("--tables", metavar="FILE",
                        help="baked tables (default: $OMR_FW_TABLES, else "
                             "$XDG_DATA_HOME/omr-fw/tables.omrt)")
    parser.add_argument("--log", metavar="FILE",
                        help="log bus traffic with python-can's loggers (.blf, .asc, .log): "
                             "received frames as Rx, sent ones as Tx with their send time, "
                             "on the channel opened")
    parser.add_argument("--autostart", action="store_true",
                        help="start the mission by itself once pose and feedback are fresh "
                             "(says what it waits for, and at exit why it never started)")
    parser.add_argument("--assume-at-start", action="store_true",
                        help="with --autostart: the Start states that the robot stands at the "
                             "trajectory's start (StartAtStartPose), required with pose.source "
                             "= odometry, where the firmware cannot know")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop (as on SIGTERM) after S seconds")
    parser.add_argument("--exit-on-finish", action="store_true",
                        help="exit when the mission has finished")
    parser.add_argument("--blackbox", metavar="FILE",
                        help="black-box exit dump (default: [runtime] blackbox_dir/"
                             "blackbox-<start time>.csv); each fault's dump goes beside it, "
                             "<stem>-fault-t<loop time>s-<fault>.csv; files are never "
                             "overwritten or written through a symlink; a name ending in .mcap "
                             "writes MCAP for Foxglove instead (needs omr-fw[telemetry])")
    parser.add_argument("--record", metavar="FILE.mcap",
                        help="record the firmware's state as MCAP for Foxglove, in wall time, "
                             "from a thread of its own (the loop never waits: ticks a stalled "
                             "writer cannot take are dropped and counted in the stop line; "
                             "needs omr-fw[telemetry])")
    parser.add_argument("--foxglove", nargs="?", const="", metavar="ADDR:PORT",
                        help="serve the --record topics live over Foxglove's WebSocket "
                             "protocol (default 127.0.0.1:8765; only the address given is "
                             "bound), from the same writer thread: the loop never waits for a "
                             "viewer (needs omr-fw[telemetry])")
    parser.add_argument("--kernel-filter", action=argparse.BooleanOptionalAction, default=False,
                        help="receive only the frames the DBC addresses to the firmware (wheel "
                             "feedback, pose, host command): filtered in the kernel on "
                             "SocketCAN, in python-can elsewhere; foreign frames then never "
                             "reach the rejection counters (default: off)")
    parser.set_defaults(func=_run)


def _load_tables(args: argparse.Namespace, cfg: Config) -> Any:
    from omr_fw.table_checks import check_tables_plausible
    from omr_fw.tables import check_tables_match, default_tables_path, read_tables

    path = Path(args.tables) if args.tables else default_tables_path()
    if not path.exists():
        hint = "omr-fw bake-tables" + (f" --config {args.config}" if args.config else "")
        if args.tables:
            hint += f" -o {path}"
        raise TablesError(f"no tables file; bake them on a workstation with `{hint}` and copy "
                          "the file here", str(path))
    tables = read_tables(path)
    check_tables_match(tables, cfg, str(path))
    check_tables_plausible(tables, cfg, str(path))
    return tables, path


def _startup_report(cfg: Config, tables: Any, path: Path, db: Any, *, interface: str,
                    channel: str, bitrate: int) -> None:
    tmo = resolve_timeouts(cfg, source_cycles(db))
    c = cfg.controller
    print(f"omr-fw run: {c.rate_hz:g} Hz, ζ = {c.zeta:g}, g = {c.g:g}, pose source "
          f"{cfg.pose.source}, feedforward {c.feedforward}", file=sys.stderr)
    print(f"  timeouts: pose {tmo.pose_s:g} s ({tmo.pose_ticks} ticks), feedback "
          f"{tmo.feedback_s:g} s ({tmo.feedback_ticks} ticks), motors {tmo.motor_cmd_s:g} s",
          file=sys.stderr)
    h = tables.header
    print(f"  tables: {path} — {tables.n_rows} rows at {tables.rate_hz:g} Hz, "
          f"{tables.duration_s:.3f} s, max wheel speed {h.get('max_wheel_speed_rad_s', 0):.2f} "
          f"rad/s, baked by omr-fw {h.get('tool_version', '?')}", file=sys.stderr)
    ident = dbc_identity_of(db)
    print(f"  DBC: OmrDbcVersion {dbc_version(db)}, "
          f"{ident.describe() if ident else 'identity unknown'}; tables baked against "
          f"{h.get('dbc_sha256') or 'a DBC they do not record'}", file=sys.stderr)
    if cfg.unsafe.allow:
        print(f"warning: safety bounds lifted by [unsafe] allow: {', '.join(cfg.unsafe.allow)}",
              file=sys.stderr)
    load = bus_load(db, c.rate_hz, bitrate, motor_traffic(cfg, db))
    print(f"  bus: {interface} {channel} at {bitrate} bit/s, load {load.fraction:.1%} "
          f"({load.frames_per_s:.0f} frames/s, worst-case stuffing)", file=sys.stderr)


def _run(args: argparse.Namespace) -> int:
    import can

    from omr_fw.busio import describe_filters, firmware_rx_filters, open_bus, resolve_bus
    from omr_fw.runtime.blackbox import check_writable
    from omr_fw.runtime.deploy_opts import apply_deploy_options
    from omr_fw.runtime.firmware import Firmware
    from omr_fw.tables import check_tables_dbc

    check_seconds(args.duration, "--duration", high_s=MAX_DURATION_S)
    serve = None
    if args.foxglove is not None:
        from omr_fw.telemetry.live import parse_address

        serve = parse_address(args.foxglove)
    mcap_blackbox = bool(args.blackbox) and Path(args.blackbox).suffix == ".mcap"
    if args.record or serve is not None or mcap_blackbox:
        from omr_fw.telemetry.recording import require_sdk

        require_sdk("--record" if args.record else "--foxglove" if serve else "--blackbox")
    cfg = config_from_args(args)
    if args.assume_at_start and not args.autostart:
        raise UsageError("only with --autostart (host start --at-start is its counterpart "
                         "for a supervisor)", "--assume-at-start")
    if args.autostart and not args.assume_at_start and cfg.pose.source == "odometry":
        raise UsageError("pose.source = odometry has no absolute pose to check the start "
                         "against: add --assume-at-start to state that the robot stands at "
                         "the trajectory's start", "--autostart")
    db = load_dbc_for(cfg.bus)
    settings = resolve_bus(args.interface, args.channel, args.bitrate, cfg.bus)
    on_bus = replace(cfg, "bus", interface=settings.interface, bitrate=settings.bitrate)
    where = at_source(args.config or "defaults")
    check_problems(problems(on_bus, db), where)
    tables, path = _load_tables(args, cfg)
    check_tables_dbc(tables, dbc_sha256_of(db), str(path))
    check_problems(tables_problems(cfg, tables), where)
    filters = firmware_rx_filters(db) if args.kernel_filter else None
    bus = open_bus(args.interface, args.channel, args.bitrate, cfg.bus, filters)
    interface = str(getattr(bus, "_omr_interface", args.interface or cfg.bus.interface or "?"))
    channel = str(getattr(bus, "channel_info", args.channel or cfg.bus.channel))
    logger = None
    try:
        _startup_report(cfg, tables, path, db, interface=interface, channel=channel,
                        bitrate=args.bitrate or cfg.bus.bitrate)
        print(f"  config: {describe_config(args)}", file=sys.stderr)
        print(f"  receive filter: {describe_filters(bus, filters) if filters else 'none'}",
              file=sys.stderr)
        if args.log:
            try:
                logger = can.Logger(args.log)
            except (ValueError, OSError) as exc:
                raise UsageError(f"cannot log to this file ({exc})", f"--log {args.log}") \
                    from None
        bb = args.blackbox or str(Path(cfg.runtime.blackbox_dir) /
                                  time.strftime("blackbox-%Y%m%d-%H%M%S.csv"))
        problem = check_writable(bb)
        print(f"  black box: {bb}" if problem is None else
              f"warning: the black box cannot be written: {problem}, {bb}", file=sys.stderr)
        fw = Firmware(cfg, tables, bus, db=db, logger=logger, blackbox_path=bb,
                      log_channel=_log_channel(args, cfg, channel))
        start_up = getattr(fw.motors, "start_up", None)
        if start_up is not None:        # a backend whose drives are configured over the bus
            print("  motors: configuring the drives", file=sys.stderr)
            start_up(bus)
        if args.autostart:
            fw.request_autostart(at_start=args.assume_at_start)
        rt = cfg.runtime
        for res in apply_deploy_options(realtime_priority=rt.realtime_priority,
                                        cpu_affinity=rt.cpu_affinity, gc_freeze=rt.gc_freeze,
                                        mlockall=rt.mlockall):
            print(f"  {'ok' if res.applied else 'warning'}: {res.message}", file=sys.stderr)
        recorder = None
        if args.record or serve is not None:
            from omr_fw.telemetry.background import open_recorder

            recorder = open_recorder(args.record, fw, period_ns=round(cfg.period_s * 1e9),
                                     t0_ns=time.time_ns(), serve=serve)
            if recorder.url:
                print(f"  foxglove: serving on {recorder.url}", file=sys.stderr, flush=True)
        return _loop(fw, cfg, args, recorder)
    finally:
        if logger is not None:
            logger.stop()
        _close_bus(bus)


def _log_channel(args: argparse.Namespace, cfg: Config, fallback: str) -> str:
    """The channel the traffic log names: the one opened (``can0``, ``/dev/ttyACM0``)."""
    from omr_fw.busio import resolve_bus
    from omr_fw.errors import BusError

    try:
        return resolve_bus(args.interface, args.channel, args.bitrate, cfg.bus).channel
    except BusError:
        return fallback


def _close_bus(bus: Any) -> None:
    """Close the bus; a failure is reported, not raised (the safe stop went out before).

    A serial adapter unplugged, or its tty gone, makes python-can's slcan ``shutdown`` fail
    writing its close command: nothing is left to send then, and a traceback would hide the
    firmware's own stop line.
    """
    import can

    try:
        bus.shutdown()
    except (can.CanError, OSError) as exc:
        print(f"warning: closing the bus failed ({exc})", file=sys.stderr)


def _loop(fw: Any, cfg: Config, args: argparse.Namespace, recorder: Any = None) -> int:
    from omr_fw.runtime.clock import RealTimeClock
    from omr_fw.runtime.states import State

    stop = StopRequest()
    old_int = signal.signal(signal.SIGINT, stop)
    old_term = signal.signal(signal.SIGTERM, stop)
    clock = RealTimeClock(cfg.period_s)
    end_tick = None if args.duration is None else round(args.duration * cfg.controller.rate_hz)
    started = False
    waiting = 0
    running = State.RUNNING
    try:
        clock.start()
        if recorder is not None:
            recorder.t0_ns = time.time_ns()     # tick k: this wall time + k periods
        print("running; SIGINT or SIGTERM stops with zero setpoints and disabled motors",
              file=sys.stderr)
        while not stop.requested:
            k = clock.wait_next()
            if end_tick is not None and k >= end_tick:
                break
            fw.tick(k)
            st = fw.status()
            state = st.state
            if recorder is not None:
                recorder.submit(k, st)
            if not started:
                started = state == running
                waits = fw.autostart_wait()
                if waits != waiting:
                    waiting = waits
                    if waits:
                        print(f"autostart: waiting for {fw.describe_wait(waits)}",
                              file=sys.stderr)
            if args.exit_on_finish and state == State.FINISHED:
                break
    finally:
        stop.stopping = True        # first: from here on a signal cannot interrupt the stop
        fw.shutdown()
        st = fw.status()
        line = stop_line(fw, st.overruns)
        if recorder is not None:
            recorder.close()
            line += f", {recorder.describe(args.record or recorder.url)}"
        print(line, file=sys.stderr)
        if st.blackbox_error:
            print(f"warning: the black box was not written ({st.blackbox_error})",
                  file=sys.stderr)
        if args.autostart and not started:
            print(f"autostart: never started: {_never_started(fw)}", file=sys.stderr)
        # Last: a signal during the lines above is only counted, and does not cut them short.
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    return 0


def stop_line(fw: Any, overruns: int) -> str:
    """The stop line of a run: where it stopped, and the counts that tell a slow host from a bug.

    Rejected frames are given by reason (the inbox's counters), because the reason is the
    diagnosis: a loop that stalled loses frames in the receive queue, which shows as
    ``wrong_sequence`` and ``syncing``, whereas ``bad_crc`` or ``repeated`` point at a sender.
    The overruns (ticks the loop skipped because it was a whole period late) are given beside
    them, so that a rejection can be set against the stalls that explain it. The other nonzero
    counters (halves without a partner, receive errors, own echoes) follow as
    extra counts. Under a MotorFault the line ends with the controllers' own report of it
    (which wheel, which error), as it was when the fault latched; after a Start the arming
    timeout refused, with why the motors were not enabled (which drive, which state).
    """
    from omr_fw.protocol.e2e import RxStatus

    reasons = {s.name.lower() for s in RxStatus if s != RxStatus.OK}
    counters = fw.inbox.counters
    by_reason = [f"{k} {v}" for k, v in counters.items() if k in reasons and v]
    extra = [f"{k} {v}" for k, v in counters.items() if k not in reasons and v]
    line = (f"stopped at tick {fw.tick_index}: state {fw.sm.state.name}, fault "
            f"{fw.sm.fault.name}, overruns {overruns}, frames sent {fw.frames_tx}, received "
            f"frames rejected {fw.inbox.rejected_total}")
    if by_reason:
        line += f" ({', '.join(by_reason)})"
    if extra:
        line += f", extra counts ({', '.join(extra)})"
    if fw.blackbox_written:
        line += f", black box {fw.blackbox_written}"
    st = fw.status()
    if st.motor_fault_detail:
        line += f"; motor fault: {st.motor_fault_detail}"
    if st.not_enabled_detail:
        line += f"; motors not enabled: {st.not_enabled_detail}"
    return line


def _never_started(fw: Any) -> str:
    """Why an ``--autostart`` run never reached RUNNING, for the last line of the run."""
    if fw.autostart_pending:
        bits = fw.autostart_wait()
        return (f"still waiting for {fw.describe_wait(bits)}" if bits
                else "stopped before its first tick")
    st = fw.status()
    if st.not_enabled_detail:
        return f"the Start was refused ({st.refusal.name}: {st.not_enabled_detail})"
    if st.refusal.name != "NONE":
        return f"the Start was refused ({st.refusal.name})"
    return f"the Start led to state {st.state.name} (fault {st.fault.name})"
