"""Receive filters of ``omr-fw run --kernel-filter``: which IDs, and that python-can applies them.

The kernel side (SocketCAN's ``CAN_RAW_FILTER``) is tested on vcan0 in
``tests/system/test_socketcan.py``; here the filter list itself and python-can's user-space
filtering on the virtual bus.
"""

from __future__ import annotations

import uuid
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import can
import pytest

from omr_fw.bake import bake
from omr_fw.busio import (
    describe_filters,
    firmware_rx_filters,
    firmware_rx_ids,
    open_bus,
    rx_pending_probe,
)
from omr_fw.config import Config, load_config
from omr_fw.errors import ProtocolError
from omr_fw.protocol.dbc import load_dbc
from omr_fw.runtime.firmware import Firmware


def test_the_filter_passes_exactly_what_the_dbc_addresses_to_the_firmware() -> None:
    ids = firmware_rx_ids(load_dbc())
    # HostCommand, HostVelocity, WheelFb, Pose
    assert ids == (0x010, 0x011, 0x181, 0x182, 0x183, 0x184, 0x191, 0x192)
    assert firmware_rx_filters(load_dbc()) == [
        {"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids]


def test_the_filter_ids_are_the_ids_the_firmware_consumes() -> None:
    """The DBC's receivers and the firmware's receivers agree: a new motor protocol module
    consuming other IDs would have to be reflected in the DBC (or this filter drops its
    feedback). HostVelocity is consumed with velocity mode on; off, it passes the filter and is
    counted unhandled."""
    cfg = load_config(None, ["controller.rate_hz=10", "drive.velocity_mode=true"])
    bus = can.Bus(interface="virtual", channel=f"flt-{uuid.uuid4().hex}")
    try:
        fw = Firmware(cfg, bake(cfg), bus)
        assert fw.vel_rx is not None
        consumed = {*fw.motors.frame_ids, *fw.pose_rx.frame_ids, *fw.host_rx.frame_ids,
                    *fw.vel_rx.frame_ids}
    finally:
        bus.shutdown()
    assert consumed == set(firmware_rx_ids(fw.db))


def test_a_dbc_without_firmware_receivers_is_refused() -> None:
    msg = SimpleNamespace(frame_id=0x100, is_extended_frame=False, receivers={"MC1"})
    with pytest.raises(ProtocolError, match="no standard frame is received by node Firmware"):
        firmware_rx_ids(SimpleNamespace(messages=[msg]))


def test_open_bus_applies_the_filters_from_the_first_frame() -> None:
    channel = f"flt-{uuid.uuid4().hex}"
    sender = can.Bus(interface="virtual", channel=channel)
    filters = firmware_rx_filters(load_dbc())
    bus = open_bus("virtual", channel, None, Config().bus, filters)
    try:
        for fid, ext in ((0x123, False), (0x181, True), (0x300, False), (0x181, False),
                         (0x010, False)):
            sender.send(can.Message(arbitration_id=fid, is_extended_id=ext, data=bytes(8)))
        got = []
        while (m := bus.recv(timeout=0.05)) is not None:
            got.append((m.arbitration_id, m.is_extended_id))
        assert got == [(0x181, False), (0x010, False)]
        assert describe_filters(bus, filters) == (
            "8 IDs (0x010, 0x011, 0x181, 0x182, 0x183, 0x184, 0x191, 0x192), in python-can "
            "(user space)")
    finally:
        bus.shutdown()
        sender.shutdown()


def test_open_bus_without_filters_receives_everything() -> None:
    channel = f"flt-{uuid.uuid4().hex}"
    sender = can.Bus(interface="virtual", channel=channel)
    bus = open_bus("virtual", channel, None, Config().bus)
    try:
        sender.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes(8)))
        m = bus.recv(timeout=1.0)
        assert m is not None
        assert m.arbitration_id == 0x123
    finally:
        bus.shutdown()
        sender.shutdown()


@pytest.fixture(scope="module")
def tables(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from omr_fw.cli import main
    path = tmp_path_factory.mktemp("tables") / "t.omrt"
    assert main(["bake-tables", "-o", str(path)]) == 0
    return path


@pytest.mark.parametrize(("flag", "expected"), [
    ("--kernel-filter", ("receive filter: 8 IDs (0x010, 0x011, 0x181, 0x182, 0x183, 0x184, "
                         "0x191, 0x192), in python-can (user space)")),
    ("--no-kernel-filter", "receive filter: none")])
def test_run_reports_the_receive_filter(cli: Any, tables: Path, tmp_path: Path, flag: str,
                                        expected: str) -> None:
    res = cli("run", "-i", "virtual", "-c", f"flt-{uuid.uuid4().hex}", "--tables", str(tables),
              "--duration", "0.05", "--blackbox", str(tmp_path / "bb.csv"), flag)
    assert res.code == 0, res.err
    assert [ln.strip() for ln in res.err.splitlines() if "receive filter" in ln] == [expected]


def test_the_pending_probe_exists_only_for_serial_adapters_and_reads_in_waiting() -> None:
    """Lawicel-type slcan adapters answer every sent frame; recv(0) returns None at the answer
    with frames behind it, so the firmware asks the serial port whether bytes still wait."""
    bus = can.Bus(interface="virtual", channel=f"probe-{uuid.uuid4()}")
    try:
        assert rx_pending_probe(bus) is None          # virtual, socketcan: None means empty
    finally:
        bus.shutdown()
    port = SimpleNamespace(in_waiting=0)
    probe = rx_pending_probe(SimpleNamespace(serialPortOrig=port))  # type: ignore[arg-type]
    assert probe is not None
    assert probe() is False
    port.in_waiting = 12
    assert probe() is True

    # python-can 4.1 drains the port into its own line buffer and hands out one line a call
    old_style = SimpleNamespace(serialPortOrig=SimpleNamespace(in_waiting=0),
                                _buffer=bytearray(b"t1818" + b"00" * 8 + b"\r"))
    probe_old = rx_pending_probe(old_style)  # type: ignore[arg-type]
    assert probe_old is not None
    assert probe_old() is True
    old_style._buffer = bytearray(b"t18180")      # half a line: nothing to read yet
    assert probe_old() is False

    class Gone:
        @property
        def in_waiting(self) -> int:
            raise OSError("device reports readiness to read but returned no data")
    gone = rx_pending_probe(SimpleNamespace(serialPortOrig=Gone()))  # type: ignore[arg-type]
    assert gone is not None
    assert gone() is False                            # the next recv reports the error


def _feedback_frame(db: Any, wheel: int, counter: int) -> can.Message:
    """An E2E-valid WheelFb<wheel> frame (the firmware's own codec is not used to build it)."""
    from tests.support.fake_nodes import encode
    msg = db.get_message_by_name(f"WheelFb{wheel}")
    data = encode(msg, {f"W{wheel}_Status": 1}, counter)
    return can.Message(arbitration_id=msg.frame_id, is_extended_id=False, data=data)


@pytest.mark.parametrize("foreign_per_frame", [1, 5])
def test_the_drain_reads_past_frames_the_software_filter_drops(foreign_per_frame: int) -> None:
    """python-can's recv(0) returns None at the first frame its user-space filter drops; the
    drain must not take that for an empty queue. Frames of other nodes (IDs the filter drops)
    sit between the wheel feedback frames: every feedback frame is read in the one tick."""
    import cantools

    from omr_fw.protocol.dbc import default_dbc_path
    cdb = cantools.database.load_file(str(default_dbc_path()))
    cfg = load_config(None, ["controller.rate_hz=10"])
    channel = f"drain-{uuid.uuid4().hex}"
    sender = can.Bus(interface="virtual", channel=channel)
    bus = open_bus("virtual", channel, None, cfg.bus, firmware_rx_filters(load_dbc()))
    try:
        fw = Firmware(cfg, bake(cfg), bus)
        for wheel in (1, 2, 3, 4):
            for j in range(foreign_per_frame):
                sender.send(can.Message(arbitration_id=0x300 + j, is_extended_id=False,
                                        data=bytes(8)))
            sender.send(_feedback_frame(cdb, wheel, 0))
        fw.tick(0)
        assert fw.motors.rx_tick == [0, 0, 0, 0]
        assert fw.inbox.accepted_total == 4
    finally:
        bus.shutdown()
        sender.shutdown()


def test_the_drain_stays_bounded_by_max_frames_per_tick_while_the_filter_drops() -> None:
    """Frames the filter drops still cost receive calls: a flood of them cannot hold the loop."""
    cfg = load_config(None, ["controller.rate_hz=10", "runtime.max_frames_per_tick=8"])
    channel = f"drain-{uuid.uuid4().hex}"
    sender = can.Bus(interface="virtual", channel=channel)
    bus = open_bus("virtual", channel, None, cfg.bus, firmware_rx_filters(load_dbc()))
    try:
        fw = Firmware(cfg, bake(cfg), bus)
        for _ in range(20):
            sender.send(can.Message(arbitration_id=0x300, is_extended_id=False, data=bytes(8)))
        fw.tick(0)
        assert bus.queue.qsize() == 20 - 8      # type: ignore[attr-defined]
    finally:
        bus.shutdown()
        sender.shutdown()
