"""The emulator on a virtual bus, driven by a scripted firmware: commands, timing, truth."""

from __future__ import annotations

import dataclasses
import math
import statistics
from collections import defaultdict
from typing import Any

import can
import numpy as np
import pytest

from hil.controllers import MotorStatus
from hil.emulator import Emulator
from hil.plant_config import IDEAL, PlantConfig
from omr_fw.config import Config, RobotConfig, WheelConfig, WheelsConfig
from omr_fw.errors import ConfigError
from tests.support.scripted_firmware import MS, ScriptedFirmware, rig

CFG = Config()
R = CFG.robot.wheel_radius_m
K = (CFG.robot.wheelbase_m + CFG.robot.track_width_m) / 2
QUIET = dataclasses.replace(PlantConfig(), speed_noise_rad_s=0.0, pose_noise_m=0.0,
                            pose_noise_deg=0.0, pose_delay_s=0.0)


def wheels_for(vx: float, vy: float, om: float) -> tuple[float, float, float, float]:
    """Paper eq. 1, written out here (wheel 1 rear-left .. 4 front-left) [rad/s]."""
    return ((vx + vy - K * om) / R, (vx - vy + K * om) / R, (vx + vy + K * om) / R,
            (vx - vy - K * om) / R)


def start(emu: Emulator, fw: ScriptedFirmware) -> None:
    """Publish the frames of t = 0 and enable the motors."""
    emu.run_until(0)
    fw.drain()
    fw.enable()
    emu.receive()


def tick(emu: Emulator, fw: ScriptedFirmware, t_ns: int,
         wheels: tuple[float, float, float, float] | None = None) -> list[can.Message]:
    """One SIL tick: plant to t, firmware reads, (sends a set), emulator receives."""
    emu.run_until(t_ns)
    frames = fw.drain()
    if wheels is not None:
        fw.send_set(wheels)
    emu.receive()
    return frames


def by_name(fw: ScriptedFirmware, frames: list[can.Message]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for m in frames:
        d = fw.decode(m)
        d["t"] = m.timestamp
        out[fw.name_of(m)].append(d)
    return out


def test_setpoints_of_tick_k_act_over_tk_to_the_next_tick() -> None:
    with rig() as (emu, fw):
        start(emu, fw)
        w = wheels_for(0.5, 0.0, 0.0)
        at_0 = tick(emu, fw, 0, w)  # frames of t = 0 were drained by start()
        assert at_0 == []
        assert emu.truth.x_m == 0.0
        frames = by_name(fw, tick(emu, fw, 10 * MS))
        assert emu.truth.x_m == pytest.approx(0.5 * 0.010, abs=1e-8)  # setpoints: 1e-5 rad/s
        assert frames["PoseA"][0]["Pose_X"] == pytest.approx(0.005)
        assert frames["WheelFb1"][0]["W1_Speed"] == pytest.approx(w[0], abs=1e-5)


def test_a_constant_set_over_many_ticks_is_the_exact_arc() -> None:
    vx, vy, om = 0.4, -0.1, 0.25
    with rig() as (emu, fw):
        start(emu, fw)
        for k in range(201):
            tick(emu, fw, k * 10 * MS, wheels_for(vx, vy, om))
        t = emu.truth
    # The set is quantised to 1e-5 rad/s on the bus: compare with what the wheels got.
    body = np.linalg.lstsq(np.array([[1, 1, -K], [1, -1, K], [1, 1, K], [1, -1, -K]]),
                           R * np.array(t.wheel_rad_s), rcond=None)[0]
    bvx, bvy, bom = (float(v) for v in body)
    a = bom * 2.0
    fwd = (bvx * math.sin(a) - bvy * (1 - math.cos(a))) / bom
    left = (bvx * (1 - math.cos(a)) + bvy * math.sin(a)) / bom
    assert (t.x_m, t.y_m, t.phi_rad) == pytest.approx((fwd, left, a), abs=1e-12)
    assert (t.vx_m_s, t.vy_m_s, t.omega_rad_s) == pytest.approx((vx, vy, om), abs=1e-6)


def test_half_a_set_is_never_applied() -> None:
    with rig() as (emu, fw):
        start(emu, fw)
        fw.send_set((1.0, 2.0, 3.0, 4.0), counter=0, halves="A")
        tick(emu, fw, 10 * MS)
        assert emu.setpoints_rad_s == pytest.approx((0.0, 0.0, 0.0, 0.0))
        fw.send_set((5.0, 5.0, 5.0, 5.0), counter=1, halves="B")  # another counter: no pair
        tick(emu, fw, 20 * MS)
        assert emu.setpoints_rad_s == pytest.approx((0.0, 0.0, 0.0, 0.0))
        assert emu.stats.halves_dropped == 1
        fw.send_set((6.0, 7.0, 5.0, 5.0), counter=1, halves="A")  # B then A: a set
        tick(emu, fw, 30 * MS)
        assert emu.setpoints_rad_s == pytest.approx((6.0, 7.0, 5.0, 5.0))
        fw.send_set((9.0, 9.0, 9.0, 9.0), counter=2, halves="A")  # its B is lost
        tick(emu, fw, 40 * MS)
        assert emu.setpoints_rad_s == pytest.approx((6.0, 7.0, 5.0, 5.0))  # previous set kept
        assert emu.truth.wheel_rad_s == pytest.approx((6.0, 7.0, 5.0, 5.0))
        fw.send_set((1.5, 2.5, 3.5, 4.5), counter=3)
        tick(emu, fw, 50 * MS)
        assert emu.setpoints_rad_s == pytest.approx((1.5, 2.5, 3.5, 4.5))
        s = emu.stats
        assert (s.sets_applied, s.halves_dropped) == (2, 2)
        assert sum(s.rejected.values()) == 0


@pytest.mark.parametrize(("fault", "reason"), [
    ("crc", "crc"), ("repeat", "repeated"), ("window", "wrong_sequence"), ("short", "length")])
def test_bad_frames_are_counted_and_never_applied(fault: str, reason: str) -> None:
    with rig() as (emu, fw):
        start(emu, fw)
        fw.send_set((1.0, 1.0, 1.0, 1.0), counter=0)
        tick(emu, fw, 10 * MS)
        assert emu.setpoints_rad_s == pytest.approx((1.0, 1.0, 1.0, 1.0))
        bad = {"crc": 1, "repeat": 0, "window": 4, "short": 1}[fault]
        if fault == "short":
            for name in ("MotorCmdA", "MotorCmdB"):
                m = fw.frame(name, counter=bad)
                fw.bus.send(can.Message(arbitration_id=m.arbitration_id, data=m.data[:7],
                                        is_extended_id=False))
        else:
            fw.send_set((5.0, 5.0, 5.0, 5.0), counter=bad, corrupt="AB" if fault == "crc" else "")
        tick(emu, fw, 20 * MS)
        assert emu.setpoints_rad_s == pytest.approx((1.0, 1.0, 1.0, 1.0))
        assert emu.truth.wheel_rad_s == pytest.approx((1.0, 1.0, 1.0, 1.0))
        s = emu.stats
        assert s.rejected[reason] == 2
        assert sum(s.rejected.values()) == 2
        assert (s.sets_applied, s.cmd_frames_received, s.cmd_frames_accepted) == (1, 5, 3)
        # The stream goes on: the next counter is accepted.
        fw.send_set((2.0, 2.0, 2.0, 2.0), counter=(bad + 1) % 16)
        tick(emu, fw, 30 * MS)
        assert emu.setpoints_rad_s == pytest.approx((2.0, 2.0, 2.0, 2.0))


def test_enable_and_disable() -> None:
    plant = dataclasses.replace(IDEAL, wheel_accel_limit_rad_s2=60.0, motor_timeout_s=10.0)
    with rig(plant) as (emu, fw):
        emu.run_until(0)
        fb = by_name(fw, fw.drain())["WheelFb1"][0]
        assert fb["W1_Status"] == 0  # Disabled (the DBC's value)
        fw.send_set((10.0, 10.0, 10.0, 10.0))
        emu.receive()
        emu.run_until(100 * MS)
        assert emu.truth.wheel_rad_s == pytest.approx((0.0, 0.0, 0.0, 0.0))
        assert emu.stats.sets_ignored_disabled == 1
        assert not emu.enabled
        fw.enable()
        fw.send_set((12.0, 12.0, 12.0, 12.0))
        emu.receive()
        emu.run_until(400 * MS)
        assert emu.enabled
        assert emu.motor_status == (MotorStatus.ENABLED,) * 4
        assert emu.truth.wheel_rad_s == pytest.approx((12.0,) * 4)  # 12/60 = 0.2 s of ramp
        assert by_name(fw, fw.drain())["WheelFb3"][-1]["W3_Status"] == 1  # Enabled
        fw.enable(on=False)
        emu.receive()
        emu.run_until(500 * MS)
        assert emu.truth.wheel_rad_s == pytest.approx((6.0,) * 4)  # ramps down at 60 rad/s²
        frames = by_name(fw, fw.drain())
        assert {d["W3_Status"] for d in frames["WheelFb3"]} == {0}
        emu.run_until(700 * MS)
        assert emu.truth.wheel_rad_s == (0.0,) * 4
        assert emu.motor_status == (MotorStatus.DISABLED,) * 4
        assert (emu.stats.enables, emu.stats.disables) == (1, 1)


def test_command_timeout_ramps_to_zero_latches_and_re_arms() -> None:
    with rig(QUIET) as (emu, fw):
        assert emu.motor_timeout_s == pytest.approx(0.1)  # max(10 periods, 100 ms)
        start(emu, fw)
        w = 20.0
        for k in range(50):
            tick(emu, fw, k * 10 * MS, (w, w, w, w))
        last_set_ns = 49 * 10 * MS
        emu.run_until(last_set_ns + 50 * MS)
        fw.enable()  # enable frames keep coming: they do not feed the watchdog
        emu.receive()
        emu.run_until(last_set_ns + 100 * MS)  # exactly the timeout: not longer than it
        assert emu.enabled
        emu.run_until(last_set_ns + 100 * MS + 1)
        assert not emu.enabled
        assert emu.motor_status == (MotorStatus.CMD_TIMEOUT,) * 4
        assert emu.stats.timeouts == 1
        speed_at_trip = emu.truth.wheel_rad_s[0]
        assert speed_at_trip == pytest.approx(w, abs=0.01)  # lag: 3·exp(-0.31/0.05) short
        ramp_ns = round(speed_at_trip / 60.0 * 1e9)
        emu.run_until(last_set_ns + 100 * MS + ramp_ns - 10 * MS)
        assert 0.0 < emu.truth.wheel_rad_s[0] < 1.0
        emu.run_until(last_set_ns + 100 * MS + ramp_ns + 1_000)
        assert emu.truth.wheel_rad_s == (0.0,) * 4
        frames = by_name(fw, fw.drain())
        assert frames["WheelFb2"][-1]["W2_Status"] == 2  # CmdTimeout
        # Enable without ClearFault is ignored; so are sets.
        fw.enable()
        fw.send_set((w, w, w, w))
        emu.receive()
        emu.run_until(emu.t_ns + 50 * MS)
        assert emu.motor_status == (MotorStatus.CMD_TIMEOUT,) * 4
        assert emu.truth.wheel_rad_s == (0.0,) * 4
        # ClearFault with Enable re-arms; the watchdog runs again from the enable.
        fw.enable(clear_fault=True)
        fw.send_set((w, w, w, w))
        emu.receive()
        t_enable = emu.t_ns
        assert emu.motor_status == (MotorStatus.ENABLED,) * 4
        emu.run_until(t_enable + 100 * MS)
        assert emu.enabled
        emu.run_until(t_enable + 101 * MS)
        assert emu.stats.timeouts == 2
        assert emu.stats.faults_cleared == 1


def test_enabled_without_any_set_times_out_after_the_timeout() -> None:
    with rig(IDEAL, rate_hz=10.0) as (emu, fw):
        assert emu.motor_timeout_s == pytest.approx(1.0)  # 10 loop periods at 10 Hz
        start(emu, fw)
        emu.run_until(1_000 * MS)
        assert emu.enabled
        emu.run_until(1_000 * MS + 1)
        assert emu.motor_status[0] is MotorStatus.CMD_TIMEOUT


def test_step_response_reaches_63_percent_after_the_lag() -> None:
    plant = dataclasses.replace(QUIET, wheel_accel_limit_rad_s2=0.0)
    with rig(plant) as (emu, fw):
        start(emu, fw)
        tick(emu, fw, 0, (10.0, 10.0, 10.0, 10.0))
        emu.run_until(50 * MS)  # motor_lag_s of the default plant
        assert emu.truth.wheel_rad_s[0] == pytest.approx(10.0 * (1 - math.exp(-1)), rel=1e-9)
        fb = by_name(fw, fw.drain())["WheelFb1"]
        assert fb[-1]["t"] == pytest.approx(0.05)
        assert fb[-1]["W1_Speed"] == pytest.approx(6.3212, abs=1e-4)


def test_acceleration_and_speed_limits() -> None:
    plant = dataclasses.replace(IDEAL, wheel_accel_limit_rad_s2=60.0,
                                wheel_speed_limit_rad_s=30.0, motor_timeout_s=10.0)
    with rig(plant) as (emu, fw):
        start(emu, fw)
        tick(emu, fw, 0, (40.0, -40.0, 10.0, 0.0))
        emu.run_until(250 * MS)
        assert emu.truth.wheel_rad_s == pytest.approx((15.0, -15.0, 10.0, 0.0))
        emu.run_until(600 * MS)
        assert emu.truth.wheel_rad_s == pytest.approx((30.0, -30.0, 10.0, 0.0))
        assert emu.setpoints_rad_s == pytest.approx((30.0, -30.0, 10.0, 0.0))


@pytest.mark.parametrize("rate_hz", [10.0, 1000.0])
def test_feedback_and_pose_every_10_ms_whatever_the_loop_rate(rate_hz: float) -> None:
    v = 0.5
    w = wheels_for(v, 0.0, 0.0)
    period_ns = round(1e9 / rate_hz)
    frames: list[can.Message] = []
    with rig(IDEAL, rate_hz=rate_hz) as (emu, fw):
        emu.run_until(0)
        frames += fw.drain()
        fw.enable()
        fw.send_set(w)
        emu.receive()
        for k in range(1, round(0.5 * rate_hz) + 1):
            frames += tick(emu, fw, k * period_ns, w)
        stats = emu.stats
    got = by_name(fw, frames)
    expected_t = [j * 0.01 for j in range(51)]
    for name in ("WheelFb1", "WheelFb2", "WheelFb3", "WheelFb4", "PoseA", "PoseB"):
        assert [d["t"] for d in got[name]] == pytest.approx(expected_t, abs=1e-12), name
        assert [d[f"{name}_Counter"] for d in got[name]] == [j % 16 for j in range(51)]
    # Each frame is sampled at its own due time, not at the tick.
    assert [d["Pose_X"] for d in got["PoseA"]] == pytest.approx(
        [v * t for t in expected_t], abs=0.6e-4)
    assert stats.frames_sent == len(frames) == 6 * 51
    assert stats.frames_sent_by_message["PoseB"] == 51


@pytest.mark.parametrize("delay_s", [0.0, 0.0137, 0.03])
def test_pose_delay_and_age(delay_s: float) -> None:
    v = 0.5
    plant = dataclasses.replace(IDEAL, pose_delay_s=delay_s)
    frames: list[can.Message] = []
    with rig(plant) as (emu, fw):
        start(emu, fw)
        for k in range(21):
            frames += tick(emu, fw, k * 10 * MS, wheels_for(v, 0.0, 0.0))
    got = by_name(fw, frames)
    for a, b in zip(got["PoseA"], got["PoseB"], strict=True):
        assert a["PoseA_Counter"] == b["PoseB_Counter"]
        assert b["Pose_Age"] == pytest.approx(delay_s, abs=0.6e-4)
        # Moving since t = 0: the frame sent at t shows the truth of t - delay.
        assert a["Pose_X"] == pytest.approx(v * max(0.0, a["t"] - delay_s), abs=0.6e-4)
        assert a["Pose_Valid"] == 1


def test_noise_has_the_configured_sigma() -> None:
    frames: list[can.Message] = []
    with rig(PlantConfig(), seed=3) as (emu, fw):
        for k in range(600):
            emu.run_until(k * 10 * MS)
            frames += fw.drain()
    got = by_name(fw, frames)
    xs = [d["Pose_X"] for d in got["PoseA"]]
    phis = [d["Pose_Phi"] for d in got["PoseB"]]
    speeds = [d["W2_Speed"] for d in got["WheelFb2"]]
    assert statistics.stdev(xs) == pytest.approx(0.001, rel=0.15)
    assert statistics.stdev(phis) == pytest.approx(math.radians(0.05), rel=0.15)
    assert statistics.stdev(speeds) == pytest.approx(0.02, rel=0.15)
    assert abs(statistics.mean(xs)) < 0.0003


def test_heading_is_wrapped_on_the_bus_and_continuous_in_the_truth() -> None:
    om = 2.0
    frames: list[can.Message] = []
    with rig(IDEAL, initial_pose=(0.0, 0.0, 3.0)) as (emu, fw):
        start(emu, fw)
        for k in range(101):
            frames += tick(emu, fw, k * 10 * MS, wheels_for(0.0, 0.0, om))
        phi_truth = emu.truth.phi_rad
    assert phi_truth == pytest.approx(3.0 + om * 1.0, abs=1e-4)
    phis = [d["Pose_Phi"] for d in by_name(fw, frames)["PoseB"]]
    assert all(-math.pi - 1e-5 <= p < math.pi for p in phis)
    assert phis[-1] == pytest.approx(phi_truth - 2 * math.pi, abs=1e-4)


def _record(seed: int) -> list[tuple[int, bytes, float]]:
    out: list[tuple[int, bytes, float]] = []
    with rig(PlantConfig(), seed=seed) as (emu, fw):
        start(emu, fw)
        for k in range(60):
            out.extend((m.arbitration_id, bytes(m.data), m.timestamp)
                       for m in tick(emu, fw, k * 10 * MS, (3.0 + k % 7, 2.0, -1.0, 4.0)))
    return out


def test_same_seed_same_frames_other_seed_other_noise() -> None:
    first, second, other = _record(7), _record(7), _record(8)
    assert first == second
    assert len(first) == len(other) == 6 * 59  # the frames of t = 0 went to start()
    assert first != other


def test_frames_received_stay_as_sent_although_the_emulator_reuses_its_messages() -> None:
    """One Message per frame ID is refilled every cycle: what a receiver got must not move."""
    with rig(QUIET) as (emu, fw):
        start(emu, fw)
        kept: list[tuple[can.Message, bytes, float]] = []
        for k in range(1, 6):
            kept.extend((m, bytes(m.data), m.timestamp)
                        for m in tick(emu, fw, k * 10 * MS, (3.0 + k, 2.0, -1.0, 4.0)))
        assert len(kept) == 6 * 5
        assert len({id(m) for m, _, _ in kept}) == len(kept)
        for m, data, stamp in kept:       # later frames changed nothing received earlier
            assert (bytes(m.data), m.timestamp, m.dlc) == (data, stamp, 8)
        counters = [fw.decode(m)["WheelFb1_Counter"] for m, _, _ in kept
                    if fw.name_of(m) == "WheelFb1"]
        assert counters == [1, 2, 3, 4, 5]
        assert emu.stats.frames_sent == 6 * 6


def test_mirrored_motors_and_gears_take_wheel_speeds_and_count_the_shaft() -> None:
    """The bus carries wheel speeds both ways; gear and direction show only in the encoder."""
    wheels = WheelsConfig(w2=WheelConfig(corner="rear-right", direction=-1),
                          w3=WheelConfig(corner="front-right", gear_ratio=2.0))
    cfg = dataclasses.replace(CFG, wheels=wheels)
    w = wheels_for(0.3, 0.0, 0.0)
    frames: list[can.Message] = []
    with rig(IDEAL, cfg=cfg) as (emu, fw):
        start(emu, fw)
        for k in range(11):
            frames += tick(emu, fw, k * 10 * MS, w)
        t = emu.truth
    assert t.wheel_rad_s == pytest.approx(w, abs=1e-5)
    assert (t.vx_m_s, t.vy_m_s, t.omega_rad_s) == pytest.approx((0.3, 0.0, 0.0), abs=1e-6)
    assert t.y_m == pytest.approx(0.0, abs=1e-9)
    got = by_name(fw, frames)
    assert got["WheelFb2"][-1]["W2_Speed"] == pytest.approx(w[1], abs=1e-5)
    assert got["WheelFb3"][-1]["W3_Speed"] == pytest.approx(w[2], abs=1e-5)
    assert got["WheelFb2"][-1]["W2_Position"] < 0 < got["WheelFb1"][-1]["W1_Position"]
    assert got["WheelFb3"][-1]["W3_Position"] == pytest.approx(
        2 * got["WheelFb1"][-1]["W1_Position"], abs=2)


@pytest.mark.parametrize(("exact", "knob"), [(True, 0), (False, None), (False, 1 << 22)])
def test_encoder_counts_the_shaft_and_wraps_modulo_2_24(exact: bool, knob: int | None) -> None:
    """The robot's counts/rev, whatever the plant (auto, or the same number given)."""
    cpr = 1 << 22
    cfg = dataclasses.replace(CFG, robot=RobotConfig(encoder_counts_per_rev=cpr))
    plant = dataclasses.replace(IDEAL, encoder_counts_per_rev=knob)
    speed = 20.0
    frames: list[can.Message] = []
    with rig(plant, cfg=cfg) as (emu, fw):
        start(emu, fw)
        for k in range(101):
            frames += tick(emu, fw, k * 10 * MS, (speed, 0.0, 0.0, 0.0))
    fb = by_name(fw, frames)["WheelFb1"]
    for d in fb:
        turned = speed * d["t"] * cpr / (2 * math.pi)
        counts = round(turned) if exact else math.floor(turned)
        assert d["W1_Position"] == (counts + (1 << 23)) % (1 << 24) - (1 << 23)
    assert fb[-1]["W1_Position"] < 0  # 13.35 M counts after 1 s: wrapped


def test_command_latency_delays_the_effect() -> None:
    plant = dataclasses.replace(IDEAL, cmd_latency_s=0.02)
    with rig(plant) as (emu, fw):
        start(emu, fw)
        emu.run_until(10 * MS)
        tick(emu, fw, 20 * MS, (5.0, 5.0, 5.0, 5.0))
        emu.run_until(40 * MS - 1)
        assert emu.truth.wheel_rad_s == (0.0,) * 4
        assert emu.enabled  # the enable also arrived 20 ms late
        emu.run_until(40 * MS)
        assert emu.truth.wheel_rad_s == pytest.approx((5.0,) * 4)


def test_start_offsets_are_in_the_robot_frame_of_the_nominal_start() -> None:
    plant = dataclasses.replace(IDEAL, start_offset_x_m=0.1, start_offset_y_m=0.05,
                                start_offset_deg=10.0)
    with rig(plant, initial_pose=(1.0, 2.0, math.pi / 2)) as (emu, fw):
        emu.run_until(0)
        t = emu.truth
        a = by_name(fw, fw.drain())["PoseA"][0]
    assert (t.x_m, t.y_m, t.phi_rad) == pytest.approx((0.95, 2.1, math.radians(100.0)))
    assert (a["Pose_X"], a["Pose_Y"]) == pytest.approx((0.95, 2.1), abs=1e-4)


def test_other_frames_are_ignored_and_counted() -> None:
    with rig() as (emu, fw):
        start(emu, fw)
        fw.send("FwStatus", Fw_State=2)
        fw.bus.send(can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=True))
        emu.receive()
        assert emu.stats.other_frames == 2
        assert emu.stats.cmd_frames_received == 1  # the enable


def test_timeout_shorter_than_two_periods_is_refused() -> None:
    plant = dataclasses.replace(IDEAL, motor_timeout_s=0.015)
    with pytest.raises(ConfigError, match="two loop periods") as exc, rig(plant):
        pass
    assert exc.value.where == "plant.motor_timeout_s"


def test_time_only_runs_forward() -> None:
    with rig() as (emu, _):
        emu.run_until(5 * MS)
        with pytest.raises(ValueError, match="time runs forward"):
            emu.run_until(4 * MS)
        with pytest.raises(TypeError):
            emu.run_until(6e6)  # type: ignore[arg-type]
