"""Motor link, pose pairing, host link, inbox: frames built and checked with cantools directly.

The reference side of every test is cantools (encode/decode and its profile 2 CRC) with the data
IDs read straight from the DBC attribute, not the firmware's codec: one bug cannot hide itself on
both sides.
"""

from __future__ import annotations

from typing import Any

import can
import pytest
from cantools.autosar.end_to_end import apply_profile2_crc, check_profile2_crc
from hypothesis import given, settings
from hypothesis import strategies as st

from omr_fw.errors import ProtocolError
from omr_fw.protocol.codec import build_codecs
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.e2e import RxStatus
from omr_fw.protocol.host_link import (
    FirmwareStatusReceiver,
    HostCommandReceiver,
    HostCommandTransmitter,
    StatusTransmitter,
    session_gap_ticks_for,
)
from omr_fw.protocol.inbox import Inbox
from omr_fw.protocol.omr_motors import OmrMotorLink
from omr_fw.protocol.pose_rx import PoseReceiver, pair_window_ticks_for

DB = load_dbc()
CODECS = build_codecs(DB)


def ids_of(name: str) -> list[int]:
    msg = DB.get_message_by_name(name)
    return [int(x) for x in msg.dbc.attributes["E2E_DataIDs"].value.split(",")]


def frame(name: str, counter: int, **values: float) -> bytes:
    """A frame as a cantools-based sender (the emulator) builds it; unset signals are 0."""
    msg = DB.get_message_by_name(name)
    data: dict[str, float] = {s.name: 0 for s in msg.signals}
    data.update(values)
    data[f"{name}_Counter"] = counter
    out = apply_profile2_crc(msg.encode(data, strict=True), ids_of(name)[counter % 16])
    assert out is not None
    return bytes(out)


def decode(name: str, data: bytes | bytearray) -> dict[str, Any]:
    msg = DB.get_message_by_name(name)
    counter = data[1] & 15
    assert check_profile2_crc(bytes(data), ids_of(name)[counter]) is True
    decoded: dict[str, Any] = msg.decode(bytes(data), decode_choices=False)
    return decoded


def fid(name: str) -> int:
    return int(DB.get_message_by_name(name).frame_id)


# -- motor link: setpoints out -------------------------------------------------------------


def test_setpoint_set_is_two_frames_with_one_counter() -> None:
    link = OmrMotorLink(DB, CODECS)
    for k in range(40):
        w = [0.5 + k, -1.25, 2.0 - k, 83.0]
        (id_a, a), (id_b, b) = link.setpoint_frames(w)
        assert (id_a, id_b) == (fid("MotorCmdA"), fid("MotorCmdB"))
        da, db_ = decode("MotorCmdA", a), decode("MotorCmdB", b)
        assert da["MotorCmdA_Counter"] == db_["MotorCmdB_Counter"] == k % 16
        assert [da["W1_SpeedCmd"], da["W2_SpeedCmd"], db_["W3_SpeedCmd"],
                db_["W4_SpeedCmd"]] == pytest.approx([min(v, 83.88607) for v in w], abs=1e-5)


@settings(max_examples=60, deadline=None)
@given(sets=st.lists(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=4,
                              max_size=4), min_size=1, max_size=20))
def test_setpoint_pair_always_carries_one_counter(sets: list[list[float]]) -> None:
    link = OmrMotorLink(DB, CODECS)
    for k, w in enumerate(sets):
        (_, a), (_, b) = link.setpoint_frames(w)
        assert a[1] & 15 == b[1] & 15 == k % 16
        decode("MotorCmdA", a)  # CRC valid whatever the values
        decode("MotorCmdB", b)


def test_setpoints_saturate_at_the_dbc_range() -> None:
    (_, a), (_, b) = OmrMotorLink(DB, CODECS).setpoint_frames([1e6, -1e6, float("inf"), 0.0])
    assert decode("MotorCmdA", a)["W1_SpeedCmd"] == pytest.approx(83.88607)
    assert decode("MotorCmdA", a)["W2_SpeedCmd"] == pytest.approx(-83.88607)
    assert decode("MotorCmdB", b)["W3_SpeedCmd"] == pytest.approx(83.88607)


def test_enable_frame_has_its_own_counter() -> None:
    link = OmrMotorLink(DB, CODECS)
    link.setpoint_frames([0, 0, 0, 0])
    link.setpoint_frames([0, 0, 0, 0])
    frame_id, data = link.enable_frame(enabled=True)
    assert frame_id == fid("MotorEnable")
    d = decode("MotorEnable", data)
    assert (d["Motor_Enable"], d["Motor_ClearFault"], d["MotorEnable_Counter"]) == (1, 0, 0)
    d = decode("MotorEnable", link.enable_frame(enabled=False, clear_fault=True)[1])
    assert (d["Motor_Enable"], d["Motor_ClearFault"], d["MotorEnable_Counter"]) == (0, 1, 1)
    assert link.setpoint_counter == 2


# -- motor link: feedback in ---------------------------------------------------------------


def fb(n: int, counter: int, status: int = 1, speed: float = 0.0, pos: int = 0) -> bytes:
    return frame(f"WheelFb{n}", counter, **{f"W{n}_Status": status, f"W{n}_Speed": speed,
                                            f"W{n}_Position": pos})


def test_feedback_updates_only_its_wheel() -> None:
    link = OmrMotorLink(DB, CODECS)
    assert link.frame_ids == tuple(fid(f"WheelFb{n}") for n in (1, 2, 3, 4))
    assert link.accept(fid("WheelFb3"), fb(3, 0, status=1, speed=-12.5, pos=-4096), 7) == 0
    assert link.speed_rad_s == [0.0, 0.0, pytest.approx(-12.5), 0.0]
    assert link.position_counts == [0, 0, -4096, 0]
    assert link.status == [0, 0, 1, 0]
    assert link.rx_tick == [-1, -1, 7, -1]
    assert not link.motors_enabled()
    for n in (1, 2, 4):
        assert link.accept(fid(f"WheelFb{n}"), fb(n, 5), 8) == 0
    assert link.motors_enabled()
    assert link.status_codes == {"Disabled": 0, "Enabled": 1, "CmdTimeout": 2, "Fault": 3}


def test_rejected_feedback_changes_nothing() -> None:
    link = OmrMotorLink(DB, CODECS)
    fb1 = fid("WheelFb1")
    assert link.accept(fb1, fb(1, 3, speed=1.0, pos=10), 1) == 0
    bad = bytearray(fb(1, 4, speed=9.0))
    bad[3] ^= 0x10
    assert link.accept(fb1, bad, 2) == RxStatus.BAD_CRC
    assert link.accept(fb1, fb(1, 3, speed=9.0), 3) == RxStatus.REPEATED
    assert link.accept(fb1, fb(1, 4, speed=9.0)[:7], 4) == RxStatus.BAD_LENGTH
    assert link.accept(fb1, fb(1, 4, status=9, speed=9.0), 5) == RxStatus.OUT_OF_RANGE
    assert link.accept(fid("PoseA"), fb(1, 5), 6) == RxStatus.UNKNOWN_ID
    assert (link.speed_rad_s[0], link.position_counts[0], link.rx_tick[0]) == (
        pytest.approx(1.0), 10, 1)
    assert link.accept(fb1, fb(1, 5, speed=2.0), 7) == 0  # 3 -> 5: one lost, still fine
    assert link.speed_rad_s[0] == pytest.approx(2.0)


def test_stuck_feedback_is_not_used_and_ages_by_its_last_accepted_tick() -> None:
    link = OmrMotorLink(DB, CODECS)
    fb2 = fid("WheelFb2")
    link.accept(fb2, fb(2, 0), 0)
    for t in range(3):
        assert link.accept(fb2, fb(2, 0, speed=9.0), t + 1) == RxStatus.REPEATED
    assert link.rx_tick == [-1, 0, -1, -1]      # the loop's feedback timeout judges it
    assert link.speed_rad_s[1] == 0.0


# -- pose ----------------------------------------------------------------------------------


def pose_a(counter: int, x: float = 1.0, y: float = 2.0, valid: int = 1) -> bytes:
    return frame("PoseA", counter, Pose_X=x, Pose_Y=y, Pose_Valid=valid)


def pose_b(counter: int, phi: float = 0.5, age: float = 0.01) -> bytes:
    return frame("PoseB", counter, Pose_Phi=phi, Pose_Age=age)


A, B = fid("PoseA"), fid("PoseB")


def test_pose_a_alone_never_updates_the_pose() -> None:
    rx = PoseReceiver(DB, CODECS)
    for k in range(40):
        assert rx.accept(A, pose_a(k % 16, x=k), k) == 0
    assert (rx.samples, rx.rx_tick, rx.x_m, rx.valid) == (0, -1, 0.0, False)
    assert rx.incomplete_pairs == 39  # each superseded by the next


def test_pose_a_then_pose_b_with_one_counter_make_a_sample() -> None:
    rx = PoseReceiver(DB, CODECS)
    assert rx.accept(A, pose_a(4, x=-3.25, y=7.5), 10) == 0
    assert rx.accept(B, pose_b(4, phi=-1.5, age=0.02), 10) == 0
    assert (rx.x_m, rx.y_m, rx.phi_rad, rx.age_s) == pytest.approx((-3.25, 7.5, -1.5, 0.02))
    assert (rx.valid, rx.rx_tick, rx.samples, rx.incomplete_pairs) == (True, 10, 1, 0)


def test_a_pose_b_never_waits_for_the_pose_a_after_it() -> None:
    """A PoseB first would pair with the next PoseA of its counter, whatever came between."""
    rx = PoseReceiver(DB, CODECS)
    assert rx.accept(B, pose_b(4), 10) == 0
    assert rx.accept(A, pose_a(4), 10) == 0
    assert (rx.samples, rx.incomplete_pairs) == (0, 1)
    assert rx.accept(B, pose_b(5), 10) == 0     # A(4) waits for B(4): this one is not it
    assert (rx.samples, rx.incomplete_pairs) == (0, 3)


def test_a_pose_b_counter_one_ahead_never_pairs_halves_of_two_samples() -> None:
    """A sender whose PoseB counter runs one ahead: A(c) B(c+1), one cycle later A(c+1) B(c+2).
    Equal counters would pair B(c+1) with the A(c+1) sent 10 ms after it; no sample is made,
    so the pose goes stale (PoseTimeout) instead of mixing instants."""
    rx = PoseReceiver(DB, CODECS, period_s=0.01)
    for k in range(40):
        c = k % 16
        rx.accept(A, pose_a(c, x=float(k)), k)
        rx.accept(B, pose_b((c + 1) % 16, phi=(k + 1) / 100), k)
    assert rx.samples == 0
    assert rx.incomplete_pairs == 80


def test_mismatched_counters_never_pair() -> None:
    rx = PoseReceiver(DB, CODECS)
    assert rx.accept(A, pose_a(1), 0) == 0
    assert rx.accept(B, pose_b(2), 0) == 0  # A(1)'s partner is lost, B(2) has no PoseA
    assert rx.accept(A, pose_a(3), 1) == 0
    assert rx.samples == 0
    assert rx.incomplete_pairs == 2
    assert rx.accept(B, pose_b(3), 1) == 0
    assert rx.samples == 1


def test_stale_half_does_not_pair_after_a_gap() -> None:
    rx = PoseReceiver(DB, CODECS, period_s=0.01)
    assert rx.pair_window_ticks == pair_window_ticks_for(DB, 0.01) == 2
    rx.accept(A, pose_a(6), 0)
    assert rx.accept(B, pose_b(6), 50) == 0
    assert rx.samples == 0
    assert rx.incomplete_pairs == 2     # A(6) too old for its partner, and B(6) without it
    assert pair_window_ticks_for(DB, 0.0001) == 101  # a 10 kHz loop: one 10 ms cycle


def test_invalid_fix_is_reported_not_hidden() -> None:
    rx = PoseReceiver(DB, CODECS)
    rx.accept(A, pose_a(0, valid=0), 0)
    rx.accept(B, pose_b(0), 0)
    assert rx.samples == 1
    assert rx.valid is False


def test_corrupt_half_leaves_the_pending_half_alone() -> None:
    rx = PoseReceiver(DB, CODECS)
    rx.accept(A, pose_a(2), 0)
    bad = bytearray(pose_b(2))
    bad[5] ^= 1
    assert rx.accept(B, bad, 0) == RxStatus.BAD_CRC
    assert rx.accept(B, pose_b(2), 0) == 0
    assert rx.samples == 1


@settings(max_examples=150, deadline=None)
@given(events=st.lists(st.tuples(st.booleans(), st.integers(0, 15)), max_size=60))
def test_a_sample_never_mixes_halves_of_different_counters(
        events: list[tuple[bool, int]]) -> None:
    """x carries the counter of its PoseA, phi the counter of its PoseB: they must agree."""
    rx = PoseReceiver(DB, CODECS, period_s=0.01)
    for tick, (is_a, counter) in enumerate(events):
        before = rx.samples
        data = pose_a(counter, x=float(counter)) if is_a else pose_b(counter, phi=counter / 10)
        rx.accept(A if is_a else B, data, tick // 2)
        if rx.samples != before:
            assert rx.x_m == pytest.approx(rx.phi_rad * 10)


# -- host link -----------------------------------------------------------------------------


def host(counter: int, command: int) -> bytes:
    return frame("HostCommand", counter, Host_Command=command)


H = fid("HostCommand")


def test_host_command_codes_come_from_the_dbc() -> None:
    rx = HostCommandReceiver(DB, CODECS)
    c = rx.codes
    assert (c.start, c.stop, c.emergency_stop, c.reset, c.heartbeat) == (1, 2, 3, 4, 5)
    assert c.names[3] == "EmergencyStop"


def test_host_sessions_each_start_at_counter_zero() -> None:
    rx = HostCommandReceiver(DB, CODECS, period_s=0.01)
    assert (rx.command, rx.command_tick, rx.sequence) == (0, -1, 0)
    assert rx.accept(H, host(0, 1), 100) == 0
    assert (rx.command, rx.command_tick, rx.sequence) == (1, 100, 1)
    assert rx.accept(H, host(0, 1), 110) == RxStatus.REPEATED  # same frame within the gap
    assert rx.sequence == 1
    assert rx.accept(H, host(0, 2), 200) == 0  # a new process after a gap: counter 0 again
    assert (rx.command, rx.sequence) == (2, 2)


def test_session_gap_follows_the_loop_period() -> None:
    assert HostCommandReceiver(DB, CODECS, period_s=0.01).session_gap_ticks == 20
    assert HostCommandReceiver(DB, CODECS, period_s=0.001,
                               session_gap_s=0.5).session_gap_ticks == 500


def test_take_hands_out_each_command_once() -> None:
    rx = HostCommandReceiver(DB, CODECS)
    assert rx.take(0) == 0
    rx.accept(H, host(0, 1), 5)
    assert rx.take(4) == 0  # not yet: accepted at tick 5
    assert rx.take(5) == 1
    assert rx.take(6) == 0
    rx.accept(H, host(1, 2), 7)
    rx.accept(H, host(2, 2), 7)  # a second Stop is a command too
    assert rx.take(7) == 2
    assert rx.sequence == 3


@pytest.mark.parametrize(("codes", "taken"), [
    ((3, 1), 3),  # EmergencyStop then Start in one tick: the e-stop stays
    ((1, 3), 3),
    ((2, 5), 2),  # a heartbeat does not swallow a Stop
    ((5, 5), 5),
    ((5, 1), 1),  # the later real command wins
    ((4, 1), 1),
])
def test_take_never_swallows_what_matters(codes: tuple[int, int], taken: int) -> None:
    rx = HostCommandReceiver(DB, CODECS)
    for c, code in enumerate(codes):
        assert rx.accept(H, host(c, code), 3) == 0
    assert rx.take(3) == taken
    assert rx.command == codes[-1]


def test_heartbeat_stream_within_a_session() -> None:
    rx = HostCommandReceiver(DB, CODECS, period_s=0.01)
    for k in range(40):
        assert rx.accept(H, host(k % 16, 5), 10 * k) == 0
    assert rx.sequence == 40
    assert rx.check.bad_in_row == 0


@pytest.mark.parametrize("heartbeat_counter", range(16))
def test_double_estop_gets_through_a_concurrent_heartbeat_sender(heartbeat_counter: int) -> None:
    rx = HostCommandReceiver(DB, CODECS, period_s=0.01)
    rx.accept(H, host(heartbeat_counter, 5), 0)
    results = [rx.accept(H, host(c, 3), 1 + c) for c in (0, 1)]
    assert RxStatus.OK in results
    assert rx.command == 3


def test_bad_host_frames_are_rejected() -> None:
    rx = HostCommandReceiver(DB, CODECS)
    bad = bytearray(host(0, 1))
    bad[0] ^= 0xFF
    assert rx.accept(H, bad, 0) == RxStatus.BAD_CRC
    assert rx.accept(H, host(0, 1)[:3], 0) == RxStatus.BAD_LENGTH
    assert rx.accept(H, host(1, 10), 0) == RxStatus.OUT_OF_RANGE
    assert rx.accept(A, host(2, 1), 0) == RxStatus.UNKNOWN_ID
    assert rx.command == 0


def test_host_transmitter_frames_decode_with_cantools() -> None:
    tx = HostCommandTransmitter(DB, CODECS, first_counter=14)
    counters = []
    for _ in range(3):
        frame_id, data = tx.command_frame(tx.codes.stop)
        assert frame_id == H
        d = decode("HostCommand", data)
        assert d["Host_Command"] == 2
        counters.append(d["HostCommand_Counter"])
    assert counters == [14, 15, 0]
    with pytest.raises(ValueError, match=r"0\.\.15"):
        HostCommandTransmitter(DB, CODECS, first_counter=16)


def test_session_gap_in_ticks() -> None:
    assert session_gap_ticks_for(0.01) == 20
    assert session_gap_ticks_for(0.001) == 200
    assert session_gap_ticks_for(1.0) == 1


def test_status_and_telemetry_frames() -> None:
    tx = StatusTransmitter(DB, CODECS)
    assert tx.tx_frame_ids == (fid("FwStatus"), fid("FwTelemetry"), fid("FwPose"),
                               fid("FwVelocity"))
    frame_id, data = tx.status_frame(state=2, fault=0, refusal=3, tick=(1 << 24) + 5)
    assert frame_id == fid("FwStatus")
    d = decode("FwStatus", data)
    assert (d["Fw_State"], d["Fw_FaultCode"], d["Fw_StartRefusal"], d["Fw_Tick"]) == (2, 0, 3, 5)
    assert d["Fw_DbcVersion"] == DB.dbc.attributes["OmrDbcVersion"].value
    assert decode("FwStatus", tx.status_frame(5, 6, 0, 6)[1])["FwStatus_Counter"] == 1
    frame_id, data = tx.telemetry_frame(pos_err_m=0.0123, heading_err_deg=-1.5,
                                        progress_pct=45.5, overruns=3)
    d = decode("FwTelemetry", data)
    assert (d["Fw_PosErr"], d["Fw_HeadingErr"], d["Fw_Progress"], d["Fw_Overruns"]) == \
        pytest.approx((0.0123, -1.5, 45.5, 3))
    d = decode("FwTelemetry", tx.telemetry_frame(99.0, -400.0, 250.0, 1000)[1])
    assert (d["Fw_PosErr"], d["Fw_HeadingErr"], d["Fw_Progress"], d["Fw_Overruns"]) == \
        pytest.approx((6.5535, -32.768, 100.0, 255))


def test_pose_and_body_velocity_frames() -> None:
    """Where the robot is and how it moves, to the DBC's resolution; saturating, counting."""
    tx = StatusTransmitter(DB, CODECS)
    frame_id, data = tx.pose_frame(1.2345, -0.5, -3.14159)
    assert frame_id == fid("FwPose")
    d = decode("FwPose", data)
    assert (d["Fw_PoseX"], d["Fw_PoseY"], d["Fw_PosePhi"]) == pytest.approx(
        (1.2345, -0.5, -3.14159), abs=6e-4)
    assert d["FwPose_Counter"] == 0
    d = decode("FwPose", tx.pose_frame(100.0, -100.0, 3.14159)[1])
    assert (d["Fw_PoseX"], d["Fw_PoseY"], d["Fw_PosePhi"], d["FwPose_Counter"]) == \
        pytest.approx((32.767, -32.768, 3.1416, 1))
    frame_id, data = tx.velocity_frame(0.25, -0.125, 0.5)
    assert frame_id == fid("FwVelocity")
    d = decode("FwVelocity", data)
    assert (d["Fw_Vx"], d["Fw_Vy"], d["Fw_Omega"]) == pytest.approx((0.25, -0.125, 0.5))
    rx = FirmwareStatusReceiver(DB, CODECS)
    assert rx.accept(*tx.pose_frame(2.0, 1.0, 0.5), 0) == RxStatus.OK
    assert rx.last_name == "FwPose"
    assert (rx.pose["Fw_PoseX"], rx.pose["Fw_PoseY"]) == pytest.approx((2.0, 1.0))
    assert rx.accept(*tx.velocity_frame(0.1, 0.2, 0.3), 1) == RxStatus.OK
    assert rx.velocity["Fw_Omega"] == pytest.approx(0.3)


# -- inbox ---------------------------------------------------------------------------------


def make_inbox() -> tuple[Inbox, OmrMotorLink, PoseReceiver, HostCommandReceiver]:
    link = OmrMotorLink(DB, CODECS)
    pose = PoseReceiver(DB, CODECS)
    hostrx = HostCommandReceiver(DB, CODECS)
    return Inbox(DB, link, pose, hostrx), link, pose, hostrx


def msg(frame_id: int, data: bytes, **flags: bool) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, check=False,
                       is_extended_id=flags.pop("is_extended_id", False), **flags)


def test_inbox_dispatches_by_id_and_counts_every_reason() -> None:
    inbox, link, pose, hostrx = make_inbox()
    feeds = [
        (msg(fid("WheelFb1"), fb(1, 0, speed=3.0)), RxStatus.OK),
        (msg(A, pose_a(0)), RxStatus.OK),
        (msg(B, pose_b(0)), RxStatus.OK),
        (msg(H, host(0, 1)), RxStatus.OK),
        (msg(fid("WheelFb1"), fb(1, 0)), RxStatus.REPEATED),
        (msg(fid("WheelFb2"), fb(2, 0)[:5]), RxStatus.BAD_LENGTH),
        (msg(fid("WheelFb2"), bytes(8)), RxStatus.BAD_CRC),
        (msg(0x7FF, bytes(8)), RxStatus.UNKNOWN_ID),
        (msg(fid("MotorCmdA"), bytes(8)), RxStatus.UNHANDLED_ID),
        (msg(fid("WheelFb1"), fb(1, 1), is_extended_id=True), RxStatus.EXTENDED_ID),
        (msg(fid("WheelFb1"), b"", is_remote_frame=True), RxStatus.REMOTE_FRAME),
        (msg(0, b"", is_error_frame=True), RxStatus.ERROR_FRAME),
        (msg(fid("WheelFb1"), fb(1, 1) * 8, is_fd=True), RxStatus.FD_FRAME),
    ]
    for m, expected in feeds:
        assert inbox.feed(m, 3) == expected
    assert inbox.count(RxStatus.OK) == 4
    assert inbox.count(RxStatus.BAD_CRC) == 1
    assert link.speed_rad_s[0] == pytest.approx(3.0)
    assert pose.samples == 1
    assert hostrx.command == 1
    assert inbox.accepted_total == 4
    assert inbox.rejected_total == len(feeds) - 4
    counters = inbox.counters
    for name in ("repeated", "bad_length", "bad_crc", "unknown_id", "unhandled_id",
                 "extended_id", "remote_frame", "error_frame", "fd_frame"):
        assert counters[name] == 1, name
    assert counters["incomplete_pair"] == 0
    assert counters["internal_error"] == 0
    assert inbox.last_rejected_status == RxStatus.FD_FRAME
    inbox.counters["recv_error"] = 2  # the loop may add its own keys
    inbox.reset_counters()
    assert inbox.rejected_total == 0
    assert set(inbox.counters.values()) == {0}
    assert "recv_error" in inbox.counters


def test_inbox_reports_incomplete_pairs() -> None:
    inbox, *_ = make_inbox()
    inbox.feed(msg(A, pose_a(0)), 0)
    inbox.feed(msg(A, pose_a(1)), 1)
    assert inbox.counters["incomplete_pair"] == 1
    assert inbox.accepted_total == 2
    inbox.reset_counters()
    assert inbox.counters["incomplete_pair"] == 0
    inbox.feed(msg(A, pose_a(2)), 2)
    assert inbox.counters["incomplete_pair"] == 1


def test_inbox_refuses_unknown_or_doubly_consumed_ids() -> None:
    link = OmrMotorLink(DB, CODECS)
    with pytest.raises(ProtocolError, match="two receivers"):
        Inbox(DB, link, OmrMotorLink(DB, CODECS))

    class Foreign:
        frame_ids = (0x7FF,)

        def accept(self, frame_id: int, data: Any, tick: int) -> int:
            return 0

    with pytest.raises(ProtocolError, match="does not define"):
        Inbox(DB, Foreign())


def test_inbox_counts_a_receiver_bug_instead_of_raising() -> None:
    class Broken:
        frame_ids = (fid("PoseA"),)

        def accept(self, frame_id: int, data: Any, tick: int) -> int:
            raise ZeroDivisionError("bug")

    inbox = Inbox(DB, Broken())
    assert inbox.feed(msg(A, pose_a(0)), 0) == RxStatus.INTERNAL_ERROR
    assert "ZeroDivisionError" in inbox.last_error


# -- fuzz ----------------------------------------------------------------------------------

DBC_IDS = [int(m.frame_id) for m in DB.messages]


@st.composite
def random_frames(draw: st.DrawFn) -> can.Message:
    frame_id = draw(st.one_of(st.sampled_from(DBC_IDS), st.integers(0, 0x7FF),
                              st.integers(0, 0x1FFFFFFF)))
    extended = frame_id > 0x7FF or draw(st.booleans())
    length = draw(st.one_of(st.integers(0, 8), st.just(64)))
    payload = bytearray(draw(st.binary(min_size=length, max_size=length)))
    name = next((m.name for m in DB.messages if m.frame_id == frame_id), None)
    if name is not None and length >= 2 and draw(st.booleans()):
        # Give it the right CRC sometimes, so that range and counter checks get exercised.
        fixed = apply_profile2_crc(bytes(payload), ids_of(name)[payload[1] & 15])
        assert fixed is not None
        payload = bytearray(fixed)
    return can.Message(arbitration_id=frame_id, data=payload, check=False,
                       is_extended_id=extended, is_fd=length > 8,
                       is_remote_frame=draw(st.integers(0, 9)) == 0,
                       is_error_frame=draw(st.integers(0, 19)) == 0)


@settings(max_examples=300, deadline=None)
@given(frames=st.lists(random_frames(), max_size=30))
def test_fuzz_inbox_never_raises_and_counts_every_frame(frames: list[can.Message]) -> None:
    inbox, *_ = make_inbox()
    for tick, m in enumerate(frames):
        assert isinstance(inbox.feed(m, tick), int)
    assert inbox.accepted_total + inbox.rejected_total == len(frames)
    reasons = {k: v for k, v in inbox.counters.items() if k != "incomplete_pair"}
    assert sum(reasons.values()) == inbox.rejected_total
    assert inbox.count(RxStatus.INTERNAL_ERROR) == 0


@settings(max_examples=300, deadline=None)
@given(frame_id=st.one_of(st.sampled_from(DBC_IDS), st.integers(0, 0x7FF)),
       payload=st.one_of(st.binary(max_size=8), st.binary(min_size=64, max_size=64)))
def test_fuzz_every_receiver_accept_never_raises(frame_id: int, payload: bytes) -> None:
    receivers: list[Any] = [OmrMotorLink(DB, CODECS), PoseReceiver(DB, CODECS),
                            HostCommandReceiver(DB, CODECS)]
    for rx in receivers:
        status = rx.accept(frame_id, payload, 0)
        assert status in set(RxStatus)
        if frame_id not in rx.frame_ids:
            assert status == RxStatus.UNKNOWN_ID
