"""The state machine's go-to-start and wait-at-stop transitions, and their refusals."""

from __future__ import annotations

from typing import Any

import pytest

from omr_fw.runtime.states import Command, Fault, Refusal, State, StateMachine, TickInputs

READY = {"pose_fresh": True, "feedback_fresh": True, "motors_enabled": True}


def ready(**kw: Any) -> TickInputs:
    """A tick with fresh pose and feedback and the motors enabled."""
    return TickInputs(**{**READY, **kw})


def going(**kw: Any) -> StateMachine:
    """A machine in GOING_TO_START (go-to-start enabled unless ``kw`` says otherwise)."""
    sm = StateMachine(arming_timeout_ticks=5, **{"go_to_start": True, **kw})
    sm.step(ready(command=Command.GO_TO_START, motors_enabled=False))
    assert sm.state == State.ARMED
    assert sm.motors_should_be_enabled
    sm.step(ready())
    assert sm.state == State.GOING_TO_START
    assert sm.entered_going
    return sm


def test_go_to_start_arms_drives_then_stops_to_idle_once_arrived() -> None:
    sm = going()
    sm.step(ready())
    assert sm.state == State.GOING_TO_START
    assert not sm.entered_going
    sm.step(ready(arrived=True))
    assert sm.state == State.STOPPING
    sm.step(ready(stopped=True))
    assert sm.state == State.IDLE
    assert sm.refusal == Refusal.NONE


@pytest.mark.parametrize(("machine", "inputs", "refusal"), [
    ({"go_to_start": False}, {}, Refusal.GO_TO_START_OFF),
    ({"go_to_start": True, "absolute_pose": False}, {}, Refusal.NEEDS_ABSOLUTE_POSE),
    ({"go_to_start": True}, {"start_too_far": True}, Refusal.START_TOO_FAR),
    ({"go_to_start": True}, {"pose_fresh": False}, Refusal.NO_POSE),
    ({"go_to_start": True}, {"feedback_fresh": False}, Refusal.NO_FEEDBACK),
])
def test_go_to_start_refusals(machine: dict[str, bool], inputs: dict[str, bool],
                              refusal: Refusal) -> None:
    sm = StateMachine(arming_timeout_ticks=5, **machine)
    sm.step(ready(command=Command.GO_TO_START, **inputs))
    assert sm.state == State.IDLE
    assert sm.refusal == refusal
    assert not sm.motors_should_be_enabled


def test_go_to_start_refused_with_a_fault_latched_and_while_moving() -> None:
    sm = StateMachine(arming_timeout_ticks=5, go_to_start=True)
    sm.step(ready(command=Command.EMERGENCY_STOP))
    sm.step(ready(command=Command.GO_TO_START))
    assert (sm.state, sm.refusal) == (State.EMERGENCY_STOP, Refusal.FAULT_LATCHED)
    sm = going()
    sm.step(ready(command=Command.GO_TO_START))
    assert (sm.state, sm.refusal) == (State.GOING_TO_START, Refusal.NOT_IDLE)


@pytest.mark.parametrize("command", [Command.STOP, Command.PAUSE])
def test_stop_and_pause_interrupt_go_to_start(command: Command) -> None:
    sm = going()
    sm.step(ready(command=command))
    assert sm.state == State.STOPPING
    sm.step(ready(stopped=True))
    assert sm.state == State.IDLE


@pytest.mark.parametrize("fault", [Fault.POSE_TIMEOUT, Fault.FEEDBACK_TIMEOUT,
                                   Fault.HOST_TIMEOUT])
def test_a_fault_during_go_to_start_latches(fault: Fault) -> None:
    sm = going()
    sm.step(ready(fault=fault))
    assert (sm.state, sm.fault) == (State.FAULT, fault)
    assert not sm.motors_should_be_enabled


def test_emergency_stop_interrupts_go_to_start() -> None:
    sm = going()
    sm.step(ready(command=Command.EMERGENCY_STOP))
    assert sm.state == State.EMERGENCY_STOP


def running() -> StateMachine:
    sm = StateMachine(arming_timeout_ticks=5)
    sm.step(ready(command=Command.START, near_start=True, motors_enabled=False))
    sm.step(ready())
    assert sm.state == State.RUNNING
    return sm


def test_a_host_stop_waits_until_resume_then_runs_the_same_row_on() -> None:
    sm = running()
    sm.step(ready(at_host_stop=True))
    assert sm.state == State.WAITING_AT_STOP
    assert sm.motors_should_be_enabled
    for _ in range(1000):
        sm.step(ready(stopped=True))
    assert sm.state == State.WAITING_AT_STOP
    sm.step(ready(command=Command.RESUME, stopped=True, near_resume=True))
    assert sm.state == State.RUNNING
    assert sm.resumed


@pytest.mark.parametrize(("inputs", "refusal"), [
    ({"stopped": False, "near_resume": True}, Refusal.STILL_MOVING),
    ({"stopped": True, "near_resume": False}, Refusal.FAR_FROM_PATH),
    ({"stopped": True, "near_resume": True, "pose_fresh": False}, Refusal.NO_POSE)])
def test_resume_at_a_host_stop_is_judged_as_from_pause(inputs: dict[str, bool],
                                                       refusal: Refusal) -> None:
    sm = running()
    sm.step(ready(at_host_stop=True))
    sm.step(ready(command=Command.RESUME, **inputs))
    assert (sm.state, sm.refusal) == (State.WAITING_AT_STOP, refusal)


def test_stop_while_waiting_aborts_and_a_fault_latches() -> None:
    sm = running()
    sm.step(ready(at_host_stop=True))
    sm.step(ready(command=Command.STOP))
    assert sm.state == State.STOPPING
    sm = running()
    sm.step(ready(at_host_stop=True))
    sm.step(ready(fault=Fault.HOST_TIMEOUT))
    assert (sm.state, sm.fault) == (State.FAULT, Fault.HOST_TIMEOUT)


def test_pause_while_waiting_changes_nothing() -> None:
    sm = running()
    sm.step(ready(at_host_stop=True))
    sm.step(ready(command=Command.PAUSE))
    assert sm.state == State.WAITING_AT_STOP


def test_go_to_start_is_rate_limited_like_start() -> None:
    from omr_fw.protocol.dbc import load_dbc
    from omr_fw.protocol.host_link import HostCommandReceiver, HostCommandTransmitter

    db = load_dbc()
    rx = HostCommandReceiver(db, period_s=0.01, min_interval_s=0.5)
    tx = HostCommandTransmitter(db)
    for tick, code in ((0, tx.codes.go_to_start), (20, tx.codes.go_to_start),
                       (30, tx.codes.start), (80, tx.codes.go_to_start)):
        fid, data = tx.command_frame(code)
        assert rx.accept(fid, data, tick) == 0
    assert rx.rate_limited == 2             # the GoToStart 0.2 s after one, the Start after it
    assert rx.command == tx.codes.go_to_start
