"""``omr-fw host ...``: be the supervisor on the bus: send HostCommand frames, watch the firmware.

Each command frame is E2E protected like every frame (CRC with the data ID of its counter). A
new ``omr-fw host`` process starts its counter at ``--counter`` (default 0); the firmware's host
counter rule (:mod:`omr_fw.protocol.host_link`) accepts the first frame of a new sender session,
so separate runs need no shared state. ``start --at-start`` sends StartAtStartPose instead of
Start: the operator's assertion that the robot stands at the trajectory's start, the only Start
a firmware without an absolute pose (``pose.source = "odometry"``) accepts. ``estop`` sends its
frame twice by default, with consecutive counters, so that a counter collision with another
sender cannot swallow it. ``hold`` (:mod:`omr_fw.commands._host_hold`) keeps a robot with a host
deadman running; ``drive`` (:mod:`omr_fw.commands._host_drive`) drives it in velocity mode.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import can

from omr_fw.busio import BusSettings, open_settings, resolve_bus
from omr_fw.commands._common import add_bus_args, add_config_args, check_seconds, config_from_args
from omr_fw.commands._host_drive import add_drive_parser
from omr_fw.commands._host_hold import add_hold_parser
from omr_fw.commands._host_watch_plot import add_plot_args, open_watch_plot
from omr_fw.errors import BusError, UsageError
from omr_fw.protocol.codec import build_codecs
from omr_fw.protocol.dbc import dbc_version, load_dbc_for
from omr_fw.protocol.e2e import COUNTER_MODULUS, RxStatus
from omr_fw.protocol.host_link import FirmwareStatusReceiver, HostCommandTransmitter

#: CLI action -> Host_Command value-table name in the DBC.
ACTIONS = {"start": "Start", "stop": "Stop", "estop": "EmergencyStop", "reset": "Reset",
           "heartbeat": "Heartbeat", "pause": "Pause", "resume": "Resume",
           "go-to-start": "GoToStart"}
#: Frames sent per run when --repeat is not given.
DEFAULT_REPEAT = {"estop": 2}
SEND_TIMEOUT_S = 1.0
#: Longest ``--interval`` between frames [s].
MAX_INTERVAL_S = 3600.0
#: Longest ``watch --timeout`` [s] (a day).
MAX_TIMEOUT_S = 86400.0
#: How long one ``recv`` waits before the watch loop looks at its timeout again [s].
RECV_POLL_S = 0.1


def add_subparser(subparsers: Any) -> None:
    """Register ``host`` and its actions."""
    parser = subparsers.add_parser(
        "host", help="act as the supervisor: send a command or watch the firmware's status",
        description="Send E2E-protected HostCommand frames, or print FwStatus/FwTelemetry.")
    actions = parser.add_subparsers(title="actions", dest="action", metavar="ACTION",
                                    required=True)
    for action, choice in ACTIONS.items():
        sub = actions.add_parser(action, help=f"send HostCommand {choice}")
        add_bus_args(sub)
        add_config_args(sub)
        sub.add_argument("--counter", type=int, default=0, metavar="N",
                         help="E2E alive counter of the first frame, 0..15 (default 0; +1 per "
                              "frame)")
        sub.add_argument("--repeat", type=int, default=DEFAULT_REPEAT.get(action, 1),
                         metavar="N", help="frames to send, counter +1 each; 0 = until Ctrl-C "
                                           f"(default {DEFAULT_REPEAT.get(action, 1)})")
        sub.add_argument("--interval", type=float, default=0.1, metavar="S",
                         help="seconds between frames (default 0.1)")
        if action == "start":
            sub.add_argument("--at-start", action="store_true",
                             help="send StartAtStartPose: assert that the robot stands at the "
                                  "trajectory's start (required with pose.source = odometry, "
                                  "where the firmware cannot know; with a pose source the "
                                  "measured pose is still checked)")
        sub.set_defaults(func=_send, choice=choice)
    add_hold_parser(actions, _add_common)
    add_drive_parser(actions, _add_common)
    watch = actions.add_parser("watch", help="print FwStatus, FwTelemetry, FwPose and "
                                             "FwVelocity, one line each")
    add_bus_args(watch)
    add_config_args(watch)
    watch.add_argument("--count", type=int, metavar="N", help="stop after N frames")
    watch.add_argument("--timeout", type=float, metavar="S",
                       help="fail when no FwStatus/FwTelemetry frame arrives for S seconds")
    add_plot_args(watch)
    watch.set_defaults(func=_watch)


def _add_common(parser: argparse.ArgumentParser) -> None:
    add_bus_args(parser)
    add_config_args(parser)


def bus_and_dbc_of(args: argparse.Namespace) -> tuple[BusSettings, Any]:
    """The bus of ``-i/-c/-b`` over the configuration's ``[bus]``, and the DBC it names."""
    cfg = config_from_args(args)
    return (resolve_bus(args.interface, args.channel, args.bitrate, cfg.bus),
            load_dbc_for(cfg.bus))


def _send(args: argparse.Namespace) -> int:
    if not 0 <= args.counter < COUNTER_MODULUS:
        raise UsageError(f"counter must be 0..15, got {args.counter}", "flag --counter")
    if args.repeat < 0:
        raise UsageError(f"repeat must be >= 0, got {args.repeat}", "flag --repeat")
    check_seconds(args.interval, "flag --interval", high_s=MAX_INTERVAL_S, zero_ok=True)
    settings, db = bus_and_dbc_of(args)
    tx = HostCommandTransmitter(db, first_counter=args.counter)
    choice = "StartAtStartPose" if getattr(args, "at_start", False) else args.choice
    code = {name: value for value, name in tx.codes.names.items()}[choice]
    bus = open_settings(settings)
    try:
        sent = 0
        while args.repeat == 0 or sent < args.repeat:
            if sent:
                time.sleep(args.interval)
            counter = tx.counter
            frame_id, data = tx.command_frame(code)
            try:
                bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False),
                         timeout=SEND_TIMEOUT_S)
            except can.CanError as exc:
                raise BusError(f"cannot send HostCommand ({exc})", settings.where) from exc
            print(f"sent HostCommand {choice} counter={counter} id=0x{frame_id:03X} "
                  f"data={data.hex(' ')} on {settings}", flush=True)
            sent += 1
    finally:
        bus.shutdown()
    return 0


def _watch(args: argparse.Namespace) -> int:
    if args.count is not None and args.count < 1:
        raise UsageError(f"count must be >= 1, got {args.count}", "flag --count")
    check_seconds(args.timeout, "flag --timeout", high_s=MAX_TIMEOUT_S)
    settings, db = bus_and_dbc_of(args)
    rx = FirmwareStatusReceiver(db, build_codecs(db))
    ours = dbc_version(db)
    plot = open_watch_plot(args, time.monotonic)
    bus = open_settings(settings)
    try:
        lines = 0
        last_rx = time.monotonic()
        while args.count is None or lines < args.count:
            if plot is not None and not plot.redraw_if_due():
                break
            msg = bus.recv(timeout=RECV_POLL_S)
            now = time.monotonic()
            if msg is None or msg.arbitration_id not in rx.frame_ids or msg.is_extended_id \
                    or msg.is_remote_frame or msg.is_error_frame:
                if args.timeout is not None and now - last_rx > args.timeout:
                    raise BusError(f"no FwStatus/FwTelemetry frame for {args.timeout:g} s",
                                   settings.where)
                continue
            last_rx = now
            status = rx.accept(msg.arbitration_id, msg.data, lines)
            print(_line(rx, status, ours), flush=True)
            if plot is not None and not status:
                plot.frame(rx.last_name, rx.values[rx.last_name], rx.label)
            lines += 1
    finally:
        bus.shutdown()
        if plot is not None:
            plot.close()
    return 0


def _line(rx: FirmwareStatusReceiver, status: int, ours: int | None) -> str:
    """One line per frame: decoded values, or why the frame was rejected."""
    name = f"{rx.last_name:<11}"
    if status:
        return f"{name} rejected: {RxStatus(status).name.lower()}"
    if rx.last_name == "FwStatus":
        s = rx.status
        version = int(s["Fw_DbcVersion"])
        mismatch = "" if version == ours else f" (this tool speaks {ours})"
        return (f"{name} state={rx.label('Fw_State', s['Fw_State'])} "
                f"fault={rx.label('Fw_FaultCode', s['Fw_FaultCode'])} "
                f"refusal={rx.label('Fw_StartRefusal', s['Fw_StartRefusal'])} "
                f"tick={int(s['Fw_Tick'])} dbc={version}{mismatch}")
    if rx.last_name == "FwPose":
        p = rx.pose
        return (f"{name} x={p['Fw_PoseX']:.3f} m y={p['Fw_PoseY']:.3f} m "
                f"phi={p['Fw_PosePhi']:.4f} rad")
    if rx.last_name == "FwVelocity":
        v = rx.velocity
        return (f"{name} vx={v['Fw_Vx']:.3f} m/s vy={v['Fw_Vy']:.3f} m/s "
                f"omega={v['Fw_Omega']:.3f} rad/s")
    t = rx.telemetry
    return (f"{name} pos_err={t['Fw_PosErr']:.4f} m heading_err={t['Fw_HeadingErr']:.3f} deg "
            f"progress={t['Fw_Progress']:.1f} % overruns={int(t['Fw_Overruns'])}")
