"""The loop shell around the control law: one tick as six named stages over preallocated records.

:class:`Firmware` is built once from the configuration, the DBC and the tables (every part and
parameter below); :meth:`Firmware.tick` then runs, per control period, these stages in this
order (paper-notes.md: one extra tick of delay triples the tracking error, so the frames sampled
at t_k must be used at tick k):

1. **sense** (:meth:`~Firmware._sense`): count the ticks a late loop skipped; drain the bus (at
   most ``runtime.max_frames_per_tick`` frames) into the receivers (motor link, pose, host),
   which keep each source's newest accepted values with its receive tick; every bad frame is
   counted and dropped, none raises; this firmware's own frames handed back by the bus
   (``is_rx`` false, or on udp_multicast an exact copy of one it sent:
   :mod:`omr_fw.protocol.own_echo`) are counted as ``own_echo`` and skipped; a None from
   ``recv`` while frames still wait (a frame python-can's software filter dropped, a serial
   adapter's answer line: :func:`omr_fw.busio.rx_pending_probe`) does not end it. Then
   integrate odometry up to this tick (skipped ticks included) and offer a newly completed
   pose sample to the estimator. What the receivers do not keep goes into one
   :class:`SenseRecord`.
2. **judge** (:meth:`~Firmware._judge`): freshness by the loop's own receive tick (never
   ``msg.timestamp``); a frame that waited in the receive queue looks fresh by its receive
   tick, so a drain that ends at its bound with frames still queued for longer than
   ``runtime.max_backlog_s`` (default: the shorter freshness timeout, the silence the loop
   tolerates) makes every source stale (its timeout fault). Then every monitor
   (:mod:`omr_fw.runtime.monitors`: runaway/stuck motors, slip, host heartbeat), all into one
   :class:`~omr_fw.runtime.states.FaultEvidence`, ranked by the one fault arbiter
   :func:`~omr_fw.runtime.states.rank_faults`.
3. **decide** (:meth:`~Firmware._decide`): the host command (or ``--autostart``'s Start) and the
   fault into the state machine's :class:`~omr_fw.runtime.states.TickInputs`; the state machine
   makes every state change.
4. **act** (:meth:`~Firmware._act`): step the controller on table row ``tick − start tick``
   while running; a non-finite result or a path beyond its tolerance is latched as a fault by
   the state machine and zero goes out in the same tick; the go-to-start law
   (:mod:`omr_fw.runtime.go_to_start`) while going to the start; velocity mode's commander in
   VELOCITY; the controlled ramp to zero while stopping, paused or waiting at a stop for the
   host (a row of the tables' ``host_stop_rows`` reached); zero otherwise.
5. **publish** (:meth:`~Firmware._publish`): the motor link's setpoint frames every tick, its
   arm/disarm frames on change and at their cycle, status and telemetry at their cycles and on
   every state change; the motor monitor learns what was sent.
6. **record** (:meth:`~Firmware._record`): the tick's black-box row in its named slots, and a
   fault's own dump when this tick latched one (the exit dump is :meth:`Firmware.shutdown`'s).

:meth:`shutdown` is the exit path of every way the loop ends (signal, exception, end of run):
zero setpoints and disable go out before anything else is closed, with SIGINT/SIGTERM deferred
until the sequence is complete (:func:`omr_fw.runtime.signals.run_uninterrupted`).

The traffic log (``logger``, a python-can listener) gets every frame received and sent, stamped
and marked by :class:`~omr_fw.runtime.traffic_log.TrafficLog` (the SIL passes simulated time).

Faults, in the order the arbiter ranks them (the first one found is the one reported; the
state machine latches it only while arming, running or stopping):

* **Overrun**: the tick index jumped by more ticks than the shorter freshness timeout (a late
  real-time loop skips the ticks it missed and uses the row for *now*; frames that waited in the
  socket during the stall would otherwise look fresh). A shorter jump is only counted
  (:attr:`Firmware.ticks_skipped`, the one overrun count: a real-time clock skips exactly the
  ticks it missed, so the jumps in the tick index are its overruns).
* **PoseTimeout** / **PoseJump**: no pose sample accepted for the pose timeout; PoseJump when
  samples did arrive but were rejected as physically impossible jumps. Samples older than
  ``pose.max_age_s`` by their own ``Pose_Age`` are rejected (``est.ages_rejected``), so a source
  that only sends those times out.
* **FeedbackTimeout**: a wheel's feedback older than its timeout.
* **SendError**: ``monitor.send_error_ticks`` consecutive ticks with a failed send.
* **BadFrames**: an E2E-valid frame on an ID this firmware transmits, sent by another node (a
  replay, a second firmware, a spoofer), classic or CAN FD: the motor controllers cannot tell
  it from ours.
* **MotorFault**: a motor not Enabled while it should be, or a wheel that does not turn as
  commanded (stuck); **MotorRunaway**: a wheel faster than commanded or turning while disabled.
* **WheelSlip**: pose and wheel odometry disagree.
* **HostTimeout**: no valid host frame for ``monitor.host_heartbeat_timeout_s`` (when set).
* **PathTolerance**: the controller's tracking error beyond ``monitor.path_tolerance_m`` /
  ``monitor.path_tolerance_deg`` for ``monitor.path_tolerance_time_s``
  (:class:`omr_fw.runtime.monitors.PathToleranceMonitor`); judged on the controller's error of
  this tick, after the others, and latched in the same tick like NonFinite.

Every reaction is the same: zero setpoints and disable in the same tick. A motor that ignores
disable cannot be stopped by this firmware: that needs a hardware safe-torque-off.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from omr_fw.angles import wrap_angle_rad
from omr_fw.busio import echoes_own_frames, marks_own_frames, rx_pending_probe
from omr_fw.config import Config, resolve_timeouts
from omr_fw.config_check import check_bus_range
from omr_fw.controller import LtvController
from omr_fw.errors import ConfigError, TablesError
from omr_fw.kinematics import MecanumKinematics
from omr_fw.protocol.codec import MessageCodec, build_codecs
from omr_fw.protocol.dbc import cycle_time_s, load_dbc, source_cycles
from omr_fw.protocol.e2e import RxStatus
from omr_fw.protocol.frame_buffer import FrameBuffer, TxMessage
from omr_fw.protocol.host_link import HostCommandReceiver, StatusTransmitter
from omr_fw.protocol.host_velocity import HostVelocityReceiver
from omr_fw.protocol.inbox import Inbox
from omr_fw.protocol.motor_link import MotorLink, describe_not_enabled, open_motor_link
from omr_fw.protocol.motor_link import describe_fault as describe_motor_fault
from omr_fw.protocol.own_echo import OwnEchoes
from omr_fw.protocol.pose_rx import PoseReceiver
from omr_fw.runtime import blackbox as bb
from omr_fw.runtime.blackbox import BlackBox, DumpNames
from omr_fw.runtime.estimator import PoseEstimator
from omr_fw.runtime.go_to_start import GoToStartLaw
from omr_fw.runtime.monitors import (
    MOTOR_RUNAWAY,
    MOTOR_STUCK,
    MotorMonitor,
    PathToleranceMonitor,
    SlipMonitor,
)
from omr_fw.runtime.signals import run_uninterrupted
from omr_fw.runtime.states import (
    MOTION_STATES,
    Command,
    Fault,
    FaultEvidence,
    Refusal,
    State,
    StateMachine,
    TickInputs,
    rank_faults,
)
from omr_fw.runtime.status import FirmwareStatus
from omr_fw.runtime.traffic_log import TrafficLog
from omr_fw.runtime.velocity import VelocityCommander
from omr_fw.tables import Tables

# Enum members the tick compares against, as module globals (one global lookup instead of an
# attribute lookup on the enum class; each alias is the member itself).
_IDLE, _ARMED, _RUNNING, _STOPPING = State.IDLE, State.ARMED, State.RUNNING, State.STOPPING
_ESTOP, _VELOCITY, _PAUSED = State.EMERGENCY_STOP, State.VELOCITY, State.PAUSED
_FINISHED = State.FINISHED
_GOING, _WAITING = State.GOING_TO_START, State.WAITING_AT_STOP
_HOLDING_STATES = (State.PAUSED, State.WAITING_AT_STOP)
_STARTABLE_STATES = (State.IDLE, State.FINISHED)
_LATCHED_STATES = (State.FAULT, State.EMERGENCY_STOP)
_DRIVING_STATES = (State.RUNNING, State.STOPPING, State.VELOCITY, State.PAUSED,
                   State.GOING_TO_START, State.WAITING_AT_STOP)
_CMD_NONE, _CMD_START, _CMD_RESET, _CMD_START_AT, _CMD_RESUME = (
    Command.NONE, Command.START, Command.RESET, Command.START_AT_START_POSE, Command.RESUME)
_CMD_GO_TO_START = Command.GO_TO_START
_NO_FAULT = Fault.NONE
_RX_UNHANDLED_ID = RxStatus.UNHANDLED_ID
_RX_FD_FRAME = RxStatus.FD_FRAME
#: Command member by code (the DBC's Host_Command values are 0..n-1).
_COMMAND_OF: tuple[Command, ...] = tuple(Command(i) for i in range(len(Command)))


def host_stop_rows(tables: Tables) -> tuple[int, ...]:
    """The tables' ``host_stop_rows`` (ascending rows inside the table), or TablesError."""
    rows = tables.header.get("host_stop_rows", [])
    if not (isinstance(rows, list) and all(
            type(r) is int and 0 < r < tables.n_rows for r in rows)
            and rows == sorted(set(rows))):
        raise TablesError(f"host_stop_rows: expected ascending row numbers from 1 to "
                          f"{tables.n_rows - 1}, got {str(rows)[:80]}", "tables")
    return tuple(rows)


class SenseRecord:
    """What the sense stage found beyond the receivers' own state (one instance, reused)."""

    __slots__ = ("backlogged", "gap_ticks", "pose_jumped", "pose_stale_before_sample")

    def __init__(self) -> None:
        """Nothing sensed yet."""
        #: Ticks skipped since the last tick (0 on the first: a late start is no stall).
        self.gap_ticks = 0
        #: The drain ended at its bound for longer than ``runtime.max_backlog_s``.
        self.backlogged = False
        #: The pose was stale before this tick's sample was offered (see :meth:`Firmware._sense`).
        self.pose_stale_before_sample = False
        #: Pose samples were rejected as jumps since the last accepted one.
        self.pose_jumped = False


class Firmware:
    """The on-target firmware: one instance per bus, driven by a clock via :meth:`tick`."""

    def __init__(self, cfg: Config, tables: Tables, bus: can.BusABC, *, db: Any = None,
                 logger: Any = None, blackbox_path: str | Path | None = None,
                 log_time: Callable[[], float] | None = None,
                 log_channel: str | None = None) -> None:
        """Build every part once; nothing is allocated per tick beyond frames and ints.

        Tables baked for another loop rate are refused here too (the commands check the whole
        bake first): row k must be tick k, or the robot runs the path at the wrong speed. So is
        a wheel-speed limit the DBC cannot carry (:func:`~omr_fw.config_check.check_bus_range`,
        which ``config check`` and ``run`` apply first): the codec would clip wheels one by one.
        ``blackbox_path``: the exit dump; fault dumps go beside it (:class:`DumpNames`).
        ``log_time``/``log_channel``: the traffic log's time stamp and channel (module docstring;
        the channel defaults to the bus's ``channel_info``).
        """
        self.cfg = cfg
        self.db = db if db is not None else load_dbc()
        self.bus = bus
        self.period_s = cfg.period_s
        if tables.rate_hz != cfg.controller.rate_hz:
            raise TablesError(f"tables baked at {tables.rate_hz:g} Hz, config runs at "
                              f"{cfg.controller.rate_hz:g} Hz", "tables")
        self.tables = tables
        self.kin = MecanumKinematics.from_config(cfg)
        self.ctrl = LtvController(
            tables.data, tables.columns, self.kin,
            wheel_speed_limit_rad_s=cfg.limits.wheel_speed_limit_rad_s,
            setpoint_accel_limit_rad_s2=cfg.limits.setpoint_accel_limit_rad_s2,
            period_s=self.period_s, feedforward=cfg.controller.feedforward)
        self.timeouts = resolve_timeouts(cfg, source_cycles(self.db))
        codecs = build_codecs(self.db)
        self.motors: MotorLink = open_motor_link(cfg.motors.protocol, self.db, codecs, cfg)
        beyond = check_bus_range(cfg, self.db)
        if beyond:
            raise ConfigError(beyond[0].reason, beyond[0].key)
        self.pose_rx = PoseReceiver(self.db, codecs, period_s=self.period_s)
        mon = cfg.monitor
        self.host_rx = HostCommandReceiver(self.db, codecs, period_s=self.period_s,
                                           min_interval_s=mon.host_command_interval_s)
        self.status_tx = StatusTransmitter(self.db, codecs)
        drive = cfg.drive
        #: Velocity mode's receiver; None when ``[drive] velocity_mode`` is off (the inbox then
        #: rejects HostVelocity frames as unhandled).
        self.vel_rx = (HostVelocityReceiver(self.db, codecs, period_s=self.period_s)
                       if drive.velocity_mode else None)
        self.inbox = Inbox(self.db, self.motors, self.pose_rx, self.host_rx,
                           *(() if self.vel_rx is None else (self.vel_rx,)))
        self.velocity = VelocityCommander(
            self.kin, self.period_s, max_speed_m_s=drive.max_speed_m_s,
            max_omega_rad_s=drive.max_omega_rad_s, accel_m_s2=drive.accel_m_s2,
            alpha_rad_s2=drive.alpha_rad_s2,
            wheel_speed_limit_rad_s=cfg.limits.wheel_speed_limit_rad_s,
            wheel_accel_limit_rad_s2=cfg.limits.wheel_accel_limit_rad_s2)
        self._velocity_timeout_ticks = math.ceil(drive.velocity_timeout_s / self.period_s - 1e-9)
        r = cfg.robot.wheel_radius_m
        k_m = 0.5 * (cfg.robot.wheelbase_m + cfg.robot.track_width_m)
        w_max = cfg.limits.wheel_speed_limit_rad_s
        self.est = PoseEstimator(
            cfg.pose.source, self.kin, self.period_s,
            max_speed_m_s=r * w_max, max_yaw_rate_rad_s=r * w_max / k_m,
            jump_margin_m=cfg.pose.jump_margin_m,
            jump_margin_rad=math.radians(cfg.pose.jump_margin_deg),
            stale_after_ticks=self.timeouts.pose_ticks, max_age_s=cfg.pose.max_age_s)
        self.sm = StateMachine(
            arming_timeout_ticks=max(1, round(cfg.runtime.arming_timeout_s / self.period_s)),
            fault_hold_ticks=math.ceil(mon.fault_hold_s / self.period_s - 1e-9),
            start_after_reset_ticks=math.ceil(mon.start_after_reset_s / self.period_s - 1e-9),
            go_to_start=cfg.go_to_start.enabled, absolute_pose=cfg.pose.source != "odometry")
        self.motor_mon = MotorMonitor(
            self.period_s, wheel_accel_limit_rad_s2=cfg.limits.wheel_accel_limit_rad_s2,
            tolerance_rad_s=mon.runaway_tolerance_rad_s, time_s=mon.runaway_time_s,
            command_delay_s=self.timeouts.motor_cmd_s)
        self.slip_mon = SlipMonitor(
            self.kin, self.period_s, tolerance_m_s=mon.slip_tolerance_m_s, time_s=mon.slip_time_s,
            pose_cycle_s=cycle_time_s(self.db, "PoseA") or self.period_s,
            max_age_s=cfg.pose.max_age_s,
            half_diagonal_m=0.5 * math.hypot(cfg.robot.wheelbase_m, cfg.robot.track_width_m))
        self.path_mon = PathToleranceMonitor(
            self.period_s, tolerance_m=mon.path_tolerance_m,
            tolerance_rad=math.radians(mon.path_tolerance_deg), time_s=mon.path_tolerance_time_s)
        self._send_error_ticks = mon.send_error_ticks
        self._heartbeat_ticks = (math.ceil(mon.host_heartbeat_timeout_s / self.period_s - 1e-9)
                                 if mon.host_heartbeat_timeout_s > 0.0 else 0)
        #: Whether the host deadman is on: fixed by the config, so judged once here and not
        #: per tick (the tick reads only this flag while it is off).
        self._host_deadman = self._heartbeat_ticks > 0
        self._needs_pose = cfg.pose.source != "odometry"
        #: A tick-index jump longer than this is an Overrun fault (see the module docstring).
        self.overrun_limit_ticks = (min(self.timeouts.pose_ticks, self.timeouts.feedback_ticks)
                                    if self._needs_pose else self.timeouts.feedback_ticks)
        # IDs this firmware sends: the same ID E2E-valid from elsewhere is another node's frame.
        self._own_codecs: dict[int, MessageCodec] = {
            c.frame_id: c for c in codecs.values()
            if c.frame_id in (*self.motors.tx_frame_ids, *self.status_tx.tx_frame_ids)}
        self.blackbox = BlackBox(max(1, round(cfg.runtime.blackbox_s / self.period_s)))
        self.blackbox_path = Path(blackbox_path) if blackbox_path is not None else None
        self._dump_names = DumpNames(self.blackbox_path) if self.blackbox_path else None
        #: Every black-box file written, in order (fault dumps, then the exit dump).
        self.blackbox_files: list[Path] = []
        #: Why the last black-box dump failed ("" when none did).
        self.blackbox_error = ""
        self._fault_dumped: tuple[int, int] | None = None
        self._exit_dumped = False
        self._log = None if logger is None else TrafficLog(
            logger, log_channel if log_channel is not None else str(
                getattr(bus, "channel_info", "") or ""), log_time)
        self._enable_every = self._ticks_of_cycle(self.motors.arm_cycle_s)
        self._status_every = self._ticks_of("FwStatus")
        self._telemetry_every = self._ticks_of("FwTelemetry")
        # One reusable can.Message per transmitted ID (python-can copies or serialises at send).
        tx_lengths = {c.frame_id: c.length for c in codecs.values()
                      if c.frame_id in self.status_tx.tx_frame_ids}
        tx_lengths.update(self.motors.tx_lengths)
        self._tx_msgs: dict[int, can.Message] = {
            fid: TxMessage(arbitration_id=fid, is_extended_id=False, data=FrameBuffer(length))
            for fid, length in sorted(tx_lengths.items())}
        self.cmd_rad_s = [0.0, 0.0, 0.0, 0.0]
        self._zero = [0.0, 0.0, 0.0, 0.0]
        self._bb_row = self.blackbox.new_row()
        #: The black box's slot indices in the order :meth:`_record` writes them, bound once:
        #: the slots are fixed by :data:`~omr_fw.runtime.blackbox.FIELDS` at import, so one
        #: tuple unpack per tick replaces a module attribute read per field.
        self._bb_slots = (bb.TICK, bb.STATE, bb.FAULT, bb.ROW, bb.X_M, bb.Y_M, bb.PHI_RAD,
                          bb.POSE_AGE_TICKS, bb.FB_W1, bb.FB_W2, bb.FB_W3, bb.FB_W4, bb.E_XR_M,
                          bb.E_YR_M, bb.E_PHI_RAD, bb.CMD_W1, bb.CMD_W2, bb.CMD_W3, bb.CMD_W4,
                          bb.ENABLED, bb.RX_REJECTED)
        self._inputs = TickInputs()
        self._sensed = SenseRecord()
        self._evidence = FaultEvidence()
        self._evidence.pose_needed = self._needs_pose     # fixed by the configuration
        self._feedback_limit_ticks = self.timeouts.feedback_ticks
        self._max_frames_per_tick = cfg.runtime.max_frames_per_tick
        #: A drain that ends at the bound for more ticks in a row than this: sources stale.
        backlog_s = cfg.runtime.max_backlog_s
        self._backlog_limit_ticks = (max(1, math.ceil(backlog_s / self.period_s - 1e-9))
                                     if backlog_s > 0.0 else self.overrun_limit_ticks)
        self._backlog_run = 0
        #: Ticks whose drain ended at ``max_frames_per_tick`` with frames still queued.
        self.backlog_ticks = 0
        #: Where a None from recv(0) may not mean "empty": whether frames still wait.
        self._rx_pending = rx_pending_probe(bus)
        #: On a bus that hands our own frames back unmarked (udp_multicast): what we sent.
        self._echoes = (OwnEchoes((*self._own_codecs, *self.motors.tx_frame_ids))
                        if echoes_own_frames(bus) else None)
        #: Whether ``is_rx = False`` marks this process's own frames (busio.marks_own_frames).
        self._own_marked = marks_own_frames(bus)
        self._pose_samples_seen = 0
        self._enabled_sent: bool | None = None
        self._start_tick = 0
        self.row = -1
        self.tick_index = -1
        self.frames_tx = 0
        self.send_errors = 0
        self._send_fail_ticks = 0
        self._stopped = False
        #: Ticks the loop skipped, as this firmware sees them in its tick index (those before
        #: the first tick included): the overruns FwTelemetry and :meth:`status` report.
        self.ticks_skipped = 0
        #: E2E-valid frames on this firmware's own IDs that another node sent.
        self.own_id_frames = 0
        self._own_id_seen = False
        self._jumps_at_accept = 0
        self._motion_since_tick = -1
        self._clear_motor_fault = False
        x0, y0, phi0 = tables.column("x_m")[0], tables.column("y_m")[0], tables.column(
            "phi_rad")[0]
        self._start_pose = (float(x0), float(y0), float(phi0))
        self._ref_x_m = tables.column("x_m")
        self._ref_y_m = tables.column("y_m")
        self._ref_phi_rad = tables.column("phi_rad")
        #: The row a Pause froze; Resume goes on from it.
        self.paused_row = -1
        self._tol_m = cfg.start.position_tolerance_m
        self._tol_rad = math.radians(cfg.start.heading_tolerance_deg)
        gts = cfg.go_to_start
        #: Go to start's law (:mod:`omr_fw.runtime.go_to_start`), toward row 0's pose.
        self.go_law = GoToStartLaw(
            self.kin, self.period_s, self._start_pose, gain_1_s=gts.gain_1_s,
            speed_m_s=gts.speed_m_s, omega_rad_s=gts.omega_rad_s, accel_m_s2=gts.accel_m_s2,
            alpha_rad_s2=gts.alpha_rad_s2,
            wheel_speed_limit_rad_s=cfg.limits.wheel_speed_limit_rad_s,
            wheel_accel_limit_rad_s2=cfg.limits.wheel_accel_limit_rad_s2,
            arrive_m=gts.arrive_tolerance_m,
            arrive_rad=math.radians(gts.arrive_tolerance_deg))
        self._go_max_distance_m = gts.max_distance_m
        #: The rows where the mission waits for the host (the bake's ``host_stop_rows``),
        #: ascending, then a row past the end: the next one is always at ``_host_stops[i]``.
        self._host_stops = (*host_stop_rows(tables), self.ctrl.n_rows)
        self._next_host_stop = 0
        self.blackbox_written: Path | None = None
        #: Which controllers reported what when the last MotorFault latched (the motor link's
        #: words, taken once on that transition; "" before any).
        self.motor_fault_detail = ""
        #: Why the motors were not enabled when the arming timeout last refused a Start (the
        #: motor link's words, taken on that transition; "" before any).
        self.not_enabled_detail = ""
        self._autostart = False
        self._autostart_command = _CMD_START

    def status(self) -> FirmwareStatus:
        """The read port: one snapshot after the last tick (:mod:`omr_fw.runtime.status`)."""
        sm = self.sm
        est = self.est
        inbox = self.inbox
        c = self.cmd_rad_s
        return FirmwareStatus(
            tick=self.tick_index, state=sm.state, fault=sm.fault, refusal=sm.refusal,
            row=self.row, n_rows=self.ctrl.n_rows, cmd_rad_s=(c[0], c[1], c[2], c[3]),
            x_m=est.x_m, y_m=est.y_m, phi_rad=est.phi_rad, enable_sent=bool(self._enabled_sent),
            motors_faulted=self.motors.motors_faulted(), overruns=self.ticks_skipped,
            frames_tx=self.frames_tx, send_errors=self.send_errors,
            frames_accepted=inbox.accepted_total, frames_rejected=inbox.rejected_total,
            rejected_by_reason=dict(inbox.counters), own_id_frames=self.own_id_frames,
            backlog_ticks=self.backlog_ticks, pose_jumps_rejected=est.jumps_rejected,
            pose_ages_rejected=est.ages_rejected, host_rate_limited=self.host_rx.rate_limited,
            motor_worst_rad_s=self.motor_mon.worst_rad_s, slip_worst_m_s=self.slip_mon.worst_m_s,
            path_worst_m=self.path_mon.worst_m, path_worst_rad=self.path_mon.worst_rad,
            blackbox_written=self.blackbox_written, blackbox_error=self.blackbox_error,
            motor_fault_detail=self.motor_fault_detail if sm.fault == Fault.MOTOR_FAULT else "",
            not_enabled_detail=(self.not_enabled_detail
                                if sm.refusal == Refusal.MOTORS_NOT_ENABLED else ""))

    @property
    def enable_sent(self) -> bool:
        """Whether the last MotorEnable frame sent asked for enabled motors."""
        return bool(self._enabled_sent)

    def request_autostart(self, *, at_start: bool = False) -> None:
        """Issue one Start by itself as soon as pose and feedback are fresh (``--autostart``).

        ``at_start``: a StartAtStartPose instead, the operator's assertion that the robot stands
        at the trajectory's start (``--assume-at-start``; needed with ``pose.source =
        "odometry"``, see :mod:`omr_fw.runtime.states`).
        """
        self._autostart = True
        self._autostart_command = _CMD_START_AT if at_start else _CMD_START

    @property
    def autostart_pending(self) -> bool:
        """Whether ``--autostart``'s Start has not been issued yet."""
        return self._autostart

    def autostart_wait(self) -> int:
        """What the pending autostart waits for, as bits (0: nothing, or no autostart pending).

        Bit 0: the state machine is not IDLE; bit 1: no fresh pose; bits 2-5: no fresh feedback
        of wheel 1-4. Cheap enough for every tick; :meth:`describe_wait` words it.
        """
        if not self._autostart:
            return 0
        k = self.tick_index
        bits = 0 if self.sm.state == _IDLE else 1
        if self._needs_pose and not self.est.pose_fresh(k):
            bits |= 2
        limit = self._feedback_limit_ticks
        for i, t in enumerate(self.motors.rx_tick):
            if t < 0 or k - t > limit:
                bits |= 4 << i
        return bits

    def describe_wait(self, bits: int) -> str:
        """:meth:`autostart_wait`'s bits in words, e.g. ``a fresh pose (PoseA/PoseB) ...``."""
        parts = []
        if bits & 1:
            parts.append(f"state IDLE (it is {self.sm.state.name}, fault "
                         f"{self.sm.fault.name}: send Reset)")
        if bits & 2:
            seen = "none accepted yet" if self.est.last_sample_tick < 0 else "the last is stale"
            parts.append(f"a fresh pose (PoseA/PoseB; {seen})")
        wheels = [i for i in range(4) if bits & (4 << i)]
        if wheels:
            never = [i for i in wheels if self.motors.rx_tick[i] < 0]
            names = ", ".join(f"WheelFb{i + 1}" for i in wheels)
            seen = "none accepted yet" if len(never) == len(wheels) else "some stale"
            parts.append(f"wheel feedback ({names}; {seen})")
        return " and ".join(parts) if parts else "nothing"

    def _ticks_of(self, name: str) -> int:
        return self._ticks_of_cycle(cycle_time_s(self.db, name))

    def _ticks_of_cycle(self, cycle_s: float | None) -> int:
        return 1 if cycle_s is None else max(1, round(cycle_s / self.period_s))

    # ------------------------------------------------------------------ the tick
    def tick(self, k: int) -> None:
        """One control period at loop tick ``k``: the stages of the module docstring, in order."""
        self._sense(k)
        fault = self._judge(k)
        state = self._decide(k, fault)
        self._act(k, state)
        self._publish(k)
        self._record(k)

    def _sense(self, k: int) -> None:
        """Sense: count skipped ticks, drain the bus into the receivers, odometry, pose sample."""
        sensed = self._sensed
        skipped = k - self.tick_index - 1
        if skipped > 0:
            self.ticks_skipped += skipped
        sensed.gap_ticks = skipped if self.tick_index >= 0 else 0   # a late first tick: no stall
        self.tick_index = k
        if self._receive(k):
            self._backlog_run = 0
        else:
            self.backlog_ticks += 1
            self._backlog_run += 1
        backlogged = sensed.backlogged = self._backlog_run > self._backlog_limit_ticks
        est = self.est
        est.on_tick(self.motors.speed_rad_s, k)    # odometry up to t_k first, then fuse
        self.slip_mon.on_tick_body(est.body, est.phi_rad, k)   # the same speeds' body velocity
        # Staleness is judged before this tick's sample: the estimator re-acquires a stale
        # pose with whatever sample comes next (a jump included), so judged after it a pose
        # that jumped for longer than the timeout would never look stale.
        sensed.pose_stale_before_sample = self._needs_pose and (backlogged
                                                                or not est.pose_fresh(k))
        sensed.pose_jumped = est.jumps_rejected > self._jumps_at_accept
        pose_rx = self.pose_rx
        if pose_rx.samples != self._pose_samples_seen:
            self._pose_samples_seen = pose_rx.samples
            if pose_rx.valid and est.on_pose_sample(pose_rx.x_m, pose_rx.y_m, pose_rx.phi_rad,
                                                    pose_rx.age_s, k):
                self._jumps_at_accept = est.jumps_rejected
                self.slip_mon.on_pose(pose_rx.x_m, pose_rx.y_m, pose_rx.phi_rad, pose_rx.age_s,
                                      k)

    def _judge(self, k: int) -> Fault:
        """Judge: freshness by receive tick, every monitor, then the one fault arbiter.

        Fills the state machine's freshness and enabled inputs and the fault evidence; returns
        the tick's fault (:func:`~omr_fw.runtime.states.rank_faults`).
        """
        sensed = self._sensed
        inputs = self._inputs
        ev = self._evidence
        backlogged = sensed.backlogged
        fb_fresh = not backlogged and self._feedback_fresh(k)
        pose_fresh = ((not backlogged and self.est.pose_fresh(k)) if self._needs_pose
                      else fb_fresh)
        motors_enabled = self.motors.motors_enabled()
        inputs.feedback_fresh = fb_fresh
        inputs.pose_fresh = pose_fresh
        inputs.motors_enabled = motors_enabled
        motor = self.motor_mon.check(self.motors.speed_rad_s, fb_fresh)
        state = self.sm.state
        ev.stalled = sensed.gap_ticks > self.overrun_limit_ticks
        ev.pose_fresh = pose_fresh and not sensed.pose_stale_before_sample
        ev.pose_jumped = sensed.pose_jumped
        ev.feedback_fresh = fb_fresh
        ev.send_failing = self._send_fail_ticks >= self._send_error_ticks
        ev.foreign_own_id = self._own_id_seen
        self._own_id_seen = False
        ev.motors_disabled_while_driving = not motors_enabled and state in _DRIVING_STATES
        ev.motor_runaway = motor == MOTOR_RUNAWAY
        ev.motor_stuck = motor == MOTOR_STUCK
        ev.wheel_slip = self.slip_mon.tripped
        # The deadman reads the receivers only while it is on and the robot is in motion
        # (host_silent is False otherwise, whatever they hold).
        if self._host_deadman and state in MOTION_STATES:
            alive = self.host_rx.alive_tick
            vel_rx = self.vel_rx
            if vel_rx is not None and vel_rx.rx_tick > alive:
                alive = vel_rx.rx_tick
            since = self._motion_since_tick
            ev.host_silent = k - (alive if alive > since else since) > self._heartbeat_ticks
        else:
            ev.host_silent = False
        return rank_faults(ev)

    def _decide(self, k: int, fault: Fault) -> State:
        """Decide: the host command (or the autostart) and the fault into the state machine."""
        sm = self.sm
        est = self.est
        inputs = self._inputs
        needs_pose = self._needs_pose
        before = sm.state
        command = self._take_command(k)
        if command == _CMD_NONE and self._autostart and before == _IDLE \
                and inputs.pose_fresh and inputs.feedback_fresh:
            command = self._autostart_command
            self._autostart = False
        inputs.command = command
        inputs.fault = fault
        # Only a Start is judged by the distance to the path's start (the state machine reads
        # near_start nowhere else), so the distance is computed only then. Without an absolute
        # pose only the operator's assertion places the robot (states module docstring).
        asserted = command == _CMD_START_AT
        starting = asserted or command == _CMD_START
        inputs.start_pose_unknown = starting and not needs_pose and not asserted
        if needs_pose:
            inputs.near_start = starting and self._near_start()
        else:   # a pose sample, when one is fresh, must agree with the operator's word
            inputs.near_start = asserted and (not est.pose_fresh(k)
                                              or self._is_near_start(*est.last_sample))
        inputs.trajectory_done = before == _RUNNING and k - self._start_tick >= self.ctrl.n_rows
        inputs.stopped = self._stopped
        inputs.near_resume = (command == _CMD_RESUME and before in _HOLDING_STATES
                              and self._near_row(self.paused_row))
        inputs.at_host_stop = (before == _RUNNING
                               and k - self._start_tick >= self._host_stops[self._next_host_stop])
        inputs.start_too_far = command == _CMD_GO_TO_START and not (
            est.valid and self.go_law.distance_to_goal_m(est.x_m, est.y_m)
            <= self._go_max_distance_m)
        inputs.arrived = before == _GOING and self.go_law.arrived
        vel_rx = self.vel_rx
        if vel_rx is not None:
            inputs.velocity_request = vel_rx.take(k)
            inputs.velocity_stale = vel_rx.stale(k, self._velocity_timeout_ticks)
        state = sm.step(inputs)
        # Entering RUNNING, VELOCITY or resuming is a state change (the step sets those flags
        # only on a transition into a state other than the one before), so every hook below
        # is tested only on a tick whose state changed.
        if sm.changed:
            if asserted and not needs_pose and state == _ARMED:
                est.seed(*self._start_pose)     # the operator's word is the only pose there is
            if sm.entered_running:
                self._start_tick = k
                self._next_host_stop = 0
                self.ctrl.reset()
            if sm.entered_going:
                self.go_law.reset()
            if state == _WAITING:
                self.paused_row = self._host_stops[self._next_host_stop]
                self._next_host_stop += 1
            if sm.entered_velocity:
                self.velocity.reset()
            if state == _PAUSED:
                self.paused_row = self.row
            if sm.resumed:      # the same row goes on, from rest
                self._start_tick = k - self.paused_row
                self.ctrl.reset()
            if state == _ARMED:
                self._motion_since_tick = k
        if command == _CMD_RESET and state in _STARTABLE_STATES:
            self._clear_motor_fault = True      # also clears the motors' latched CmdTimeout
            self.motor_mon.reset()
            self.slip_mon.reset()
            self.path_mon.reset()
        return state

    def _receive(self, k: int) -> bool:
        """Step 1 of the tick; False when it stopped at the bound with frames still queued."""
        bus = self.bus
        inbox = self.inbox
        log = self._log
        own = self._own_codecs
        pending = self._rx_pending
        echoes = self._echoes
        own_marked = self._own_marked
        screen_own = own_marked or echoes is not None    # fixed by the bus: one test a frame
        for _ in range(self._max_frames_per_tick):
            try:
                msg = bus.recv(0.0)
            except (can.CanError, OSError):
                self.inbox.counters["recv_error"] = self.inbox.counters.get("recv_error", 0) + 1
                return True
            if msg is None:
                if pending is None or not pending():
                    return True
                continue    # a dropped frame or answer line, more behind it (busio)
            if screen_own and ((own_marked and not msg.is_rx) or (
                    echoes is not None and echoes.take(msg.arbitration_id, msg.data))):
                counters = inbox.counters     # our own frame handed back (busio, own_echo)
                counters["own_echo"] = counters.get("own_echo", 0) + 1
                continue
            status = inbox.feed(msg, k)
            # A frame on an ID this firmware sends, E2E-valid, is another node's, CAN FD or not:
            # a motor controller that also speaks FD could take it for a command.
            # Both statuses are rejections (non-zero): an accepted frame takes one test.
            if status and (status == _RX_UNHANDLED_ID or (status == _RX_FD_FRAME
                                                          and not msg.is_extended_id)):
                codec = own.get(msg.arbitration_id)
                if codec is not None and codec.crc_ok(msg.data):
                    self.own_id_frames += 1
                    self._own_id_seen = True
            if log is not None:
                log.received(msg)
        return pending is not None and not pending()    # at the bound: emptied only if known

    def _take_command(self, k: int) -> Command:
        """The host command accepted this tick; an emergency stop wins over anything else."""
        code = self.host_rx.take(k)
        return _COMMAND_OF[code] if 0 <= code < len(_COMMAND_OF) else Command(code)

    def _feedback_fresh(self, k: int) -> bool:
        """Every wheel's last accepted feedback within the feedback timeout (unrolled: hot)."""
        limit = self._feedback_limit_ticks
        t = self.motors.rx_tick
        t0, t1, t2, t3 = t[0], t[1], t[2], t[3]
        return (t0 >= 0 and t1 >= 0 and t2 >= 0 and t3 >= 0 and k - t0 <= limit
                and k - t1 <= limit and k - t2 <= limit and k - t3 <= limit)

    def _near_start(self) -> bool:
        est = self.est
        return est.valid and self._is_near_start(est.x_m, est.y_m, est.phi_rad)

    def _near_row(self, row: int) -> bool:
        """The estimate within the start tolerances of row ``row``'s reference pose."""
        est = self.est
        if not (est.valid and 0 <= row < self.ctrl.n_rows):
            return False
        dphi = abs(wrap_angle_rad(float(self._ref_phi_rad[row]) - est.phi_rad))
        return (math.hypot(est.x_m - float(self._ref_x_m[row]),
                           est.y_m - float(self._ref_y_m[row])) <= self._tol_m
                and dphi <= self._tol_rad)

    def _is_near_start(self, x_m: float, y_m: float, phi_rad: float) -> bool:
        x0, y0, phi0 = self._start_pose
        dphi = abs(wrap_angle_rad(phi0 - phi_rad))
        return math.hypot(x_m - x0, y_m - y0) <= self._tol_m and dphi <= self._tol_rad

    def _act(self, k: int, state: State) -> None:
        """Act: the controller on row ``k`` − start while running, the ramp while stopping."""
        cmd = self.cmd_rad_s
        if state == _RUNNING:
            self.row = k - self._start_tick
            ctrl = self.ctrl
            out = ctrl.step(self.row, self.est.x_m, self.est.y_m, self.est.phi_rad)
            if ctrl.nonfinite:
                self.sm.latch_fault(Fault.NON_FINITE)   # dumped at the tick's end, row included
            elif self.path_mon.update(ctrl.e_xr_m, ctrl.e_yr_m, ctrl.e_phi_rad):
                self.sm.latch_fault(Fault.PATH_TOLERANCE)     # zero and disable this tick
            cmd[0], cmd[1], cmd[2], cmd[3] = out[0], out[1], out[2], out[3]
            if self.sm.state != _RUNNING:
                cmd[0] = cmd[1] = cmd[2] = cmd[3] = 0.0
            self._stopped = False
        elif state == _VELOCITY and (vel_rx := self.vel_rx) is not None:   # else: zero
            self.path_mon.idle()
            out = self.velocity.step(vel_rx.vx_m_s, vel_rx.vy_m_s, vel_rx.omega_rad_s)
            cmd[0], cmd[1], cmd[2], cmd[3] = out[0], out[1], out[2], out[3]
            self._stopped = False
        elif state == _GOING:
            self.path_mon.idle()
            est = self.est
            out = self.go_law.step(est.x_m, est.y_m, est.phi_rad)
            cmd[0], cmd[1], cmd[2], cmd[3] = out[0], out[1], out[2], out[3]
            self._stopped = False
        elif state in (_STOPPING, _PAUSED, _WAITING):
            self.path_mon.idle()
            self._ramp_down(cmd)
        else:
            self.path_mon.idle()
            cmd[0] = cmd[1] = cmd[2] = cmd[3] = 0.0
            self._stopped = True

    def _ramp_down(self, cmd: list[float]) -> None:
        """Controlled stop: all four wheels toward zero at the wheel acceleration limit."""
        step = self.cfg.limits.wheel_accel_limit_rad_s2 * self.period_s
        peak = max(abs(cmd[0]), abs(cmd[1]), abs(cmd[2]), abs(cmd[3]))
        if peak <= step:
            cmd[0] = cmd[1] = cmd[2] = cmd[3] = 0.0
            self._stopped = True
            return
        scale = (peak - step) / peak
        for i in range(4):
            cmd[i] *= scale
        self._stopped = False

    # ------------------------------------------------------------------ output
    def _publish(self, k: int) -> None:
        """Publish: setpoints every tick, enable/status/telemetry at their cycles and on change.

        Last, the motor monitor learns what was sent: the next tick's feedback answers it.
        """
        motors = self.motors
        ok = True
        for frame_id, data in motors.setpoint_frames(self.cmd_rad_s):
            ok &= self._send(frame_id, data)
        want = self.sm.motors_should_be_enabled
        clear = self._clear_motor_fault
        if want != self._enabled_sent or k % self._enable_every == 0 or clear:
            for frame_id, data in (motors.arm_frames(clear_fault=clear) if want else
                                   motors.disarm_frames(clear_fault=clear,
                                                        estop=self.sm.state == _ESTOP)):
                ok &= self._send(frame_id, data)
            self._enabled_sent = want
            self._clear_motor_fault = False
        if self.sm.changed or k % self._status_every == 0:
            ok &= self._send(*self.status_tx.status_frame(
                int(self.sm.state), int(self.sm.fault), int(self.sm.refusal), k))
        if k % self._telemetry_every == 0:
            # FwTelemetry, FwPose and FwVelocity share one cycle: one test, one state read and
            # one lookup of the transmitter and the send for all three.
            ctrl = self.ctrl
            state = self.sm.state
            progress = 0.0
            if state in (_RUNNING, _PAUSED, _WAITING):
                progress = 100.0 * self.row / max(1, ctrl.n_rows - 1)
            elif state == _FINISHED:
                progress = 100.0
            tx = self.status_tx
            send = self._send
            ok &= send(*tx.telemetry_frame(
                math.hypot(ctrl.e_xr_m, ctrl.e_yr_m), math.degrees(ctrl.e_phi_rad), progress,
                self.ticks_skipped))
            est = self.est
            ok &= send(*tx.pose_frame(est.x_m, est.y_m, est.phi_rad))
            body = est.body
            ok &= send(*tx.velocity_frame(body[0], body[1], body[2]))
        self._send_fail_ticks = 0 if ok else self._send_fail_ticks + 1
        self.motor_mon.advance(self.cmd_rad_s, enabled=bool(self._enabled_sent))

    def _send(self, frame_id: int, data: bytearray) -> bool:
        msg = self._tx_msgs[frame_id]
        msg.data = data      # same length as the buffer the message was built with: dlc holds
        try:
            self.bus.send(msg)
        except (can.CanError, OSError):
            self.send_errors += 1
            return False
        self.frames_tx += 1
        if self._echoes is not None:
            self._echoes.note(frame_id, data)
        if self._log is not None:
            self._log.sent(msg)
        return True

    def _record(self, k: int) -> None:
        """Record: one black-box row in its named slots; a fault's own dump when one latched."""
        r = self._bb_row
        sp = self.motors.speed_rad_s
        c = self.cmd_rad_s
        ctrl = self.ctrl
        est = self.est
        sm = self.sm
        (s_tick, s_state, s_fault, s_row, s_x, s_y, s_phi, s_age, s_fb1, s_fb2, s_fb3, s_fb4,
         s_exr, s_eyr, s_ephi, s_cmd1, s_cmd2, s_cmd3, s_cmd4, s_enabled,
         s_rejected) = self._bb_slots
        r[s_tick] = k
        r[s_state] = sm.state
        r[s_fault] = sm.fault
        r[s_row] = self.row
        r[s_x] = est.x_m
        r[s_y] = est.y_m
        r[s_phi] = est.phi_rad
        last = est.last_sample_tick
        r[s_age] = k - last if last >= 0 else -1
        r[s_fb1] = sp[0]
        r[s_fb2] = sp[1]
        r[s_fb3] = sp[2]
        r[s_fb4] = sp[3]
        r[s_exr] = ctrl.e_xr_m
        r[s_eyr] = ctrl.e_yr_m
        r[s_ephi] = ctrl.e_phi_rad
        r[s_cmd1] = c[0]
        r[s_cmd2] = c[1]
        r[s_cmd3] = c[2]
        r[s_cmd4] = c[3]
        r[s_enabled] = 1.0 if self._enabled_sent else 0.0
        r[s_rejected] = self.inbox.rejected_total
        self.blackbox.record(r)
        if sm.changed and sm.refusal == Refusal.MOTORS_NOT_ENABLED and sm.state == _IDLE:
            self.not_enabled_detail = describe_not_enabled(self.motors)
        if sm.changed and sm.state in _LATCHED_STATES:
            if sm.fault == Fault.MOTOR_FAULT:
                self.motor_fault_detail = describe_motor_fault(self.motors)
            self.write_fault_dump()

    # ------------------------------------------------------------------ exit
    def shutdown(self) -> None:
        """Zero setpoints and disable on the bus, then write the exit dump of the black box.

        Called on every exit path; safe to call twice, and runs to its end whatever
        SIGINT/SIGTERM arrive meanwhile (:func:`~omr_fw.runtime.signals.run_uninterrupted`:
        they are deferred, and the sequence restarts if one got through before). Send failures
        here are counted, not raised: there is nothing better to do on the way out than try,
        and the motors' own command timeout stops the robot if the bus is gone.
        """
        run_uninterrupted(self._stop_sequence)

    def _stop_sequence(self) -> None:
        """The idempotent exit sequence: two rounds of zero setpoints and disable, the dump."""
        z = self._zero
        self.cmd_rad_s[:] = z
        motors = self.motors
        for _ in range(2):
            for frame_id, data in motors.setpoint_frames(z):
                self._send(frame_id, data)
            for frame_id, data in motors.disarm_frames():
                self._send(frame_id, data)
        self._enabled_sent = False
        if not self._exit_dumped:
            self._exit_dumped = True
            if self._dump_names is not None:
                self._dump(self._dump_names.exit_path)

    def write_fault_dump(self) -> Path | None:
        """Write the black box to this fault's own file (once per fault); returns the path."""
        names = self._dump_names
        key = (self.tick_index, int(self.sm.fault))
        if names is None or key == self._fault_dumped:
            return None
        self._fault_dumped = key
        return self._dump(names.fault_path(max(0, self.tick_index) * self.period_s,
                                           self.sm.fault.name.lower()))

    def _dump(self, path: Path) -> Path | None:
        if self.blackbox.count == 0:
            return None
        try:
            written = self.blackbox.dump(path, round(self.period_s * 1e9))
        except OSError as exc:
            self.blackbox_error = f"{path}: {exc.strerror or exc}"
            return None
        self.blackbox_files.append(written)
        self.blackbox_written = written
        return written
