"""``omr-fw host drive`` from the keyboard: keys in a terminal drive the robot in velocity mode.

:class:`KeyboardSession` is the clock-injected core: bytes from the terminal go through
:class:`._keys.KeyDecoder` to :class:`._teleop.Teleop`, and one HostVelocity frame of its command
goes out every interval whether or not a key is pressed (the firmware's deadman sees a live
host; an idle keyboard sends zeros). :func:`keyboard_loop` runs it with the read, receive,
send and clock calls as arguments, so tests run it on a simulated clock; :func:`drive_terminal`
is the thin shell over a real terminal, and :func:`run_keyboard` the command.

Every way out (q, Esc, Ctrl-C, Ctrl-D, the end of input, the terminal going away, SIGINT,
SIGTERM, SIGHUP, an exception) sends zero HostVelocity twice and Stop twice (consecutive
counters, so one lost frame loses neither) and puts the terminal's mode back. A SIGKILL cannot
be caught: then the firmware's deadman (``[drive] velocity_timeout_s``) stops the robot.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from collections.abc import Callable

import can

from omr_fw.commands._keys import KeyDecoder
from omr_fw.commands._teleop import LEVELS, Teleop
from omr_fw.commands._terminal import TerminalOut, keys_mode, terminal_read, tty_fd_of
from omr_fw.protocol.host_link import FirmwareStatusReceiver, HostCommandTransmitter
from omr_fw.protocol.host_velocity import HostVelocityTransmitter
from omr_fw.runtime.signals import STOP_SIGNALS, signals_ignored, signals_interrupt

Frame = tuple[int, bytearray]
#: ``read(timeout_s)``: terminal bytes, None when none came within ``timeout_s``, b"" at the end.
Read = Callable[[float], "bytes | None"]
#: ``recv()``: a received frame, or None when none is waiting.
Recv = Callable[[], "can.Message | None"]
Send = Callable[[Frame, str], None]
#: Zero velocity and Stop frames at the end, each with consecutive counters.
STOP_REPEAT = 2
#: Received frames handled per wake-up at most (a flood cannot stop the sending).
MAX_RX_PER_WAKE = 64
#: The signals that end the drive through its stop: SIGINT, SIGTERM and a terminal's hangup.
END_SIGNALS = (*STOP_SIGNALS, signal.SIGHUP)
#: The exit's reasons, by how the loop ended.
QUIT, END_OF_INPUT, INTERRUPTED = "quit key", "end of input", "signal"


class KeyboardSession:
    """Keys and firmware frames in; the frames to send and a status line out."""

    def __init__(self, teleop: Teleop, velocity_tx: HostVelocityTransmitter,
                 command_tx: HostCommandTransmitter, status_rx: FirmwareStatusReceiver, *,
                 interval_s: float) -> None:
        """``interval_s``: seconds between HostVelocity frames (well below the deadman)."""
        if not (math.isfinite(interval_s) and interval_s > 0.0):
            raise ValueError(f"interval must be a positive number of seconds, got {interval_s}")
        self.teleop = teleop
        self.velocity_tx = velocity_tx
        self.command_tx = command_tx
        self.status_rx = status_rx
        self.interval_s = interval_s
        self.decoder = KeyDecoder()
        #: When the next HostVelocity frame is due [s].
        self.next_s = -math.inf
        self._t0_s: float | None = None
        self._n = 0
        #: HostVelocity frames sent, the stop's not counted.
        self.sent = 0
        #: The last command sent (vx [m/s], vy [m/s], Ω [rad/s]).
        self.last = (0.0, 0.0, 0.0)

    @property
    def quit(self) -> bool:
        """A quit key was pressed."""
        return self.teleop.quit

    def keys(self, data: bytes, now_s: float) -> None:
        """Terminal bytes received at ``now_s`` (b"" to let a lone Esc time out)."""
        for key in self.decoder.feed(data, now_s):
            self.teleop.press(key, now_s)

    def due(self, now_s: float) -> list[tuple[Frame, str]]:
        """The HostVelocity frame due at ``now_s``, if any (a late call sends one, no burst)."""
        if self.quit or now_s < self.next_s:
            return []
        self.last = self.teleop.command(now_s)
        if self._t0_s is None:
            self._t0_s = now_s
        self._n = max(self._n + 1, math.floor((now_s - self._t0_s) / self.interval_s) + 1)
        self.next_s = self._t0_s + self._n * self.interval_s
        self.sent += 1
        return [(self.velocity_tx.velocity_frame(*self.last), "HostVelocity")]

    def firmware(self, msg: can.Message) -> None:
        """A received frame: FwStatus, FwPose, FwVelocity (and FwTelemetry) update the status."""
        if msg.arbitration_id in self.status_rx.frame_ids and not (
                msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame):
            self.status_rx.accept(msg.arbitration_id, msg.data, 0)

    def wake_s(self) -> float:
        """When the loop must look again without a key: the next frame, or a lone Esc's end."""
        return min(self.next_s, self.decoder.deadline_s())

    def status_line(self) -> str:
        """The last command sent, the speed step, and what the firmware last reported.

        Units in :func:`help_lines`: commanded vx, vy [m/s] and om [rad/s]; the firmware's
        state, its pose x, y [m] and phi [rad], its velocity (vx, vy, om).
        """
        vx, vy, om = self.last
        line = f"cmd {vx:+.2f} {vy:+.2f} {om:+.2f} step {self.teleop.level}/{LEVELS}"
        rx = self.status_rx
        if not rx.status:
            return f"{line} | no FwStatus"
        s = rx.status
        line += f" | {rx.label('Fw_State', s['Fw_State'])}"
        if s["Fw_FaultCode"]:
            line += f" fault={rx.label('Fw_FaultCode', s['Fw_FaultCode'])}"
        if s["Fw_StartRefusal"]:
            line += f" refusal={rx.label('Fw_StartRefusal', s['Fw_StartRefusal'])}"
        if rx.pose:
            p = rx.pose
            line += f" | pose {p['Fw_PoseX']:.3f} {p['Fw_PoseY']:.3f} {p['Fw_PosePhi']:+.3f}"
        if rx.velocity:
            v = rx.velocity
            line += f" | vel {v['Fw_Vx']:+.2f} {v['Fw_Vy']:+.2f} {v['Fw_Omega']:+.2f}"
        return line

    def stop_frames(self) -> list[tuple[Frame, str]]:
        """Zero HostVelocity, then Stop, each :data:`STOP_REPEAT` times."""
        zero = [(self.velocity_tx.velocity_frame(0.0, 0.0, 0.0), "HostVelocity")
                for _ in range(STOP_REPEAT)]
        self.last = (0.0, 0.0, 0.0)
        return zero + [(self.command_tx.command_frame(self.command_tx.codes.stop),
                        "HostCommand Stop") for _ in range(STOP_REPEAT)]


def keyboard_loop(session: KeyboardSession, *, read: Read, recv: Recv, send: Send,
                  show: Callable[[str], None], clock: Callable[[], float]) -> str:
    """Drive until a quit key, the end of input or KeyboardInterrupt; the stop always last.

    Returns why it ended (:data:`QUIT`, :data:`END_OF_INPUT`, :data:`INTERRUPTED`); another
    exception propagates after the stop frames were tried.
    """
    reason = INTERRUPTED
    try:
        while True:
            now = clock()
            session.keys(b"", now)
            if session.quit:
                reason = QUIT
                break
            for frame, what in session.due(now):
                send(frame, what)
            for _ in range(MAX_RX_PER_WAKE):
                msg = recv()
                if msg is None:
                    break
                session.firmware(msg)
            show(session.status_line())
            data = read(max(0.0, session.wake_s() - clock()))
            if data == b"":
                reason = END_OF_INPUT
                break
            if data:
                session.keys(data, clock())
    except KeyboardInterrupt:
        reason = INTERRUPTED
    finally:
        with signals_ignored(END_SIGNALS):
            for frame, what in session.stop_frames():
                send(frame, what)
            show(session.status_line())
    return reason


def drive_terminal(session: KeyboardSession, bus: can.BusABC, *, in_fd: int, out: TerminalOut,
                   send: Send, clock: Callable[[], float]) -> str:
    """Run :func:`keyboard_loop` on the terminal ``in_fd`` in key mode; returns why it ended.

    The mode is restored on every way out; SIGTERM and SIGHUP end the drive like Ctrl-C.
    """
    with signals_interrupt(END_SIGNALS[1:]), keys_mode(in_fd):
        return keyboard_loop(session, read=terminal_read(in_fd),
                             recv=lambda: bus.recv(timeout=0.0), send=send, show=out.show,
                             clock=clock)


def help_lines(session: KeyboardSession) -> str:
    """The key table printed when the drive starts."""
    t = session.teleop
    return ("keys: arrows or W/A/S/D move (forward/left/back/right), , and . turn left/right,\n"
            "      space stops, + and - change the speed step, q, Esc or Ctrl-C quit\n"
            f"step n/{LEVELS}: n/{LEVELS} of drive.max_speed_m_s = {t.max_speed_m_s:g} m/s and "
            f"drive.max_omega_rad_s = {t.max_omega_rad_s:g} rad/s; HostVelocity every "
            f"{session.interval_s:g} s\n"
            "status: cmd vx vy [m/s] om [rad/s] sent, step | firmware state | "
            "pose x y [m] phi [rad] | vel vx vy om\n")


def run_keyboard(args: argparse.Namespace, interval_s: float | None) -> int:
    """The command: check stdin is a terminal, read the limits, open the bus, drive."""
    from omr_fw.busio import open_settings, resolve_bus
    from omr_fw.commands._common import config_from_args, describe_config
    from omr_fw.commands._host_hold import send_frame
    from omr_fw.errors import UsageError
    from omr_fw.protocol.codec import build_codecs
    from omr_fw.protocol.dbc import cycle_time_s, load_dbc_for
    from omr_fw.protocol.host_velocity import VELOCITY_MESSAGE

    in_fd = tty_fd_of(sys.stdin)
    if in_fd is None:
        raise UsageError("the keyboard drive reads keys from a terminal; from a script give "
                         "--vx/--vy/--omega and --for S", "stdin (not a terminal)")
    cfg = config_from_args(args)
    db = load_dbc_for(cfg.bus)
    interval_s = interval_s if interval_s is not None else (
        cycle_time_s(db, VELOCITY_MESSAGE) or 0.05)
    deadman_s = cfg.drive.velocity_timeout_s
    if interval_s > deadman_s / 2.0:
        raise UsageError(f"interval {interval_s:g} s is above half of drive.velocity_timeout_s "
                         f"= {deadman_s:g} s: one lost frame would run out the deadman",
                         "flag --interval")
    settings = resolve_bus(args.interface, args.channel, args.bitrate, cfg.bus)
    codecs = build_codecs(db)
    session = KeyboardSession(
        Teleop(cfg.drive.max_speed_m_s, cfg.drive.max_omega_rad_s),
        HostVelocityTransmitter(db, codecs, first_counter=args.counter),
        HostCommandTransmitter(db, codecs, first_counter=args.counter),
        FirmwareStatusReceiver(db, codecs), interval_s=interval_s)
    out_fd = tty_fd_of(sys.stdout)
    out = TerminalOut(out_fd if out_fd is not None else in_fd)
    bus = open_settings(settings)

    def send(frame: Frame, what: str) -> None:
        send_frame(bus, frame, what, settings.where)

    note = "" if cfg.drive.velocity_mode else (
        f"note: drive.velocity_mode is false in {describe_config(args)}: a firmware with this "
        "configuration ignores HostVelocity\n")
    try:
        out.write(f"keyboard drive on {settings}\n{note}" + help_lines(session))
        reason = drive_terminal(session, bus, in_fd=in_fd, out=out, send=send,
                                clock=time.monotonic)
    finally:
        bus.shutdown()
    out.write(f"\nsent {session.sent} HostVelocity frames from the keyboard, then zero and "
              f"Stop on {settings} ({reason})\n")
    return 0
