"""The firmware's state machine: idle -> armed -> running -> finished, plus stop, fault, e-stop.

Pure logic on one tick's inputs; the loop shell feeds it and acts on the result. Values match the
DBC's ``Fw_State``, ``Fw_FaultCode`` and ``Fw_StartRefusal`` value tables (a test checks them).

Rules:

* EmergencyStop from any state -> EMERGENCY_STOP, latched until Reset. Never rate-limited.
* A fault while armed, running or stopping -> FAULT, latched until Reset. In IDLE or FINISHED a
  stale pose or feedback is not a fault: it only refuses Start.
* Start is accepted in IDLE and FINISHED (a new run of the mission) and refused otherwise, with a
  reason: FaultLatched (FAULT / EMERGENCY_STOP), NotIdle, NoPose, NoFeedback, FarFromStart.
* ARMED enables the motors and waits until all four report Enabled -> RUNNING; if they do not
  within the arming timeout -> IDLE with refusal MotorsNotEnabled.
* Stop: ARMED -> IDLE; RUNNING -> STOPPING (ramp to zero) -> IDLE once the setpoints are zero.
* RUNNING -> FINISHED after the last table row.
* Idle, finished, fault and e-stop send zero setpoints and keep the motors disabled.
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


class Refusal(IntEnum):
    """Fw_StartRefusal in the DBC."""

    NONE = 0
    FAULT_LATCHED = 1
    FAR_FROM_START = 2
    NO_POSE = 3
    NO_FEEDBACK = 4
    NOT_IDLE = 5
    MOTORS_NOT_ENABLED = 6


class Command(IntEnum):
    """Host_Command in the DBC (0 = nothing this tick)."""

    NONE = 0
    START = 1
    STOP = 2
    EMERGENCY_STOP = 3
    RESET = 4
    HEARTBEAT = 5


MOTION_STATES = frozenset({State.ARMED, State.RUNNING, State.STOPPING})


@dataclass
class TickInputs:
    """What the state machine needs to know about one tick."""

    command: Command = Command.NONE
    fault: Fault = Fault.NONE
    pose_fresh: bool = False
    feedback_fresh: bool = False
    near_start: bool = False
    motors_enabled: bool = False
    trajectory_done: bool = False
    stopped: bool = False


class StateMachine:
    """Transitions of :class:`State` (see the module docstring); ``step`` once per tick."""

    def __init__(self, arming_timeout_ticks: int) -> None:
        """``arming_timeout_ticks``: how long ARMED waits for the motors to report Enabled."""
        self.state = State.IDLE
        self.fault = Fault.NONE
        self.refusal = Refusal.NONE
        self.arming_timeout_ticks = arming_timeout_ticks
        self._armed_ticks = 0
        self.entered_running = False
        self.changed = False

    def step(self, inp: TickInputs) -> State:
        """Apply one tick's inputs; returns the new state (``changed`` tells if it moved)."""
        before = self.state
        self.entered_running = False
        cmd = inp.command
        if cmd == Command.EMERGENCY_STOP:
            self.state = State.EMERGENCY_STOP
        elif self.state in MOTION_STATES and inp.fault != Fault.NONE:
            self.state = State.FAULT
            self.fault = inp.fault
        elif cmd == Command.RESET:
            if self.state in (State.FAULT, State.EMERGENCY_STOP, State.FINISHED):
                self.state = State.IDLE
                self.fault = Fault.NONE
                self.refusal = Refusal.NONE
        elif cmd == Command.START:
            self._start(inp)
        elif cmd == Command.STOP:
            if self.state == State.ARMED:
                self.state = State.IDLE
            elif self.state == State.RUNNING:
                self.state = State.STOPPING
        self._advance(inp)
        self.changed = self.state != before
        return self.state

    def _start(self, inp: TickInputs) -> None:
        if self.state in (State.FAULT, State.EMERGENCY_STOP):
            self.refusal = Refusal.FAULT_LATCHED
        elif self.state not in (State.IDLE, State.FINISHED):
            self.refusal = Refusal.NOT_IDLE
        elif not inp.pose_fresh:
            self.refusal = Refusal.NO_POSE
        elif not inp.feedback_fresh:
            self.refusal = Refusal.NO_FEEDBACK
        elif not inp.near_start:
            self.refusal = Refusal.FAR_FROM_START
        else:
            self.refusal = Refusal.NONE
            self.state = State.ARMED
            self._armed_ticks = 0

    def _advance(self, inp: TickInputs) -> None:
        """Transitions that need no command: arming done, trajectory done, stop done."""
        if self.state == State.ARMED:
            if inp.motors_enabled:
                self.state = State.RUNNING
                self.entered_running = True
            else:
                self._armed_ticks += 1
                if self._armed_ticks > self.arming_timeout_ticks:
                    self.state = State.IDLE
                    self.refusal = Refusal.MOTORS_NOT_ENABLED
        elif self.state == State.RUNNING and inp.trajectory_done:
            self.state = State.FINISHED
        elif self.state == State.STOPPING and inp.stopped:
            self.state = State.IDLE

    def latch_fault(self, fault: Fault) -> None:
        """A fault found after this tick's step (e.g. a non-finite controller output)."""
        if self.state in MOTION_STATES:
            self.state = State.FAULT
            self.fault = fault
            self.changed = True

    @property
    def motors_should_be_enabled(self) -> bool:
        """The motors are enabled only while arming, running or ramping down."""
        return self.state in MOTION_STATES
