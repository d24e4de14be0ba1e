"""The emulator: four motor controllers, the robot body and the pose source on one CAN bus.

Lockstep contract (simulated time in integer nanoseconds, so an hour at 1 kHz does not drift):

- :meth:`Emulator.run_until` integrates the plant to ``t_ns`` and publishes every periodic
  frame due at or before it, each sampled at its own due time, in due-time order (frames due
  together go in frame-ID order); those due exactly at ``t_ns`` go last, sampled at ``t_ns``.
- :meth:`Emulator.receive` drains the bus and applies every command frame at the current time
  (``cmd_latency_s`` later when set); CAN FD frames are counted and dropped (the protocol is
  classic CAN).

So with ``run_until(t_k)`` → firmware tick k → ``receive()``, the firmware's tick k sees pose and
feedback sampled at ``t_k`` and its setpoints act over ``[t_k, t_k + Ts)``: no extra tick of
delay (the paper's figures need exactly this order).

Events at one instant are handled in this order: delayed commands taking effect, the command
watchdog, pose samples, then frames. Cycle times come from the DBC (``GenMsgCycleTime``), not
the loop rate. No wall clock is read here: the real-time runner is :mod:`hil.realtime`.

Each periodic frame ID has one ``can.Message`` that is refilled and sent again every cycle (the
SIL publishes six frames a tick, and building a Message each time is measurable). So the bus's
``send`` must copy or serialise the frame before it returns, as python-can's interfaces do (the
virtual bus deep-copies it for each receiver).

Fault hooks for :mod:`hil.faults` (plant-side faults; the bus-side ones wrap the bus instead):
:meth:`Emulator.jam_wheel`, :meth:`Emulator.run_away`, :meth:`Emulator.set_slip`, and
:meth:`Emulator.place` for a soak that carries the robot back to its start.
"""

from __future__ import annotations

import dataclasses
import math
import operator
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from hil.codec import FrameCodec
from hil.controllers import CommandStats, MotorControllers, MotorStatus
from hil.mecanum import shaft_factors
from hil.noise import streams
from hil.plant import Plant
from hil.plant_config import (
    PlantConfig,
    resolve_encoder,
    resolve_motor_timeout_s,
    validate_plant,
)
from hil.plant_hooks import PlantFaultHooks
from hil.pose_source import PoseSource
from hil.robot import offset_pose
from hil.wheel_feedback import WheelFeedback
from omr_fw.config import Config
from omr_fw.errors import ProtocolError
from omr_fw.protocol.dbc import load_dbc

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class EmulatorStats:
    """What the emulator has sent and received (a snapshot)."""

    frames_sent: int
    frames_sent_by_message: dict[str, int]
    send_errors: int
    cmd_frames_received: int
    cmd_frames_accepted: int
    rejected: dict[str, int]
    sets_applied: int
    sets_ignored_disabled: int
    halves_dropped: int
    timeouts: int
    enables: int
    disables: int
    faults_cleared: int
    #: Frames not for the motor controllers (other IDs, 29-bit, remote, error, CAN FD).
    other_frames: int
    #: CAN FD frames among :attr:`other_frames`: the protocol is classic CAN, so they are
    #: dropped whatever their ID (an FD-capable controller must not act on them).
    fd_frames: int


@dataclass(eq=False)
class _Publisher:
    """Periodic frames sent together: next due time, period, how they are filled, the frames.

    Each ``fills`` entry refreshes the payload of one source's Message(s) in place, given the
    motors' status (which only the wheel feedback uses); then ``messages`` are sent in order.
    Every publisher starts at 0 and moves on one period per publication, so
    ``due_ns // period_ns`` is how many times it has published.
    """

    due_ns: int
    period_ns: int
    fills: tuple[Callable[[MotorStatus], None], ...]
    messages: tuple[can.Message, ...]


def _merge_runs(pubs: list[_Publisher]) -> list[_Publisher]:
    """Merge each run of publishers with one period, in frame-ID order, into one publisher.

    They start at 0 together, so they are always due together, and frames due together go in
    frame-ID order, which a run keeps. In the SIL all five sources share the 10 ms cycle:
    :meth:`Emulator._publish_due` then checks one due time, reads the bus's ``send`` and the
    motors' status once, and calls each source's encoder directly (no wrapper per frame).
    """
    out: list[_Publisher] = []
    for pub in pubs:
        last = out[-1] if out else None
        if last is not None and last.period_ns == pub.period_ns:
            last.fills += pub.fills
            last.messages += pub.messages
        else:
            out.append(dataclasses.replace(pub))
    return out


def _message(codec: FrameCodec, data: bytearray) -> can.Message:
    """The reusable Message of one periodic frame, holding the payload ``data`` itself.

    python-can keeps a ``bytearray`` it is given rather than copying it, so the frame's encoder
    refills the Message's payload in place; only the timestamp is set at every send. The
    payload length, hence ``dlc``, is the codec's and never changes.
    """
    if len(data) != codec.length:
        raise ValueError(f"{codec.name}: payload of {len(data)} bytes, {codec.length} expected")
    msg = can.Message(arbitration_id=codec.frame_id, is_extended_id=False, data=data)
    if msg.data is not data:    # a python-can that copies: refilling would not reach the bus
        raise RuntimeError("can.Message copied its bytearray payload")
    return msg


def _cycle_ns(db: Any, name: str) -> int:
    ms = db.get_message_by_name(name).cycle_time
    if not ms:
        raise ProtocolError("needs a non-zero GenMsgCycleTime", f"DBC: {name}")
    return int(ms) * 1_000_000


class Emulator(PlantFaultHooks):
    """The plant on the other side of the bus, driven in simulated time.

    ``initial_pose`` is the nominal start (x [m], y [m], φ [rad]); the plant's start offsets
    move the robot from it in its own frame. ``rate_hz`` is the firmware's loop rate: it
    resolves and validates the motor command timeout. ``db`` defaults to the shipped DBC.
    """

    def __init__(self, cfg: Config, plant: PlantConfig, bus: can.BusABC, *, rate_hz: float,
                 initial_pose: tuple[float, float, float], seed: int = 0,
                 db: Any = None) -> None:
        self.cfg = cfg
        self.plant_config = plant
        self.bus = bus
        self.db = db if db is not None else load_dbc()
        validate_plant(plant, rate_hz, cfg=cfg, db=self.db)
        self.rate_hz = rate_hz
        self.motor_timeout_s = resolve_motor_timeout_s(plant, rate_hz, cfg)
        start = offset_pose(initial_pose, plant.start_offset_x_m, plant.start_offset_y_m,
                            math.radians(plant.start_offset_deg))
        self._plant = Plant(cfg, plant, start)
        factors = shaft_factors(cfg)
        self._controllers = MotorControllers(self.db, self._plant.drives,
                                             round(self.motor_timeout_s * NS_PER_S),
                                             plant.max_delta)
        speed_noise, pose_noise = streams(seed, 2)
        cpr, exact = resolve_encoder(plant, cfg)
        self._feedback = [WheelFeedback(self.db, i + 1, self._plant.drives[i], factors[i], cpr,
                                        exact_encoder=exact, noise=speed_noise,
                                        speed_noise_rad_s=plant.speed_noise_rad_s)
                          for i in range(4)]
        self._pose = PoseSource(self.db, plant, pose_noise)
        self._latency_ns = round(plant.cmd_latency_s * NS_PER_S)
        self._delayed: deque[tuple[int, int, bytes]] = deque()
        self._other_frames = 0
        self._fd_frames = 0
        pubs = [_Publisher(0, _cycle_ns(self.db, fb.codec.name), (fb.update,),
                           (_message(fb.codec, fb.data),)) for fb in self._feedback]
        pubs.append(self._pose_publisher())
        pubs.sort(key=lambda p: p.messages[0].arbitration_id)
        self._publishers = _merge_runs(pubs)
        #: The earliest due time of any publisher (kept up to date by :meth:`_publish_due`).
        self._next_publish_ns = min(p.due_ns for p in self._publishers)
        #: Send errors by frame ID, in frame-ID order (the sent counts follow from them).
        self._failed: dict[int, int] = {msg.arbitration_id: 0 for p in self._publishers
                                        for msg in p.messages}

    # -- lockstep API ---------------------------------------------------------------------

    @property
    def t_ns(self) -> int:
        """Simulated time [ns]."""
        return self._plant.t_ns

    def run_until(self, t_ns: int) -> None:
        """Integrate to ``t_ns``, publishing every frame due at or before it at its due time.

        ``t_ns`` must be an integer (a float would bring back the drift integer time avoids).
        """
        t_ns = operator.index(t_ns)
        plant = self._plant
        if t_ns < plant.t_ns:
            raise ValueError(f"time runs forward: {t_ns} ns is before {plant.t_ns} ns")
        while True:
            t_event = self._next_event_ns()
            if t_event > t_ns:
                break
            plant.advance_to(t_event)
            self._handle_events(t_event)
            if t_event == t_ns:     # handled: every next event is later (the usual case)
                return
        plant.advance_to(t_ns)

    def receive(self) -> None:
        """Drain the bus without blocking; apply command frames now (or after the latency)."""
        recv = self.bus.recv
        receivers = self._controllers.receivers
        now_ns = self._plant.t_ns     # receiving does not move the plant
        latency_ns = self._latency_ns
        while True:
            msg = recv(timeout=0)
            if msg is None:
                return
            fid = msg.arbitration_id
            receiver = receivers.get(fid)
            if (receiver is None or msg.is_extended_id or msg.is_remote_frame
                    or msg.is_error_frame or msg.is_fd):
                self._other_frames += 1
                if msg.is_fd:       # the DBC's frames are classic: FD is never a command
                    self._fd_frames += 1
                continue
            if latency_ns:    # kept for later: a copy nobody else can change
                self._delayed.append((now_ns + latency_ns, fid, bytes(msg.data)))
            else:
                receiver(now_ns, msg.data)

    # -- fault hooks -------------------------------------------------------------------------

    @property
    def on_set_applied(self) -> Callable[[int, int, tuple[float, float, float, float]],
                                         None] | None:
        """Observer of every applied set: (t_ns, counter, wheel speeds [rad/s])."""
        return self._controllers.on_apply

    @on_set_applied.setter
    def on_set_applied(self, callback: Callable[[int, int, tuple[float, float, float, float]],
                                                None] | None) -> None:
        self._controllers.on_apply = callback

    @property
    def rejected_total(self) -> int:
        """Command frames rejected so far, every reason (cheaper than :attr:`stats`)."""
        return sum(self._controllers.stats.rejected.values())

    @property
    def halves_dropped(self) -> int:
        """Setpoint halves dropped without their partner so far."""
        return self._controllers.stats.halves_dropped

    @property
    def watchdog_trips(self) -> int:
        """Command timeouts of the motor controllers so far."""
        return self._controllers.stats.timeouts

    @property
    def frames_received(self) -> int:
        """Every frame taken off the bus so far (commands and others)."""
        return self._controllers.stats.received + self._other_frames

    @property
    def motor_status(self) -> tuple[MotorStatus, MotorStatus, MotorStatus, MotorStatus]:
        """Status of motor controllers 1..4 (what ``W*_Status`` reports)."""
        s = self._controllers.status
        return (s, s, s, s)

    @property
    def enabled(self) -> bool:
        """Whether the motors are enabled (armed and following setpoints)."""
        return self._controllers.enabled

    @property
    def setpoints_rad_s(self) -> tuple[float, float, float, float]:
        """The wheel speed targets in force [rad/s at the wheel] (after the speed limit)."""
        d = self._plant.drives
        return (d[0].target_rad_s, d[1].target_rad_s, d[2].target_rad_s, d[3].target_rad_s)

    @property
    def stats(self) -> EmulatorStats:
        """Counters of frames and commands so far."""
        c: CommandStats = self._controllers.stats
        sent = {self._name_of(msg.arbitration_id):
                p.due_ns // p.period_ns - self._failed[msg.arbitration_id]
                for p in self._publishers for msg in p.messages}
        return EmulatorStats(
            frames_sent=sum(sent.values()), frames_sent_by_message=sent,
            send_errors=sum(self._failed.values()),
            cmd_frames_received=c.received, cmd_frames_accepted=c.accepted,
            rejected=dict(c.rejected), sets_applied=c.sets_applied,
            sets_ignored_disabled=c.sets_ignored_disabled, halves_dropped=c.halves_dropped,
            timeouts=c.timeouts, enables=c.enables, disables=c.disables,
            faults_cleared=c.faults_cleared, other_frames=self._other_frames,
            fd_frames=self._fd_frames)

    # -- internals --------------------------------------------------------------------------

    def _name_of(self, frame_id: int) -> str:
        return str(self.db.get_message_by_frame_id(frame_id).name)

    def _next_event_ns(self) -> int:
        t = min(self._next_publish_ns, self._pose.next_sample_ns)
        delayed = self._delayed
        if delayed and delayed[0][0] < t:
            t = delayed[0][0]
        deadline = self._controllers.deadline_ns
        if deadline is not None and deadline < t:
            t = deadline
        return t

    def _handle_events(self, t_ns: int) -> None:
        delayed = self._delayed
        while delayed and delayed[0][0] <= t_ns:
            _, fid, data = delayed.popleft()
            self._controllers.on_frame(t_ns, fid, data)
        controllers = self._controllers
        deadline = controllers.deadline_ns
        if deadline is not None and deadline <= t_ns:
            controllers.on_watchdog(t_ns)
        pose = self._pose
        while pose.next_sample_ns <= t_ns:
            p = self._plant
            pose.take_sample(p.x_m, p.y_m, p.phi_rad)
        if self._next_publish_ns <= t_ns:
            self._publish_due(t_ns)

    def _publish_due(self, t_ns: int) -> None:
        """Send every frame due at ``t_ns`` (in frame-ID order), then find the next due time.

        Each due publisher's encoders fill its payloads, then its frames are sent; a bus error
        is counted, never raised (the emulator must keep running), and the other frames still
        go out.
        """
        stamp = t_ns / NS_PER_S
        send = self.bus.send
        status = self._controllers.status
        next_ns = -1
        for pub in self._publishers:
            due = pub.due_ns
            if due == t_ns:
                for fill in pub.fills:
                    fill(status)
                for msg in pub.messages:
                    msg.timestamp = stamp
                    try:
                        send(msg)
                    except can.CanError:
                        self._failed[msg.arbitration_id] += 1
                due += pub.period_ns
                pub.due_ns = due
            if next_ns < 0 or due < next_ns:
                next_ns = due
        self._next_publish_ns = next_ns

    def _pose_publisher(self) -> _Publisher:
        """``PoseA`` and ``PoseB``, filled together by the pose source's encoder."""
        pose = self._pose
        update = pose.update

        def fill(_status: MotorStatus) -> None:
            update()
        return _Publisher(0, pose.cycle_ns, (fill,), (_message(pose.codec_a, pose.data_a),
                                                     _message(pose.codec_b, pose.data_b)))


def snapshot(stats: EmulatorStats) -> dict[str, Any]:
    """The stats as a plain dict (for printing and logs)."""
    return dataclasses.asdict(stats)
