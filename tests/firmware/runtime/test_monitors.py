"""The firmware's monitors and the host link's protection, unit by unit and in the SIL.

Every ``[monitor]`` key is shown to do what its doc says by changing it and watching the
reaction move on the simulated clock.
"""

from __future__ import annotations

import math
from functools import cache
from typing import Any

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.faults import parse_injection
from hil.plant_config import load_plant
from hil.sil import Rig, run_sil
from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.config_check import cross_check
from omr_fw.kinematics import MecanumKinematics
from omr_fw.protocol.codec import build_codecs
from omr_fw.protocol.dbc import load_dbc, source_cycles
from omr_fw.protocol.e2e import RxStatus
from omr_fw.protocol.host_link import HostCommandReceiver, HostCommandTransmitter
from omr_fw.reaction_times import SLIP_WINDOW_S
from omr_fw.runtime.monitors import (
    MOTOR_OK,
    MOTOR_RUNAWAY,
    MOTOR_STUCK,
    MotorMonitor,
    PathToleranceMonitor,
    SlipMonitor,
)
from omr_fw.runtime.states import Fault, State
from omr_fw.tables import Tables

DB = load_dbc()
CODECS = build_codecs(DB)
KIN = MecanumKinematics.from_config(Config())
TS = 0.01


@cache
def setup(*overrides: str) -> tuple[Config, Tables]:
    cfg = load_config(None, ["controller.rate_hz=100", *overrides])
    return cfg, bake(cfg)


def motor_monitor(tol: float = 5.0, time_s: float = 0.2) -> MotorMonitor:
    return MotorMonitor(TS, wheel_accel_limit_rad_s2=60.0, tolerance_rad_s=tol,
                        time_s=time_s)


def drive(mon: MotorMonitor, cmd: list[float], measured: list[float], ticks: int,
          enabled: bool = True) -> list[int]:
    out = []
    for _ in range(ticks):
        out.append(mon.check(measured, fresh=True))
        mon.advance(cmd, enabled=enabled)
    return out


# --------------------------------------------------------------------------- MotorMonitor

def test_a_wheel_faster_than_the_model_but_not_than_its_command_is_fine() -> None:
    mon = motor_monitor()
    assert set(drive(mon, [20.0] * 4, [20.0] * 4, 100)) == {MOTOR_OK}   # an ideal jump


def test_a_wheel_following_the_acceleration_limit_is_fine() -> None:
    mon = motor_monitor()
    speed = [0.0] * 4
    for _ in range(100):
        assert mon.check(speed, fresh=True) == MOTOR_OK
        mon.advance([20.0] * 4, enabled=True)
        speed = [min(20.0, speed[0] + 0.6)] * 4
    assert mon.worst_rad_s == 0.0


@pytest.mark.parametrize(("measured", "verdict"), [
    (0.0, MOTOR_STUCK), (-0.01, MOTOR_STUCK), (4.0, MOTOR_STUCK),      # noise around zero
    (16.0, MOTOR_RUNAWAY), (-6.0, MOTOR_RUNAWAY)])                     # faster, other way
def test_out_of_band_for_the_trip_time_and_not_one_tick_less(measured: float,
                                                               verdict: int) -> None:
    mon = motor_monitor()
    drive(mon, [10.0] * 4, [10.0] * 4, 50)
    wheels = [10.0, 10.0, measured, 10.0]
    got = drive(mon, [10.0] * 4, wheels, 20)
    assert got[:19] == [MOTOR_OK] * 19
    assert got[19] == verdict
    assert mon.tripped_wheel == 2


def test_turning_while_disabled_is_a_runaway_after_the_braking_ramp() -> None:
    mon = motor_monitor()
    drive(mon, [20.0] * 4, [20.0] * 4, 60)
    # disabled: the prediction ramps down at 60 rad/s²; a wheel braking at it is fine
    speed = 20.0
    for _ in range(60):
        assert mon.check([speed] * 4, fresh=True) == MOTOR_OK
        mon.advance([0.0] * 4, enabled=False)
        speed = max(0.0, speed - 0.6)
    # a wheel that keeps turning at 10 rad/s once the prediction is down is a runaway
    got = drive(mon, [0.0] * 4, [10.0] * 4, 25, enabled=False)
    assert MOTOR_RUNAWAY in got


def test_stale_feedback_restarts_the_persistence() -> None:
    mon = motor_monitor()
    drive(mon, [10.0] * 4, [10.0] * 4, 50)
    drive(mon, [10.0] * 4, [0.0] * 4, 15)
    assert mon.check([0.0] * 4, fresh=False) == MOTOR_OK
    assert drive(mon, [10.0] * 4, [0.0] * 4, 19) == [MOTOR_OK] * 19


# --------------------------------------------------------------------------- SlipMonitor

def slip_monitor(tol: float = 0.05, time_s: float = 0.5) -> SlipMonitor:
    return SlipMonitor(KIN, TS, tolerance_m_s=tol, time_s=time_s, pose_cycle_s=0.01,
                       max_age_s=0.05, half_diagonal_m=0.208)


def forward_speeds(v_m_s: float) -> list[float]:
    out = [0.0] * 4
    KIN.inverse_into(v_m_s, 0.0, 0.0, out)
    return out


def run_slip(mon: SlipMonitor, ticks: int, v_wheels_m_s: float, v_pose_m_s: float,
             age_s: float = 0.0) -> list[bool]:
    speeds = forward_speeds(v_wheels_m_s)
    tripped = []
    for k in range(ticks):
        mon.on_tick(speeds, 0.0, k)
        x = v_pose_m_s * (k * TS - age_s)
        mon.on_pose(x, 0.0, 0.0, age_s, k)
        tripped.append(mon.tripped)
    return tripped


def test_agreeing_sensors_never_trip_even_with_a_pose_delay() -> None:
    mon = slip_monitor()
    assert not any(run_slip(mon, 500, 0.5, 0.5, age_s=0.02))
    assert mon.worst_m_s < 1e-9


def test_a_disagreement_trips_after_the_window_and_the_slip_time() -> None:
    mon = slip_monitor()
    tripped = run_slip(mon, 200, 0.5, 0.4)                  # 0.1 m/s apart
    first = tripped.index(True)
    window = round(SLIP_WINDOW_S / TS)
    assert first == window + 50                             # judged from the first window
    assert mon.disagreement_m_s == pytest.approx(0.1)


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 4) | st.just(0)), min_size=10,
                max_size=300),
       st.sampled_from([0.05, 0.1]))
def test_the_fast_reference_search_finds_the_walks_slot(steps: list[tuple[int, int]],
                                                         pose_cycle_s: float) -> None:
    """_find_ref (O(1) on in-order samples) == _scan_ref (the definition) before every sample.

    Streams mix in-order samples, ages that jump back and forth (out-of-order sample ticks),
    pauses and ticks with no sample. A 50 ms loop makes the window 5 ticks, so short streams
    reach it and the ring wraps many times.
    """
    period_s = 0.05
    mon = SlipMonitor(KIN, period_s, tolerance_m_s=0.05, time_s=0.5,
                      pose_cycle_s=pose_cycle_s, max_age_s=0.2, half_diagonal_m=0.208)
    speeds = forward_speeds(0.3)
    k = 0
    for advance, age_ticks in steps:
        for _ in range(advance):
            k += 1
            mon.on_tick(speeds, 0.0, k)
        if k == 0:
            mon.on_tick(speeds, 0.0, k)
        ts = k - age_ticks
        assert mon._find_ref(ts) == mon._scan_ref(ts), (k, age_ticks)
        mon.on_pose(0.3 * ts * period_s, 0.0, 0.0, age_ticks * period_s, k)


def test_the_reference_is_never_the_slot_about_to_be_overwritten() -> None:
    """One old sample, then a ring's worth at one later tick: the old one is no reference."""
    mon = slip_monitor()
    speeds = forward_speeds(0.0)
    window = round(SLIP_WINDOW_S / TS)
    for k in range(window + 1):
        mon.on_tick(speeds, 0.0, k)
        if k == 0:
            mon.on_pose(0.0, 0.0, 0.0, 0.0, 0)
    for _ in range(mon._n_samples):
        ts = window
        assert mon._find_ref(ts) == mon._scan_ref(ts)
        mon.on_pose(0.0, 0.0, 0.0, 0.0, window)
    assert mon._scan_ref(window) == -1


def test_rotation_counts_at_the_wheels() -> None:
    """Same translation, but the pose turns and the wheels do not: 0.3 rad/s × 0.208 m."""
    mon = slip_monitor()
    speeds = [0.0] * 4
    for k in range(200):
        mon.on_tick(speeds, 0.0, k)
        mon.on_pose(0.0, 0.0, 0.3 * k * TS, 0.0, k)
    assert mon.tripped
    assert mon.disagreement_m_s == pytest.approx(0.3 * 0.208)


def test_a_disagreement_below_the_tolerance_never_trips() -> None:
    assert not any(run_slip(slip_monitor(), 300, 0.5, 0.46))


# --------------------------------------------------------------------------- host link

H = CODECS["HostCommand"].frame_id


def host_frames(*codes: int) -> list[bytes]:
    tx = HostCommandTransmitter(DB, CODECS)
    return [bytes(tx.command_frame(c)[1]) for c in codes]


def test_start_and_reset_are_rate_limited_stop_and_estop_never() -> None:
    rx = HostCommandReceiver(DB, CODECS, period_s=0.01, min_interval_s=0.1)
    assert rx.min_interval_ticks == 10
    start, reset, start2, stop, estop, hb, start3 = host_frames(1, 4, 1, 2, 3, 5, 1)
    assert rx.accept(H, start, 0) == RxStatus.OK
    assert rx.take(0) == 1
    assert rx.accept(H, reset, 3) == RxStatus.OK          # a valid frame...
    assert rx.take(3) == 0                                 # ...whose command is dropped
    assert rx.accept(H, start2, 6) == RxStatus.OK
    assert rx.take(6) == 0
    assert rx.rate_limited == 2
    assert rx.accept(H, stop, 7) == RxStatus.OK
    assert rx.take(7) == 2                                 # Stop: never limited
    assert rx.accept(H, estop, 8) == RxStatus.OK
    assert rx.take(8) == 3                                 # EmergencyStop: never limited
    assert rx.accept(H, hb, 9) == RxStatus.OK
    assert rx.take(9) == 5
    assert rx.accept(H, start3, 10) == RxStatus.OK
    assert rx.take(10) == 1                                # the interval is over
    assert rx.rate_limited == 2
    assert rx.alive_tick == 10


def test_a_dropped_start_does_not_extend_the_interval() -> None:
    rx = HostCommandReceiver(DB, CODECS, period_s=0.01, min_interval_s=0.1)
    a, b, c = host_frames(1, 1, 1)
    rx.accept(H, a, 0)
    rx.accept(H, b, 9)                  # dropped: the interval still runs from tick 0
    rx.accept(H, c, 10)
    assert rx.take(10) == 1
    assert rx.rate_limited == 1


def test_the_host_command_frame_carries_nothing_but_a_command_code() -> None:
    """No host frame can set a wheel speed: the message has no other signal."""
    msg = DB.get_message_by_name("HostCommand")
    assert sorted(s.name for s in msg.signals) == [
        "HostCommand_CRC", "HostCommand_Counter", "Host_Command"]


def rig_idle(*overrides: str) -> Rig:
    cfg, tables = setup(*overrides)
    rig = Rig(cfg, load_plant("default"), tables, with_node=True)
    for k in range(30):
        rig.step(k)
    assert rig.fw.sm.state == State.IDLE
    assert rig.fw.est.pose_fresh(29)
    return rig


def send_host(rig: Rig, tx: HostCommandTransmitter, code: int) -> None:
    fid, data = tx.command_frame(code)
    assert rig.bus_node is not None
    rig.bus_node.send(can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=False))


def test_no_host_frame_moves_an_idle_robot_but_start() -> None:
    rig = rig_idle()
    try:
        tx = HostCommandTransmitter(DB, CODECS)
        k = 30
        for code in [0, *range(2, 6), *range(7, 256)]:
            send_host(rig, tx, code)
            for _ in range(2):
                rig.step(k)
                k += 1
                assert rig.fw.cmd_rad_s == [0.0, 0.0, 0.0, 0.0]
                assert not rig.fw.enable_sent
        # 0 and 10..255: no such code; 9 (GoToStart) is refused GoToStartOff by default.
        assert rig.fw.inbox.counters["out_of_range"] == 247
        # The EmergencyStop (3) among them latched; the Reset after it came within the hold.
        assert rig.fw.sm.state == State.EMERGENCY_STOP
        for code, ticks in ((4, 210), (1, 110)):       # past the hold, past the start delay
            for _ in range(ticks):
                rig.step(k)
                k += 1
            send_host(rig, tx, code)
        for _ in range(20):
            rig.step(k)
            k += 1
        assert rig.fw.sm.state == State.RUNNING
    finally:
        rig.shutdown()


def test_an_estop_right_after_a_start_is_taken() -> None:
    rig = rig_idle()
    try:
        tx = HostCommandTransmitter(DB, CODECS)
        send_host(rig, tx, 1)
        rig.step(30)
        rig.step(31)
        send_host(rig, tx, 3)
        rig.step(32)
        assert rig.fw.sm.state == State.EMERGENCY_STOP
        assert rig.fw.host_rx.rate_limited == 0
        send_host(rig, tx, 4)               # Reset 3 ticks after the Start: dropped
        rig.step(33)
        assert rig.fw.sm.state == State.EMERGENCY_STOP
        assert rig.fw.host_rx.rate_limited == 1
    finally:
        rig.shutdown()


def test_reset_clears_the_motors_latched_command_timeout() -> None:
    """After the motors timed out by themselves, Reset clears their latch (Motor_ClearFault)
    and Start runs the mission again."""
    cfg, tables = setup()
    rig = Rig(cfg, load_plant("default"), tables, with_node=True,
              inject=[parse_injection("cmd-loss:at=3,for=0.5")])
    try:
        rig.fw.request_autostart()
        k = 0
        while k < 400:
            rig.step(k)
            k += 1
        assert rig.fw.sm.fault == Fault.MOTOR_FAULT
        assert rig.emu.motor_status[0].name == "CMD_TIMEOUT"
        tx = HostCommandTransmitter(DB, CODECS)
        rig.emu.place(rig.start_pose)
        for _ in range(200):                 # past monitor.fault_hold_s (2 s)
            rig.step(k)
            k += 1
        send_host(rig, tx, 4)
        for _ in range(20):
            rig.step(k)
            k += 1
        assert rig.fw.sm.state == State.IDLE
        assert rig.emu.motor_status[0].name == "DISABLED"
        for _ in range(100):                 # past monitor.start_after_reset_s (1 s)
            rig.step(k)
            k += 1
        send_host(rig, tx, 1)
        for _ in range(30):
            rig.step(k)
            k += 1
        assert rig.fw.sm.state == State.RUNNING
    finally:
        rig.shutdown()


def test_only_an_e2e_valid_frame_on_an_own_id_is_another_node() -> None:
    rig = rig_idle()
    try:
        fw = rig.fw
        assert rig.bus_node is not None
        good = bytes(CODECS["MotorEnable"].encode([0.0, 0.0], 5))
        bad = bytes([good[0] ^ 1]) + good[1:]
        rig.bus_node.send(can.Message(arbitration_id=0x100, data=bad, is_extended_id=False))
        rig.step(30)
        assert fw.own_id_frames == 0
        assert fw.inbox.counters["unhandled_id"] == 1
        rig.bus_node.send(can.Message(arbitration_id=0x100, data=good, is_extended_id=False))
        rig.step(31)
        assert fw.own_id_frames == 1
    finally:
        rig.shutdown()


# --------------------------------------------------------------------------- [monitor] keys

def first_fault(text: str, *overrides: str, stop_after_s: float = 9.0) -> dict[str, Any]:
    cfg, tables = setup(*overrides)
    r = run_sil(cfg, load_plant("default"), tables, inject=[parse_injection(text)],
                stop_after_s=stop_after_s).report
    (f,) = r["faults"]
    assert isinstance(f, dict)
    return f


def test_runaway_time_s_sets_the_persistence() -> None:
    a = first_fault("motor-runaway:at=5,for=1")
    b = first_fault("motor-runaway:at=5,for=1", "monitor.runaway_time_s=0.4")
    assert a["fault"] == b["fault"] == "motor_runaway"
    assert b["detection_latency_s"] - a["detection_latency_s"] == pytest.approx(0.2, abs=0.011)


def test_runaway_tolerance_rad_s_sets_the_band() -> None:
    assert first_fault("motor-runaway:at=5,for=1,speed=20")["fault"] == "motor_runaway"
    f = first_fault("motor-runaway:at=5,for=1,speed=20", "monitor.runaway_tolerance_rad_s=15")
    assert f["fault"] is None


def test_slip_keys_set_tolerance_and_time() -> None:
    a = first_fault("wheel-slip:at=5,for=2")
    b = first_fault("wheel-slip:at=5,for=2", "monitor.slip_time_s=1.0")
    assert a["fault"] == b["fault"] == "wheel_slip"
    assert b["detection_latency_s"] - a["detection_latency_s"] == pytest.approx(0.5, abs=0.1)
    # Past the slip monitor, the robot slides off its path: the path tolerance is the net.
    assert first_fault("wheel-slip:at=5,for=2", "monitor.slip_tolerance_m_s=0.3")["fault"] \
        == "path_tolerance"


def test_host_heartbeat_timeout_s_requires_a_host_while_moving() -> None:
    cfg, tables = setup("monitor.host_heartbeat_timeout_s=0.5")
    seen: list[tuple[int, State, Fault]] = []
    r = run_sil(cfg, load_plant("default"), tables, stop_after_s=3.0,
                observer=lambda k, fw, _e: seen.append((k, fw.sm.state, fw.sm.fault))).report
    armed = next(k for k, s, _ in seen if s == State.ARMED)
    faulted = next(k for k, s, _ in seen if s == State.FAULT)
    assert r["final_fault"] == "host_timeout"
    assert faulted - armed == 51                      # more than 50 ticks without a host frame


def test_a_heartbeat_keeps_the_robot_going() -> None:
    cfg, tables = setup("monitor.host_heartbeat_timeout_s=0.5")
    rig = Rig(cfg, load_plant("default"), tables, with_node=True)
    try:
        rig.fw.request_autostart()
        tx = HostCommandTransmitter(DB, CODECS)
        for k in range(400):
            if k % 20 == 0:
                send_host(rig, tx, 5)
            rig.step(k)
        assert rig.fw.sm.state == State.RUNNING
    finally:
        rig.shutdown()


def test_host_command_interval_s_is_the_receivers_interval() -> None:
    rig = rig_idle("monitor.host_command_interval_s=0.25")
    try:
        assert rig.fw.host_rx.min_interval_ticks == 25
    finally:
        rig.shutdown()
    assert math.isclose(setup()[0].monitor.host_command_interval_s, 0.1)


def stop_under_delay(delay_s: float, *extra: str) -> tuple[State, Fault]:
    """The improved design stopped by the host at 5 s while every command arrives late."""
    cfg, tables = setup("controller.design=improved")
    inject = [parse_injection(f"cmd-delay:at=0,for=100,delay={delay_s}")]
    inject += [parse_injection(text) for text in extra]
    rig = Rig(cfg, load_plant("default"), tables, with_node=True, inject=inject)
    try:
        rig.fw.request_autostart(at_start=True)
        tx = HostCommandTransmitter(DB, CODECS)
        for k in range(800):
            if k == 500:
                send_host(rig, tx, tx.codes.stop)
            rig.step(k)
            if rig.fw.sm.state == State.FAULT:
                break
        return rig.fw.sm.state, rig.fw.sm.fault
    finally:
        rig.shutdown()


@pytest.mark.parametrize("delay_s", [0.05, 0.09])
def test_a_command_delay_below_the_motor_timeout_during_a_stop_is_no_fault(
        delay_s: float) -> None:
    """The review's case: a 50 ms cmd-delay during a controlled stop was a MotorRunaway (the
    wheel 50 ms behind the ramp plus its speed loop's lag, more than the tolerance)."""
    assert stop_under_delay(delay_s) == (State.IDLE, Fault.NONE)


def test_a_runaway_during_a_delayed_stop_is_still_caught() -> None:
    assert stop_under_delay(0.05, "motor-runaway:at=5.1,for=2") == (
        State.FAULT, Fault.MOTOR_RUNAWAY)


def test_the_band_spans_the_command_delay() -> None:
    """A wheel that follows the commands 80 ms late is inside the band of a 0.1 s delay, and
    outside the band of none."""
    late = 8
    for delay_s, trips in ((0.1, False), (0.0, True)):
        mon = MotorMonitor(TS, wheel_accel_limit_rad_s2=60.0, tolerance_rad_s=1.0,
                           time_s=0.05, command_delay_s=delay_s)
        preds: list[float] = []
        results = []
        cmd = 30.0
        for k in range(100):
            measured = preds[k - late] if k >= late else 0.0
            results.append(mon.check([measured] * 4, fresh=True))
            cmd = max(0.0, cmd - 60.0 * TS) if k > 50 else cmd
            mon.advance([cmd] * 4, enabled=True)
            preds.append(mon.predicted_rad_s[0])
        assert any(r != MOTOR_OK for r in results) == trips


def reference_band_check(history: list[list[float]], measured: list[float], tol: float,
                         out: list[int], trip: int) -> tuple[int, float, int]:
    """MotorMonitor.check by its definition: min/max over every prediction and command kept.

    Returns the verdict, the largest deviation of this tick (0 if none) and the tripped wheel
    (-1 if none); ``out`` holds the persistence counts.
    """
    result, worst, wheel = MOTOR_OK, 0.0, -1
    for i in range(4):
        m, lo, hi = measured[i], min(history[i]), max(history[i])
        if m > hi + tol:
            dev, slower = m - hi, hi < 0.0 and m < tol
        elif m < lo - tol:
            dev, slower = lo - m, lo > 0.0 and m > -tol
        else:
            out[i] = 0
            continue
        worst = max(worst, dev)
        out[i] += 1
        if out[i] >= trip:
            wheel = i
            if not slower:
                result = MOTOR_RUNAWAY
            elif result == MOTOR_OK:
                result = MOTOR_STUCK
    return result, worst, wheel


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(-6, 6), st.booleans(), st.integers(-9, 9)), min_size=1,
                max_size=200),
       st.sampled_from([0.0, 0.02, 0.1]))
def test_the_band_is_the_min_and_max_of_the_history(steps: list[tuple[int, bool, int]],
                                                     delay_s: float) -> None:
    """check judges against min/max of every prediction and command of the delay, exactly.

    Commands on a coarse grid (whole rad/s against a 0.6 rad/s step per tick) repeat values
    and trend for several ticks; turning the motors off and on makes prediction and command
    cross; measured speeds from far below to far above the band (tolerance 1 rad/s) take
    the in-band shortcut, the exact band on either side, trips and their resets.
    """
    depth = max(1, math.ceil(delay_s / TS - 1e-9) + 1)
    mon = MotorMonitor(TS, wheel_accel_limit_rad_s2=60.0, tolerance_rad_s=1.0, time_s=0.03,
                       command_delay_s=delay_s)
    history = [[0.0] * (2 * depth) for _ in range(4)]      # the motors at rest before
    out = [0, 0, 0, 0]
    worst = 0.0
    for n, (cmd, enabled, offset) in enumerate(steps):
        measured = [mon.predicted_rad_s[i] + 0.7 * offset * (-1) ** i for i in range(4)]
        verdict, dev, wheel = reference_band_check(history, measured, 1.0, out, 3)
        before = mon.tripped_wheel
        assert mon.check(measured, fresh=True) == verdict, n
        worst = max(worst, dev)
        assert mon.worst_rad_s == worst
        assert mon.tripped_wheel == (wheel if wheel >= 0 else before)
        cmds = [float(cmd), -float(cmd), 0.5 * cmd, float(n % 3)]
        mon.advance(cmds, enabled=enabled)
        for i in range(4):
            history[i] = [*history[i][2:], mon.predicted_rad_s[i], cmds[i] if enabled else 0.0]


# --------------------------------------------------------------------------- path tolerance

def test_the_path_tolerance_trips_after_its_time_and_not_one_tick_less() -> None:
    mon = PathToleranceMonitor(TS, tolerance_m=0.3, tolerance_rad=math.radians(15),
                               time_s=0.5)
    for _ in range(49):
        assert not mon.update(0.25, 0.2, 0.0)            # |(0.25, 0.2)| = 0.32 m
    assert mon.update(0.25, 0.2, 0.0)
    mon.idle()
    assert not mon.tripped
    for _ in range(49):
        assert not mon.update(0.0, 0.0, math.radians(16))
    assert not mon.update(0.0, 0.0, math.radians(14))     # back inside: starts afresh
    assert not mon.update(0.0, 0.0, math.radians(16))
    assert mon.worst_m == pytest.approx(math.hypot(0.25, 0.2))
    assert mon.worst_rad == pytest.approx(math.radians(16))


def rows_edited(tables: Tables, column: str, rows: slice, delta: float) -> Tables:
    data = np.array(tables.data, dtype=np.float32)
    data[rows, tables.col(column)] += delta
    return Tables(tables.header, data)


@pytest.mark.parametrize(("column", "delta", "rows"), [
    ("x_m", 5.0, slice(300, None)),                  # the review's 5 m jump
    ("k3_1_s", -0.5, slice(None)),                   # a negative K3 (heading diverges)
    ("phi_rad", math.radians(30), slice(300, None)),
])
def test_rows_that_drive_the_robot_off_its_path_are_a_path_tolerance_fault(
        column: str, delta: float, rows: slice) -> None:
    """Tables the load check would refuse, run anyway: the robot does not follow them."""
    cfg, tables = setup()
    bad = rows_edited(tables, column, rows, delta)
    rig = Rig(cfg, load_plant("default"), bad)
    try:
        rig.fw.request_autostart()
        for k in range(3000):
            rig.step(k)
            if rig.fw.sm.state == State.FAULT:
                break
        assert rig.fw.sm.fault == Fault.PATH_TOLERANCE
        assert rig.fw.cmd_rad_s == [0.0, 0.0, 0.0, 0.0]
        assert not rig.fw.enable_sent
    finally:
        rig.shutdown()


def test_the_path_tolerance_is_above_the_start_tolerance() -> None:
    cycles = source_cycles(DB)
    assert cross_check(Config(), cycles) == []
    cfg = load_config(None, ["monitor.path_tolerance_m=0.2", "monitor.path_tolerance_deg=5"])
    assert [p.key for p in cross_check(cfg, cycles)] == [
        "monitor.path_tolerance_m", "monitor.path_tolerance_deg"]
