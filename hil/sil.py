"""Software in the loop: the firmware and the emulator in lockstep on one simulated clock.

Both sides talk over python-can's ``virtual`` bus, frames encoded and decoded for real. Within
tick k (paper-notes.md: one extra tick of delay triples the errors):

1. the emulator publishes what is due up to t_k, sampled at its due time (``run_until``);
2. the firmware reads it, uses table row k and sends (``Firmware.tick``);
3. the emulator takes the setpoints, which act over [t_k, t_k + Ts) (``receive``).

Errors are measured against the ground truth (not the firmware's belief) and against the table
row the firmware used, from the tick it starts running (time spent arming is not tracking
error). The same config, plant and seed give identical frames: the report carries a SHA-256 over
every frame on the bus, in order.

Faults (``inject``, :mod:`hil.faults`) sit between the firmware and its side of the bus
(:class:`~hil.faults.FaultBus`), in a third node on the bus, in the emulator's hooks, or in the
loop itself (skipped ticks). Each injection gets an entry in the report's ``faults`` list:
when it started and ended, when anything first noticed (``detected_by``: the firmware or the
motor controllers), the firmware's fault, the reaction seen, the time until the ground-truth
robot speed fell below :data:`STOP_SPEED_M_S` (``stop_latency_s``; null where the fault needs
no stop and none came), and whether that matches the fault's expected reaction. The report's
``frames`` block accounts for every frame: what each node sent is what the others received,
plus what the faults dropped or still hold.

The report's ``outcome`` (:mod:`hil.outcome`) says whether the run did what was asked of it:
the mission finished, or every injected fault got its expected reaction; ``outcome_reason``
says why not otherwise.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from hil.angles import wrap_angle_rad
from hil.cia402.plant_side import Cia402Emulator
from hil.emulator import Emulator
from hil.faults import (
    FLAG,
    Context,
    Env,
    Expectation,
    FaultBus,
    FaultRunner,
    Injection,
    InjectorNode,
)
from hil.go_to_start_host import GoToStartHost
from hil.odrive.emulator import AnyEmulator, OdriveEmulator, odrive_settings
from hil.outcome import judge
from hil.plant_config import PlantConfig, resolve_motor_timeout_s, validate_plant
from omr_fw.config import Config
from omr_fw.errors import ConfigError, UsageError
from omr_fw.protocol.dbc import dbc_sha256_of, load_dbc_for, source_cycles
from omr_fw.protocol.motor_link import motor_link_class
from omr_fw.runtime import blackbox as bb
from omr_fw.runtime.firmware import Firmware
from omr_fw.runtime.states import Fault, Refusal, State
from omr_fw.runtime.status import FirmwareStatus
from omr_fw.tables import Tables

#: Below this position error [m] a run counts as settled (``pos_err_settle_s``).
SETTLE_POS_ERR_M = 0.01
#: Ticks simulated after the mission ends, to see the robot stop.
TAIL_S = 1.0
#: The robot counts as stopped below this speed [m/s]: its centre's speed plus its yaw rate
#: times half its wheelbase-plus-track, a bound on the speed of any wheel's contact point.
STOP_SPEED_M_S = 0.01
#: A firmware fault this long after an injection ended is no longer attributed to it [s].
ATTRIBUTION_S = 1.0

_channels = itertools.count()


#: The hashed 4-byte little-endian ID of every standard frame ID, built once (the SIL hashes
#: every frame; other IDs, extended ones from the garbage node, are converted per frame).
_ID_BYTES = tuple(i.to_bytes(4, "little") for i in range(0x800))


class _HashingBus(can.BusABC):
    """A pass-through wrapper that hashes every frame it sends, for the determinism check.

    Each frame adds its ID (4 bytes, little-endian) and its payload to the digest, as one
    update of the two concatenated (the same digest as two updates, and cheaper). Receiving
    needs nothing of the wrapper, so the instance's ``recv`` is the inner bus's own bound
    method: ten calls a SIL tick skip a Python frame each.
    """

    def __init__(self, inner: can.BusABC, digest: Any) -> None:
        super().__init__(channel=inner.channel_info)
        self._inner = inner
        self._digest = digest
        self._update = digest.update
        self.channel_info = inner.channel_info
        self.sent = 0
        self.recv = inner.recv  # type: ignore[method-assign]

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        fid = msg.arbitration_id
        prefix = _ID_BYTES[fid] if 0 <= fid < 0x800 else fid.to_bytes(4, "little")
        try:
            self._update(prefix + msg.data)
        except TypeError:           # data given as a list of ints (python-can accepts that)
            self._update(prefix + bytes(msg.data))
        self.sent += 1
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self._inner.recv(timeout), False

    def shutdown(self) -> None:
        self._inner.shutdown()
        super().shutdown()


class _TappedBus(_HashingBus):
    """A hashing bus that also keeps the frames it sends while :attr:`tap` is a list.

    The cia402 rig taps its buses during the drives' start-up, which no firmware log sees, so
    a benchmark can rebuild the SIL's hash from the start-up, its own capture and the tail.
    Untapped, the instance's ``send`` is the hashing one itself: the lockstep's every frame
    skips a Python frame and a test.
    """

    def __init__(self, inner: can.BusABC, digest: Any) -> None:
        super().__init__(inner, digest)
        self._tap: list[tuple[int, bytes]] | None = None

    @property
    def tap(self) -> list[tuple[int, bytes]] | None:
        """Where each sent frame is kept (None: nowhere)."""
        return self._tap

    @tap.setter
    def tap(self, log: list[tuple[int, bytes]] | None) -> None:
        self._tap = log
        if log is None:
            self.__dict__.pop("send", None)
        else:
            self.send = self._send_tapped  # type: ignore[method-assign]

    def _send_tapped(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._tap is not None:
            self._tap.append((msg.arbitration_id, bytes(msg.data)))
        _HashingBus.send(self, msg, timeout)


@dataclass(frozen=True)
class PoseMark:
    """A moment of a run for the path figure: where the robot truly was, and what happened.

    ``t_s`` is simulated time from tick 0 (the time base of the report's ``fault_at_s`` and
    ``injected_at_s``), not the mission time of :attr:`Series.t_s`.
    """

    t_s: float
    x_m: float
    y_m: float
    label: str


@dataclass
class Series:
    """Per-tick signals of the running phase, for plots (filled only when asked).

    Wheel speeds are at the wheel [rad/s], whatever the gear: ``wheel_cmd_rad_s`` as the
    controller commands them, ``wheel_fb_rad_s`` as the firmware's motor link reports the
    feedback (converted from the motor's units), ``wheel_rad_s`` the plant's truth. The marks
    cover the whole run: each fault the firmware latched (entering Fault or EmergencyStop,
    labelled with the fault's name) and each injection's start (labelled with its name).
    """

    t_s: list[float] = field(default_factory=list)
    x_m: list[float] = field(default_factory=list)
    y_m: list[float] = field(default_factory=list)
    phi_rad: list[float] = field(default_factory=list)
    xd_m: list[float] = field(default_factory=list)
    yd_m: list[float] = field(default_factory=list)
    phid_rad: list[float] = field(default_factory=list)
    speed_m_s: list[float] = field(default_factory=list)
    speed_d_m_s: list[float] = field(default_factory=list)
    omega_rad_s: list[float] = field(default_factory=list)
    omega_d_rad_s: list[float] = field(default_factory=list)
    pos_err_m: list[float] = field(default_factory=list)
    heading_err_deg: list[float] = field(default_factory=list)
    wheel_cmd_rad_s: list[tuple[float, float, float, float]] = field(default_factory=list)
    wheel_fb_rad_s: list[tuple[float, float, float, float]] = field(default_factory=list)
    wheel_rad_s: list[tuple[float, float, float, float]] = field(default_factory=list)
    k_1_s: list[tuple[float, float, float]] = field(default_factory=list)
    fault_marks: list[PoseMark] = field(default_factory=list)
    injection_marks: list[PoseMark] = field(default_factory=list)


@dataclass
class SilResult:
    """The report (JSON-ready) and, when recorded, the series behind it."""

    report: dict[str, Any]
    series: Series | None = None


#: Motor protocols whose own emulator the SIL runs (the own one answers every other backend
#: that speaks the DBC's motor frames).
_EMULATED_PROTOCOLS = ("omr", "odrive", "cia402")

class Rig:
    """Firmware, emulator, fault machinery and buses on one simulated clock, one tick a step.

    One tick k (see the module docstring): faults switched for t_k, the emulator publishes up
    to t_k, the firmware ticks (unless an overrun makes it skip), frames held by faults are
    released, the third node hears and sends, the emulator takes the commands.
    """

    def __init__(self, cfg: Config, plant: PlantConfig, tables: Tables, *, seed: int = 0,
                 logger: Any = None, inject: Sequence[Injection] = (),
                 with_node: bool = False, blackbox_path: str | Path | None = None) -> None:
        """Build everything; ``with_node`` adds the third node even without node faults.

        ``logger`` gets the firmware's traffic stamped with simulated time (:attr:`now_s`, from
        0 at tick 0), on the virtual :attr:`channel`; ``blackbox_path``: the firmware's black
        box (its exit dump; fault dumps beside it).
        """
        if cfg.motors.protocol not in _EMULATED_PROTOCOLS and hasattr(
                motor_link_class(cfg.motors.protocol), "from_config"):
            # A backend built from the configuration speaks frames of its own, which only its
            # own emulator answers; any other speaks the DBC's, which the own emulator answers.
            raise ConfigError(f"the SIL has no plant for the {cfg.motors.protocol} motor "
                              f"protocol ({', '.join(_EMULATED_PROTOCOLS)} only)",
                              "motors.protocol")
        refuse_inapplicable(inject, cfg.motors.protocol)
        self.cfg = cfg
        self.plant = plant
        self.db = db = load_dbc_for(cfg.bus)
        rate_hz = cfg.controller.rate_hz
        validate_plant(plant, rate_hz, cfg=cfg, db=db)
        self.period_ns = round(1e9 / rate_hz)
        channel = f"omr-sil-{next(_channels)}"
        #: The virtual bus channel every node of this rig is on.
        self.channel = channel
        #: Simulated time of the tick being run [s].
        self.now_s = 0.0
        self.digest = hashlib.sha256()
        hashing = _TappedBus if cfg.motors.protocol == "cia402" else _HashingBus
        self.bus_fw = hashing(can.Bus(interface="virtual", channel=channel), self.digest)
        self.bus_emu = hashing(can.Bus(interface="virtual", channel=channel), self.digest)
        #: cia402: every frame of the drives' start-up, in bus order, and the frames still
        #: unread by the firmware when the run ended (what its log cannot show).
        self.start_up_log: list[tuple[int, bytes]] = []
        self.tail_log: list[tuple[int, bytes]] = []
        self.fault_bus = FaultBus(self.bus_fw)
        self.bus_node: _HashingBus | None = None
        self.node: InjectorNode | None = None
        try:
            self.cols = reference_columns(tables)
            self.start_pose = (self.cols["x_m"][0], self.cols["y_m"][0],
                               self.cols["phi_rad"][0])
            self.fw = Firmware(cfg, tables, self.fault_bus, db=db, logger=logger,
                               blackbox_path=blackbox_path, log_time=self._log_time,
                               log_channel=channel)
            self.emu: AnyEmulator
            if cfg.motors.protocol == "odrive":
                self.emu = OdriveEmulator(cfg, plant, self.bus_emu, initial_pose=self.start_pose,
                                          seed=seed, db=db, settings=odrive_settings(
                                              cfg, resolve_motor_timeout_s(plant, rate_hz, cfg)))
            elif cfg.motors.protocol == "cia402":
                self.emu = Cia402Emulator(cfg, plant, self.bus_emu, initial_pose=self.start_pose,
                                          seed=seed, db=db)
            else:
                self.emu = Emulator(cfg, plant, self.bus_emu, rate_hz=rate_hz,
                                    initial_pose=self.start_pose, seed=seed, db=db)
            if with_node or any(_by_node(i) for i in inject):
                self.bus_node = _HashingBus(can.Bus(interface="virtual", channel=channel),
                                            self.digest)
                self.node = InjectorNode(self.bus_node)
            self.env = Env(self.emu, db, self.period_ns, cfg.bus.bitrate, seed, self.fault_bus,
                           self.node)
            self.runner = FaultRunner(inject, self.env)
            self.runner.on_start = self._before_start
            #: Per injection starting now: the motors' evidence and watchdog trips before it.
            self.motors_before: dict[int, tuple[int, int]] = {}
            #: Firmware frames read and left after the drives' start-up (cia402: SDO answers).
            self.fw_start_up_drained = 0
            #: cia402: per tick with new drive feedback, its age when the firmware used it [ns]
            #: (SYNC sample time to the tick that read the TPDOs).
            self.feedback_age_ns: list[int] = []
            if isinstance(self.emu, Cia402Emulator):
                self._start_up_drives(self.emu)
        except BaseException:
            self.shutdown()
            raise
        self._skip_until = 0
        self.fw_ticks = 0
        robot = cfg.robot
        self._half_span_m = 0.5 * (robot.wheelbase_m + robot.track_width_m)

    def _start_up_drives(self, emu: Cia402Emulator) -> None:
        """The firmware's SDO configuration of the drives before the loop, as ``omr-fw run``."""
        start_up = self.fw.motors.start_up  # type: ignore[attr-defined]
        buses = (self.bus_fw, self.bus_emu)
        for bus in buses:
            if isinstance(bus, _TappedBus):
                bus.tap = self.start_up_log
        try:
            emu.start_up(lambda: start_up(self.bus_fw))
        finally:
            for bus in buses:
                if isinstance(bus, _TappedBus):
                    bus.tap = None
        self.fw_start_up_drained = _drain(self.bus_fw)

    def _before_start(self, i: int) -> None:
        emu = self.emu
        self.motors_before[i] = (emu.rejected_total + emu.halves_dropped + emu.watchdog_trips,
                                 emu.watchdog_trips)

    def _log_time(self) -> float:
        return self.now_s

    def step(self, k: int) -> list[int]:
        """Simulate tick ``k``; returns the indices of the injections that started now."""
        t_ns = k * self.period_ns
        self.now_s = t_ns * 1e-9
        started = self.runner.begin_tick(k, t_ns)
        self.emu.run_until(t_ns)
        if k >= self._skip_until:
            emu = self.emu
            sample_ns = emu.drives.sync_ns if isinstance(emu, Cia402Emulator) else -1
            self.fw.tick(k)
            self.fw_ticks += 1
            if sample_ns >= 0 and k in self.fw.motors.rx_tick:
                self.feedback_age_ns.append(t_ns - sample_ns)
            skip = self.runner.skip_ticks()
            if skip:
                self._skip_until = k + 1 + skip   # the firmware counts them from its tick index
        self.runner.end_tick()
        self.emu.receive()
        return started

    def robot_speed_m_s(self) -> float:
        """Ground-truth speed bound of the robot (see :data:`STOP_SPEED_M_S`)."""
        tr = self.emu.truth
        return math.hypot(tr.vx_m_s, tr.vy_m_s) + abs(tr.omega_rad_s) * self._half_span_m

    def context(self) -> Context:
        """What the faults' expected reactions depend on, from this setup."""
        cfg = self.cfg
        fw = self.fw
        mon = cfg.monitor
        accel = self.plant.wheel_accel_limit_rad_s2 or cfg.limits.wheel_accel_limit_rad_s2
        cycles = source_cycles(self.db)
        backend = {"motor_timeout_s": resolve_motor_timeout_s(self.plant, cfg.controller.rate_hz,
                                                              cfg),
                   **_odrive_context(self), **_cia402_context(self)}
        return Context(
            period_s=cfg.period_s, pose_needed=cfg.pose.source != "odometry",
            pose_timeout_s=fw.timeouts.pose_s, feedback_timeout_s=fw.timeouts.feedback_s,
            motor_max_delta=self.plant.max_delta, send_error_ticks=mon.send_error_ticks,
            runaway_tolerance_rad_s=mon.runaway_tolerance_rad_s,
            runaway_time_s=mon.runaway_time_s, slip_time_s=mon.slip_time_s,
            overrun_limit_ticks=fw.overrun_limit_ticks, jump_margin_m=cfg.pose.jump_margin_m,
            ramp_s=cfg.limits.wheel_speed_limit_rad_s / accel,
            accel_rad_s2=self.plant.wheel_accel_limit_rad_s2,
            source_cycle_s=max(cycles.pose_s, cycles.feedback_s),
            wheel_radius_m=cfg.robot.wheel_radius_m, arming_timeout_s=cfg.runtime.arming_timeout_s,
            **backend)

    def frames(self) -> dict[str, Any]:
        """Every frame accounted for (``balanced``).

        What each node sent is what the others received, plus what the faults dropped or still
        hold, plus what is still unread in a queue (read and counted here).
        """
        fb = self.fault_bus
        fw = self.fw
        emu = self.emu
        node_sent = self.bus_node.sent if self.bus_node is not None else 0
        fw_unread = _drain(self.bus_fw, self.tail_log)
        emu_unread = _drain(self.bus_emu)
        node_unread = _drain(self.bus_node) if self.bus_node is not None else 0
        st = fw.status()
        fw_received = st.frames_accepted + st.frames_rejected
        emu_received = emu.frames_received
        to_fw = emu.stats.frames_sent + node_sent
        to_emu = fb.forwarded + node_sent
        out: dict[str, Any] = {
            "firmware_sent": st.frames_tx,
            "firmware_send_raised": fb.send_raised,
            "fault_dropped_tx": fb.tx_dropped,
            "fault_added_tx": fb.tx_added,
            "fault_held_tx": fb.held,
            "on_bus_from_firmware": fb.forwarded,
            "emulator_sent": emu.stats.frames_sent,
            "node_sent": node_sent,
            "firmware_received": fw_received,
            "fault_dropped_rx": fb.rx_dropped,
            "firmware_unread": fw_unread,
            "emulator_received": emu_received,
            "emulator_unread": emu_unread,
            "node_received": (self.node.received if self.node is not None else 0) + node_unread,
        }
        # A fault node on a cia402 bus also heard the drives' SDO start-up, both ways.
        heard_start_up = sum(emu.start_up_frames) if isinstance(emu, Cia402Emulator) else 0
        balanced = (
            st.frames_tx == fb.sent_by_firmware
            and fb.sent_by_firmware == fb.forwarded - fb.tx_added + fb.tx_dropped + fb.held
            and to_fw == fw_received + fb.rx_dropped + fw_unread
            and to_emu == emu_received + emu_unread
            and (self.node is None
                 or fb.forwarded + emu.stats.frames_sent + heard_start_up
                 == out["node_received"]))
        out["balanced"] = balanced
        if isinstance(emu, Cia402Emulator):
            sent, taken = emu.start_up_frames
            out["start_up"] = {"drives_sent": sent, "drives_received": taken,
                               "firmware_left_unread": self.fw_start_up_drained}
        return out

    def shutdown(self) -> None:
        """Close every bus (safe to call twice)."""
        for bus in (self.fault_bus, self.bus_emu, self.bus_node):
            if bus is not None:
                bus.shutdown()


def reference_columns(tables: Tables) -> dict[str, list[float]]:
    """The table columns the errors are measured against, as lists of Python floats.

    Lists, not arrays: :func:`_measure` reads one row of each every tick, and a numpy scalar
    is slower to index and to compute with (the values are the same float64 numbers).
    """
    return {name: tables.column(name).astype(np.float64).tolist() for name in (
        "x_m", "y_m", "phi_rad", "speed_m_s", "omega_rad_s", "k1_1_s", "k2_1_s", "k3_1_s")}


def refuse_inapplicable(inject: Sequence[Injection], protocol: str) -> None:
    """UsageError naming the first fault (its flag) that cannot act on backend ``protocol``."""
    for inj in inject:
        if protocol not in inj.spec.protocols:
            raise UsageError(f"fault {inj.name} applies to motors.protocol = "
                             f"{' or '.join(inj.spec.protocols)} only, not {protocol}",
                             f"{FLAG} {inj.text}")


def _odrive_context(rig: Rig) -> dict[str, Any]:
    """The ODrive drives' part of :class:`Context` (nothing on the own protocol)."""
    emu = rig.emu
    if not isinstance(emu, OdriveEmulator):
        return {}
    limit_ticks = getattr(rig.fw.motors, "heartbeat_limit_ticks", 0)
    return {"protocol": "odrive", "heartbeat_s": emu.settings.heartbeat_ms / 1000.0,
            "heartbeat_limit_s": limit_ticks * rig.cfg.period_s}


def _cia402_context(rig: Rig) -> dict[str, Any]:
    """The CiA 402 drives' part of :class:`Context` (nothing on the other backends).

    The drives' command timeout is their consumer of the firmware's heartbeat, as the
    firmware's start-up wrote it (0x1016), not a plant knob.
    """
    emu = rig.emu
    if not isinstance(emu, Cia402Emulator):
        return {}
    m = rig.cfg.motors
    limit_ticks = getattr(rig.fw.motors, "heartbeat_limit_ticks", 0)
    return {"protocol": "cia402", "heartbeat_s": m.cia402_heartbeat_ms / 1000.0,
            "heartbeat_limit_s": limit_ticks * rig.cfg.period_s,
            "motor_timeout_s": m.cia402_heartbeat_timeout_ms / 1000.0}


def _feedback_age(ages_ns: list[int]) -> dict[str, Any]:
    """The drive feedback's age when the firmware used it: SYNC (the TPDOs' sample) to tick.

    The SIL's bus has no transmission time: on a real bus the TPDOs follow the SYNC by their
    frame times, inside the same interval.
    """
    if not ages_ns:
        return {"feedback_ticks": 0, "feedback_age_min_s": None, "feedback_age_p50_s": None,
                "feedback_age_max_s": None}
    s = sorted(ages_ns)
    return {"feedback_ticks": len(s), "feedback_age_min_s": s[0] * 1e-9,
            "feedback_age_p50_s": s[len(s) // 2] * 1e-9, "feedback_age_max_s": s[-1] * 1e-9}


def _by_node(inj: Injection) -> bool:
    """Whether an injection needs the third node (garbage; a replay seen by everyone)."""
    return inj.name == "garbage" or (inj.name == "cmd-replay" and int(inj.params["seen"]) == 1)


def _drain(bus: can.BusABC, keep: list[tuple[int, bytes]] | None = None) -> int:
    """Frames still queued for ``bus`` (read and counted; ``keep`` given: appended to it)."""
    n = 0
    inner = getattr(bus, "_inner", bus)
    while (msg := inner.recv(0.0)) is not None:
        n += 1
        if keep is not None:
            keep.append((msg.arbitration_id, bytes(msg.data)))
    return n


class FaultTracker:
    """What one injection caused: first evidence, the firmware's fault, the stop."""

    def __init__(self, rig: Rig, inj: Injection, tick: int, ctx: Context, *,
                 before: FirmwareStatus | None = None, index: int | None = None) -> None:
        """Snapshot the counters at the tick the injection started.

        ``before``: the firmware's status before that tick, for its state: a fault that trips
        in the injection's own tick (a drive error its heartbeat reports at once) is the
        injection's, not one it found. ``index``: the injection's number in the rig's runner,
        for the motors' counters from just before it started.
        """
        self.inj = inj
        self.rig = rig
        self.start_tick = tick
        self.period_s = rig.cfg.period_s
        st = rig.fw.status()
        prior = before if before is not None else st
        ctx = dataclasses.replace(ctx, wheel_rad_s=st.cmd_rad_s,
                                  started=prior.state not in (State.IDLE, State.ARMED))
        self.expectation: Expectation = inj.spec.expectation(inj.params, inj.for_s, ctx)
        self._fw0 = self._fw_evidence(st)
        self._mot0 = self._motor_evidence()
        self._base = self._counts(st)
        motors = rig.motors_before.pop(index, None) if index is not None else None
        if motors is not None:
            self._mot0, self._base["motor_timeouts"] = motors
        self.counts: dict[str, int] | None = None
        self.was_faulted = prior.state in (State.FAULT, State.EMERGENCY_STOP)
        self.was_refused = prior.refusal != Refusal.NONE
        self.refused = False
        self.detected_tick: int | None = None
        self.detected_by: str | None = None
        self.fault: str | None = None
        self.fault_tick: int | None = None
        self.stop_tick: int | None = None
        self.motor_timeout_tick: int | None = None
        self.end_tick = tick + max(1, round(inj.for_s / self.period_s))
        self.done = False
        self._st = st

    @staticmethod
    def _fw_evidence(st: FirmwareStatus) -> int:
        return (st.frames_rejected + st.pose_jumps_rejected + st.own_id_frames
                + st.send_errors + st.overruns + st.host_rate_limited)

    def _motor_evidence(self) -> int:
        emu = self.rig.emu
        return emu.rejected_total + emu.halves_dropped + emu.watchdog_trips

    def _counts(self, st: FirmwareStatus) -> dict[str, int]:
        emu = self.rig.emu
        fb = self.rig.fault_bus
        return {"firmware_rejected": st.frames_rejected,
                "pose_jumps_rejected": st.pose_jumps_rejected,
                "own_id_frames": st.own_id_frames, "send_errors": st.send_errors,
                "ticks_skipped": st.overruns, "motor_rejected": emu.rejected_total,
                "motor_halves_dropped": emu.halves_dropped,
                "motor_timeouts": emu.watchdog_trips, "dropped_rx": fb.rx_dropped,
                "dropped_tx": fb.tx_dropped}

    def update(self, k: int, st: FirmwareStatus | None = None) -> None:
        """Look at tick ``k`` (after it ran); ``st``: the firmware's status after it, if taken."""
        if self.done:
            return
        rig = self.rig
        if st is None:
            st = rig.fw.status()
        self._st = st
        if self.detected_tick is None:
            if self._fw_evidence(st) != self._fw0 or (
                    not self.was_faulted and st.state == State.FAULT) or (
                    not self.was_refused and st.refusal != Refusal.NONE):
                self.detected_tick, self.detected_by = k, "firmware"
            elif self._motor_evidence() != self._mot0:
                self.detected_tick, self.detected_by = k, "motors"
        if self.motor_timeout_tick is None and rig.emu.watchdog_trips != self._base[
                "motor_timeouts"]:
            self.motor_timeout_tick = k
        attributable = k <= self.end_tick + round(ATTRIBUTION_S / self.period_s)
        if (self.fault_tick is None and not self.was_faulted and attributable
                and st.state == State.FAULT):
            self.fault_tick = k
            self.fault = st.fault.name.lower()
        elif (self.fault_tick is None and attributable and not self.was_refused
                and st.refusal != Refusal.NONE):
            self.fault = st.refusal.name.lower()     # a refused Start: nothing to stop
            self.refused = True
            self.fault_tick = k
        # A stop is looked for while the fault may still cause one, or after a fault it caused
        # (a drive that ignores disable stops only when its fault ends).
        wants_stop = (self.expectation.stop and attributable) or (
            self.fault_tick is not None and not self.refused)
        if self.stop_tick is None and wants_stop and rig.robot_speed_m_s() < STOP_SPEED_M_S:
            self.stop_tick = k
        if not attributable and self.counts is None:
            self.counts = self._delta()
        if not attributable and (self.stop_tick is not None or not wants_stop):
            self.done = True

    def _delta(self) -> dict[str, int]:
        now = self._counts(self._st)
        return {key: now[key] - self._base[key] for key in now}

    def entry(self) -> dict[str, Any]:
        """The report's entry for this injection."""
        ts = self.period_s
        inj = self.inj
        exp = self.expectation

        def at(tick: int | None) -> float | None:
            return None if tick is None else round(tick * ts, 9)

        def since(tick: int | None) -> float | None:
            return None if tick is None else round((tick - self.start_tick) * ts, 9)

        stop_latency = since(self.stop_tick)
        counts = self.counts if self.counts is not None else self._delta()
        as_expected: bool | None = None
        if exp.judged:
            as_expected = self.fault == exp.fault
            if exp.stop:
                as_expected &= (stop_latency is not None and exp.stop_within_s is not None
                                and stop_latency <= exp.stop_within_s)
            else:
                as_expected &= stop_latency is None or stop_latency > inj.for_s
        return {
            "name": inj.name,
            "injection": inj.canonical(),
            "params": dict(inj.params),
            "injected_at_s": at(self.start_tick),
            "cleared_at_s": at(self.end_tick),
            "detected_at_s": at(self.detected_tick),
            "detected_by": self.detected_by,
            "detection_latency_s": since(self.detected_tick),
            "fault": self.fault,
            "fault_at_s": at(self.fault_tick),
            "motor_timeout_at_s": at(self.motor_timeout_tick),
            "reaction": self._reaction(counts),
            "stop_latency_s": stop_latency,
            "expected": inj.spec.reaction,
            "expected_fault": exp.fault,
            "expected_stop": exp.stop,
            "expected_stop_within_s": exp.stop_within_s,
            "as_expected": as_expected,
            "counts": counts,
        }

    def _reaction(self, counts: dict[str, int]) -> str:
        parts: list[str] = []
        ts = self.period_s
        if self.fault_tick is not None and self.refused:
            parts.append(f"firmware: Start refused ({self.fault}) at {self.fault_tick * ts:.3f} "
                         f"s")
        elif self.fault_tick is not None:
            parts.append(f"firmware: {self.fault} fault at {self.fault_tick * ts:.3f} s, zero "
                         f"setpoints and disable")
        if self.motor_timeout_tick is not None:
            parts.append(f"motors: command timeout at {self.motor_timeout_tick * ts:.3f} s, "
                         f"stopped by themselves")
        counted = [f"{key} {value}" for key, value in counts.items()
                   if value and key not in ("motor_timeouts",)]
        if counted:
            parts.append("counted: " + ", ".join(counted))
        if self.stop_tick is not None:
            parts.append(f"robot stopped at {self.stop_tick * ts:.3f} s")
        return "; ".join(parts) if parts else "none observed"


def run_sil(cfg: Config, plant: PlantConfig, tables: Tables, *, seed: int = 0,
            plant_name: str = "custom", logger: Any = None, record_series: bool = False,
            progress: Callable[[float], None] | None = None,
            inject: Sequence[Injection] = (),
            observer: Callable[[int, Firmware, Any], None] | None = None,
            stop_after_s: float | None = None,
            blackbox_path: str | Path | None = None,
            instrument: Callable[[Rig], None] | None = None,
            go_to_start: bool = False) -> SilResult:
    """Run the whole mission through firmware and emulator; returns the report.

    The firmware starts itself (``--autostart``, with the start-pose assertion an honest
    operator would give: :func:`honest_at_start`) as soon as pose and feedback are fresh; the
    run ends ``TAIL_S`` after the firmware leaves the running state (and after the last
    injection ended), or when it never gets there within the arming allowance. ``inject``:
    faults (:func:`hil.faults.parse_injection`); ``observer(k, fw, emu)`` is called after
    every tick (tests watch the firmware tick by tick with it); ``stop_after_s`` ends the run
    at that simulated time at the latest (a fault test need not fly the whole mission).
    ``blackbox_path``: the firmware's black box (fault dumps; the exit dump is the caller's
    ``Firmware.shutdown``). ``instrument(rig)`` is called once, when the rig is built and
    before the first tick: a benchmark wraps the parts it times on those instances
    (``rig.step``, ``rig.emu.run_until``, ``rig.fw.tick``, ``rig.emu.receive``), which the loop
    looks up every tick; None, the default, adds nothing to the loop. ``go_to_start``: no
    autostart; a host on the third node sends GoToStart, then Start once the robot is there
    (:class:`hil.go_to_start_host.GoToStartHost`; the report's ``go_to_start`` says how it went).
    """
    rig = Rig(cfg, plant, tables, seed=seed, logger=logger, inject=inject,
              blackbox_path=blackbox_path, with_node=go_to_start)
    try:
        fw, emu = rig.fw, rig.emu
        host = GoToStartHost(rig) if go_to_start else None
        if host is None:
            fw.request_autostart(at_start=honest_at_start(cfg, plant))
        ctx = rig.context()
        injections = rig.runner.injections
        trackers: list[FaultTracker | None] = [None] * len(injections)
        series = Series() if record_series else None
        bb_row = fw.blackbox.new_row()
        if instrument is not None:
            instrument(rig)
        wall0 = time.perf_counter()
        stats = _Stats()
        period_s = cfg.period_s
        tail_ticks = round(TAIL_S / period_s)
        start_wait_ticks = round((cfg.runtime.arming_timeout_s + 1.0) / period_s)
        arming_ticks = start_wait_ticks + (0 if host is None else host.allowance_ticks)
        inject_end_tick = math.ceil(rig.runner.end_ns / rig.period_ns) + tail_ticks \
            if inject else 0
        max_ticks = max(arming_ticks + tables.n_rows + tail_ticks, inject_end_tick) + tail_ticks
        if stop_after_s is not None:
            max_ticks = min(max_ticks, round(stop_after_s / period_s) + 1)
        left_tick: int | None = None
        was_running = False
        finished = False
        fault_tick: int | None = None
        k = 0
        before = fw.status()
        for k in range(max_ticks):
            for i in rig.step(k):
                trackers[i] = FaultTracker(rig, injections[i], k, ctx, before=before,
                                           index=i)
                if series is not None:
                    series.injection_marks.append(_mark(emu, k * period_s, injections[i].name))
            was_stopped = before.state in (State.FAULT, State.EMERGENCY_STOP)
            st = before = fw.status()
            for tracker in trackers:
                if tracker is not None:
                    tracker.update(k, st)
            if observer is not None:
                observer(k, fw, emu)
            state = st.state
            if host is not None:
                host.step(k, state, st.refusal)
            if state == State.FINISHED:
                finished = True
            elif state in (State.FAULT, State.EMERGENCY_STOP):
                if fault_tick is None:
                    fault_tick = k
                if series is not None and not was_stopped:
                    series.fault_marks.append(_mark(
                        emu, k * period_s, st.fault.name.lower() if st.fault != Fault.NONE
                        else state.name.lower()))
            if state == State.RUNNING:
                if not was_running:
                    stats.start_tick = k
                was_running = True
                left_tick = None
                _measure(stats, series, st, emu, rig.cols, period_s=period_s)
                if series is not None:
                    series.wheel_fb_rad_s.append(_feedback_rad_s(fw, bb_row))
            elif was_running:
                if left_tick is None:
                    left_tick = k
                stats.measure_stop(emu)
                if k - left_tick + 1 >= tail_ticks and k >= inject_end_tick:
                    break
            elif k > arming_ticks and k >= inject_end_tick:
                break
            elif host is not None and not host.busy and k - host.ended_tick > start_wait_ticks:
                break       # refused, interrupted, or the Start after it was not taken
            if progress is not None and k % 500 == 0:
                progress(min(1.0, k / max_ticks))
        wall_s = time.perf_counter() - wall0
        if progress is not None:
            progress(1.0)
        st = fw.status()
        report = _report(cfg, st, emu, stats, plant_name=plant_name, seed=seed, ticks=k + 1,
                         wall_s=wall_s, buses=(rig.bus_fw, rig.bus_emu),
                         frames_sha256=rig.digest.hexdigest(), dbc_sha256=dbc_sha256_of(fw.db))
        if host is not None:
            report["go_to_start"] = host.entry()
        report["faults"] = [t.entry() if t is not None else _never_started(inj)
                            for t, inj in zip(trackers, injections, strict=True)]
        report["frames"] = rig.frames()
        if isinstance(emu, Cia402Emulator):
            report["cia402"] = _feedback_age(rig.feedback_age_ns)
        report["finished"] = finished
        report["fault_at_s"] = None if fault_tick is None else round(fault_tick * period_s, 9)
        judged = judge(report, n_rows=tables.n_rows)
        report["outcome"] = judged.name
        report["outcome_reason"] = judged.reason
        report["monitors"] = {
            "motor_worst_rad_s": st.motor_worst_rad_s,
            "slip_worst_m_s": st.slip_worst_m_s,
            "own_id_frames": st.own_id_frames,
            "ticks_skipped": st.overruns,
            "pose_jumps_rejected": st.pose_jumps_rejected,
            "pose_ages_rejected": st.pose_ages_rejected,
            "path_worst_m": st.path_worst_m,
            "path_worst_deg": math.degrees(st.path_worst_rad),
            "host_rate_limited": st.host_rate_limited,
            "send_errors": st.send_errors,
        }
    finally:
        rig.shutdown()
    return SilResult(report=report, series=series)


def honest_at_start(cfg: Config, plant: PlantConfig) -> bool:
    """Whether an honest operator would assert that the robot stands at the start.

    The simulation knows the truth: the plant's start offset within the start tolerances.
    With ``pose.source = "odometry"`` only such an assertion starts the mission; a plant placed
    further off gets a plain Start, which the firmware refuses there.
    """
    dist_m = math.hypot(plant.start_offset_x_m, plant.start_offset_y_m)
    return (dist_m <= cfg.start.position_tolerance_m
            and abs(plant.start_offset_deg) <= cfg.start.heading_tolerance_deg)


def _never_started(inj: Injection) -> dict[str, Any]:
    """The entry of an injection the run ended before (its start lies beyond the run)."""
    return {"name": inj.name, "injection": inj.canonical(), "params": dict(inj.params),
            "injected_at_s": None, "cleared_at_s": None, "detected_at_s": None,
            "detected_by": None, "detection_latency_s": None, "fault": None,
            "fault_at_s": None, "motor_timeout_at_s": None,
            "reaction": "not injected: the run ended first",
            "stop_latency_s": None, "expected": inj.spec.reaction, "expected_fault": None,
            "expected_stop": None, "expected_stop_within_s": None, "as_expected": None,
            "counts": {}}


@dataclass
class _Stats:
    start_tick: int = -1
    n: int = 0
    max_pos: float = 0.0
    sum_pos2: float = 0.0
    max_head: float = 0.0
    sum_head2: float = 0.0
    max_speed: float = 0.0
    max_yaw: float = 0.0
    last_above_settle_s: float | None = None
    first_s: float | None = None
    final_speed_m_s: float = 0.0

    def measure_stop(self, emu: AnyEmulator) -> None:
        """After the mission: how fast the robot still moves."""
        self.final_speed_m_s = _stop_speed(emu)


def _measure(st: _Stats, series: Series | None, fw: FirmwareStatus, emu: AnyEmulator,
             cols: dict[str, list[float]], *, period_s: float) -> None:
    """Add the errors of one running tick against table row ``fw.row`` (its status).

    ``cols``: :func:`reference_columns`. It runs every tick, so it reads the truth without
    building a :class:`~hil.plant.Truth` (the series needs the wheel speeds: it does).
    """
    row = fw.row
    x, y, phi, vx, vy, omega = emu.pose_and_velocity()
    xd, yd, phid = cols["x_m"][row], cols["y_m"][row], cols["phi_rad"][row]
    pos = math.hypot(x - xd, y - yd)
    head = abs(wrap_angle_rad(phid - phi))
    speed = math.hypot(vx, vy)
    e_speed = abs(speed - cols["speed_m_s"][row])
    e_yaw = abs(omega - cols["omega_rad_s"][row])
    st.n += 1
    st.max_pos = max(st.max_pos, pos)
    st.sum_pos2 += pos * pos
    st.max_head = max(st.max_head, head)
    st.sum_head2 += head * head
    st.max_speed = max(st.max_speed, e_speed)
    st.max_yaw = max(st.max_yaw, e_yaw)
    run_t = row * period_s
    if st.first_s is None:
        st.first_s = run_t
    if pos >= SETTLE_POS_ERR_M:
        st.last_above_settle_s = run_t
    if series is not None:
        series.t_s.append(run_t)
        series.x_m.append(x)
        series.y_m.append(y)
        series.phi_rad.append(phi)
        series.xd_m.append(xd)
        series.yd_m.append(yd)
        series.phid_rad.append(phid)
        series.speed_m_s.append(speed)
        series.speed_d_m_s.append(cols["speed_m_s"][row])
        series.omega_rad_s.append(omega)
        series.omega_d_rad_s.append(cols["omega_rad_s"][row])
        series.pos_err_m.append(pos)
        series.heading_err_deg.append(math.degrees(wrap_angle_rad(phid - phi)))
        c = fw.cmd_rad_s
        series.wheel_cmd_rad_s.append((c[0], c[1], c[2], c[3]))
        series.wheel_rad_s.append(emu.truth.wheel_rad_s)
        series.k_1_s.append((cols["k1_1_s"][row], cols["k2_1_s"][row], cols["k3_1_s"][row]))


def _mark(emu: AnyEmulator, t_s: float, label: str) -> PoseMark:
    """The robot's true position now, marked with ``label``."""
    x, y, _phi, _vx, _vy, _omega = emu.pose_and_velocity()
    return PoseMark(t_s=round(t_s, 9), x_m=x, y_m=y, label=label)


def _feedback_rad_s(fw: Firmware, row: Any) -> tuple[float, float, float, float]:
    """The wheel feedback the firmware used in its last tick (its black-box row) [rad/s]."""
    if not fw.blackbox.latest_into(row):
        return (math.nan, math.nan, math.nan, math.nan)
    return (row[bb.FB_W1], row[bb.FB_W2], row[bb.FB_W3], row[bb.FB_W4])


def _stop_speed(emu: AnyEmulator) -> float:
    tr = emu.truth
    return math.hypot(tr.vx_m_s, tr.vy_m_s)


def _report(cfg: Config, fw: FirmwareStatus, emu: AnyEmulator, st: _Stats, *,
            plant_name: str,
            seed: int, ticks: int, wall_s: float, buses: tuple[_HashingBus, _HashingBus],
            frames_sha256: str, dbc_sha256: str | None) -> dict[str, Any]:
    bus_fw, bus_emu = buses
    es = emu.stats
    sim_time_s = ticks * cfg.period_s
    emu_rejected = sum(es.rejected.values())
    settle: float | None
    if st.n == 0:
        settle = None
    elif st.last_above_settle_s is None:
        settle = 0.0
    else:
        settle = st.last_above_settle_s + cfg.period_s
        if settle > (st.n - 1) * cfg.period_s:
            settle = None
    return {
        "plant": plant_name,
        "seed": seed,
        "rate_hz": cfg.controller.rate_hz,
        "zeta": cfg.controller.zeta,
        "g": cfg.controller.g,
        "pose_source": cfg.pose.source,
        "ticks": ticks,
        "running_ticks": st.n,
        "sim_time_s": sim_time_s,
        "wall_s": wall_s,
        "realtime_factor": sim_time_s / wall_s if wall_s > 0 else math.inf,
        "max_pos_err_m": st.max_pos,
        "rms_pos_err_m": math.sqrt(st.sum_pos2 / st.n) if st.n else 0.0,
        "max_heading_err_deg": math.degrees(st.max_head),
        "rms_heading_err_deg": math.degrees(math.sqrt(st.sum_head2 / st.n)) if st.n else 0.0,
        "max_speed_err_m_s": st.max_speed,
        "max_yaw_rate_err_rad_s": st.max_yaw,
        "pos_err_settle_s": settle,
        "final_state": fw.state.name.lower(),
        "final_fault": fw.fault.name.lower(),
        "motor_fault_detail": fw.motor_fault_detail,
        "start_refusal": fw.refusal.name.lower(),
        "start_refusal_detail": fw.not_enabled_detail,
        "final_speed_m_s": _stop_speed(emu),
        "frames_tx": bus_fw.sent + bus_emu.sent,
        "frames_rx": fw.frames_accepted + fw.frames_rejected + es.cmd_frames_received,
        "frames_rejected": fw.frames_rejected + emu_rejected,
        "firmware_frames_tx": bus_fw.sent,
        "firmware_rejected": fw.rejected_by_reason,
        "emulator_frames_tx": bus_emu.sent,
        "emulator_rejected": dict(es.rejected),
        "emulator_sets_applied": es.sets_applied,
        "motor_timeouts": es.timeouts,
        "frames_sha256": frames_sha256,
        "dbc_sha256": dbc_sha256,
    }
