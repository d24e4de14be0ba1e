"""The emulator's byte-wise frame encoders write exactly what ``FrameCodec.encode`` packs.

``WheelFeedback.update`` and ``PoseSource.update`` are straight-line encoders for the SIL's hot
path; ``FrameCodec.encode`` (proven equal to cantools in ``tests/hil/test_codec.py``) is the
reference. The motors' byte-wise receiver of the setpoint halves is held to ``FrameCodec.unpack``
likewise.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.angles import wrap_angle_rad
from hil.codec import crc8_frame8
from hil.controllers import REJECT_REASONS, MotorControllers, MotorStatus
from hil.e2e import AliveCounterCheck, CounterVerdict, crc8_profile2
from hil.emulator import Emulator
from hil.motors import WheelDrive
from hil.noise import NormalStream
from hil.plant_config import IDEAL, PlantConfig
from hil.pose_source import PoseSource
from hil.wheel_feedback import WheelFeedback
from omr_fw.config import load_config
from omr_fw.errors import ProtocolError
from omr_fw.protocol.dbc import default_dbc_path, load_dbc

DB = load_dbc()
# Finite floats up to well past every signal's range (saturation), on and off the raw grid.
VALUES = st.floats(-2e3, 2e3, allow_nan=False) | st.sampled_from(
    [0.0, -0.0, 5e-6, -5e-6, 1.5e-5, 83.886075, -83.886085, 1e300, -1e300])


def _noise() -> NormalStream:
    return NormalStream(np.random.SeedSequence(0))


@given(st.binary(min_size=8, max_size=8), st.integers(0, 255))
def test_the_eight_byte_crc_is_the_profile_2_crc(payload: bytes, data_id: int) -> None:
    p = payload
    assert crc8_frame8(p[1], p[2], p[3], p[4], p[5], p[6], p[7], data_id) == crc8_profile2(
        p, data_id)


@given(st.integers(1, 4), st.lists(st.tuples(VALUES, st.floats(-1e7, 1e7)), min_size=1,
                                    max_size=20),
       st.sampled_from(list(MotorStatus)), st.booleans(), st.sampled_from([0.5, -14.0]))
def test_wheel_feedback_equals_encode(number: int, states: list[tuple[float, float]],
                                      status: MotorStatus, exact: bool,
                                      factor: float) -> None:
    drive = WheelDrive(0.0, 0.0, 0.0)
    fb = WheelFeedback(DB, number, drive, factor, 4096, exact_encoder=exact, noise=_noise(),
                       speed_noise_rad_s=0.0)
    codec = fb.codec
    for counter, (omega, angle) in enumerate(states):
        drive.omega_rad_s, drive.angle_rad = omega, angle
        counts_f = factor * angle * fb.counts_per_rad
        counts = round(counts_f) if exact else math.floor(counts_f)
        wrapped = (counts + (1 << 23)) % (1 << 24) - (1 << 23)
        fb.update(status)
        assert fb.data == codec.encode(counter, (fb.status_values[status], omega, wrapped))


def test_wheel_feedback_follows_a_status_change() -> None:
    fb = WheelFeedback(DB, 2, WheelDrive(0.0, 0.0, 0.0), 1.0, 4096, exact_encoder=True,
                       noise=_noise(), speed_noise_rad_s=0.0)
    for counter, status in enumerate([MotorStatus.DISABLED, MotorStatus.ENABLED,
                                      MotorStatus.ENABLED, MotorStatus.FAULT] * 5):
        fb.update(status)
        assert fb.data == fb.codec.encode(counter, (fb.status_values[status], 0.0, 0))


@given(st.lists(st.tuples(VALUES, VALUES, st.floats(-1e4, 1e4)), min_size=1, max_size=20),
       st.sampled_from([0.0, 0.02, 0.1234]))
def test_pose_source_equals_encode(samples: list[tuple[float, float, float]],
                                   delay_s: float) -> None:
    plant = dataclasses.replace(IDEAL, pose_delay_s=delay_s)
    pose = PoseSource(DB, plant, _noise())
    for counter, (x, y, phi) in enumerate(samples):
        pose.take_sample(x, y, phi)
        pose.update()
        assert pose.data_a == pose.codec_a.encode(counter % 16, (pose.valid_value, x, y))
        assert pose.data_b == pose.codec_b.encode(counter % 16, (wrap_angle_rad(phi), pose.age_s))


def _db_with(old: str, new: str) -> Any:
    text = Path(default_dbc_path()).read_text()
    assert old in text
    return cantools.database.load_string(text.replace(old, new), database_format="dbc",
                                         strict=False)


def test_a_wheel_feedback_layout_it_does_not_write_is_refused() -> None:
    db = _db_with("SG_ W2_Position : 40|24@1- (1,0)", "SG_ W2_Position : 40|24@1- (2,0)")
    with pytest.raises(ProtocolError, match="byte-wise") as exc:
        WheelFeedback(db, 2, WheelDrive(0.0, 0.0, 0.0), 1.0, 4096, exact_encoder=True,
                      noise=_noise(), speed_noise_rad_s=0.0)
    assert exc.value.where == "DBC: WheelFb2"


def test_a_pose_layout_it_does_not_write_is_refused() -> None:
    db = _db_with("SG_ Pose_Age : 40|16@1+", "SG_ Pose_Age : 36|16@1+")
    with pytest.raises(ProtocolError, match="byte-wise"):
        PoseSource(db, PlantConfig(), _noise())


def test_each_message_holds_its_encoders_payload() -> None:
    """The emulator refills payloads in place: what goes on the bus is the encoder's bytes."""
    with can.Bus(interface="virtual", channel="byte-enc", preserve_timestamps=True) as bus, \
            can.Bus(interface="virtual", channel="byte-enc") as rx:
        emu = Emulator(load_config(), IDEAL, bus, rate_hz=100.0, initial_pose=(1.0, -2.0, 0.5))
        emu.run_until(0)
        got = {}
        while (msg := rx.recv(timeout=0)) is not None:
            got[msg.arbitration_id] = bytes(msg.data)
        emu.run_until(10_000_000)
        for name in ("WheelFb1", "WheelFb4", "PoseA", "PoseB"):
            codec_id = DB.get_message_by_name(name).frame_id
            assert got[codec_id][1] & 0x0F == 0    # the first frame, counter 0
        pa = DB.get_message_by_name("PoseA").decode(got[401], decode_choices=False)
        assert (pa["Pose_X"], pa["Pose_Y"]) == (1.0, -2.0)


def _controllers(db: Any = DB) -> MotorControllers:
    drives = tuple(WheelDrive(0.0, 0.0, 0.0) for _ in range(4))
    return MotorControllers(db, drives, 10**9, 3)


@given(st.sampled_from(["MotorCmdA", "MotorCmdB"]),
       st.lists(st.tuples(st.integers(0, 15), VALUES, VALUES, st.integers(0, 3)), min_size=1,
                max_size=20))
def test_a_setpoint_half_is_judged_and_decoded_as_unpack_does(
        name: str, frames: list[tuple[int, float, float, int]]) -> None:
    """The byte-wise half receiver against ``FrameCodec.unpack`` and the counter check."""
    mc = _controllers()
    codec = mc.cmd_a_codec if name == "MotorCmdA" else mc.cmd_b_codec
    got: list[tuple[int, int, float, float]] = []
    receive = mc._half_receiver(codec, AliveCounterCheck(3),
                                lambda t, c, v1, v2: got.append((t, c, v1, v2)))
    want: list[tuple[int, int, float, float]] = []
    check = AliveCounterCheck(3)
    rejected = dict.fromkeys(REJECT_REASONS, 0)
    for t, (counter, v1, v2, damage) in enumerate(frames):
        data = codec.encode(counter, (v1, v2))
        if damage == 1:
            data[5] ^= 0x10                 # a bit flip: the CRC fails
        elif damage == 2:
            data = data[:7]                 # too short
        receive(t, bytes(data))
        unpacked = codec.unpack(data)
        if unpacked is None:
            rejected["length" if len(data) != 8 else "crc"] += 1
            continue
        verdict = check.check(unpacked[0])
        if verdict is not CounterVerdict.OK:
            rejected[verdict.value] += 1
            continue
        w1, w2 = unpacked[1]
        want.append((t, unpacked[0], w1, w2))
    assert got == want
    assert mc.stats.rejected == rejected
    assert mc.stats.received == len(frames)
    assert mc.stats.accepted == len(want)


def test_a_setpoint_layout_it_does_not_read_is_refused() -> None:
    db = _db_with("SG_ W2_SpeedCmd : 40|24@1-", "SG_ W2_SpeedCmd : 36|24@1-")
    with pytest.raises(ProtocolError, match="byte-wise") as exc:
        _controllers(db)
    assert exc.value.where == "DBC: MotorCmdA"


def test_frames_of_different_cycles_due_together_go_in_frame_id_order() -> None:
    """WheelFb2 every 20 ms splits the run of 10 ms publishers the emulator merges."""
    db = _db_with('BA_ "GenMsgCycleTime" BO_ 386 10;', 'BA_ "GenMsgCycleTime" BO_ 386 20;')
    with can.Bus(interface="virtual", channel="byte-cycles") as bus, \
            can.Bus(interface="virtual", channel="byte-cycles") as rx:
        emu = Emulator(load_config(), IDEAL, bus, rate_hz=100.0, initial_pose=(0.0, 0.0, 0.0),
                       db=db)
        for t_ms in (0, 10, 20, 30, 40):
            emu.run_until(t_ms * 1_000_000)
            ids = []
            while (msg := rx.recv(timeout=0)) is not None:
                ids.append(msg.arbitration_id)
            fb = [0x181, 0x182, 0x183, 0x184] if t_ms % 20 == 0 else [0x181, 0x183, 0x184]
            assert ids == [*fb, 0x191, 0x192]
        sent = emu.stats.frames_sent_by_message
        assert sent == {"WheelFb1": 5, "WheelFb2": 3, "WheelFb3": 5, "WheelFb4": 5,
                        "PoseA": 5, "PoseB": 5}
