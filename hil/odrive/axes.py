"""Four emulated ODrive axes: axis states, velocity control, the watchdog, errors, feedback.

Each axis (one node ID, one wheel) models what the firmware relies on:

- **Axis states.** IDLE (no torque: the wheel drive brakes to a stop) and CLOSED_LOOP_CONTROL,
  entered on a Set_Axis_State request unless an axis error is latched or the axis is set to
  refuse (a drive that fails its closed-loop entry). Any error drops the axis to IDLE.
- **Velocity control.** In closed loop with control mode VELOCITY, ``Set_Input_Vel`` [motor
  turns/s] drives the wheel through its gear ratio and direction: ``wheel rad/s = turns/s · 2π ·
  direction / gear``. The plant's wheel drive supplies the lag and the speed and acceleration
  limits; input mode VEL_RAMP also limits the acceleration to ``vel_ramp_rate_turns_s2``.
- **Watchdog** (``watchdog_timeout_s`` > 0, as ``axis.config.enable_watchdog``): on firmware
  0.5 every frame to the node feeds it (RTR requests included), on 0.6 only ``Set_Input_Vel``
  does, and Clear_Errors restarts it (the 0.6 feeding rules beyond Set_Input_Vel are not
  documented; this is the emulator's assumption). On expiry, in any state, the axis latches
  WATCHDOG_TIMER_EXPIRED and goes to IDLE.
- **Estop** latches ESTOP_REQUESTED; **Clear_Errors** clears every latched error (on 0.5 of
  the whole board: each emulated axis is its own board here). The axis stays IDLE until asked
  for closed loop again.
- **Feedback.** Heartbeat (axis error, state) and encoder estimates (motor position [turns],
  velocity [turns/s]) at their rates (0 = off), and as the answer to an RTR request.

Frames of another length than CAN Simple's are counted and ignored.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from hil.motors import WheelDrive
from hil.odrive import frames as f

NS_PER_S = 1_000_000_000
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class OdriveSettings:
    """What a user configures on the drives (ODrive's own settings, not the firmware's)."""

    firmware: str = "0.6"
    node_ids: tuple[int, int, int, int] = (1, 2, 3, 4)
    heartbeat_ms: int = 100
    encoder_ms: int = 10
    watchdog_timeout_s: float = 0.0
    vel_ramp_rate_turns_s2: float = 10.0
    #: Node IDs whose closed-loop entry fails (the axis stays IDLE, as after a failed check).
    refuse_closed_loop: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.firmware not in f.COMMAND_LENGTH:
            raise ValueError(f"ODrive firmware {self.firmware!r} (known: 0.6, 0.5)")
        if len(set(self.node_ids)) != 4 or not all(0 <= n <= 63 for n in self.node_ids):
            raise ValueError(f"four distinct node IDs 0..63, got {self.node_ids}")
        if self.heartbeat_ms < 0 or self.encoder_ms < 0 or self.watchdog_timeout_s < 0:
            raise ValueError("rates and the watchdog timeout are >= 0 (0 = off)")


@dataclass
class AxisStats:
    """Counters of one emulated axis."""

    frames: int = 0
    bad_length: int = 0
    state_requests: int = 0
    refused: int = 0
    setpoints: int = 0
    watchdog_trips: int = 0
    estops: int = 0
    clears: int = 0
    rtr_answers: int = 0


@dataclass
class OdriveAxis:
    """One axis: its node, wheel drive, conversion, state, error and watchdog."""

    node_id: int
    drive: WheelDrive
    #: Wheel rad/s per motor turn/s (2π · direction / gear).
    wheel_per_turn_s: float
    firmware: str
    state: int = f.STATE_IDLE
    error: int = 0
    control_mode: int = f.CONTROL_VELOCITY
    input_mode: int = f.INPUT_PASSTHROUGH
    input_vel_turns_s: float = 0.0
    #: Time the watchdog expires [ns] (None: not running).
    watchdog_ns: int | None = None
    stats: AxisStats = field(default_factory=AxisStats)

    @property
    def vel_turns_s(self) -> float:
        """Motor velocity [turns/s] (the encoder estimate)."""
        return self.drive.omega_rad_s / self.wheel_per_turn_s

    @property
    def pos_turns(self) -> float:
        """Motor position [turns] (the encoder estimate)."""
        return self.drive.angle_rad / self.wheel_per_turn_s

    def heartbeat(self) -> bytes:
        """The heartbeat payload (the flag bytes zero: no motor/encoder/controller flags)."""
        return f.HEARTBEAT.pack(self.error, self.state, 0, 0, 0)

    def encoder_estimates(self) -> bytes:
        """The encoder-estimates payload."""
        return f.ENCODER_ESTIMATES.pack(self.pos_turns, self.vel_turns_s)


class OdriveAxes:
    """The four axes on one bus: frames in, state and feedback out, in simulated time."""

    def __init__(self, settings: OdriveSettings, drives: Sequence[WheelDrive],
                 gear_ratios: Sequence[float], directions: Sequence[int]) -> None:
        self.settings = settings
        fw = settings.firmware
        self.axes = tuple(
            OdriveAxis(n, d, TWO_PI * s / g, fw)
            for n, d, g, s in zip(settings.node_ids, drives, gear_ratios, directions,
                                  strict=True))
        self._by_node = {a.node_id: a for a in self.axes}
        self._lengths = f.COMMAND_LENGTH[fw]
        self._ramp_rate_wheel = [settings.vel_ramp_rate_turns_s2 * abs(a.wheel_per_turn_s)
                                 for a in self.axes]
        self._plant_accel = [d.accel_limit_rad_s2 for d in drives]
        self._timeout_ns = round(settings.watchdog_timeout_s * NS_PER_S)
        self._watchdog_bit = f.WATCHDOG_EXPIRED[fw]
        self._estop_bit = f.ESTOP_REQUESTED[fw]
        self.other_frames = 0
        #: Node IDs whose closed-loop entry fails now (the settings', and injected ones).
        self.refusing: set[int] = set(settings.refuse_closed_loop)

    def handles(self, frame_id: int) -> bool:
        """Whether ``frame_id`` is addressed to one of the emulated nodes."""
        return f.node_of(frame_id) in self._by_node

    # -- frames in ------------------------------------------------------------------------

    def on_frame(self, t_ns: int, frame_id: int, data: bytes | bytearray, *,
                 remote: bool = False) -> tuple[int, bytes] | None:
        """Act on one frame at ``t_ns``; returns the answer to an RTR request, if any."""
        axis = self._by_node.get(f.node_of(frame_id))
        if axis is None:
            self.other_frames += 1
            return None
        cmd = f.cmd_of(frame_id)
        axis.stats.frames += 1
        if self._timeout_ns and axis.firmware == "0.5":
            axis.watchdog_ns = t_ns + self._timeout_ns      # every frame to the node feeds it
        if remote:
            return self._answer(axis, cmd)
        want = self._lengths.get(cmd)
        if want is not None and len(data) != want:
            axis.stats.bad_length += 1
            return None
        if cmd == f.CMD_SET_INPUT_VEL:
            self._on_input_vel(t_ns, axis, data)
        elif cmd == f.CMD_SET_AXIS_STATE:
            self._on_state_request(axis, f.AXIS_STATE.unpack_from(data)[0])
        elif cmd == f.CMD_SET_CONTROLLER_MODE:
            axis.control_mode, axis.input_mode = f.CONTROLLER_MODE[axis.firmware].unpack(data)
            self._apply_input_mode(axis)
            self._drive_setpoint(axis)
        elif cmd == f.CMD_CLEAR_ERRORS:
            axis.error = 0
            axis.stats.clears += 1
            if self._timeout_ns:
                axis.watchdog_ns = t_ns + self._timeout_ns
        elif cmd == f.CMD_ESTOP:
            axis.stats.estops += 1
            self._latch(axis, self._estop_bit)
        elif cmd in (f.CMD_HEARTBEAT, f.CMD_ENCODER_ESTIMATES) and not data:
            return self._answer(axis, cmd)                 # a DLC-0 request
        return None

    def _answer(self, axis: OdriveAxis, cmd: int) -> tuple[int, bytes] | None:
        if cmd == f.CMD_ENCODER_ESTIMATES:
            axis.stats.rtr_answers += 1
            return f.frame_id(axis.node_id, cmd), axis.encoder_estimates()
        if cmd == f.CMD_HEARTBEAT:
            axis.stats.rtr_answers += 1
            return f.frame_id(axis.node_id, cmd), axis.heartbeat()
        return None

    def _on_input_vel(self, t_ns: int, axis: OdriveAxis, data: bytes | bytearray) -> None:
        vel, _torque_ff = f.INPUT_VEL.unpack(data)
        axis.stats.setpoints += 1
        if self._timeout_ns and axis.firmware == "0.6":
            axis.watchdog_ns = t_ns + self._timeout_ns
        axis.input_vel_turns_s = vel
        self._drive_setpoint(axis)

    def _on_state_request(self, axis: OdriveAxis, state: int) -> None:
        axis.stats.state_requests += 1
        if state == f.STATE_CLOSED_LOOP:
            if axis.error or axis.node_id in self.refusing:
                axis.stats.refused += 1
                return
            axis.state = f.STATE_CLOSED_LOOP
            self._drive_setpoint(axis)
        elif state == f.STATE_IDLE:
            axis.state = f.STATE_IDLE
            axis.drive.brake()

    def _apply_input_mode(self, axis: OdriveAxis) -> None:
        i = self.axes.index(axis)
        plant = self._plant_accel[i]
        if axis.input_mode == f.INPUT_VEL_RAMP:
            ramp = self._ramp_rate_wheel[i]
            axis.drive.accel_limit_rad_s2 = min(plant, ramp) if plant > 0.0 else ramp
        else:
            axis.drive.accel_limit_rad_s2 = plant

    def _drive_setpoint(self, axis: OdriveAxis) -> None:
        if axis.state == f.STATE_CLOSED_LOOP and axis.control_mode == f.CONTROL_VELOCITY:
            axis.drive.set_target(axis.input_vel_turns_s * axis.wheel_per_turn_s)

    def _latch(self, axis: OdriveAxis, bit: int) -> None:
        axis.error |= bit
        axis.state = f.STATE_IDLE
        axis.drive.brake()

    # -- time -----------------------------------------------------------------------------

    @property
    def deadline_ns(self) -> int | None:
        """The earliest running watchdog's expiry [ns] (None: none runs)."""
        times = [a.watchdog_ns for a in self.axes if a.watchdog_ns is not None]
        return min(times) if times else None

    def latch_error(self, axis: OdriveAxis, bits: int) -> None:
        """Latch axis error ``bits`` on ``axis`` (a drive-side failure): it drops to IDLE."""
        self._latch(axis, bits)

    def expire_watchdog(self, axis: OdriveAxis) -> None:
        """``axis``'s watchdog expires now, as on a missed feed (it waits for the next one)."""
        axis.watchdog_ns = None
        axis.stats.watchdog_trips += 1
        self._latch(axis, self._watchdog_bit)

    def on_watchdog(self, t_ns: int) -> None:
        """Expire every watchdog due at or before ``t_ns`` (it trips once, then waits a feed)."""
        for axis in self.axes:
            if axis.watchdog_ns is not None and axis.watchdog_ns <= t_ns:
                self.expire_watchdog(axis)

    def arm_watchdogs(self, t_ns: int) -> None:
        """Start every watchdog at ``t_ns`` (the drives' power-up: it runs from boot)."""
        if self._timeout_ns:
            for axis in self.axes:
                axis.watchdog_ns = t_ns + self._timeout_ns
