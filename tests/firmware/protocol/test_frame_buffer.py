"""FrameBuffer and TxMessage: a payload and a message whose deep copy is plain and independent."""

from __future__ import annotations

import copy

import can

from omr_fw.protocol.codec import build_codecs
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.frame_buffer import FrameBuffer, TxMessage


def test_deepcopy_is_an_equal_independent_bytearray() -> None:
    buf = FrameBuffer(b"\x01\x02\x03\x04\x05\x06\x07\x08")
    dup = copy.deepcopy(buf)
    assert dup == buf
    assert dup is not buf
    assert type(dup) is bytearray
    buf[0] = 0xFF
    assert dup[0] == 0x01            # later writes to the reused buffer do not reach the copy


def test_a_message_sent_on_the_virtual_bus_arrives_as_sent_while_the_buffer_is_reused() -> None:
    channel = "test-frame-buffer"
    tx = can.Bus(interface="virtual", channel=channel)
    rx = can.Bus(interface="virtual", channel=channel)
    try:
        buf = FrameBuffer(8)
        msg = can.Message(arbitration_id=0x101, is_extended_id=False, data=buf)
        sent = []
        for value in range(3):
            buf[:] = bytes([value] * 8)
            tx.send(msg)
            sent.append(bytes(buf))
        got = [bytes(m.data) for m in iter(lambda: rx.recv(0.0), None)]
        assert got == sent
    finally:
        tx.shutdown()
        rx.shutdown()


def test_encode_builds_frame_buffers() -> None:
    codec = build_codecs(load_dbc())["MotorCmdA"]
    assert isinstance(codec.encode([1.0, -1.0], 3), FrameBuffer)


def test_a_tx_message_deep_copies_every_field_python_can_defines() -> None:
    """Every slot of can.Message gets a distinct value; the copy must carry each one (a slot a
    later python-can adds, and the copy forgets, fails here)."""
    values = {"timestamp": 12.5, "arbitration_id": 0x123, "is_extended_id": False,
              "is_remote_frame": False, "is_error_frame": True, "channel": "can7", "dlc": 8,
              "data": FrameBuffer(b"\x01\x02\x03\x04\x05\x06\x07\x08"), "is_fd": True,
              "is_rx": False, "bitrate_switch": True, "error_state_indicator": True}
    slots = set(can.Message.__slots__) - {"__weakref__"}
    assert slots == set(values)
    msg, plain = TxMessage(), can.Message()
    for name, value in values.items():
        setattr(msg, name, value)
        setattr(plain, name, value)
    dup = copy.deepcopy(msg)
    reference = copy.deepcopy(plain)          # python-can's own copy of the same fields
    assert type(dup) is can.Message
    for name, value in values.items():
        assert getattr(dup, name) == value == getattr(reference, name), name
    assert type(dup.data) is bytearray
    assert dup.data is not msg.data
    msg.data[0] = 0xFF
    assert dup.data[0] == 0x01       # later writes to the reused message do not reach the copy


def test_a_tx_message_with_an_object_channel_deep_copies_the_channel() -> None:
    channel = [7, 1]                 # a channel python-can allows that is not a plain value
    dup = copy.deepcopy(TxMessage(channel=channel))
    assert dup.channel == channel
    assert dup.channel is not channel
