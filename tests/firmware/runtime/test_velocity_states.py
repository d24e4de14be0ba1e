"""Velocity mode in the state machine: entry, arming, deadman, stop, faults, and what it refuses."""

from __future__ import annotations

from typing import Any

import pytest

from omr_fw.runtime.states import Command, Fault, Refusal, State, StateMachine, TickInputs

READY = {"pose_fresh": True, "feedback_fresh": True}


def ready(**kw: Any) -> TickInputs:
    """A tick with fresh pose and feedback and a fresh velocity command."""
    return TickInputs(**{**READY, **kw})


def in_velocity(**kw: Any) -> StateMachine:
    sm = StateMachine(arming_timeout_ticks=5, **kw)
    sm.step(ready(velocity_request=True))
    assert sm.state == State.ARMED
    assert sm.arming_velocity
    sm.step(ready(motors_enabled=True))
    assert sm.state == State.VELOCITY
    assert sm.entered_velocity
    assert not sm.entered_running
    return sm


def test_a_velocity_frame_in_idle_arms_and_enters_velocity() -> None:
    sm = in_velocity()
    assert sm.motors_should_be_enabled
    sm.step(ready(motors_enabled=True, velocity_request=True))
    assert sm.state == State.VELOCITY
    assert not sm.entered_velocity


def test_the_deadman_is_a_controlled_stop_not_a_fault() -> None:
    sm = in_velocity()
    sm.step(ready(motors_enabled=True, velocity_stale=True))
    assert sm.state == State.STOPPING
    assert sm.fault == Fault.NONE
    sm.step(ready(motors_enabled=True, velocity_stale=True))
    assert sm.state == State.STOPPING         # ramping down
    sm.step(ready(motors_enabled=True, velocity_stale=True, stopped=True))
    assert sm.state == State.IDLE
    assert sm.fault == Fault.NONE


def test_a_stale_command_while_arming_for_velocity_returns_to_idle() -> None:
    sm = StateMachine(arming_timeout_ticks=5)
    sm.step(ready(velocity_request=True))
    sm.step(ready(velocity_stale=True))
    assert sm.state == State.IDLE
    assert not sm.motors_should_be_enabled


def test_stop_in_velocity_ramps_down() -> None:
    sm = in_velocity()
    sm.step(ready(motors_enabled=True, command=Command.STOP))
    assert sm.state == State.STOPPING


@pytest.mark.parametrize(("command", "fault", "state"), [
    (Command.EMERGENCY_STOP, Fault.NONE, State.EMERGENCY_STOP),
    (Command.NONE, Fault.MOTOR_FAULT, State.FAULT),
    (Command.NONE, Fault.HOST_TIMEOUT, State.FAULT)])
def test_faults_and_estop_latch_in_velocity(command: Command, fault: Fault,
                                            state: State) -> None:
    sm = in_velocity()
    sm.step(ready(motors_enabled=True, command=command, fault=fault))
    assert sm.state == state
    assert not sm.motors_should_be_enabled


def test_a_start_in_velocity_is_refused_not_idle() -> None:
    sm = in_velocity()
    sm.step(ready(motors_enabled=True, command=Command.START, near_start=True))
    assert sm.state == State.VELOCITY
    assert sm.refusal == Refusal.NOT_IDLE


@pytest.mark.parametrize(("missing", "refusal"), [
    ("pose_fresh", Refusal.NO_POSE), ("feedback_fresh", Refusal.NO_FEEDBACK)])
def test_velocity_entry_needs_fresh_sources(missing: str, refusal: Refusal) -> None:
    sm = StateMachine(arming_timeout_ticks=5)
    sm.step(ready(velocity_request=True, **{missing: False}))
    assert sm.state == State.IDLE
    assert sm.refusal == refusal


def test_velocity_entry_does_not_need_the_start_pose() -> None:
    sm = StateMachine(arming_timeout_ticks=5)
    sm.step(ready(velocity_request=True, near_start=False, start_pose_unknown=True))
    assert sm.state == State.ARMED


def test_velocity_frames_during_a_mission_change_nothing() -> None:
    sm = StateMachine(arming_timeout_ticks=5)
    sm.step(ready(command=Command.START, near_start=True))
    sm.step(ready(motors_enabled=True))
    assert sm.state == State.RUNNING
    sm.step(ready(motors_enabled=True, velocity_request=True))
    assert sm.state == State.RUNNING
    sm.step(ready(motors_enabled=True, velocity_stale=True))      # no deadman for a mission
    assert sm.state == State.RUNNING


@pytest.mark.parametrize("state", [State.FINISHED, State.FAULT, State.EMERGENCY_STOP])
def test_velocity_frames_outside_idle_do_not_arm(state: State) -> None:
    sm = StateMachine(arming_timeout_ticks=5)
    sm.step(ready(command=Command.START, near_start=True))
    sm.step(ready(motors_enabled=True))
    if state == State.FINISHED:
        sm.step(ready(motors_enabled=True, trajectory_done=True))
    elif state == State.FAULT:
        sm.step(ready(motors_enabled=True, fault=Fault.POSE_TIMEOUT))
    else:
        sm.step(ready(command=Command.EMERGENCY_STOP))
    assert sm.state == state
    sm.step(ready(velocity_request=True))
    assert sm.state == state


def arming_ticks(first: TickInputs, then: TickInputs) -> int:
    """Steps from ``first`` until ARMED gives up waiting for the motors."""
    sm = StateMachine(arming_timeout_ticks=3)
    sm.step(first)
    n = 1
    while sm.state == State.ARMED:
        sm.step(then)
        n += 1
    assert sm.state == State.IDLE
    assert sm.refusal == Refusal.MOTORS_NOT_ENABLED
    return n


def test_velocity_arming_times_out_like_a_start() -> None:
    mission = arming_ticks(ready(command=Command.START, near_start=True), ready())
    velocity = arming_ticks(ready(velocity_request=True), ready(velocity_request=True))
    assert velocity == mission == 4


def test_velocity_entry_waits_out_the_start_delay_after_a_reset() -> None:
    sm = in_velocity(start_after_reset_ticks=10)
    sm.step(ready(command=Command.EMERGENCY_STOP))
    sm.step(ready(command=Command.RESET))
    assert sm.state == State.IDLE
    sm.step(ready(velocity_request=True))
    assert sm.state == State.IDLE
    assert sm.refusal == Refusal.TOO_SOON_AFTER_RESET
    for _ in range(10):
        sm.step(ready())
    sm.step(ready(velocity_request=True))
    assert sm.state == State.ARMED


def test_a_mission_start_after_velocity_mode_runs_the_mission() -> None:
    sm = in_velocity()
    sm.step(ready(motors_enabled=True, command=Command.STOP))
    sm.step(ready(motors_enabled=True, stopped=True))
    assert sm.state == State.IDLE
    sm.step(ready(command=Command.START, near_start=True))
    assert not sm.arming_velocity
    sm.step(ready(motors_enabled=True))
    assert sm.state == State.RUNNING
    sm.step(ready(motors_enabled=True, velocity_stale=True))
    assert sm.state == State.RUNNING
