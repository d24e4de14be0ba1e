"""FrameBuffer: a bytearray whose deep copy is a plain, independent copy of its bytes."""

from __future__ import annotations

import copy

import can

from omr_fw.protocol.codec import build_codecs
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.frame_buffer import FrameBuffer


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
