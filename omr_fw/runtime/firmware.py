"""The loop shell around the control law: read, judge freshness, decide, step, bound, publish.

One :meth:`Firmware.tick` per control period, in this order (paper-notes.md: one extra tick of
delay triples the tracking error, so the frames sampled at t_k must be used at tick k):

1. drain the bus (at most ``runtime.max_frames_per_tick`` frames) into the receivers; every bad
   frame is counted and dropped, none raises;
2. offer a newly completed pose sample to the estimator, integrate one tick of odometry;
3. judge freshness by the loop's own receive tick (never ``msg.timestamp``);
4. run the state machine on the host command and the faults;
5. step the controller on table row ``tick − start tick`` while running (zero otherwise), replace
   a non-finite result by zero and latch a fault;
6. send both setpoint halves every tick, the enable frame on change and at its cycle, status and
   telemetry at their cycles and on every state change;
7. record the tick in the black box (written out on a fault and at exit).

:meth:`shutdown` is the exit path of every way the loop ends (signal, exception, end of run):
zero setpoints and disable go out before anything else is closed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import can

from omr_fw.config import Config, resolve_timeouts
from omr_fw.controller import LtvController
from omr_fw.kinematics import MecanumKinematics
from omr_fw.protocol.codec import build_codecs
from omr_fw.protocol.dbc import cycle_time_s, load_dbc, source_cycles
from omr_fw.protocol.host_link import HostCommandReceiver, StatusTransmitter
from omr_fw.protocol.inbox import Inbox
from omr_fw.protocol.omr_motors import OmrMotorLink
from omr_fw.protocol.pose_rx import PoseReceiver
from omr_fw.runtime.blackbox import BlackBox
from omr_fw.runtime.estimator import PoseEstimator
from omr_fw.runtime.states import Command, Fault, State, StateMachine, TickInputs
from omr_fw.tables import Tables

#: W*_Status value of an enabled motor controller (DBC value table).
MOTOR_ENABLED = 1
#: Consecutive ticks whose sends all failed before a SendError fault.
SEND_FAIL_TICKS = 3


class Firmware:
    """The on-target firmware: one instance per bus, driven by a clock via :meth:`tick`."""

    def __init__(self, cfg: Config, tables: Tables, bus: can.BusABC, *, db: Any = None,
                 logger: Any = None, blackbox_path: str | Path | None = None) -> None:
        """Build every part once; nothing is allocated per tick beyond frames and ints."""
        self.cfg = cfg
        self.db = db if db is not None else load_dbc()
        self.bus = bus
        self.period_s = cfg.period_s
        self.tables = tables
        self.kin = MecanumKinematics.from_config(cfg)
        self.ctrl = LtvController(
            tables.data, tables.columns, self.kin,
            wheel_speed_limit_rad_s=cfg.limits.wheel_speed_limit_rad_s,
            setpoint_accel_limit_rad_s2=cfg.limits.setpoint_accel_limit_rad_s2,
            period_s=self.period_s, feedforward=cfg.controller.feedforward)
        self.timeouts = resolve_timeouts(cfg, source_cycles(self.db))
        codecs = build_codecs(self.db)
        self.motors = OmrMotorLink(self.db, codecs)
        self.pose_rx = PoseReceiver(self.db, codecs, period_s=self.period_s)
        self.host_rx = HostCommandReceiver(self.db, codecs, period_s=self.period_s)
        self.status_tx = StatusTransmitter(self.db, codecs)
        self.inbox = Inbox(self.db, self.motors, self.pose_rx, self.host_rx)
        r = cfg.robot.wheel_radius_m
        k_m = 0.5 * (cfg.robot.wheelbase_m + cfg.robot.track_width_m)
        w_max = cfg.limits.wheel_speed_limit_rad_s
        self.est = PoseEstimator(
            cfg.pose.source, self.kin, self.period_s,
            max_speed_m_s=r * w_max, max_yaw_rate_rad_s=r * w_max / k_m,
            jump_margin_m=cfg.pose.jump_margin_m,
            jump_margin_rad=math.radians(cfg.pose.jump_margin_deg),
            stale_after_ticks=self.timeouts.pose_ticks)
        self.sm = StateMachine(arming_timeout_ticks=max(
            1, round(cfg.runtime.arming_timeout_s / self.period_s)))
        self.blackbox = BlackBox(max(1, round(cfg.runtime.blackbox_s / self.period_s)))
        self.blackbox_path = Path(blackbox_path) if blackbox_path is not None else None
        self._logger = logger
        self._enable_every = self._ticks_of("MotorEnable")
        self._status_every = self._ticks_of("FwStatus")
        self._telemetry_every = self._ticks_of("FwTelemetry")
        self._tx_msgs: dict[int, can.Message] = {}
        self.cmd_rad_s = [0.0, 0.0, 0.0, 0.0]
        self._zero = [0.0, 0.0, 0.0, 0.0]
        self._record = [0.0] * 21
        self._pose_samples_seen = 0
        self._enabled_sent: bool | None = None
        self._start_tick = 0
        self.row = -1
        self.tick_index = -1
        self.frames_tx = 0
        self.send_errors = 0
        self._send_fail_ticks = 0
        self._stopped = False
        self.overruns = 0
        x0, y0, phi0 = tables.column("x_m")[0], tables.column("y_m")[0], tables.column(
            "phi_rad")[0]
        self._start_pose = (float(x0), float(y0), float(phi0))
        self._tol_m = cfg.start.position_tolerance_m
        self._tol_rad = math.radians(cfg.start.heading_tolerance_deg)
        self.blackbox_written: Path | None = None
        self._autostart = False

    def request_autostart(self) -> None:
        """Issue one Start by itself as soon as pose and feedback are fresh (``--autostart``)."""
        self._autostart = True

    def _ticks_of(self, name: str) -> int:
        cycle = cycle_time_s(self.db, name)
        return 1 if cycle is None else max(1, round(cycle / self.period_s))

    # ------------------------------------------------------------------ the tick
    def tick(self, k: int) -> None:
        """One control period at loop tick ``k`` (see the module docstring for the order)."""
        self.tick_index = k
        self._receive(k)
        est = self.est
        est.on_tick(self.motors.speed_rad_s, k)    # odometry up to t_k first, then fuse
        pose_rx = self.pose_rx
        if pose_rx.samples != self._pose_samples_seen:
            self._pose_samples_seen = pose_rx.samples
            if pose_rx.valid:
                est.on_pose_sample(pose_rx.x_m, pose_rx.y_m, pose_rx.phi_rad, pose_rx.age_s, k)

        fb_fresh = self._feedback_fresh(k)
        needs_pose = self.cfg.pose.source != "odometry"
        pose_fresh = est.pose_fresh(k) if needs_pose else fb_fresh
        fault = Fault.NONE
        if needs_pose and not pose_fresh:
            fault = Fault.POSE_TIMEOUT
        elif not fb_fresh:
            fault = Fault.FEEDBACK_TIMEOUT
        elif self._send_fail_ticks >= SEND_FAIL_TICKS:
            fault = Fault.SEND_ERROR
        elif self.sm.state in (State.RUNNING, State.STOPPING) and not self._motors_enabled():
            fault = Fault.MOTOR_FAULT

        sm = self.sm
        running = sm.state == State.RUNNING
        command = self._take_command(k)
        if command == Command.NONE and self._autostart and sm.state == State.IDLE \
                and pose_fresh and fb_fresh:
            command = Command.START
            self._autostart = False
        inputs = TickInputs(
            command=command,
            fault=fault,
            pose_fresh=pose_fresh,
            feedback_fresh=fb_fresh,
            near_start=self._near_start(),
            motors_enabled=self._motors_enabled(),
            trajectory_done=running and k - self._start_tick >= self.ctrl.n_rows,
            stopped=self._stopped,
        )
        if inputs.command == Command.START and sm.state in (State.IDLE, State.FINISHED) \
                and self.cfg.pose.source == "odometry" and not est.pose_fresh(k):
            est.seed(*self._start_pose)
        state = sm.step(inputs)
        if sm.entered_running:
            self._start_tick = k
            self.ctrl.reset()
        self._compute_outputs(k, state)
        self._publish(k)
        self._record_tick(k)
        if sm.changed and sm.state in (State.FAULT, State.EMERGENCY_STOP):
            self.write_blackbox()

    def _receive(self, k: int) -> None:
        bus = self.bus
        inbox = self.inbox
        log = self._logger
        for _ in range(self.cfg.runtime.max_frames_per_tick):
            try:
                msg = bus.recv(0.0)
            except (can.CanError, OSError):
                self.inbox.counters["recv_error"] = self.inbox.counters.get("recv_error", 0) + 1
                return
            if msg is None:
                return
            inbox.feed(msg, k)
            if log is not None:
                log.on_message_received(msg)

    def _take_command(self, k: int) -> Command:
        """The host command accepted this tick; an emergency stop wins over anything else."""
        return Command(self.host_rx.take(k))

    def _feedback_fresh(self, k: int) -> bool:
        limit = self.timeouts.feedback_ticks
        return all(t >= 0 and k - t <= limit for t in self.motors.rx_tick)

    def _motors_enabled(self) -> bool:
        return all(s == MOTOR_ENABLED for s in self.motors.status)

    def _near_start(self) -> bool:
        x0, y0, phi0 = self._start_pose
        est = self.est
        if not est.valid:
            return False
        dphi = abs((phi0 - est.phi_rad + math.pi) % (2 * math.pi) - math.pi)
        return math.hypot(est.x_m - x0, est.y_m - y0) <= self._tol_m and dphi <= self._tol_rad

    def _compute_outputs(self, k: int, state: State) -> None:
        cmd = self.cmd_rad_s
        if state == State.RUNNING:
            self.row = k - self._start_tick
            out = self.ctrl.step(self.row, self.est.x_m, self.est.y_m, self.est.phi_rad)
            if self.ctrl.nonfinite:
                self.sm.latch_fault(Fault.NON_FINITE)
                self.write_blackbox()
            cmd[0], cmd[1], cmd[2], cmd[3] = out[0], out[1], out[2], out[3]
            if self.sm.state != State.RUNNING:
                cmd[0] = cmd[1] = cmd[2] = cmd[3] = 0.0
            self._stopped = False
        elif state == State.STOPPING:
            self._ramp_down(cmd)
        else:
            cmd[0] = cmd[1] = cmd[2] = cmd[3] = 0.0
            self._stopped = True

    def _ramp_down(self, cmd: list[float]) -> None:
        """Controlled stop: all four wheels toward zero at the wheel acceleration limit."""
        step = self.cfg.limits.wheel_accel_limit_rad_s2 * self.period_s
        per = self.kin.motor_per_wheel
        peak = max(abs(cmd[i]) / per[i] for i in range(4))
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
        ok = True
        a, b = self.motors.setpoint_frames(self.cmd_rad_s)
        ok &= self._send(*a)
        ok &= self._send(*b)
        want = self.sm.motors_should_be_enabled
        if want != self._enabled_sent or k % self._enable_every == 0:
            ok &= self._send(*self.motors.enable_frame(enabled=want))
            self._enabled_sent = want
        if self.sm.changed or k % self._status_every == 0:
            ok &= self._send(*self.status_tx.status_frame(
                int(self.sm.state), int(self.sm.fault), int(self.sm.refusal), k))
        if k % self._telemetry_every == 0:
            ctrl = self.ctrl
            progress = 0.0
            if self.sm.state == State.RUNNING:
                progress = 100.0 * self.row / max(1, ctrl.n_rows - 1)
            elif self.sm.state == State.FINISHED:
                progress = 100.0
            ok &= self._send(*self.status_tx.telemetry_frame(
                math.hypot(ctrl.e_xr_m, ctrl.e_yr_m), math.degrees(ctrl.e_phi_rad), progress,
                self.overruns))
        self._send_fail_ticks = 0 if ok else self._send_fail_ticks + 1

    def _send(self, frame_id: int, data: bytearray) -> bool:
        msg = self._tx_msgs.get(frame_id)
        if msg is None:
            msg = can.Message(arbitration_id=frame_id, is_extended_id=False, data=bytes(8))
            self._tx_msgs[frame_id] = msg
        msg.data = data
        msg.dlc = len(data)
        try:
            self.bus.send(msg)
        except (can.CanError, OSError):
            self.send_errors += 1
            return False
        self.frames_tx += 1
        if self._logger is not None:
            self._logger.on_message_received(msg)
        return True

    def _record_tick(self, k: int) -> None:
        r = self._record
        m = self.motors
        c = self.cmd_rad_s
        ctrl = self.ctrl
        est = self.est
        r[0] = k
        r[1] = int(self.sm.state)
        r[2] = int(self.sm.fault)
        r[3] = self.row
        r[4] = est.x_m
        r[5] = est.y_m
        r[6] = est.phi_rad
        r[7] = k - est.last_sample_tick if est.last_sample_tick >= 0 else -1
        r[8], r[9], r[10], r[11] = m.speed_rad_s[0], m.speed_rad_s[1], m.speed_rad_s[2], \
            m.speed_rad_s[3]
        r[12] = ctrl.e_xr_m
        r[13] = ctrl.e_yr_m
        r[14] = ctrl.e_phi_rad
        r[15], r[16], r[17], r[18] = c[0], c[1], c[2], c[3]
        r[19] = 1.0 if self._enabled_sent else 0.0
        r[20] = self.inbox.rejected_total
        self.blackbox.record(r)

    # ------------------------------------------------------------------ exit
    def shutdown(self) -> None:
        """Zero setpoints and disable on the bus, then write the black box.

        Called on every exit path; safe to call twice. Send failures here are counted, not
        raised: there is nothing better to do on the way out than try, and the motors' own
        command timeout stops the robot if the bus is gone.
        """
        z = self._zero
        self.cmd_rad_s[:] = z
        for _ in range(2):
            a, b = self.motors.setpoint_frames(z)
            self._send(*a)
            self._send(*b)
            self._send(*self.motors.enable_frame(enabled=False))
        self._enabled_sent = False
        self.write_blackbox()

    def write_blackbox(self) -> Path | None:
        """Write the black box to its file (if one was configured); returns the path."""
        if self.blackbox_path is None or self.blackbox.count == 0:
            return None
        try:
            self.blackbox_written = self.blackbox.dump(self.blackbox_path)
        except OSError:
            return None
        return self.blackbox_written
