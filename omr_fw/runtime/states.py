"""The firmware's state machine: idle -> armed -> running -> finished, velocity mode, stop, faults.

Pure logic on one tick's inputs; the loop shell feeds it and acts on the result. Values match the
DBC's ``Fw_State``, ``Fw_FaultCode`` and ``Fw_StartRefusal`` value tables (a test checks them).

Rules:

* EmergencyStop from any state -> EMERGENCY_STOP, latched until Reset. Never rate-limited.
* A fault while armed, running or stopping -> FAULT, latched until Reset. In IDLE or FINISHED a
  stale pose or feedback is not a fault: it only refuses Start.
* A person in the loop after a fault: a Reset sooner than the fault hold (``fault_hold_ticks``,
  from ``monitor.fault_hold_s``) after FAULT or EMERGENCY_STOP was entered is ignored and
  counted (:attr:`StateMachine.resets_held`); after a Reset that cleared one, a Start sooner
  than ``start_after_reset_ticks`` (``monitor.start_after_reset_s``) is refused
  TooSoonAfterReset. The Start must be a new command: one taken before the Reset is gone (the
  host receiver hands each command out once), and the loop's ``--autostart`` fires only once,
  from IDLE. So a host script looping Reset/Start re-arms a faulting robot at most once per
  hold plus start delay; it does not make a person look (SECURITY.md).
* Start is accepted in IDLE and FINISHED (a new run of the mission) and refused otherwise, with a
  reason: FaultLatched (FAULT / EMERGENCY_STOP), NotIdle, NoPose, NoFeedback,
  NeedsStartAtStartPose, FarFromStart.
* StartAtStartPose is a Start that carries the operator's assertion that the robot stands at the
  trajectory's start. Without an absolute pose (``pose.source = "odometry"``) the firmware cannot
  know where the robot is, so there only StartAtStartPose is accepted (the estimate is then set
  to the start pose) and a plain Start is refused NeedsStartAtStartPose. With a pose source the
  assertion changes nothing: the measured pose is judged against the start either way. No check
  leaves anything behind that a repeated Start could pass on: a refused Start is refused again
  until what it was refused for has changed.
* ARMED enables the motors and waits until all four report Enabled -> RUNNING; if they do not
  within the arming timeout -> IDLE with refusal MotorsNotEnabled.
* Stop: ARMED -> IDLE; RUNNING -> STOPPING (ramp to zero) -> IDLE once the setpoints are zero.
* RUNNING -> FINISHED after the last table row.
* Idle, finished, fault and e-stop send zero setpoints and keep the motors disabled.
* Velocity mode (``[drive] velocity_mode``): a HostVelocity frame in IDLE (``velocity_request``)
  is judged like a Start without the start-pose checks (FaultLatched, TooSoonAfterReset,
  NoPose, NoFeedback), and ARMED then leads to VELOCITY instead of RUNNING. HostVelocity frames
  in any other state change nothing: a mission is not steered by a host. In VELOCITY (or while
  arming for it) a command older than ``[drive] velocity_timeout_s`` (``velocity_stale``) or a
  Stop -> STOPPING (the same controlled ramp as a mission's Stop) -> IDLE; a stale command is
  no fault, and a fault or EmergencyStop is handled as in every motion state. A stale command
  while still arming for velocity -> IDLE at once (nothing was moving).
* Mission control: Pause in RUNNING -> PAUSED: the wheels ramp to zero (the controlled stop)
  and the robot holds with the motors enabled, the trajectory's row frozen. Resume in PAUSED
  -> RUNNING from that same row, refused StillMoving (the ramp is not done), NoPose,
  NoFeedback, or FarFromPath (``near_resume``: the pose not within the start tolerances of
  the paused row's reference); Resume anywhere else is refused NotPaused. Stop in PAUSED
  aborts the mission (STOPPING -> IDLE; the next Start begins at row 0). Faults, EmergencyStop
  and the host deadman act in PAUSED as in RUNNING.
* A stop that waits for the host (a waypoint ``[x, y, "host"]``): RUNNING reaching that row
  (``at_host_stop``) -> WAITING_AT_STOP, which holds like PAUSED (wheels ramped to zero, motors
  enabled, the row frozen) for as long as it takes. Its own state rather than PAUSED, so a host
  watching FwStatus can tell a mission that waits for it by design from one an operator paused;
  the same Resume goes on from the row (refused as from PAUSED), Stop aborts, and faults,
  EmergencyStop and the host deadman act as in RUNNING (a heartbeat timeout faults it with the
  wheels already at zero: it never moves it).
* Go to start (``[go_to_start] enabled``): GoToStart is judged in IDLE and FINISHED: refused
  GoToStartOff when it is not enabled, NeedsAbsolutePose without a pose source (odometry cannot
  know where the start is from where it stands), then as a Start (FaultLatched, NotIdle,
  TooSoonAfterReset, NoPose, NoFeedback), and StartTooFar when the start is farther than
  ``[go_to_start] max_distance_m`` (``start_too_far``). ARMED then leads to GOING_TO_START,
  which drives to the start pose (:mod:`omr_fw.runtime.go_to_start`); once there
  (``arrived``) -> STOPPING -> IDLE, ready for a Start. Stop and Pause interrupt it (STOPPING
  -> IDLE); faults, EmergencyStop and the host deadman act as in every motion state.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class State(IntEnum):
    """Fw_State in the DBC."""

    IDLE = 0
    ARMED = 1
    RUNNING = 2
    FINISHED = 3
    STOPPING = 4
    FAULT = 5
    EMERGENCY_STOP = 6
    VELOCITY = 7
    PAUSED = 8
    GOING_TO_START = 9
    WAITING_AT_STOP = 10


class Fault(IntEnum):
    """Fw_FaultCode in the DBC."""

    NONE = 0
    POSE_TIMEOUT = 1
    FEEDBACK_TIMEOUT = 2
    POSE_JUMP = 3
    NON_FINITE = 4
    BAD_FRAMES = 5
    MOTOR_FAULT = 6
    MOTOR_RUNAWAY = 7
    WHEEL_SLIP = 8
    SEND_ERROR = 9
    OVERRUN = 10
    HOST_TIMEOUT = 11
    PATH_TOLERANCE = 12


class Refusal(IntEnum):
    """Fw_StartRefusal in the DBC."""

    NONE = 0
    FAULT_LATCHED = 1
    FAR_FROM_START = 2
    NO_POSE = 3
    NO_FEEDBACK = 4
    NOT_IDLE = 5
    MOTORS_NOT_ENABLED = 6
    NEEDS_START_AT_START_POSE = 7
    TOO_SOON_AFTER_RESET = 8
    NOT_PAUSED = 9
    FAR_FROM_PATH = 10
    STILL_MOVING = 11
    START_TOO_FAR = 12
    GO_TO_START_OFF = 13
    NEEDS_ABSOLUTE_POSE = 14


class Command(IntEnum):
    """Host_Command in the DBC (0 = nothing this tick)."""

    NONE = 0
    START = 1
    STOP = 2
    EMERGENCY_STOP = 3
    RESET = 4
    HEARTBEAT = 5
    START_AT_START_POSE = 6
    PAUSE = 7
    RESUME = 8
    GO_TO_START = 9


MOTION_STATES = frozenset({State.ARMED, State.RUNNING, State.STOPPING, State.VELOCITY,
                           State.PAUSED, State.GOING_TO_START, State.WAITING_AT_STOP})

# Module-level aliases of the members the per-tick code compares against: one global lookup
# each instead of an attribute lookup on the enum class. Each alias is the member itself, so
# every comparison gives what it gives with the member.
_IDLE, _ARMED, _RUNNING, _FINISHED, _STOPPING, _FAULT, _ESTOP = (
    State.IDLE, State.ARMED, State.RUNNING, State.FINISHED, State.STOPPING, State.FAULT,
    State.EMERGENCY_STOP)
_VELOCITY, _PAUSED = State.VELOCITY, State.PAUSED
_GOING, _WAITING = State.GOING_TO_START, State.WAITING_AT_STOP
_HOLDING_STATES = (State.PAUSED, State.WAITING_AT_STOP)
_LATCHED_STATES = (State.FAULT, State.EMERGENCY_STOP)
_STARTABLE_STATES = (State.IDLE, State.FINISHED)
_RESETTABLE_STATES = (State.FAULT, State.EMERGENCY_STOP, State.FINISHED)
_CMD_START, _CMD_STOP, _CMD_ESTOP, _CMD_RESET, _CMD_START_AT = (
    Command.START, Command.STOP, Command.EMERGENCY_STOP, Command.RESET,
    Command.START_AT_START_POSE)
_CMD_PAUSE, _CMD_RESUME, _CMD_NONE = Command.PAUSE, Command.RESUME, Command.NONE
_CMD_GO_TO_START = Command.GO_TO_START
_NO_FAULT = Fault.NONE


@dataclass(slots=True)
class TickInputs:
    """What the state machine needs to know about one tick.

    The loop shell keeps one instance and overwrites its fields every tick (no allocation).
    """

    command: Command = Command.NONE
    fault: Fault = Fault.NONE
    pose_fresh: bool = False
    feedback_fresh: bool = False
    near_start: bool = False
    #: A Start without the start-pose assertion where only one with it can be judged (no
    #: absolute pose): refused NeedsStartAtStartPose.
    start_pose_unknown: bool = False
    motors_enabled: bool = False
    trajectory_done: bool = False
    stopped: bool = False
    #: A HostVelocity frame was accepted this tick (velocity mode enabled).
    velocity_request: bool = False
    #: The last accepted HostVelocity frame is older than ``[drive] velocity_timeout_s``.
    velocity_stale: bool = False
    #: With a Resume: the pose is within the start tolerances of the paused row's reference.
    near_resume: bool = False
    #: RUNNING reached a row where the mission waits for the host.
    at_host_stop: bool = False
    #: With a GoToStart: the pose is farther from the start than ``[go_to_start]
    #: max_distance_m``.
    start_too_far: bool = False
    #: In GOING_TO_START: the robot stands at the start pose (the go-to-start law's verdict).
    arrived: bool = False


class FaultEvidence:
    """What the judge stage found in one tick, in the terms :func:`rank_faults` ranks.

    The loop shell keeps one instance and overwrites every field every tick (no allocation);
    each field is a plain yes/no, so the ranking below is the whole policy.
    """

    __slots__ = ("feedback_fresh", "foreign_own_id", "host_silent", "motor_runaway",
                 "motor_stuck", "motors_disabled_while_driving", "pose_fresh", "pose_jumped",
                 "pose_needed", "send_failing", "stalled", "wheel_slip")

    def __init__(self) -> None:
        """All clear: no evidence of anything."""
        self.stalled = False            # the tick index jumped past the overrun limit
        self.pose_needed = False        # the pose source is not odometry
        self.pose_fresh = True
        self.pose_jumped = False        # samples arrived but were rejected as jumps
        self.feedback_fresh = True
        self.send_failing = False       # send errors on monitor.send_error_ticks ticks in a row
        self.foreign_own_id = False     # an E2E-valid frame on our own ID from another node
        self.motors_disabled_while_driving = False
        self.motor_runaway = False
        self.motor_stuck = False
        self.wheel_slip = False
        self.host_silent = False        # no host frame for the heartbeat timeout while moving


def rank_faults(ev: FaultEvidence) -> Fault:
    """The one fault arbiter: the first fault found, in this order, is the tick's fault.

    A stall first (everything after it is judged on frames that waited), then the sources that
    went silent (pose, feedback), the bus (sends failing, another node on our IDs), the motors
    (not enabled while driving, runaway, stuck), slip, and last the host's heartbeat.
    NonFinite and PathTolerance are judged on the controller's output, after the state machine
    stepped, and latched by :meth:`StateMachine.latch_fault` in the same tick.
    """
    if ev.stalled:
        return Fault.OVERRUN
    if ev.pose_needed and not ev.pose_fresh:
        return Fault.POSE_JUMP if ev.pose_jumped else Fault.POSE_TIMEOUT
    if not ev.feedback_fresh:
        return Fault.FEEDBACK_TIMEOUT
    if ev.send_failing:
        return Fault.SEND_ERROR
    if ev.foreign_own_id:
        return Fault.BAD_FRAMES
    if ev.motors_disabled_while_driving:
        return Fault.MOTOR_FAULT
    if ev.motor_runaway:
        return Fault.MOTOR_RUNAWAY
    if ev.motor_stuck:
        return Fault.MOTOR_FAULT
    if ev.wheel_slip:
        return Fault.WHEEL_SLIP
    if ev.host_silent:
        return Fault.HOST_TIMEOUT
    return _NO_FAULT        # the usual answer: the member through a global, not the enum class


class StateMachine:
    """Transitions of :class:`State` (see the module docstring); ``step`` once per tick."""

    def __init__(self, arming_timeout_ticks: int, *, fault_hold_ticks: int = 0,
                 start_after_reset_ticks: int = 0, go_to_start: bool = False,
                 absolute_pose: bool = True) -> None:
        """``arming_timeout_ticks``: how long ARMED waits for the motors to report Enabled.

        ``fault_hold_ticks`` / ``start_after_reset_ticks``: the person-in-the-loop delays of
        the module docstring, in steps (one step per executed tick: a tick the loop skipped
        makes them longer in time, never shorter). ``go_to_start``: ``[go_to_start] enabled``;
        ``absolute_pose``: the pose source is not odometry (both fixed by the configuration).
        """
        self.go_to_start = go_to_start
        self.absolute_pose = absolute_pose
        self.state = State.IDLE
        self.fault = Fault.NONE
        self.refusal = Refusal.NONE
        self.arming_timeout_ticks = arming_timeout_ticks
        self.fault_hold_ticks = fault_hold_ticks
        self.start_after_reset_ticks = start_after_reset_ticks
        #: Resets ignored because the fault hold had not passed.
        self.resets_held = 0
        self._step = 0
        self._latched_step = -fault_hold_ticks - 1
        self._reset_step = -start_after_reset_ticks - 1
        self._armed_ticks = 0
        self.entered_running = False
        #: VELOCITY was entered in this step (the velocity ramp starts from rest).
        self.entered_velocity = False
        #: The ARMED state arms for velocity mode, not for the mission.
        self.arming_velocity = False
        #: The ARMED state arms for go-to-start.
        self.arming_go_to_start = False
        #: GOING_TO_START was entered in this step.
        self.entered_going = False
        #: RUNNING was re-entered from PAUSED in this step (the same row goes on).
        self.resumed = False
        self.changed = False

    def step(self, inp: TickInputs) -> State:
        """Apply one tick's inputs; returns the new state (``changed`` tells if it moved)."""
        before = state = self.state
        self.entered_running = False
        self.entered_velocity = False
        self.entered_going = False
        self.resumed = False
        self._step += 1
        cmd = inp.command
        if cmd == _CMD_ESTOP:
            self.state = _ESTOP
            self._latched_step = self._step
        elif state in MOTION_STATES and inp.fault != _NO_FAULT:
            self.state = _FAULT
            self.fault = inp.fault
            self._latched_step = self._step
        elif cmd == _CMD_NONE:
            # Most ticks carry no command: of the branches below only the velocity request's
            # can act then, so it is tested alone here instead of after every command test.
            if inp.velocity_request and state == _IDLE:
                self._start_velocity(inp)
        elif cmd == _CMD_RESET:
            if state in _LATCHED_STATES:
                if self._step - self._latched_step < self.fault_hold_ticks:
                    self.resets_held += 1
                else:
                    self._reset_step = self._step
                    self._clear()
            elif state in _RESETTABLE_STATES:
                self._clear()
        elif cmd in (_CMD_START, _CMD_START_AT):
            self._start(inp)
        elif cmd == _CMD_STOP:
            if state == _ARMED:
                self.state = _IDLE
            elif state in (_RUNNING, _VELOCITY, _PAUSED, _GOING, _WAITING):
                self.state = _STOPPING
        elif cmd == _CMD_PAUSE:
            if state == _RUNNING:
                self.state = _PAUSED
            elif state == _GOING:
                self.state = _STOPPING
        elif cmd == _CMD_RESUME:
            self._resume(inp)
        elif cmd == _CMD_GO_TO_START:
            self._go_to_start(inp)
        elif inp.velocity_request and state == _IDLE:
            self._start_velocity(inp)
        self._advance(inp)
        self.changed = self.state != before
        return self.state

    def _clear(self) -> None:
        self.state = _IDLE
        self.fault = Fault.NONE
        self.refusal = Refusal.NONE

    def _refused_entry(self, inp: TickInputs) -> bool:
        """The refusals a Start and a velocity request share; True when one was set."""
        if self.state in _LATCHED_STATES:
            self.refusal = Refusal.FAULT_LATCHED
        elif self.state not in _STARTABLE_STATES:
            self.refusal = Refusal.NOT_IDLE
        elif self._step - self._reset_step < self.start_after_reset_ticks:
            self.refusal = Refusal.TOO_SOON_AFTER_RESET
        elif not inp.pose_fresh:
            self.refusal = Refusal.NO_POSE
        elif not inp.feedback_fresh:
            self.refusal = Refusal.NO_FEEDBACK
        else:
            return False
        return True

    def _resume(self, inp: TickInputs) -> None:
        if self.state not in _HOLDING_STATES:
            self.refusal = Refusal.NOT_PAUSED
        elif not inp.stopped:
            self.refusal = Refusal.STILL_MOVING
        elif not inp.pose_fresh:
            self.refusal = Refusal.NO_POSE
        elif not inp.feedback_fresh:
            self.refusal = Refusal.NO_FEEDBACK
        elif not inp.near_resume:
            self.refusal = Refusal.FAR_FROM_PATH
        else:
            self.refusal = Refusal.NONE
            self.state = _RUNNING
            self.resumed = True

    def _start_velocity(self, inp: TickInputs) -> None:
        if not self._refused_entry(inp):
            self._arm(velocity=True)

    def _go_to_start(self, inp: TickInputs) -> None:
        if not self.go_to_start:
            self.refusal = Refusal.GO_TO_START_OFF
        elif not self.absolute_pose:
            self.refusal = Refusal.NEEDS_ABSOLUTE_POSE
        elif self._refused_entry(inp):
            return
        elif inp.start_too_far:
            self.refusal = Refusal.START_TOO_FAR
        else:
            self._arm(going=True)

    def _arm(self, *, velocity: bool = False, going: bool = False) -> None:
        self.refusal = Refusal.NONE
        self.state = _ARMED
        self.arming_velocity = velocity
        self.arming_go_to_start = going
        self._armed_ticks = 0

    def _start(self, inp: TickInputs) -> None:
        if self._refused_entry(inp):
            return
        if inp.start_pose_unknown:
            self.refusal = Refusal.NEEDS_START_AT_START_POSE
        elif not inp.near_start:
            self.refusal = Refusal.FAR_FROM_START
        else:
            self._arm()

    def _advance(self, inp: TickInputs) -> None:
        """Transitions that need no command: arming done, trajectory done, stop done."""
        state = self.state
        if state == _RUNNING:
            if inp.trajectory_done:
                self.state = _FINISHED
            elif inp.at_host_stop:
                self.state = _WAITING
        elif state == _GOING:
            if inp.arrived:
                self.state = _STOPPING
        elif state == _VELOCITY:
            if inp.velocity_stale:
                self.state = _STOPPING
        elif state == _ARMED:
            if self.arming_velocity and inp.velocity_stale:
                self.state = _IDLE
            elif inp.motors_enabled:
                if self.arming_velocity:
                    self.state = _VELOCITY
                    self.entered_velocity = True
                elif self.arming_go_to_start:
                    self.state = _GOING
                    self.entered_going = True
                else:
                    self.state = _RUNNING
                    self.entered_running = True
            else:
                self._armed_ticks += 1
                if self._armed_ticks > self.arming_timeout_ticks:
                    self.state = _IDLE
                    self.refusal = Refusal.MOTORS_NOT_ENABLED
        elif state == _STOPPING and inp.stopped:
            self.state = _IDLE

    def latch_fault(self, fault: Fault) -> None:
        """A fault found after this tick's step (e.g. a non-finite controller output)."""
        if self.state in MOTION_STATES:
            self.state = _FAULT
            self.fault = fault
            self._latched_step = self._step
            self.changed = True

    @property
    def motors_should_be_enabled(self) -> bool:
        """The motors are enabled only while arming, running or ramping down."""
        return self.state in MOTION_STATES
