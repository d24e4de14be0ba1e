"""One tick at a time: frames in to the motor link, a procedure's command out, a safe stop last.

A :class:`Procedure` says per tick what the motors should do (:class:`Command`); the driver
receives every waiting frame into the link first, then sends the command's frames: setpoints
every tick while the procedure drives, the arm or disarm frames on a change and again at the
link's ``arm_cycle_s``, remote requests when asked. Whatever ends the run (the procedure, an
exception, a stop request from a signal handler), a driver that sent anything driving sends
zero setpoints and the disarm for :data:`STOP_ROUNDS` ticks before it returns, with SIGINT and
SIGTERM deferred (:func:`omr_fw.runtime.signals.run_uninterrupted`), as ``omr-fw run`` does.

A bus that hands this process's own frames back (python-can's ``udp_multicast``) has them
told from another sender's by :class:`~omr_fw.protocol.own_echo.OwnEchoes`, as the firmware
does. The clock is injected: :class:`~omr_fw.runtime.clock.RealTimeClock` on a bus, a lockstep clock
that steps an emulator in tests.
"""

from __future__ import annotations

import contextlib
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Protocol

import can

from omr_fw.busio import echoes_own_frames
from omr_fw.errors import BusError
from omr_fw.protocol.motor_link import Frame, MotorLink
from omr_fw.protocol.own_echo import OwnEchoes
from omr_fw.runtime.signals import run_uninterrupted

#: Ticks of zero setpoints and disarm sent when a run ends.
STOP_ROUNDS = 3
#: Most frames read in one tick (a flooded bus must not stall the stop).
MAX_FRAMES_PER_TICK = 1000
#: How long one send may wait for room in the transmit queue [s].
SEND_TIMEOUT_S = 0.02
ZERO_RAD_S = (0.0, 0.0, 0.0, 0.0)


class Clock(Protocol):
    """What the driver needs of a clock: the next tick, waited for."""

    def start(self) -> None:
        """Tick 0 is due now."""

    def wait_next(self) -> int:
        """Wait for the next tick and return its index."""
        ...


@dataclass(frozen=True)
class Command:
    """What the motors do this tick.

    ``drive``: send setpoints and the arm state at all (a scan only listens); ``armed``: arm
    (else disarm); ``clear_fault``: an arm that starts now clears latched faults first;
    ``request``: send the link's remote requests.
    """

    wheel_rad_s: tuple[float, float, float, float] = ZERO_RAD_S
    armed: bool = False
    clear_fault: bool = False
    drive: bool = True
    request: bool = False


class Procedure(Protocol):
    """A bring-up procedure: a command per tick until it is done."""

    def step(self, tick: int) -> Command | None:
        """The command of ``tick`` (frames received up to it are in the link); None: done."""
        ...


class StopRequestedError(Exception):
    """A signal asked the run to end (the driver stops the motors first)."""


@dataclass
class RxCounts:
    """What the driver heard: per link ID accepted and rejected frames, other senders."""

    accepted: Counter[int] = field(default_factory=Counter)
    #: (frame ID, RxStatus value) -> frames the link rejected.
    rejected: Counter[tuple[int, int]] = field(default_factory=Counter)
    #: Node ID -> heartbeats of unconfigured controllers of the protocol.
    foreign_nodes: Counter[int] = field(default_factory=Counter)
    #: Frame ID -> frames on an ID this tool sends (another sender: a running firmware).
    competing: Counter[int] = field(default_factory=Counter)
    other: int = 0


class MotorDriver:
    """The bus, the link and the clock of one bring-up run (see the module docstring)."""

    def __init__(self, bus: can.BusABC, link: MotorLink, clock: Clock, period_s: float) -> None:
        self.bus = bus
        self.link = link
        self.clock = clock
        self.period_s = period_s
        self.rx = RxCounts()
        self.send_errors = 0
        self.last_send_error = ""
        #: Set by a signal handler: the run ends at the next tick, motors stopped.
        self.stop_requested = 0
        self.tick = -1
        self._ids = frozenset(link.frame_ids)
        self._tx_ids = frozenset(link.tx_frame_ids)
        self._echoes = OwnEchoes(link.tx_frame_ids) if echoes_own_frames(bus) else None
        self._drove = False
        self._armed: bool | None = None
        self._arm_tick = 0
        cycle = link.arm_cycle_s
        self._arm_every = 1 if cycle is None else max(1, round(cycle / period_s))

    def run(self, procedure: Procedure) -> None:
        """Step ``procedure`` to its end; the safe stop follows whatever ends it.

        Raises :class:`StopRequestedError` when :attr:`stop_requested` was set (after the stop).
        """
        self.clock.start()
        try:
            while True:
                self.tick = k = self.clock.wait_next()
                self.receive(k)
                if self.stop_requested:
                    raise StopRequestedError(self.stop_requested)
                cmd = procedure.step(k)
                if cmd is None:
                    return
                self.send(k, cmd)
        finally:
            if self._drove:
                run_uninterrupted(self._stop)

    def _stop(self) -> None:
        """Zero setpoints and disarm, :data:`STOP_ROUNDS` ticks (idempotent: may rerun)."""
        link = self.link
        for _ in range(STOP_ROUNDS):
            self.tick = k = self.clock.wait_next()
            with contextlib.suppress(BusError):   # the stop goes out all the same
                self.receive(k)
            self._send_frames(link.setpoint_frames(ZERO_RAD_S))
            self._send_frames(link.disarm_frames())
        self._armed = False

    def receive(self, tick: int) -> None:
        """Every waiting frame: the link's into :meth:`MotorLink.accept`, the rest counted.

        A bus that fails to receive (an adapter unplugged) is a :class:`BusError`.
        """
        link = self.link
        rx = self.rx
        for _ in range(MAX_FRAMES_PER_TICK):
            try:
                msg = self.bus.recv(timeout=0)
            except (can.CanError, OSError) as exc:
                raise BusError(f"receiving failed ({exc})",
                               f"bus {self.bus.channel_info}") from exc
            if msg is None:
                return
            fid = msg.arbitration_id
            if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame or msg.is_fd:
                rx.other += 1
                continue
            if fid in self._ids:
                status = link.accept(fid, msg.data, tick)
                if status:
                    rx.rejected[(fid, int(status))] += 1
                else:
                    rx.accepted[fid] += 1
            elif fid in self._tx_ids:
                if self._echoes is None or not self._echoes.take(fid, msg.data):
                    rx.competing[fid] += 1
            else:
                node = link.foreign_node(fid, len(msg.data))
                if node is None:
                    rx.other += 1
                else:
                    rx.foreign_nodes[node] += 1

    def send(self, tick: int, cmd: Command) -> None:
        """The frames of ``cmd`` (see the module docstring)."""
        link = self.link
        if cmd.request:
            for fid, dlc in link.request_frames:
                self._send(can.Message(arbitration_id=fid, is_extended_id=False,
                                       is_remote_frame=True, dlc=dlc))
        if not cmd.drive:
            return
        self._drove = True
        self._send_frames(link.setpoint_frames(cmd.wheel_rad_s))
        changed = cmd.armed != self._armed
        if changed or tick - self._arm_tick >= self._arm_every:
            self._armed = cmd.armed
            self._arm_tick = tick
            clear = changed and cmd.clear_fault
            self._send_frames(link.arm_frames(clear_fault=clear) if cmd.armed
                              else link.disarm_frames())

    def _send_frames(self, frames: tuple[Frame, ...]) -> None:
        echoes = self._echoes
        for fid, data in frames:
            payload = bytes(data)
            if echoes is not None:
                echoes.note(fid, payload)
            self._send(can.Message(arbitration_id=fid, is_extended_id=False, data=payload))

    def _send(self, msg: Any) -> None:
        """Send one frame; a failure is counted (the next tick sends again)."""
        try:
            self.bus.send(msg, timeout=SEND_TIMEOUT_S)
        except can.CanError as exc:
            self.send_errors += 1
            self.last_send_error = str(exc)
