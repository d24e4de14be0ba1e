"""Mission control: pause (controlled stop, hold), resume (the same row), abort (Stop).

State machine transitions on their inputs, then in SIL on the simulated clock with the host's
frames from the rig's third node.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import can
import pytest

from hil.plant_config import load_plant
from hil.sil import Rig
from omr_fw.bake import bake
from omr_fw.config import load_config
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.host_link import HostCommandTransmitter
from omr_fw.runtime.states import Command, Fault, Refusal, State, StateMachine, TickInputs

READY = {"pose_fresh": True, "feedback_fresh": True, "near_start": True, "motors_enabled": True}


def ready(**kw: Any) -> TickInputs:
    return TickInputs(**{**READY, **kw})


def paused() -> StateMachine:
    sm = StateMachine(arming_timeout_ticks=5)
    sm.step(ready(command=Command.START))
    sm.step(ready())
    assert sm.state == State.RUNNING
    sm.step(ready(command=Command.PAUSE))
    assert sm.state == State.PAUSED
    assert sm.motors_should_be_enabled      # holding
    return sm


def test_pause_holds_until_resume_then_runs_again() -> None:
    sm = paused()
    for _ in range(5):
        sm.step(ready(stopped=True))
        assert sm.state == State.PAUSED
    sm.step(ready(command=Command.RESUME, stopped=True, near_resume=True))
    assert sm.state == State.RUNNING
    assert sm.resumed
    assert not sm.entered_running
    sm.step(ready())
    assert not sm.resumed


@pytest.mark.parametrize(("inputs", "refusal"), [
    ({"stopped": False, "near_resume": True}, Refusal.STILL_MOVING),
    ({"stopped": True, "near_resume": False}, Refusal.FAR_FROM_PATH),
    ({"stopped": True, "near_resume": True, "pose_fresh": False}, Refusal.NO_POSE),
    ({"stopped": True, "near_resume": True, "feedback_fresh": False}, Refusal.NO_FEEDBACK)])
def test_resume_refusals(inputs: dict[str, bool], refusal: Refusal) -> None:
    sm = paused()
    sm.step(ready(command=Command.RESUME, **inputs))
    assert sm.state == State.PAUSED
    assert sm.refusal == refusal


@pytest.mark.parametrize("state", [State.IDLE, State.RUNNING, State.FINISHED])
def test_resume_outside_pause_is_refused_not_paused(state: State) -> None:
    sm = StateMachine(arming_timeout_ticks=5)
    if state != State.IDLE:
        sm.step(ready(command=Command.START))
        sm.step(ready())
    if state == State.FINISHED:
        sm.step(ready(trajectory_done=True))
    assert sm.state == state
    sm.step(ready(command=Command.RESUME, stopped=True, near_resume=True))
    assert sm.state == state
    assert sm.refusal == Refusal.NOT_PAUSED


def test_pause_outside_running_changes_nothing() -> None:
    sm = StateMachine(arming_timeout_ticks=5)
    sm.step(ready(command=Command.PAUSE))
    assert sm.state == State.IDLE
    sm.step(ready(command=Command.START, motors_enabled=False))
    sm.step(ready(command=Command.PAUSE, motors_enabled=False))
    assert sm.state == State.ARMED


def test_stop_in_pause_aborts_the_mission() -> None:
    sm = paused()
    sm.step(ready(command=Command.STOP))
    assert sm.state == State.STOPPING
    sm.step(ready(stopped=True))
    assert sm.state == State.IDLE


@pytest.mark.parametrize(("command", "fault", "state"), [
    (Command.EMERGENCY_STOP, Fault.NONE, State.EMERGENCY_STOP),
    (Command.NONE, Fault.HOST_TIMEOUT, State.FAULT),
    (Command.RESUME, Fault.FEEDBACK_TIMEOUT, State.FAULT)])
def test_faults_and_estop_latch_in_pause(command: Command, fault: Fault, state: State) -> None:
    sm = paused()
    sm.step(ready(command=command, fault=fault, stopped=True, near_resume=True))
    assert sm.state == state


# ---------------------------------------------------------------------------------- in SIL

DB = load_dbc()


class Mission:
    """A rig running the improved design's mission, with a host on the third node."""

    def __init__(self, *overrides: str) -> None:
        self.cfg = load_config(None, ["controller.design=improved", *overrides])
        self.rig = Rig(self.cfg, load_plant("default"), bake(self.cfg), with_node=True)
        self.tx = HostCommandTransmitter(DB)
        self.k = 0

    def send(self, code: int) -> None:
        fid, data = self.tx.command_frame(code)
        assert self.rig.bus_node is not None
        self.rig.bus_node.send(can.Message(arbitration_id=fid, data=bytes(data),
                                           is_extended_id=False))

    def run(self, ticks: int) -> None:
        for _ in range(ticks):
            self.rig.step(self.k)
            self.k += 1

    @property
    def fw(self) -> Any:
        return self.rig.fw


def running(*overrides: str) -> Mission:
    m = Mission(*overrides)
    m.fw.request_autostart()
    m.run(300)
    assert m.fw.sm.state == State.RUNNING
    return m


@pytest.fixture
def mission() -> Iterator[Mission]:
    m = running()
    yield m
    m.rig.shutdown()


def test_pause_stops_the_robot_and_holds_the_row(mission: Mission) -> None:
    mission.send(mission.tx.codes.pause)
    mission.run(1)
    fw = mission.fw
    assert fw.sm.state == State.PAUSED
    row = fw.paused_row
    assert row == fw.row
    mission.run(200)
    assert fw.sm.state == State.PAUSED
    assert fw.row == row
    assert fw.enable_sent                      # holding, motors enabled
    assert mission.rig.robot_speed_m_s() < 1e-3
    assert fw.sm.fault == Fault.NONE


def test_resume_goes_on_from_the_same_row_and_finishes(mission: Mission) -> None:
    mission.send(mission.tx.codes.pause)
    mission.run(200)
    fw = mission.fw
    row = fw.paused_row
    mission.send(mission.tx.codes.resume)
    mission.run(1)
    assert fw.sm.state == State.RUNNING
    assert fw.row == row
    mission.run(1)
    assert fw.row == row + 1
    for _ in range(60):
        mission.run(100)
        if fw.sm.state != State.RUNNING:
            break
    assert fw.sm.state == State.FINISHED
    assert fw.sm.fault == Fault.NONE


def test_resume_while_still_ramping_down_is_refused(mission: Mission) -> None:
    mission.send(mission.tx.codes.pause)
    mission.run(1)
    assert mission.rig.robot_speed_m_s() > 0.05
    mission.send(mission.tx.codes.resume)
    mission.run(1)
    assert mission.fw.sm.state == State.PAUSED
    assert mission.fw.sm.refusal == Refusal.STILL_MOVING


def test_resume_far_from_the_paused_row_is_refused() -> None:
    """With a tolerance below the ramp-down's coasting distance the robot stops beyond it."""
    mission = running("start.position_tolerance_m=0.01")
    try:
        mission.send(mission.tx.codes.pause)
        mission.run(200)
        mission.send(mission.tx.codes.resume)
        mission.run(1)
        assert mission.fw.sm.state == State.PAUSED
        assert mission.fw.sm.refusal == Refusal.FAR_FROM_PATH
    finally:
        mission.rig.shutdown()


def test_stop_while_paused_aborts_the_mission(mission: Mission) -> None:
    mission.send(mission.tx.codes.pause)
    mission.run(200)
    mission.send(mission.tx.codes.stop)
    mission.run(5)
    assert mission.fw.sm.state == State.IDLE
    assert not mission.fw.enable_sent


def test_resume_is_rate_limited_like_start_and_pause_is_not() -> None:
    from omr_fw.protocol.host_link import HostCommandReceiver

    rx = HostCommandReceiver(DB, period_s=0.01, min_interval_s=0.5)
    tx = HostCommandTransmitter(DB)
    for tick, code in ((0, tx.codes.start), (10, tx.codes.pause), (20, tx.codes.resume),
                       (30, tx.codes.pause)):
        fid, data = tx.command_frame(code)
        assert rx.accept(fid, data, tick) == 0
    assert rx.rate_limited == 1             # the Resume 0.2 s after the Start
    assert rx.command == tx.codes.pause
