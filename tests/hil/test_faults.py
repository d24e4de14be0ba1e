"""The fault injection matrix on the SIL: every fault's reaction, on the simulated clock.

100 Hz, the default plant, faults 5 s into the mission (the robot at ~0.4 m/s). Each run ends
two seconds after its fault (``stop_after_s``), so a fault that needs no stop costs no more than
one that does. Timing is asserted in ticks of the simulated clock, never in wall time.
"""

from __future__ import annotations

import json
import math
import uuid
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import can
import pytest

from hil.codec import FrameCodec
from hil.faults import (
    REGISTRY,
    FaultBus,
    describe_faults,
    parse_injection,
    replay_outcome,
)
from hil.plant_config import load_plant
from hil.sil import run_sil
from omr_fw.bake import bake
from omr_fw.config import Config, load_config, resolve_timeouts
from omr_fw.errors import UsageError
from omr_fw.protocol.dbc import load_dbc, source_cycles
from omr_fw.runtime.firmware import Firmware
from omr_fw.runtime.states import Fault, State
from omr_fw.tables import Tables

AT_S = 5.0
RATE_HZ = 100.0
DB = load_dbc()
FW_STATUS_ID = DB.get_message_by_name("FwStatus").frame_id
ENABLE_ID = DB.get_message_by_name("MotorEnable").frame_id
CMD_A = FrameCodec(DB.get_message_by_name("MotorCmdA"), ("W1_SpeedCmd", "W2_SpeedCmd"))
CMD_B = FrameCodec(DB.get_message_by_name("MotorCmdB"), ("W3_SpeedCmd", "W4_SpeedCmd"))
STATUS = FrameCodec(DB.get_message_by_name("FwStatus"), ("Fw_State", "Fw_FaultCode"))


@cache
def setup(*overrides: str) -> tuple[Config, Tables]:
    cfg = load_config(None, [f"controller.rate_hz={RATE_HZ}", *overrides])
    return cfg, bake(cfg)


@dataclass
class Watch:
    """Per tick: the firmware's state, fault, setpoints, enable, and the frames it sent."""

    sent: list[tuple[int, bytes]] = field(default_factory=list)
    ticks: list[dict[str, Any]] = field(default_factory=list)
    applied: list[tuple[int, tuple[float, ...]]] = field(default_factory=list)

    # python-can listener interface: the firmware logs what it sends (is_rx False) and what it
    # receives.
    def on_message_received(self, msg: can.Message) -> None:
        if not msg.is_rx:
            self.sent.append((msg.arbitration_id, bytes(msg.data)))

    def observe(self, k: int, fw: Firmware, emu: Any) -> None:
        if k == 0:
            emu.on_set_applied = lambda _t, c, w: self.applied.append((c, w))
        tr = emu.truth
        self.ticks.append({
            "k": k, "state": fw.sm.state, "fault": fw.sm.fault, "cmd": tuple(fw.cmd_rad_s),
            "enable": fw.enable_sent, "pose_tick": fw.est.last_sample_tick,
            "fb_tick": min(fw.motors.rx_tick), "sent": len(self.sent), "row": fw.row,
            "speed": math.hypot(tr.vx_m_s, tr.vy_m_s) + abs(tr.omega_rad_s) * 0.293})

    def first(self, pred: Any) -> dict[str, Any]:
        return next(t for t in self.ticks if pred(t))

    def frames_of_tick(self, k: int) -> list[tuple[int, bytes]]:
        end = self.ticks[k]["sent"]
        start = self.ticks[k - 1]["sent"] if k > 0 else 0
        return self.sent[start:end]


def run(text: str, *overrides: str, plant: str = "default", tail_s: float = 2.0
        ) -> tuple[dict[str, Any], Watch]:
    cfg, tables = setup(*overrides)
    inj = parse_injection(text)
    w = Watch()
    r = run_sil(cfg, load_plant(plant), tables, inject=[inj], observer=w.observe, logger=w,
                stop_after_s=inj.until_s + tail_s).report
    assert r["frames"]["balanced"], r["frames"]
    return r, w


def more(text: str, items: str) -> str:
    """``text`` with more ``KEY=VALUE`` items."""
    return f"{text}{',' if ':' in text else ':'}{items}"


def entry(r: dict[str, Any]) -> dict[str, Any]:
    (f,) = r["faults"]
    assert isinstance(f, dict)
    return f


# --------------------------------------------------------------------------- the matrix

@pytest.mark.parametrize("name", list(REGISTRY))
def test_every_fault_with_its_defaults_reacts_as_documented(name: str) -> None:
    r, _ = run(f"{name}:at={AT_S}")
    f = entry(r)
    assert f["as_expected"] is True, f
    assert f["injected_at_s"] == pytest.approx(AT_S)
    for key in ("name", "injected_at_s", "detected_at_s", "reaction", "stop_latency_s"):
        assert key in f
    if f["expected_stop"]:
        assert f["stop_latency_s"] is not None
        assert f["fault"] is not None
        assert r["final_state"] == "fault"
    else:
        assert f["fault"] is None or name == "motor-runaway"


def test_a_fault_that_needs_no_stop_has_no_stop_latency() -> None:
    f = entry(run(f"cmd-reorder:at={AT_S}")[0])
    assert f["expected_stop"] is False
    assert f["stop_latency_s"] is None
    assert f["fault"] is None


# --------------------------------------------------------------------------- freshness

@pytest.mark.parametrize(("text", "fault", "last_key", "timeout_key"), [
    ("pose-loss", Fault.POSE_TIMEOUT, "pose_tick", "pose_ticks"),
    ("feedback-loss", Fault.FEEDBACK_TIMEOUT, "fb_tick", "feedback_ticks"),
    ("wheel-feedback-loss:wheel=3", Fault.FEEDBACK_TIMEOUT, "fb_tick", "feedback_ticks"),
])
def test_stale_input_zero_and_disable_within_one_tick_of_the_timeout(
        text: str, fault: Fault, last_key: str, timeout_key: str) -> None:
    cfg, _ = setup()
    r, w = run(more(text, f"at={AT_S},for=1"))
    hit = w.first(lambda t: t["state"] == State.FAULT)
    assert hit["fault"] == fault
    timeout_ticks = getattr(resolve_timeouts(cfg, source_cycles(DB)), timeout_key)
    # The input is older than its timeout from tick last + timeout + 1: that very tick.
    assert hit["k"] - hit[last_key] == timeout_ticks + 1
    assert hit["cmd"] == (0.0, 0.0, 0.0, 0.0)
    assert hit["enable"] is False
    frames = w.frames_of_tick(hit["k"])
    cmds = [d for fid, d in frames if fid in (CMD_A.frame_id, CMD_B.frame_id)]
    assert len(cmds) == 2
    assert all(CMD_A.decode(d) == (0.0, 0.0) for d in cmds)
    enable = [d for fid, d in frames if fid == ENABLE_ID]
    assert enable
    assert enable[-1][1] & 0x10 == 0                                  # Motor_Enable = 0
    status = [STATUS.decode(d) for fid, d in frames if fid == FW_STATUS_ID]
    assert status == [(float(State.FAULT), float(fault))]             # reported at once
    assert entry(r)["fault"] == fault.name.lower()


def test_a_loss_shorter_than_the_timeout_is_tolerated() -> None:
    f = entry(run(f"pose-loss:at={AT_S},for=0.01")[0])
    assert f["fault"] is None
    assert f["as_expected"] is True
    # closer to the timeout the resync after the gap (two frames) decides: not judged
    f = entry(run(f"pose-loss:at={AT_S},for=0.05")[0])
    assert f["fault"] is None
    assert f["as_expected"] is None


# --------------------------------------------------------------------------- the motors

def test_motors_without_valid_commands_stop_by_themselves_within_their_timeout() -> None:
    """The firmware's frames never arrive (as if it had crashed): the motors' own command
    timeout stops the robot, whatever the firmware does."""
    r, w = run(f"cmd-loss:at={AT_S},for=1.5")
    f = entry(r)
    assert r["motor_timeouts"] == 1
    # the last set arrived one tick before the loss; the motors trip 100 ms after it
    assert f["motor_timeout_at_s"] - AT_S == pytest.approx(0.1 - 0.01, abs=0.011)
    wheel_max_rad_s = max(abs(x) for x in w.ticks[round(AT_S * RATE_HZ)]["cmd"])
    assert f["stop_latency_s"] <= 0.1 + wheel_max_rad_s / 60.0 + 0.03
    assert f["fault"] == "motor_fault"          # the firmware sees CmdTimeout afterwards


def sets_sent(w: Watch) -> list[tuple[int, tuple[float, ...]]]:
    """The genuine sets the firmware sent, in order: (counter, four wheel speeds)."""
    out: list[tuple[int, tuple[float, ...]]] = []
    half: dict[int, bytes] = {}
    for fid, data in w.sent:
        if fid == CMD_A.frame_id:
            half = {0: data}
        elif fid == CMD_B.frame_id and 0 in half:
            a = half[0]
            out.append((CMD_A.counter_of(a), CMD_A.decode(a) + CMD_B.decode(data)))
            half = {}
    return out


def applied_in_order(w: Watch) -> bool:
    """Every applied set is a genuine one, each newer than the one before."""
    genuine = sets_sent(w)
    index: dict[tuple[int, tuple[float, ...]], list[int]] = {}
    for n, s in enumerate(genuine):
        index.setdefault(s, []).append(n)
    last = -1
    for s in w.applied:
        later = [n for n in index.get(s, []) if n > last]
        if not later:
            return False
        last = later[0]
    return True


@pytest.mark.parametrize("text", [
    "cmd-corrupt:p=0.5,bits=1", "cmd-corrupt:p=0.5,bits=3", "cmd-replay:seen=0,lag=0",
    "cmd-replay:seen=0,lag=1", "cmd-replay:seen=0,lag=2", "cmd-reorder",
    "cmd-replay:seen=0,lag=7"])
def test_corrupt_duplicated_or_out_of_window_command_frames_are_never_applied(
        text: str) -> None:
    r, w = run(more(text, f"at={AT_S},for=1"))
    assert w.applied
    assert applied_in_order(w)
    assert entry(r)["counts"]["motor_rejected"] > 50     # they did arrive, and were refused


def test_a_replay_aligned_with_the_counter_cycle_is_not_detectable_by_e2e() -> None:
    """SECURITY.md: a set replayed 15 frames late carries the counter the motors expect next,
    so it passes E2E and the genuine one is refused. Only the firmware seeing its own IDs from
    another node (seen=1) catches it."""
    assert replay_outcome(15, 3) == "taken_over"
    r, w = run(f"cmd-replay:seen=0,lag=15,at={AT_S},for=1")
    assert not applied_in_order(w)                       # old sets were applied
    assert entry(r)["fault"] is None                     # and nothing noticed
    r, _ = run(f"cmd-replay:seen=1,lag=15,at={AT_S},for=1")
    f = entry(r)
    assert f["fault"] == "bad_frames"
    assert f["as_expected"] is True


def test_a_replaying_node_is_seen_by_the_firmware_at_its_first_frame() -> None:
    r, w = run(f"cmd-replay:seen=1,lag=1,at={AT_S},for=1")
    hit = w.first(lambda t: t["state"] == State.FAULT)
    assert hit["fault"] == Fault.BAD_FRAMES
    assert hit["k"] - round(AT_S * RATE_HZ) <= 2          # replayed at k+1, heard at k+2
    assert r["monitors"]["own_id_frames"] > 0


def test_replay_outcomes_follow_the_counter_window() -> None:
    assert [replay_outcome(lag, 3) for lag in range(16)] == (
        ["rejected"] * 3 + ["jammed"] * 10 + ["taken_over"] * 3)


def test_runaway_is_detected_from_feedback_disabled_and_reported() -> None:
    r, w = run(f"motor-runaway:wheel=2,at={AT_S},for=1")
    hit = w.first(lambda t: t["state"] == State.FAULT)
    assert hit["fault"] == Fault.MOTOR_RUNAWAY
    assert hit["cmd"] == (0.0, 0.0, 0.0, 0.0)
    assert hit["enable"] is False
    status = [STATUS.decode(d) for fid, d in w.frames_of_tick(hit["k"]) if fid == FW_STATUS_ID]
    assert status == [(float(State.FAULT), float(Fault.MOTOR_RUNAWAY))]
    # tolerance reached within 5 rad/s / 60 rad/s² (+ a tick), then the 0.2 s persistence
    assert (hit["k"] - round(AT_S * RATE_HZ)) / RATE_HZ <= 5.0 / 60.0 + 0.2 + 0.02
    assert entry(r)["stop_latency_s"] <= entry(r)["expected_stop_within_s"]


def test_a_drive_that_ignores_disable_keeps_turning_it_needs_safe_torque_off() -> None:
    """The firmware detects, disables and reports; the wheel keeps going until the fault ends:
    nothing on the bus can stop a drive that ignores disable (README: hardware STO)."""
    r, w = run(f"motor-runaway:wheel=2,obey_disable=0,at={AT_S},for=1")
    f = entry(r)
    assert f["fault"] == "motor_runaway"
    detected = w.first(lambda t: t["state"] == State.FAULT)["k"]
    until = round((AT_S + 1.0) * RATE_HZ)
    assert all(not t["enable"] for t in w.ticks[detected:until])
    assert all(t["speed"] > 0.1 for t in w.ticks[detected + 60:until])
    assert f["stop_latency_s"] > 1.0                     # it stopped only once the fault ended


def test_a_stuck_wheel_is_a_motor_fault() -> None:
    f = entry(run(f"motor-stuck:wheel=4,at={AT_S},for=1")[0])
    assert f["fault"] == "motor_fault"
    assert f["detection_latency_s"] <= 0.2 + 0.03


def test_a_slipping_wheel_is_detected_and_reported() -> None:
    r, _ = run(f"wheel-slip:wheel=1,slip=0.8,at={AT_S},for=2")
    f = entry(r)
    assert f["fault"] == "wheel_slip"
    assert f["detected_by"] == "firmware"
    # the disagreement must fill the window, then persist for the slip time
    assert 0.5 <= f["detection_latency_s"] <= 0.5 + 0.25 + 0.1
    assert r["monitors"]["slip_worst_m_s"] > 0.05


def test_no_false_alarm_on_a_clean_mission() -> None:
    """The monitors' worst readings on the default plant stay well inside their tolerances."""
    cfg, tables = setup()
    r = run_sil(cfg, load_plant("default"), tables, stop_after_s=40.0).report
    assert r["final_fault"] == "none"
    assert r["monitors"]["slip_worst_m_s"] < 0.5 * cfg.monitor.slip_tolerance_m_s
    assert r["monitors"]["motor_worst_rad_s"] < 0.5 * cfg.monitor.runaway_tolerance_rad_s
    assert r["frames"]["balanced"]


# --------------------------------------------------------------------------- loop and bus

def test_a_short_overrun_is_counted_and_the_row_is_for_now() -> None:
    r, w = run(f"overrun:late=0.03,at={AT_S}")
    assert entry(r)["fault"] is None
    assert r["monitors"]["ticks_skipped"] == 3
    k0 = round(AT_S * RATE_HZ)
    late = w.ticks[k0 + 4]
    before = w.ticks[k0]
    assert late["row"] - before["row"] == 4             # the row of now, not the next one


def test_a_long_overrun_is_an_overrun_fault() -> None:
    r, w = run(f"overrun:late=0.06,at={AT_S}")
    hit = w.first(lambda t: t["state"] == State.FAULT)
    assert hit["fault"] == Fault.OVERRUN
    assert hit["k"] == round(AT_S * RATE_HZ) + 7
    assert r["motor_timeouts"] == 0                      # caught before the motors' timeout


def test_send_errors_fault_after_the_configured_ticks() -> None:
    for ticks in (3, 6):
        r, w = run(f"send-error:at={AT_S},for=1", f"monitor.send_error_ticks={ticks}")
        hit = w.first(lambda t: t["state"] == State.FAULT)
        assert hit["fault"] == Fault.SEND_ERROR
        assert hit["k"] - round(AT_S * RATE_HZ) == ticks
        f = entry(r)
        assert f["stop_latency_s"] <= f["expected_stop_within_s"]


def test_garbage_is_counted_and_ignored() -> None:
    r, _ = run(f"garbage:load=0.5,at={AT_S},for=1")
    f = entry(r)
    assert f["fault"] is None
    assert f["counts"]["firmware_rejected"] > 1000
    rejected = r["firmware_rejected"]
    for reason in ("unknown_id", "extended_id", "remote_frame", "error_frame", "bad_length",
                   "bad_crc"):
        assert rejected[reason] > 0, reason
    # every garbage frame reached the firmware and was counted as a rejection
    assert f["counts"]["firmware_rejected"] == r["frames"]["node_sent"]


def test_bus_silent_the_motors_stop_the_robot() -> None:
    r, _ = run(f"bus-silent:at={AT_S},for=1")
    f = entry(r)
    assert f["fault"] == "feedback_timeout"
    assert r["motor_timeouts"] == 1
    assert f["as_expected"] is True


def test_two_faults_in_one_run_each_get_an_entry() -> None:
    cfg, tables = setup()
    inject = [parse_injection("garbage:at=3,for=0.5"), parse_injection("pose-loss:at=5")]
    r = run_sil(cfg, load_plant("default"), tables, inject=inject, stop_after_s=7.0).report
    assert [f["name"] for f in r["faults"]] == ["garbage", "pose-loss"]
    assert r["faults"][0]["fault"] is None
    assert r["faults"][1]["fault"] == "pose_timeout"


def test_the_fault_bus_receives_through_python_cans_hook() -> None:
    """FaultBus implements ``_recv_internal``: ``BusABC.recv`` applies the bus's filters."""
    channel = f"fault-bus-{uuid.uuid4().hex}"
    fw_side = can.Bus(interface="virtual", channel=channel)
    other = can.Bus(interface="virtual", channel=channel)
    fb = FaultBus(fw_side)
    try:
        fb.set_filters([{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}])
        for fid in (0x010, 0x181):
            other.send(can.Message(arbitration_id=fid, is_extended_id=False, data=b"\x01"))
        # Both frames wait already: the timeout only lets recv go past the filtered one.
        msg = fb.recv(timeout=5.0)
        assert msg is not None
        assert msg.arbitration_id == 0x181
        assert fb.recv(timeout=0.0) is None
        assert fb.rx_dropped == 0
    finally:
        fb.shutdown()
        other.shutdown()


# --------------------------------------------------------------------------- the flag

def test_parse_fills_every_default() -> None:
    inj = parse_injection("wheel-slip")
    assert inj.at_s == 10.0
    assert inj.for_s == 2.0
    assert inj.params == {"wheel": 1, "slip": 0.8}
    inj = parse_injection("cmd-replay:at=3.5,for=0.25,lag=15,seen=0")
    assert (inj.at_s, inj.for_s, inj.params["lag"], inj.params["seen"]) == (3.5, 0.25, 15, 0)
    assert inj.canonical() == "cmd-replay:at=3.5,for=0.25,lag=15,seen=0"


@pytest.mark.parametrize(("text", "message"), [
    ("pose-los", "unknown fault 'pose-los'"),
    ("pose-loss:x=1", "pose-loss has no parameter 'x' (it takes at, for, p)"),
    ("pose-loss:p=2", "p must be <= 1, got 2"),
    ("pose-loss:p=nan", "p must be finite"),
    ("pose-loss:at", "expected KEY=VALUE, got 'at'"),
    ("pose-loss:at=-1", "at must be >= 0"),
    ("pose-loss:at=1,at=2", "at given twice"),
    ("wheel-slip:wheel=5", "wheel must be <= 4, got 5"),
    ("wheel-slip:wheel=1.5", "wheel must be an integer, got '1.5'"),
    ("pose-stuck:mode=ice", "mode must be one of values, frame, got 'ice'"),
])
def test_bad_flags_name_the_flag_and_the_bad_part(text: str, message: str) -> None:
    with pytest.raises(UsageError) as exc:
        parse_injection(text)
    assert message in exc.value.what
    assert exc.value.where == f"--inject {text}"


def test_list_faults_describes_every_fault_with_its_parameters() -> None:
    text = describe_faults()
    for name, spec in REGISTRY.items():
        assert f"\n{name}  [" in text
        for p in spec.params:
            assert f"{p.name}=" in text
    assert "expected:" in text
    assert "safe-torque-off" in text


def test_sim_list_faults_and_bad_inject_flag(cli) -> None:
    res = cli("sim", "--list-faults")
    assert res.code == 0
    assert "motor-runaway" in res.out
    res = cli("sim", "--inject", "pose-loss:for=x")
    assert res.code == 2
    assert res.err.strip() == "error: for must be a number, got 'x', --inject pose-loss:for=x"


def test_sim_json_has_a_faults_list(cli) -> None:
    res = cli("sim", "--inject", "pose-loss:at=3,for=1", "--inject", "garbage:at=1,for=0.5",
              "--json")
    assert res.code == 0, res.err
    r = json.loads(res.out)
    assert [f["name"] for f in r["faults"]] == ["pose-loss", "garbage"]
    pose = r["faults"][0]
    assert pose["injected_at_s"] == 3.0
    assert pose["detected_at_s"] == pytest.approx(3.08)
    assert pose["reaction"].startswith("firmware: pose_timeout fault")
    assert 0.0 < pose["stop_latency_s"] < 1.0
    assert r["faults"][1]["stop_latency_s"] is None
    assert r["frames"]["balanced"]
    res = cli("sim", "--inject", "pose-loss:at=3,for=1")
    assert res.code == 0
    assert "fault pose-loss:at=3,for=1,p=1: detected 0.08 s after (firmware)" in res.out


# --------------------------------------------------------------------------- plant hooks

def test_a_jammed_drive_stands_still_and_follows_its_last_request_when_freed() -> None:
    from hil.motors import WheelDrive

    d = WheelDrive(lag_s=0.0, accel_limit_rad_s2=60.0, speed_limit_rad_s=30.0)
    d.set_target(10.0)
    d.advance(1.0)
    d.force(0.0, ignore_brake=True, instant=True)
    assert d.omega_rad_s == 0.0
    d.set_target(12.0)                      # told to go faster: still jammed
    d.advance(0.5)
    assert d.omega_rad_s == 0.0
    d.release()
    assert d.target_rad_s == 12.0
    d.advance(0.1)
    assert d.omega_rad_s == pytest.approx(6.0)


@pytest.mark.parametrize("ignore_brake", [False, True])
def test_a_runaway_drive_brakes_only_if_its_enable_input_works(ignore_brake: bool) -> None:
    from hil.motors import WheelDrive

    d = WheelDrive(lag_s=0.0, accel_limit_rad_s2=60.0, speed_limit_rad_s=30.0)
    d.set_target(5.0)
    d.force(50.0, ignore_brake=ignore_brake)   # clamped to the speed limit
    d.advance(1.0)
    assert d.omega_rad_s == 30.0
    d.brake()
    d.advance(1.0)
    assert d.omega_rad_s == (30.0 if ignore_brake else 0.0)
