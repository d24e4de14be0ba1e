"""The state machine: every transition and every refusal, and the DBC's value tables."""

from __future__ import annotations

from typing import Any

import pytest

from omr_fw.protocol.dbc import load_dbc
from omr_fw.runtime.states import Command, Fault, Refusal, State, StateMachine, TickInputs

READY = {"pose_fresh": True, "feedback_fresh": True, "near_start": True}


def ready(**kw: Any) -> TickInputs:
    """Inputs of a tick where pose and feedback are fresh and the robot is at the start."""
    return TickInputs(**{**READY, **kw})


def sm_in(state: State) -> StateMachine:
    """A machine driven into ``state`` through legal transitions."""
    sm = StateMachine(arming_timeout_ticks=5, go_to_start=True)
    if state == State.IDLE:
        return sm
    if state == State.GOING_TO_START:
        sm.step(ready(command=Command.GO_TO_START))
        sm.step(ready(motors_enabled=True))
        return sm
    if state in (State.FAULT, State.EMERGENCY_STOP) and state == State.EMERGENCY_STOP:
        sm.step(TickInputs(command=Command.EMERGENCY_STOP))
        return sm
    if state == State.VELOCITY:
        sm.step(ready(velocity_request=True))
        sm.step(ready(motors_enabled=True))
        return sm
    sm.step(ready(command=Command.START))
    assert sm.state == State.ARMED
    if state == State.ARMED:
        return sm
    sm.step(ready(motors_enabled=True))
    assert sm.state == State.RUNNING
    if state == State.RUNNING:
        return sm
    if state == State.STOPPING:
        sm.step(ready(command=Command.STOP, motors_enabled=True))
        return sm
    if state == State.PAUSED:
        sm.step(ready(command=Command.PAUSE, motors_enabled=True))
        return sm
    if state == State.WAITING_AT_STOP:
        sm.step(ready(at_host_stop=True, motors_enabled=True))
        return sm
    if state == State.FINISHED:
        sm.step(ready(trajectory_done=True, motors_enabled=True))
        return sm
    if state == State.FAULT:
        sm.step(ready(fault=Fault.POSE_TIMEOUT))
        return sm
    raise AssertionError(state)


@pytest.mark.parametrize("state", list(State))
def test_helper_reaches_every_state(state: State) -> None:
    assert sm_in(state).state == state


def test_start_from_idle_arms_then_runs_when_motors_report_enabled() -> None:
    sm = sm_in(State.IDLE)
    sm.step(ready(command=Command.START))
    assert sm.state == State.ARMED
    assert sm.motors_should_be_enabled
    sm.step(ready())
    assert sm.state == State.ARMED
    sm.step(ready(motors_enabled=True))
    assert sm.state == State.RUNNING
    assert sm.entered_running
    sm.step(ready(motors_enabled=True))
    assert not sm.entered_running


@pytest.mark.parametrize(("missing", "refusal"), [
    ("pose_fresh", Refusal.NO_POSE), ("feedback_fresh", Refusal.NO_FEEDBACK),
    ("near_start", Refusal.FAR_FROM_START)])
def test_start_refusals(missing: str, refusal: Refusal) -> None:
    sm = sm_in(State.IDLE)
    sm.step(ready(command=Command.START, **{missing: False}))
    assert sm.state == State.IDLE
    assert sm.refusal == refusal
    assert not sm.motors_should_be_enabled


@pytest.mark.parametrize(("state", "refusal"), [
    (State.FAULT, Refusal.FAULT_LATCHED), (State.EMERGENCY_STOP, Refusal.FAULT_LATCHED),
    (State.ARMED, Refusal.NOT_IDLE), (State.RUNNING, Refusal.NOT_IDLE),
    (State.STOPPING, Refusal.NOT_IDLE)])
def test_start_refused_outside_idle(state: State, refusal: Refusal) -> None:
    sm = sm_in(state)
    sm.step(ready(command=Command.START, motors_enabled=state != State.ARMED))
    assert sm.state == state
    assert sm.refusal == refusal


def test_start_from_finished_runs_the_mission_again() -> None:
    sm = sm_in(State.FINISHED)
    assert not sm.motors_should_be_enabled
    sm.step(ready(command=Command.START))
    assert sm.state == State.ARMED


def test_arming_timeout_returns_to_idle_with_reason() -> None:
    sm = sm_in(State.ARMED)           # the Start tick is the first of 5 armed ticks
    for _ in range(4):
        sm.step(ready())
        assert sm.state == State.ARMED
    sm.step(ready())
    assert sm.state == State.IDLE
    assert sm.refusal == Refusal.MOTORS_NOT_ENABLED


@pytest.mark.parametrize("state", list(State))
def test_emergency_stop_from_every_state_latches(state: State) -> None:
    sm = sm_in(state)
    sm.step(ready(command=Command.EMERGENCY_STOP, motors_enabled=True))
    assert sm.state == State.EMERGENCY_STOP
    assert not sm.motors_should_be_enabled
    for cmd in (Command.NONE, Command.START, Command.STOP, Command.HEARTBEAT):
        sm.step(ready(command=cmd, motors_enabled=True))
        assert sm.state == State.EMERGENCY_STOP
    sm.step(ready(command=Command.RESET))
    assert sm.state == State.IDLE


@pytest.mark.parametrize("state", [State.ARMED, State.RUNNING, State.STOPPING])
@pytest.mark.parametrize("fault", [f for f in Fault if f != Fault.NONE])
def test_faults_in_motion_latch_until_reset(state: State, fault: Fault) -> None:
    sm = sm_in(state)
    sm.step(ready(fault=fault, motors_enabled=True))
    assert sm.state == State.FAULT
    assert sm.fault == fault
    assert not sm.motors_should_be_enabled
    sm.step(ready(motors_enabled=True))
    assert sm.state == State.FAULT
    sm.step(ready(command=Command.RESET))
    assert (sm.state, sm.fault) == (State.IDLE, Fault.NONE)


@pytest.mark.parametrize("state", [State.IDLE, State.FINISHED])
def test_stale_inputs_at_rest_are_not_faults(state: State) -> None:
    sm = sm_in(state)
    sm.step(TickInputs(fault=Fault.POSE_TIMEOUT))
    assert sm.state == state


def test_stop_while_armed_goes_idle_and_while_running_ramps() -> None:
    sm = sm_in(State.ARMED)
    sm.step(ready(command=Command.STOP))
    assert sm.state == State.IDLE
    sm = sm_in(State.RUNNING)
    sm.step(ready(command=Command.STOP, motors_enabled=True))
    assert sm.state == State.STOPPING
    assert sm.motors_should_be_enabled
    sm.step(ready(motors_enabled=True, stopped=False))
    assert sm.state == State.STOPPING
    sm.step(ready(motors_enabled=True, stopped=True))
    assert sm.state == State.IDLE


def test_running_finishes_at_the_end_of_the_tables() -> None:
    sm = sm_in(State.RUNNING)
    sm.step(ready(motors_enabled=True, trajectory_done=True))
    assert sm.state == State.FINISHED
    assert not sm.motors_should_be_enabled


@pytest.mark.parametrize("state", [State.IDLE, State.ARMED, State.RUNNING])
def test_reset_does_nothing_where_nothing_is_latched(state: State) -> None:
    sm = sm_in(state)
    sm.step(ready(command=Command.RESET, motors_enabled=state != State.ARMED))
    assert sm.state == state


def test_latch_fault_after_the_step() -> None:
    sm = sm_in(State.RUNNING)
    sm.latch_fault(Fault.NON_FINITE)
    assert (sm.state, sm.fault, sm.changed) == (State.FAULT, Fault.NON_FINITE, True)
    idle = sm_in(State.IDLE)
    idle.latch_fault(Fault.NON_FINITE)
    assert idle.state == State.IDLE


@pytest.mark.parametrize(("enum", "signal"), [
    (State, "Fw_State"), (Fault, "Fw_FaultCode"), (Refusal, "Fw_StartRefusal"),
    (Command, "Host_Command")])
def test_enums_match_the_dbc_value_tables(enum: type, signal: str) -> None:
    db = load_dbc()
    sig = next(s for m in db.messages for s in m.signals if s.name == signal)
    dbc_names = {int(v): str(n).replace("_", "").lower() for v, n in sig.choices.items()}
    ours = {int(m): m.name.replace("_", "").lower() for m in enum}  # type: ignore[attr-defined]
    ours.pop(0, None) if signal == "Host_Command" else None
    assert ours == dbc_names


def test_start_at_start_pose_is_a_start() -> None:
    sm = sm_in(State.IDLE)
    sm.step(ready(command=Command.START_AT_START_POSE))
    assert sm.state == State.ARMED


@pytest.mark.parametrize("command", [Command.START, Command.START_AT_START_POSE])
def test_a_start_without_a_known_start_pose_says_what_to_send(command: Command) -> None:
    sm = sm_in(State.IDLE)
    sm.step(ready(command=command, start_pose_unknown=True))
    assert sm.state == State.IDLE
    assert sm.refusal == Refusal.NEEDS_START_AT_START_POSE
    assert sm.refusal.name == "NEEDS_START_AT_START_POSE"


def held_machine() -> StateMachine:
    sm = StateMachine(arming_timeout_ticks=5, fault_hold_ticks=10, start_after_reset_ticks=4)
    sm.step(ready(command=Command.START))
    sm.step(ready(motors_enabled=True))
    sm.step(ready(fault=Fault.MOTOR_RUNAWAY))
    assert sm.state == State.FAULT
    return sm


def test_a_reset_within_the_fault_hold_is_ignored_and_counted() -> None:
    sm = held_machine()
    for _ in range(9):
        sm.step(TickInputs(command=Command.RESET))
        assert sm.state == State.FAULT
    assert sm.resets_held == 9
    sm.step(TickInputs(command=Command.RESET))
    assert sm.state == State.IDLE
    assert sm.fault == Fault.NONE


@pytest.mark.parametrize("command", [Command.START, Command.START_AT_START_POSE])
def test_a_start_soon_after_a_reset_is_refused(command: Command) -> None:
    sm = held_machine()
    for _ in range(10):
        sm.step(TickInputs())
    sm.step(TickInputs(command=Command.RESET))
    for _ in range(3):
        sm.step(ready(command=command))
        assert sm.state == State.IDLE
        assert sm.refusal == Refusal.TOO_SOON_AFTER_RESET
    sm.step(ready(command=command))
    assert sm.state == State.ARMED


def test_the_emergency_stop_is_held_too() -> None:
    sm = StateMachine(arming_timeout_ticks=5, fault_hold_ticks=10)
    sm.step(TickInputs(command=Command.EMERGENCY_STOP))
    sm.step(TickInputs(command=Command.RESET))
    assert sm.state == State.EMERGENCY_STOP


def test_a_reset_of_a_finished_mission_needs_no_hold() -> None:
    sm = StateMachine(arming_timeout_ticks=5, fault_hold_ticks=10, start_after_reset_ticks=4)
    sm.step(ready(command=Command.START))
    sm.step(ready(motors_enabled=True))
    sm.step(ready(trajectory_done=True, motors_enabled=True))
    assert sm.state == State.FINISHED
    sm.step(TickInputs(command=Command.RESET))
    assert sm.state == State.IDLE
    sm.step(ready(command=Command.START))
    assert sm.state == State.ARMED
