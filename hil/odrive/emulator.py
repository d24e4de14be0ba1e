"""The ODrive plant on the other side of the bus: four CAN Simple axes, the body, the pose source.

The lockstep contract is :mod:`hil.emulator`'s (simulated integer nanoseconds;
:meth:`OdriveEmulator.run_until` integrates and publishes every periodic frame due at or before
``t_ns``, each at its due time; :meth:`OdriveEmulator.receive` drains the bus and acts on every
frame now), so the SIL runs either emulator the same way. The robot body and the pose source are
the shared plant (:class:`hil.plant.Plant`, :class:`hil.pose_source.PoseSource`, the plant knobs
for lag, speed and acceleration limits); the motor side is :class:`hil.odrive.axes.OdriveAxes`.

Events at one instant: watchdog expiries, pose samples, then frames (heartbeats, encoder
estimates, pose, each group in frame-ID order). Encoder estimates are the plant's exact speed
and angle: the omr encoder model (quantisation, speed noise) is the own protocol's feedback and
does not apply to an ODrive's float estimates. An RTR request is answered at once.

On python-can's ``udp_multicast`` every process receives its own datagrams too (a CAN
controller never does): there the emulator recognises the exact copies of what it sent
(:class:`omr_fw.protocol.own_echo.OwnEchoes`, each send explaining one echo) and skips them, so
its own heartbeats do not reach its axes as frames to the node (on 0.5 any such frame would
feed the watchdog).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can

from hil.cia402.plant_side import Cia402Emulator
from hil.controllers import MotorStatus
from hil.emulator import Emulator, EmulatorStats
from hil.noise import streams
from hil.odrive import frames as f
from hil.odrive.axes import NS_PER_S, OdriveAxes, OdriveAxis, OdriveSettings
from hil.plant import Plant
from hil.plant_config import PlantConfig
from hil.plant_hooks import PlantFaultHooks
from hil.pose_source import PoseSource
from hil.robot import offset_pose
from omr_fw.busio import echoes_own_frames
from omr_fw.config import Config
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.own_echo import OwnEchoes


@dataclass(eq=False)
class _Cyclic:
    """Frames sent together every ``period_ns``: a fill before sending, then the messages."""

    due_ns: int
    period_ns: int
    fill: Callable[[], None]
    messages: tuple[can.Message, ...]
    sent: int = 0
    #: Indices into ``messages`` not sent (a drive whose cyclic message is switched off).
    muted: frozenset[int] = frozenset()
    #: Per index into ``messages``: cycles it was muted in.
    skipped: dict[int, int] = field(default_factory=dict)

    def sent_of(self, i: int) -> int:
        """How many times message ``i`` went out."""
        rounds = (self.sent + sum(self.skipped.values())) // len(self.messages)
        return rounds - self.skipped.get(i, 0)


class OdriveEmulator(PlantFaultHooks):
    """Four ODrive axes and the robot in simulated time; ``settings`` are the drives' own."""

    def __init__(self, cfg: Config, plant: PlantConfig, bus: can.BusABC, *,
                 initial_pose: tuple[float, float, float], seed: int = 0,
                 settings: OdriveSettings | None = None, db: Any = None) -> None:
        self.cfg = cfg
        self.bus = bus
        self.settings = settings if settings is not None else OdriveSettings()
        self.db = db if db is not None else load_dbc()
        start = offset_pose(initial_pose, plant.start_offset_x_m, plant.start_offset_y_m,
                            math.radians(plant.start_offset_deg))
        self._plant = Plant(cfg, plant, start)
        wheels = cfg.wheels.as_tuple()
        self.axes = OdriveAxes(self.settings, self._plant.drives,
                               [w.gear_ratio for w in wheels], [w.direction for w in wheels])
        self.axes.arm_watchdogs(0)
        # The own emulator's two children, the pose stream second: one seed gives both
        # backends the same pose noise, so their tracking is compared on one realisation
        # (the first child, the own protocol's wheel-speed noise, has no use here).
        _speed_noise, pose_noise = streams(seed, 2)
        self._pose = PoseSource(self.db, plant, pose_noise)
        self._cyclic: list[_Cyclic] = []
        s = self.settings
        self._heartbeats: _Cyclic | None = None
        if s.heartbeat_ms:
            self._heartbeats = self._publisher(f.CMD_HEARTBEAT, s.heartbeat_ms, "heartbeat")
            self._cyclic.append(self._heartbeats)
        if s.encoder_ms:
            self._cyclic.append(self._publisher(f.CMD_ENCODER_ESTIMATES, s.encoder_ms,
                                                "encoder_estimates"))
        pose = self._pose
        self._cyclic.append(_Cyclic(0, pose.cycle_ns, pose.update, (
            can.Message(arbitration_id=pose.codec_a.frame_id, is_extended_id=False,
                        data=pose.data_a),
            can.Message(arbitration_id=pose.codec_b.frame_id, is_extended_id=False,
                        data=pose.data_b))))
        self.send_errors = 0
        self.frames_received = 0
        self.rtr_answered = 0
        #: On a bus that hands our own frames back (udp_multicast): what we sent, per ID.
        self._echoes = (OwnEchoes({m.arbitration_id for c in self._cyclic for m in c.messages})
                        if echoes_own_frames(bus) else None)
        #: Own frames handed back by the bus and skipped.
        self.own_echoes = 0

    def _publisher(self, cmd: int, period_ms: int, payload: str) -> _Cyclic:
        axes = self.axes.axes
        msgs = tuple(can.Message(arbitration_id=f.frame_id(a.node_id, cmd), is_extended_id=False,
                                 data=bytearray(8)) for a in axes)
        pairs = tuple((getattr(a, payload), m) for a, m in zip(axes, msgs, strict=True))

        def fill() -> None:
            for build, msg in pairs:
                msg.data[:] = build()
        return _Cyclic(0, period_ms * 1_000_000, fill, msgs)

    # -- lockstep API ---------------------------------------------------------------------

    @property
    def t_ns(self) -> int:
        """Simulated time [ns]."""
        return self._plant.t_ns

    def run_until(self, t_ns: int) -> None:
        """Integrate to ``t_ns``, handling every event due at or before it at its own time."""
        plant = self._plant
        if t_ns < plant.t_ns:
            raise ValueError(f"time runs forward: {t_ns} ns is before {plant.t_ns} ns")
        while True:
            t_event = self._next_event_ns()
            if t_event > t_ns:
                break
            plant.advance_to(t_event)
            self._handle_events(t_event)
        plant.advance_to(t_ns)

    def receive(self) -> None:
        """Drain the bus without blocking and act on every frame now (answering RTRs)."""
        now_ns = self._plant.t_ns
        axes = self.axes
        echoes = self._echoes
        while (msg := self.bus.recv(timeout=0)) is not None:
            if echoes is not None and echoes.take(msg.arbitration_id, msg.data):
                self.own_echoes += 1
                continue
            self.frames_received += 1
            fid = msg.arbitration_id
            if msg.is_extended_id or msg.is_error_frame or msg.is_fd or not axes.handles(fid):
                axes.other_frames += 1
                continue
            answer = axes.on_frame(now_ns, fid, msg.data, remote=msg.is_remote_frame)
            if answer is not None:
                self.rtr_answered += 1
                self._send(can.Message(arbitration_id=answer[0], is_extended_id=False,
                                       data=answer[1], timestamp=now_ns / NS_PER_S))

    # -- plant views ----------------------------------------------------------------------

    @property
    def watchdog_trips(self) -> int:
        """Watchdog expiries of all axes so far."""
        return sum(a.stats.watchdog_trips for a in self.axes.axes)

    @property
    def frames_sent(self) -> int:
        """Periodic and answer frames sent so far."""
        return sum(c.sent for c in self._cyclic) + self.rtr_answered - self.send_errors

    @property
    def rejected_total(self) -> int:
        """Frames to the nodes ignored for their length so far."""
        return sum(a.stats.bad_length for a in self.axes.axes)

    #: CAN Simple has no two-frame sets: nothing is ever dropped as half of one.
    halves_dropped = 0

    @property
    def stats(self) -> EmulatorStats:
        """The counters in the own emulator's shape (the SIL report reads either)."""
        axes = [a.stats for a in self.axes.axes]
        by_name: dict[str, int] = {}
        for c in self._cyclic:
            for i, msg in enumerate(c.messages):
                fid = msg.arbitration_id
                name = f"Node{fid >> 5}_{fid & 31:#04x}"
                by_name[name] = by_name.get(name, 0) + c.sent_of(i)
        received = sum(a.frames for a in axes)
        bad = sum(a.bad_length for a in axes)
        return EmulatorStats(
            frames_sent=self.frames_sent, frames_sent_by_message=by_name,
            send_errors=self.send_errors, cmd_frames_received=received,
            cmd_frames_accepted=received - bad, rejected={"length": bad},
            sets_applied=sum(a.setpoints for a in axes), sets_ignored_disabled=0,
            halves_dropped=0, timeouts=self.watchdog_trips,
            enables=sum(a.state_requests - a.refused for a in axes), disables=0,
            faults_cleared=sum(a.clears for a in axes), other_frames=self.axes.other_frames,
            fd_frames=0)

    @property
    def enabled(self) -> bool:
        """Whether every axis is in closed loop (driving its wheel)."""
        return all(a.state == f.STATE_CLOSED_LOOP for a in self.axes.axes)

    @property
    def setpoints_rad_s(self) -> tuple[float, float, float, float]:
        """The wheel speed targets in force [rad/s at the wheel] (after the speed limit)."""
        d = self._plant.drives
        return (d[0].target_rad_s, d[1].target_rad_s, d[2].target_rad_s, d[3].target_rad_s)

    @property
    def motor_status(self) -> tuple[MotorStatus, MotorStatus, MotorStatus, MotorStatus]:
        """Each axis in the own protocol's words (for checks written against those).

        Closed loop is Enabled, a watchdog error CmdTimeout, another error Fault, else Disabled.
        """
        wd = f.WATCHDOG_EXPIRED[self.settings.firmware]

        def status(a: OdriveAxis) -> MotorStatus:
            if a.error:
                return MotorStatus.CMD_TIMEOUT if a.error & wd else MotorStatus.FAULT
            return MotorStatus.ENABLED if a.state == f.STATE_CLOSED_LOOP else \
                MotorStatus.DISABLED
        a = self.axes.axes
        return (status(a[0]), status(a[1]), status(a[2]), status(a[3]))

    def refuse_closed_loop(self, wheel: int, refuse: bool) -> None:
        """Wheel ``wheel``'s axis fails (or passes again) its closed-loop entry from now on."""
        node = self._axis(wheel).node_id
        if refuse:
            self.axes.refusing.add(node)
        else:
            self.axes.refusing.discard(node)

    def latch_error(self, wheel: int, bits: int) -> None:
        """Wheel ``wheel``'s axis latches error ``bits`` now and drops to IDLE (until cleared)."""
        self.axes.latch_error(self._axis(wheel), bits)

    def expire_watchdog(self, wheel: int) -> None:
        """Wheel ``wheel``'s watchdog expires now: WATCHDOG_TIMER_EXPIRED latched, IDLE."""
        self.axes.expire_watchdog(self._axis(wheel))

    def mute_heartbeat(self, wheel: int, muted: bool) -> None:
        """Wheel ``wheel``'s drive stops (or resumes) sending its cyclic heartbeat."""
        i = self.axes.axes.index(self._axis(wheel))
        beats = self._heartbeats
        if beats is None:
            return          # heartbeats are off on every drive already
        beats.muted = beats.muted | {i} if muted else beats.muted - {i}

    def _axis(self, wheel: int) -> OdriveAxis:
        if wheel not in (1, 2, 3, 4):
            raise ValueError(f"wheels are 1..4, got {wheel}")
        return self.axes.axes[wheel - 1]

    # -- internals ------------------------------------------------------------------------

    def _next_event_ns(self) -> int:
        t = min(self._pose.next_sample_ns, *(c.due_ns for c in self._cyclic))
        deadline = self.axes.deadline_ns
        return deadline if deadline is not None and deadline < t else t

    def _handle_events(self, t_ns: int) -> None:
        deadline = self.axes.deadline_ns
        if deadline is not None and deadline <= t_ns:
            self.axes.on_watchdog(t_ns)
        pose = self._pose
        while pose.next_sample_ns <= t_ns:
            p = self._plant
            pose.take_sample(p.x_m, p.y_m, p.phi_rad)
        for c in self._cyclic:
            if c.due_ns == t_ns:
                c.fill()
                muted = c.muted
                for i, msg in enumerate(c.messages):
                    if muted and i in muted:
                        c.skipped[i] = c.skipped.get(i, 0) + 1
                        continue
                    msg.timestamp = t_ns / NS_PER_S
                    self._send(msg)
                c.sent += len(c.messages) - len(muted)
                c.due_ns += c.period_ns

    def _send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
        except can.CanError:
            self.send_errors += 1
            return
        if self._echoes is not None:
            self._echoes.note(msg.arbitration_id, msg.data)


def odrive_settings(cfg: Config, watchdog_timeout_s: float) -> OdriveSettings:
    """The drives set up as the firmware's configuration expects them (node IDs, firmware).

    ``watchdog_timeout_s``: the drives' ``watchdog_timeout``, the plant's motor command timeout.
    """
    m = cfg.motors
    return OdriveSettings(firmware=m.odrive_firmware, node_ids=m.node_ids,
                          watchdog_timeout_s=watchdog_timeout_s)


#: Any plant side of the SIL: the own protocol's emulator, the ODrive one or the CiA 402 one.
AnyEmulator = Emulator | OdriveEmulator | Cia402Emulator
