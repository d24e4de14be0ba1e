"""``omr-fw host hold``: the host deadman's other half. The robot runs while this runs.

It sends Start, then a Heartbeat every ``--interval`` seconds, and prints the firmware's state
changes (FwStatus). With ``monitor.host_heartbeat_timeout_s`` set (``deploy/install.sh`` writes
0.5 s into the robot's configuration) the firmware faults HostTimeout (zero setpoints, motors
disabled) when the heartbeats stop, so a host that dies, hangs or loses the bus stops the robot
within the timeout. Ctrl-C, SIGTERM or ``--duration`` end the hold with Stop (sent twice, with
consecutive counters, as ``estop`` is) and exit 0.

The hold also ends by itself, with Stop, when the firmware reports what a heartbeat cannot fix:
Fault or EmergencyStop (exit 1), still Idle a few status periods after Start, i.e. the Start was
refused or lost (exit 1), or Finished (exit 0).

The schedule (:class:`HoldSession`) and the loop (:func:`hold_loop`) take the clock and the
receive call as arguments, so tests run them on a simulated clock.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

import can

from omr_fw.errors import BusError, UsageError
from omr_fw.protocol.codec import build_codecs
from omr_fw.protocol.dbc import cycle_time_s
from omr_fw.protocol.host_link import FirmwareStatusReceiver, HostCommandTransmitter
from omr_fw.runtime.signals import STOP_SIGNALS, signals_ignored, signals_interrupt
from omr_fw.runtime.states import State

#: Default seconds between heartbeats: well inside the deployed 0.5 s timeout and the host
#: link's 0.2 s session gap (so the counter runs on within one sender session).
DEFAULT_INTERVAL_S = 0.1
#: Stop frames sent at the end, with consecutive counters (a collision cannot swallow both).
STOP_REPEAT = 2
#: Status periods after Start by which the firmware must have left Idle.
START_GRACE_PERIODS = 3.0
#: Longest ``--duration`` [s] (a day); without the flag the hold lasts until Ctrl-C.
MAX_DURATION_S = 86400.0
SEND_TIMEOUT_S = 1.0


def send_frame(bus: can.BusABC, frame: tuple[int, Any], what: str, where: str) -> None:
    """Send one ``(id, data)`` frame; a send the bus refuses is a BusError naming ``what``."""
    frame_id, data = frame
    try:
        bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False),
                 timeout=SEND_TIMEOUT_S)
    except can.CanError as exc:
        raise BusError(f"cannot send {what} ({exc})", where) from exc

Frame = tuple[int, bytearray]
#: ``wait(timeout_s)``: the next received message, or None after at most ``timeout_s``.
Wait = Callable[[float], "can.Message | None"]
#: ``send(frame, what)``: put one HostCommand frame on the bus.
Send = Callable[[Frame, str], None]


class HoldSession:
    """What to send when: Start at the first call, then one Heartbeat per interval.

    A late call (the host was descheduled) sends one Heartbeat, not a burst, and the next is due
    one interval after it.
    """

    def __init__(self, tx: HostCommandTransmitter, interval_s: float, *,
                 at_start: bool = False) -> None:
        """``interval_s``: seconds between heartbeats (> 0).

        ``at_start``: begin with StartAtStartPose, the operator's assertion that the robot stands
        at the start (the only Start a firmware without an absolute pose accepts), not Start.
        """
        if not (math.isfinite(interval_s) and interval_s > 0.0):
            raise ValueError(f"interval must be a positive number of seconds, got {interval_s}")
        self.tx = tx
        self.interval_s = interval_s
        self._start = (tx.codes.start_at_start_pose, "StartAtStartPose") if at_start else (
            tx.codes.start, "Start")
        #: Time of the first frame (Start) [s]; None before.
        self.started_s: float | None = None
        #: When the next Heartbeat is due [s].
        self.next_s = -math.inf
        self.heartbeats = 0

    def due(self, now_s: float) -> list[tuple[Frame, str]]:
        """The frames to send at ``now_s`` (Start first, then Heartbeats), with their names."""
        codes = self.tx.codes
        if self.started_s is None:
            self.started_s = now_s
            self.next_s = now_s + self.interval_s
            code, name = self._start
            return [(self.tx.command_frame(code), name)]
        if now_s < self.next_s:
            return []
        self.next_s = now_s + self.interval_s
        self.heartbeats += 1
        return [(self.tx.command_frame(codes.heartbeat), "Heartbeat")]

    def stop_frames(self) -> list[tuple[Frame, str]]:
        """Stop, :data:`STOP_REPEAT` times with consecutive counters."""
        return [(self.tx.command_frame(self.tx.codes.stop), "Stop") for _ in range(STOP_REPEAT)]


class StatusWatch:
    """Reads FwStatus and decides when the hold should end (None = go on)."""

    def __init__(self, db: Any, out: TextIO) -> None:
        """``out`` gets one line per state change."""
        self.rx = FirmwareStatusReceiver(db, build_codecs(db))
        self.grace_s = START_GRACE_PERIODS * (cycle_time_s(db, "FwStatus") or 0.1)
        self.state: int | None = None
        self._out = out

    def feed(self, msg: can.Message, now_s: float, started_s: float) -> int | None:
        """Take one received frame; returns an exit code when the hold must end."""
        if msg.arbitration_id not in self.rx.frame_ids or msg.is_extended_id \
                or msg.is_remote_frame or msg.is_error_frame:
            return None
        if self.rx.accept(msg.arbitration_id, msg.data, 0) or self.rx.last_name != "FwStatus":
            return None
        s = self.rx.status
        state = int(s["Fw_State"])
        if state != self.state:
            self.state = state
            print(f"firmware {self.rx.label('Fw_State', state)} "
                  f"fault={self.rx.label('Fw_FaultCode', s['Fw_FaultCode'])} "
                  f"refusal={self.rx.label('Fw_StartRefusal', s['Fw_StartRefusal'])}",
                  file=self._out, flush=True)
        if state in (State.FAULT, State.EMERGENCY_STOP):
            return 1
        if state == State.FINISHED:
            return 0
        if state == State.IDLE and now_s - started_s >= self.grace_s - 1e-9:
            print(f"firmware still Idle {now_s - started_s:.2f} s after Start (last refusal "
                  f"{self.rx.label('Fw_StartRefusal', s['Fw_StartRefusal'])})",
                  file=self._out, flush=True)
            return 1
        return None


def hold_loop(session: HoldSession, watch: StatusWatch | None, *, send: Send, wait: Wait,
              clock: Callable[[], float], duration_s: float | None = None) -> int:
    """Send the session's frames until the end; Stop always goes out last. Returns the code.

    KeyboardInterrupt (Ctrl-C, or SIGTERM turned into it by the CLI) ends the hold with 0.
    """
    t0 = clock()
    code = 0
    try:
        while True:
            now = clock()
            for frame, what in session.due(now):
                send(frame, what)
            if duration_s is not None and now - t0 >= duration_s:
                break
            until = session.next_s if duration_s is None else min(session.next_s,
                                                                   t0 + duration_s)
            msg = wait(max(0.0, until - now))
            if msg is not None and watch is not None and session.started_s is not None:
                verdict = watch.feed(msg, clock(), session.started_s)
                if verdict is not None:
                    code = verdict
                    break
    except KeyboardInterrupt:
        code = 0
    finally:
        with signals_ignored(STOP_SIGNALS):
            for frame, what in session.stop_frames():
                send(frame, what)
    return code


def add_hold_parser(actions: Any, add_common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Register ``host hold``; ``add_common`` adds the bus and config flags."""
    sub = actions.add_parser(
        "hold", help="send Start, then a Heartbeat every --interval until Ctrl-C, then Stop",
        description=__doc__.split("\n\n")[1] if __doc__ else None)
    add_common(sub)
    sub.add_argument("--counter", type=int, default=0, metavar="N",
                     help="E2E alive counter of the first frame, 0..15 (default 0)")
    sub.add_argument("--interval", type=float, default=DEFAULT_INTERVAL_S, metavar="S",
                     help=f"seconds between heartbeats (default {DEFAULT_INTERVAL_S}); keep it "
                          "well below monitor.host_heartbeat_timeout_s")
    sub.add_argument("--duration", type=float, metavar="S",
                     help="end the hold (with Stop) after S seconds; default: until Ctrl-C")
    sub.add_argument("--at-start", action="store_true",
                     help="begin with StartAtStartPose: assert that the robot stands at the "
                          "trajectory's start (required with pose.source = odometry)")
    sub.set_defaults(func=_hold)


def _hold(args: argparse.Namespace) -> int:
    from omr_fw.busio import open_settings
    from omr_fw.commands._common import check_seconds, config_from_args, describe_config
    from omr_fw.commands.host import MAX_INTERVAL_S, bus_and_dbc_of

    check_seconds(args.interval, "flag --interval", high_s=MAX_INTERVAL_S)
    check_seconds(args.duration, "flag --duration", high_s=MAX_DURATION_S)
    if not 0 <= args.counter < 16:
        raise UsageError(f"counter must be 0..15, got {args.counter}", "flag --counter")
    timeout_s = config_from_args(args).monitor.host_heartbeat_timeout_s
    if timeout_s > 0.0 and args.interval >= timeout_s:
        raise UsageError(f"interval {args.interval:g} s is not below "
                         f"monitor.host_heartbeat_timeout_s = {timeout_s:g} s: the robot would "
                         "fault HostTimeout between heartbeats", "flag --interval")
    if timeout_s == 0.0:
        print(f"warning: monitor.host_heartbeat_timeout_s is 0 in {describe_config(args)}: if "
              "the robot's configuration says the same, it keeps going when this tool dies",
              file=sys.stderr)
    settings, db = bus_and_dbc_of(args)
    session = HoldSession(HostCommandTransmitter(db, first_counter=args.counter), args.interval,
                          at_start=args.at_start)
    watch = StatusWatch(db, sys.stdout)
    bus = open_settings(settings)

    def send(frame: Frame, what: str) -> None:
        send_frame(bus, frame, f"HostCommand {what}", settings.where)
        if what != "Heartbeat":
            print(f"sent HostCommand {what} on {settings}", flush=True)

    t0 = time.monotonic()
    try:
        with signals_interrupt((signal.SIGTERM,)):
            code = hold_loop(session, watch, send=send, wait=lambda t: bus.recv(timeout=t),
                             clock=time.monotonic, duration_s=args.duration)
    finally:
        bus.shutdown()
    print(f"held {time.monotonic() - t0:.2f} s, {session.heartbeats} heartbeats", flush=True)
    return code
