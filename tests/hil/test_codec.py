"""The emulator's precompiled packing equals cantools' for every message it speaks."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cantools
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc
from hypothesis import given
from hypothesis import strategies as st

from hil.codec import FrameCodec, choice_value
from hil.e2e import data_ids
from omr_fw.errors import ProtocolError
from omr_fw.protocol.dbc import default_dbc_path, load_dbc

DB = load_dbc()

LAYOUTS = {
    "WheelFb1": ("W1_Status", "W1_Speed", "W1_Position"),
    "WheelFb4": ("W4_Status", "W4_Speed", "W4_Position"),
    "PoseA": ("Pose_Valid", "Pose_X", "Pose_Y"),
    "PoseB": ("Pose_Phi", "Pose_Age"),
    "MotorEnable": ("Motor_Enable", "Motor_ClearFault"),
    "MotorCmdA": ("W1_SpeedCmd", "W2_SpeedCmd"),
    "MotorCmdB": ("W3_SpeedCmd", "W4_SpeedCmd"),
}


@st.composite
def frames(draw: Any) -> tuple[str, int, tuple[float, ...]]:
    name = draw(st.sampled_from(sorted(LAYOUTS)))
    codec = FrameCodec(DB.get_message_by_name(name), LAYOUTS[name])
    counter = draw(st.integers(0, 15))
    values = []
    for f in codec.fields:
        # A physical value anywhere in the signal's range, not only on the raw grid.
        raw = draw(st.integers(f.raw_min, f.raw_max))
        frac = draw(st.sampled_from([0.0, 0.25, -0.3, 0.49]))
        value = (raw + (frac if f.raw_min < raw < f.raw_max else 0.0)) * f.scale + f.offset
        values.append(value)
    return name, counter, tuple(values)


@given(frames())
def test_encode_equals_cantools(frame: tuple[str, int, tuple[float, ...]]) -> None:
    name, counter, values = frame
    msg = DB.get_message_by_name(name)
    ours = FrameCodec(msg, LAYOUTS[name]).encode(counter, values)
    signals: dict[str, float] = dict(zip(LAYOUTS[name], values, strict=True))
    signals[f"{name}_Counter"] = counter
    signals[f"{name}_CRC"] = 0
    theirs = bytearray(msg.encode(signals, strict=False))
    crc = compute_profile2_crc(bytes(theirs), data_ids(msg)[counter])
    assert crc is not None
    theirs[0] = crc
    assert bytes(ours) == bytes(theirs)


@given(frames())
def test_decode_equals_cantools(frame: tuple[str, int, tuple[float, ...]]) -> None:
    name, counter, values = frame
    msg = DB.get_message_by_name(name)
    codec = FrameCodec(msg, LAYOUTS[name])
    data = codec.encode(counter, values)
    decoded = msg.decode(bytes(data), decode_choices=False)
    assert codec.decode(data) == tuple(decoded[n] for n in LAYOUTS[name])
    assert codec.counter_of(data) == counter == decoded[f"{name}_Counter"]
    assert codec.crc_ok(data)
    assert codec.checked_counter(data) == counter
    assert codec.unpack(data) == (counter, codec.decode(data))


@given(frames())
def test_bits_of_each_signal_sealed_are_the_encoded_frame(
        frame: tuple[str, int, tuple[float, ...]]) -> None:
    """The emulator keeps the bits of signals that seldom change: they must compose."""
    name, counter, values = frame
    codec = FrameCodec(DB.get_message_by_name(name), LAYOUTS[name])
    word = 0
    for index, value in enumerate(values):
        word |= codec.bits(index, value)
    assert codec.seal(counter, word) == codec.encode(counter, values)


@given(frames(), st.integers(8, 63))
def test_any_single_bit_flip_fails_the_crc(frame: tuple[str, int, tuple[float, ...]],
                                           bit: int) -> None:
    name, counter, values = frame
    codec = FrameCodec(DB.get_message_by_name(name), LAYOUTS[name])
    data = codec.encode(counter, values)
    data[bit // 8] ^= 1 << (bit % 8)
    assert not codec.crc_ok(data)
    assert codec.checked_counter(data) is None
    assert codec.unpack(data) is None


def test_encode_saturates_at_the_dbc_range() -> None:
    codec = FrameCodec(DB.get_message_by_name("PoseB"), LAYOUTS["PoseB"])
    phi, age = codec.decode(codec.encode(0, (10.0, 100.0)))
    assert phi == pytest.approx(3.1416)
    assert age == pytest.approx(6.5535)
    fb = FrameCodec(DB.get_message_by_name("WheelFb1"), LAYOUTS["WheelFb1"])
    assert fb.decode(fb.encode(0, (1, -500.0, 0)))[1] == pytest.approx(-83.88607)


def test_wrong_length_fails_the_check() -> None:
    codec = FrameCodec(DB.get_message_by_name("MotorCmdA"), LAYOUTS["MotorCmdA"])
    assert not codec.crc_ok(codec.encode(1, (1.0, 2.0))[:7])
    assert codec.checked_counter(codec.encode(1, (1.0, 2.0))[:7]) is None
    assert codec.unpack(codec.encode(1, (1.0, 2.0))[:7]) is None
    with pytest.raises(ValueError, match="2 values expected, got 3"):
        codec.encode(1, (1.0, 2.0, 3.0))


def test_status_values_come_from_the_dbc() -> None:
    msg = DB.get_message_by_name("WheelFb2")
    assert [choice_value(msg, "W2_Status", n) for n in
            ("Disabled", "Enabled", "CmdTimeout", "Fault")] == [0, 1, 2, 3]
    with pytest.raises(ProtocolError, match="no value named"):
        choice_value(msg, "W2_Status", "Sleeping")


def test_big_endian_layout_is_refused() -> None:
    text = Path(default_dbc_path()).read_text().replace(
        "SG_ W1_SpeedCmd : 16|24@1-", "SG_ W1_SpeedCmd : 23|24@0-")
    db: Any = cantools.database.load_string(text, database_format="dbc", strict=False)
    with pytest.raises(ProtocolError, match="big-endian") as exc:
        FrameCodec(db.get_message_by_name("MotorCmdA"), LAYOUTS["MotorCmdA"])
    assert exc.value.where == "DBC: MotorCmdA.W1_SpeedCmd"


def test_missing_signal_is_refused() -> None:
    with pytest.raises(ProtocolError, match="no signal 'W9_Speed'"):
        FrameCodec(DB.get_message_by_name("WheelFb1"), ("W9_Speed",))
