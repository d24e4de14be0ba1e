"""``omr-fw sim``: the whole mission through firmware and emulator, in lockstep, with a report.

It lives beside the SIL harness it runs and reaches ``omr-fw`` through the ``omr_fw.commands``
entry points (:mod:`omr_fw.cli`), so the firmware package never imports the emulator; the
harness itself loads only when the command runs. It bakes the tables in memory from the
effective configuration (or loads ``--tables``, refusing ones baked for another rate or config),
runs the trajectory on a named or custom plant and prints the paper's figures beside this run's.
Faults are injected by name (``--inject``, ``--list-faults``: :mod:`hil.faults`); the report's
``faults`` list says what each one caused.

The exit code says what the run came to (:mod:`hil.outcome`, table in the help's epilog): 0 when
the mission finished or every injected fault got its expected reaction, 6-9 for a run that
faulted, never started, reacted otherwise than expected or ended early, with the reason as the
last line (``error: ...``). The paper's figures are printed beside a run that finished only.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from hil.outcome import EXIT_CODE_HELP, EXIT_CODES
from omr_fw.cli_options import add_config_args, check_seed, config_with_design_and_rate
from omr_fw.config import DESIGNS, Config
from omr_fw.errors import UsageError
from omr_fw.telemetry.live import DEFAULT_ADDRESS, parse_address


def add_subparser(subparsers: Any) -> None:
    """Register ``sim``."""
    parser = subparsers.add_parser(
        "sim", help="simulate the mission: firmware + emulator in lockstep, with a report",
        description="Run the firmware against the motor/odometry emulator on python-can's "
                    "virtual bus, in lockstep on a simulated clock, and report the tracking "
                    "errors against the ground truth.",
        epilog=EXIT_CODE_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_args(parser)
    parser.add_argument("--plant", default="default", metavar="ideal|default|FILE",
                        help="plant: a named one or a TOML file with a [plant] table "
                             "(default: default); knobs also as --set plant.KEY=VALUE")
    parser.add_argument("--rate", type=float, metavar="HZ",
                        help="loop rate (overrides controller.rate_hz)")
    parser.add_argument("--tables", metavar="FILE",
                        help="use these baked tables instead of baking in memory")
    parser.add_argument("--seed", type=int, default=0, metavar="N",
                        help="seed of the plant's noise (default 0)")
    parser.add_argument("--log", metavar="FILE",
                        help="log the firmware's bus traffic with python-can's loggers (.blf, "
                             ".asc, .log), stamped with simulated time from 0: received frames "
                             "Rx, sent ones Tx")
    parser.add_argument("--record", metavar="FILE.mcap",
                        help="record the run as MCAP in simulated time for Foxglove: raw CAN "
                             "frames, poses (estimate, reference, truth), the path, wheels, "
                             "errors, counters, state log (needs omr-fw[telemetry])")
    parser.add_argument("--foxglove", nargs="?", const="", metavar="ADDR:PORT",
                        help="serve the --record topics live over Foxglove's WebSocket "
                             f"protocol (default {DEFAULT_ADDRESS}; port 0 picks a free one; "
                             "needs omr-fw[telemetry])")
    parser.add_argument("--realtime", action="store_true",
                        help="with --foxglove: pace the run to real time (one loop period of "
                             "wall time per tick), so the live view moves at the robot's speed")
    parser.add_argument("--plot", metavar="DIR", help="write PNG figures to DIR (matplotlib)")
    parser.add_argument("--json", action="store_true",
                        help="print the report as one JSON object on one line of stdout")
    parser.add_argument("--list-plant", action="store_true",
                        help="list every plant knob with unit, default and meaning, and exit")
    parser.add_argument("--inject", action="append", default=[],
                        metavar="NAME[:at=S,for=S,KEY=VALUE,...]",
                        help="inject a fault (repeatable); the report's faults list says what "
                             "it caused; see --list-faults")
    parser.add_argument("--design", choices=DESIGNS,
                        help="controller design (controller.design; applied after --config, "
                             "before --set)")
    parser.add_argument("--compare", action="store_true",
                        help="run the paper's and the improved design on the same plant and "
                             "print them side by side with the paper's reported figures")
    parser.add_argument("--go-to-start", action="store_true",
                        help="no autostart: a host sends GoToStart, then Start once the robot "
                             "is there (set [go_to_start] enabled = true and put the robot "
                             "off its start with --set plant.start_offset_x_m=...)")
    parser.add_argument("--list-faults", action="store_true",
                        help="list every fault with its parameters and expected reaction, and "
                             "exit")
    parser.set_defaults(func=_sim)


def _sim(args: argparse.Namespace) -> int:
    from hil.plant_config import describe_knobs, load_plant

    if args.list_plant:
        print(describe_knobs())
        return 0
    from hil.faults import describe_faults, parse_injection

    if args.list_faults:
        print(describe_faults())
        return 0
    check_seed(args.seed)
    inject = [parse_injection(text) for text in args.inject]
    cfg = config_with_design_and_rate(args)
    plant = load_plant(args.plant, list(args.overrides))
    _check_problems(cfg, plant, args)
    if args.compare:
        if args.tables or args.plot or args.log or args.record or args.foxglove or inject \
                or args.go_to_start:
            raise UsageError("bakes and runs both designs itself: no --tables, --plot, --log, "
                             "--record, --foxglove, --inject or --go-to-start with it",
                             "--compare")
        from hil.compare import compare, format_compare

        both = compare(cfg, plant, seed=args.seed, plant_name=str(args.plant))
        print(json.dumps(both, sort_keys=True) if args.json else format_compare(both))
        failed = [(name, r) for name, r in both["designs"].items()
                  if _exit_code(r["outcome"]) != 0]
        if failed:
            name, r = failed[0]
            return _fail(f"{name} design: {r['outcome_reason']}", r["outcome"])
        return 0
    tables = _tables(args, cfg)
    _check_injections(inject, cfg, tables)
    _print_bus_load(cfg)
    if args.plot:
        _check_matplotlib()
    recorder = _recorder(args, tables, cfg)
    logger = _logger(args.log)
    progress = _progress_bar() if sys.stderr.isatty() and not args.json else None
    from hil.sil import run_sil

    try:
        result = run_sil(cfg, plant, tables, seed=args.seed, plant_name=str(args.plant),
                         logger=logger, record_series=bool(args.plot), progress=progress,
                         inject=inject,
                         observer=None if recorder is None else recorder.observe,
                         instrument=None if recorder is None else recorder.instrument,
                         go_to_start=args.go_to_start)
    finally:
        if logger is not None:
            logger.stop()
        if recorder is not None:
            recorder.close()
    if args.record is not None:
        print(f"recorded the run to {args.record}", file=sys.stderr)
    report = result.report
    if args.plot and result.series is not None:
        from hil.plots import run_context, write_plots

        written = write_plots(result.series, args.plot,
                              run_context(cfg, tables, str(args.plant)))
        print(f"wrote {len(written)} figures to {args.plot}", file=sys.stderr)
    if args.json:
        print(json.dumps(report, sort_keys=True))
    else:
        print(format_report(report, papers_mission=_is_papers_mission(cfg)))
    if _exit_code(report["outcome"]) != 0:
        return _fail(report["outcome_reason"], report["outcome"])
    return 0


def _is_papers_mission(cfg: Config) -> bool:
    """Whether this is the paper's robot on the paper's path at its speed.

    Only then are the paper's figures a comparison rather than noise beside another robot's run.
    """
    paper = Config()
    return bool(cfg.robot == paper.robot
                and cfg.trajectory.control_points_m == paper.trajectory.control_points_m
                and not cfg.trajectory.segments_m and not cfg.trajectory.waypoints
                and cfg.trajectory.speed_limit_m_s == paper.trajectory.speed_limit_m_s)


def _exit_code(outcome: str) -> int:
    return EXIT_CODES[outcome]


def _fail(reason: str, outcome: str) -> int:
    """Print the reason as the run's last line (after the report) and return the exit code."""
    sys.stdout.flush()
    print(f"error: {reason}, omr-fw sim (outcome {outcome})", file=sys.stderr)
    return _exit_code(outcome)


def _tables(args: argparse.Namespace, cfg: Config) -> Any:
    from omr_fw.protocol.dbc import dbc_sha256_of, load_dbc_for
    from omr_fw.table_checks import check_tables_plausible
    from omr_fw.tables import check_tables_dbc, check_tables_match, read_tables

    if args.tables:
        tables = read_tables(args.tables)
        check_tables_match(tables, cfg, args.tables)
        check_tables_dbc(tables, dbc_sha256_of(load_dbc_for(cfg.bus)), args.tables)
        check_tables_plausible(tables, cfg, args.tables)
        return tables
    from omr_fw.bake import bake

    return bake(cfg)


def _check_problems(cfg: Config, plant: Any, args: argparse.Namespace) -> None:
    """:func:`~omr_fw.config_check.problems` of the config and the plant, as ``run`` has.

    On python-can's virtual bus, where the simulation runs: the load of the real bus is only
    reported (:func:`_print_bus_load`). A plant key is named by ``plant NAME`` or ``plant FILE``.
    """
    from omr_fw.cli_options import check_problems
    from omr_fw.config import replace
    from omr_fw.config_check import VIRTUAL_INTERFACE, problems
    from omr_fw.protocol.dbc import load_dbc_for

    config_source = args.config or "defaults"
    virtual = replace(cfg, "bus", interface=VIRTUAL_INTERFACE)
    plant_source = f"plant {args.plant}"
    check_problems(problems(virtual, load_dbc_for(cfg.bus), plant=plant),
                   lambda key: f"{plant_source if key.startswith('plant.') else config_source}: "
                               f"{key}")


def _check_injections(inject: list[Any], cfg: Config, tables: Any) -> None:
    """Every injection ends within the run of the mission (:func:`hil.faults.check_within`)."""
    from hil.faults import check_within
    from hil.sil import TAIL_S

    arming_s = cfg.runtime.arming_timeout_s + 1.0
    check_within(inject, arming_s + tables.duration_s + 2 * TAIL_S,
                 f"{arming_s:g} s of arming, the mission's {tables.duration_s:g} s and "
                 f"{2 * TAIL_S:g} s after it")


def _print_bus_load(cfg: Config) -> None:
    """The load this loop rate would put on the configured real bus.

    Reported, not enforced: the simulation itself runs on python-can's virtual bus.
    """
    from omr_fw.protocol.busload import bus_load, motor_traffic
    from omr_fw.protocol.dbc import load_dbc_for

    db = load_dbc_for(cfg.bus)
    load = bus_load(db, cfg.controller.rate_hz, cfg.bus.bitrate, motor_traffic(cfg, db))
    print(f"bus load at {cfg.controller.rate_hz:g} Hz on {cfg.bus.bitrate} bit/s: "
          f"{load.fraction:.1%} ({load.frames_per_s:.0f} frames/s, worst-case stuffing; "
          "virtual bus here, reported only)", file=sys.stderr)


def _check_matplotlib() -> None:
    try:
        import matplotlib as mpl  # noqa: F401
    except ImportError:
        raise UsageError("plots need matplotlib: pip install 'omr-fw[plot]'", "--plot") \
            from None


def _recorder(args: argparse.Namespace, tables: Any, cfg: Config) -> Any:
    """The recorder of ``--record`` and ``--foxglove`` (:mod:`hil.record`), None without them."""
    if args.realtime and args.foxglove is None:
        raise UsageError("only with --foxglove (it paces the live view)", "--realtime")
    if args.record is None and args.foxglove is None:
        return None
    serve = None if args.foxglove is None else parse_address(args.foxglove)
    from hil.record import SimRecorder
    from omr_fw.telemetry.scene import Footprint

    rec = SimRecorder(args.record, tables, round(1e9 / cfg.controller.rate_hz), serve=serve,
                      realtime=args.realtime, footprint=Footprint.of(cfg))
    if rec.url:
        print(f"serving Foxglove on {rec.url}", file=sys.stderr, flush=True)
    return rec


def _logger(path: str | None) -> Any:
    if path is None:
        return None
    import can

    try:
        return can.Logger(path)
    except (ValueError, OSError) as exc:
        raise UsageError(f"cannot log to this file ({exc})", f"--log {path}") from None


def _progress_bar() -> Any:
    def show(fraction: float) -> None:
        width = 40
        done = round(width * fraction)
        sys.stderr.write(f"\r[{'#' * done}{'.' * (width - done)}] {fraction:4.0%}")
        if fraction >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return show


def format_report(r: dict[str, Any], *, papers_mission: bool = True) -> str:
    """The human-readable report: the paper's figures beside this run's.

    ``papers_mission``: the run is the paper's robot and path; another mission's errors are not
    comparable with the paper's, and its report has no paper column.
    """
    from hil.compare import PAPER_REPORTED  # the one copy of the paper's figures

    def fmt(v: Any, unit: str, scale: float = 1.0, digits: int = 4) -> str:
        return "—" if v is None else f"{v * scale:.{digits}g} {unit}"

    rows = [
        ("max position error", PAPER_REPORTED["max_pos_err_m"], r["max_pos_err_m"], "cm", 100.0),
        ("max heading error", PAPER_REPORTED["max_heading_err_deg"], r["max_heading_err_deg"],
         "deg", 1.0),
        ("max speed error", PAPER_REPORTED["max_speed_err_m_s"], r["max_speed_err_m_s"], "m/s",
         1.0),
        ("max yaw-rate error", PAPER_REPORTED["max_yaw_rate_err_rad_s"],
         r["max_yaw_rate_err_rad_s"], "rad/s", 1.0),
    ]
    # The paper's figures beside a mission that finished only: an aborted run's errors are
    # not comparable with them.
    finished = r.get("outcome", "finished") == "finished" and papers_mission

    def paper(v: Any, unit: str, scale: float) -> str:
        return fmt(v, unit, scale) if finished else ""
    lines = [(f"plant {r['plant']}, {r['rate_hz']:g} Hz, ζ = {r['zeta']:g}, g = {r['g']:g}, "
             f"pose source {r['pose_source']}, seed {r['seed']}"),
             f"{'':22} {'paper' if finished else '':>14} {'this run':>14}"]
    lines += [f"{name:22} {paper(p, u, s):>14} {fmt(v, u, s):>14}"
              for name, p, v, u, s in rows]
    settle = r["pos_err_settle_s"]
    lines += [
        f"{'RMS position error':22} {'':>14} {fmt(r['rms_pos_err_m'], 'cm', 100.0):>14}",
        f"{'RMS heading error':22} {'':>14} {fmt(r['rms_heading_err_deg'], 'deg'):>14}",
        (f"{'settled below 1 cm':22} {'':>14} "
        f"{'never' if settle is None else f'{settle:.2f} s':>14}"),
        (f"ticks {r['ticks']} ({r['running_ticks']} running), frames sent {r['frames_tx']}, "
        f"received {r['frames_rx']}, rejected {r['frames_rejected']}"),
        (f"final state {r['final_state']} (fault {r['final_fault']}, start refusal "
        f"{r['start_refusal']}), robot speed at the end {r['final_speed_m_s']:.3g} m/s"),
        *([f"motor fault: {r['motor_fault_detail']}"] if r.get("motor_fault_detail") else []),
        *([f"motors not enabled: {r['start_refusal_detail']}"]
          if r.get("start_refusal_detail") else []),
        (f"simulated {r['sim_time_s']:.2f} s in {r['wall_s']:.2f} s of wall time "
        f"(real-time factor {r['realtime_factor']:.1f})"),
    ]
    if "go_to_start" in r:
        from hil.go_to_start_host import describe

        lines.append(describe(r["go_to_start"]))
    for f in r.get("faults", []):
        verdict = {True: "as expected", False: "NOT AS EXPECTED", None: "not judged"}[
            f["as_expected"]]
        lines.append(f"fault {f['injection']}: detected {fmt(f['detection_latency_s'], 's')} "
                     f"after ({f['detected_by'] or 'nobody'}), firmware fault "
                     f"{f['fault'] or 'none'}, stopped {fmt(f['stop_latency_s'], 's')} after; "
                     f"{verdict}")
        lines.append(f"  {f['reaction']}")
    return "\n".join(lines)
