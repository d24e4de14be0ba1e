"""Own frames handed back by the bus: python-can's ``is_rx`` mark, and exact copies on buses
that hand them back unmarked (udp_multicast, tested in a namespace in
tests/system/test_udp_multicast.py)."""

from __future__ import annotations

import uuid

import can

from omr_fw.bake import bake
from omr_fw.config import load_config
from omr_fw.protocol.own_echo import OwnEchoes
from omr_fw.runtime.firmware import Firmware


def test_each_send_explains_one_echo_and_nothing_else() -> None:
    echoes = OwnEchoes([0x101], depth=4)
    frame = bytearray(b"\x11\x02\x00\x00\x00\x00\x00\x00")
    echoes.note(0x101, frame)
    frame[0] = 0x99                             # the caller's buffer is reused
    assert not echoes.take(0x101, bytes(8))     # not a copy of what was sent
    assert not echoes.take(0x102, b"\x11\x02" + bytes(6))   # not an ID this process sends
    assert echoes.take(0x101, b"\x11\x02" + bytes(6))
    assert not echoes.take(0x101, b"\x11\x02" + bytes(6))   # a second copy is someone else's
    assert echoes.echoes == 1


def test_frames_python_can_marks_as_our_own_are_not_another_nodes() -> None:
    """``receive_own_messages=True`` (a python-can configuration may set it): the copies come
    back with ``is_rx = False`` and must not fault BadFrames."""
    cfg = load_config(None, ["controller.rate_hz=10"])
    bus = can.Bus(interface="virtual", channel=f"own-{uuid.uuid4().hex}",
                  receive_own_messages=True)
    try:
        fw = Firmware(cfg, bake(cfg), bus)
        for k in range(3):
            fw.tick(k)
        assert fw.own_id_frames == 0
        assert fw.inbox.counters["own_echo"] >= 2 * 3
        assert fw.inbox.rejected_total == 0
    finally:
        bus.shutdown()


def test_is_rx_false_marks_own_frames_only_where_the_bus_returns_them() -> None:
    """python-can's SocketCAN sets ``is_rx = False`` on every frame sent from this host, so on
    vcan0 another process's frames arrive so marked: only a bus opened with
    ``receive_own_messages`` makes the flag mean "ours"."""
    from omr_fw.busio import marks_own_frames

    class SocketcanLike:
        def __init__(self, *, own: bool) -> None:
            self._init_parameters = {"receive_own_messages": own}

    assert not marks_own_frames(SocketcanLike(own=False))  # type: ignore[arg-type]
    assert marks_own_frames(SocketcanLike(own=True))  # type: ignore[arg-type]
    assert not marks_own_frames(can.Bus(interface="virtual", channel="own-marks"))
    assert marks_own_frames(can.Bus(interface="virtual", channel="own-marks2",
                                    receive_own_messages=True))
