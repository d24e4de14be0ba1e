"""The emulated slcan adapter (``hil/slcan.py``): its protocol byte by byte on the pty, python-can's
``slcan`` interface against it, and ``omr-hil slcan``'s command line.

The two-process run (firmware through the adapter to the emulated robot) is in
``tests/system/test_slcan_two_process.py``.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from hil.cli import main as hil_main
from hil.slcan import (
    FLAG_BUS_ERROR,
    FLAG_DATA_OVERRUN,
    SlcanPtyBus,
    btr_bitrate,
    decode_frame,
    encode_frame,
)

BITRATE = 500_000


@pytest.fixture(params=["lawicel"])
def adapter(request: pytest.FixtureRequest) -> Iterator[SlcanPtyBus]:
    bus = SlcanPtyBus(bus_bitrate=BITRATE, dialect=request.param)
    yield bus
    bus.shutdown()


class Host:
    """The host end of the pty, raw, as a terminal program would open the adapter."""

    def __init__(self, adapter: SlcanPtyBus) -> None:
        self.adapter = adapter
        self.fd = os.open(adapter.tty_path, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self.fd)
        self.on_bus: list[can.Message] = []

    def ask(self, command: str) -> bytes:
        """Send ``command`` + CR, let the adapter serve it, return every byte it answered.

        Frames the host put on the bus are collected in :attr:`on_bus` (the emulator's poll).
        """
        os.write(self.fd, command.encode() + b"\r")
        while (m := self.adapter.recv(timeout=0)) is not None:
            self.on_bus.append(m)
        return self.read(first_byte_s=0.5)

    def read(self, first_byte_s: float = 0.05) -> bytes:
        """What the adapter sent: waits ``first_byte_s`` for a first byte (a pty passes bytes
        on asynchronously), then reads until 50 ms pass without one."""
        out = b""
        wait = first_byte_s
        while select.select([self.fd], [], [], wait)[0]:
            out += os.read(self.fd, 4096)
            wait = 0.05
        return out

    def close(self) -> None:
        os.close(self.fd)


@pytest.fixture
def host(adapter: SlcanPtyBus) -> Iterator[Host]:
    h = Host(adapter)
    yield h
    h.close()


def frame(fid: int, data: bytes = b"", *, ext: bool = False, remote: bool = False,
          dlc: int | None = None) -> can.Message:
    return can.Message(arbitration_id=fid, is_extended_id=ext, is_remote_frame=remote,
                       data=None if remote else data, dlc=len(data) if dlc is None else dlc)


# -- the line format ----------------------------------------------------------------------------

@pytest.mark.parametrize(("msg", "line"), [
    (frame(0x181, bytes.fromhex("4e00470b00000000")), b"t18184E00470B00000000\r"),
    (frame(0x10, b""), b"t0100\r"),
    (frame(0x1ABCDEF0, b"\x01\x02", ext=True), b"T1ABCDEF020102\r"),
    (frame(0x123, remote=True, dlc=4), b"r1234\r"),
    (frame(0x12345, ext=True, remote=True, dlc=8), b"R000123458\r"),
])
def test_frames_encode_and_decode_as_slcan_lines(msg: can.Message, line: bytes) -> None:
    assert encode_frame(msg) == line
    back = decode_frame(line[:-1].decode())
    assert back is not None
    assert back.equals(msg, timestamp_delta=None)


@pytest.mark.parametrize("line", ["t12", "t1239", "t123200110", "t12310", "tXYZ0", "T1234567",
                                  "t8000", "T2000000000", "r12", "x1230", "t12310G", ""])
def test_malformed_frame_lines_decode_to_none(line: str) -> None:
    assert decode_frame(line) is None


def test_btr_registers_give_the_bitrate() -> None:
    assert btr_bitrate(0x00, 0x1C) == pytest.approx(500_000)      # SJA1000 at 8 MHz: 500 k
    assert btr_bitrate(0x03, 0x1C) == pytest.approx(125_000)


# -- the protocol, byte by byte (lawicel dialect: every command answered) -----------------------

def test_queries_answer_as_a_lawicel_adapter(host: Host) -> None:
    assert host.ask("V") == b"V1013\r"
    assert host.ask("v") == b"v0113\r"
    assert host.ask("N") == b"NOMR1\r"
    assert host.ask("F") == b"\a"                 # status only while open
    assert host.ask("Z0") == b"\r"
    assert host.ask("Z1") == b"\a"                # timestamps are not emulated
    assert host.ask("") == b"\r"                  # python-can sends an empty line
    assert host.ask("M00000000") == b"\a"         # acceptance filters: not emulated, refused
    assert host.adapter.stats.refused == 3


def test_open_close_and_bitrate_rules(host: Host) -> None:
    assert host.ask("S6") == b"\r"
    assert host.ask("S9") == b"\a"                # 83.3 k: python-can knows it, Lawicel's do not
    assert host.ask("O") == b"\r"
    assert host.adapter.is_open
    assert host.ask("O") == b"\a"                 # already open
    assert host.ask("S4") == b"\a"                # bitrate only while closed
    assert host.ask("C") == b"\r"
    assert host.ask("s001C") == b"\r"             # BTR for 500 k
    assert host.adapter.bitrate == pytest.approx(500_000)
    assert host.ask("L") == b"\r"
    assert host.adapter.listen_only
    assert host.ask("t1230") == b"\a"             # listen-only: no transmit
    assert host.ask("C") == b"\r"


def test_frames_go_both_ways_while_open(host: Host) -> None:
    adapter = host.adapter
    adapter.send(frame(0x181, bytes(8)))          # closed: not forwarded
    assert host.read() == b""
    assert host.ask("t1230") == b"\a"             # closed: the host cannot transmit
    assert host.ask("O") == b"\r"
    adapter.send(frame(0x181, bytes(range(8))))
    adapter.send(frame(0x1ABCDEF0, b"\xff", ext=True))
    assert host.read(first_byte_s=0.5) == b"t18180001020304050607\rT1ABCDEF01FF\r"
    assert host.ask("t0103000300") == b"z\r"
    assert host.ask("T000001232ABCD") == b"Z\r"
    assert host.ask("r1002") == b"z\r"
    assert [(m.arbitration_id, m.is_extended_id, m.is_remote_frame, bytes(m.data))
            for m in host.on_bus] == [
        (0x010, False, False, b"\x00\x03\x00"), (0x123, True, False, b"\xab\xcd"),
        (0x100, False, True, b"")]
    assert host.ask("t12") == b"\a"               # malformed
    st = adapter.stats
    assert (st.frames_to_host, st.frames_from_host, st.not_forwarded_closed) == (2, 3, 1)


def test_error_frames_are_not_forwarded(host: Host) -> None:
    assert host.ask("O") == b"\r"
    host.adapter.send(can.Message(is_error_frame=True, arbitration_id=0x4, data=bytes(8)))
    assert host.read() == b""
    assert host.adapter.stats.error_frames_dropped == 1


def test_a_wrong_bitrate_exchanges_nothing_and_flags_a_bus_error(host: Host) -> None:
    assert host.ask("S4") == b"\r"                # 125 k on a 500 k bus
    assert host.ask("O") == b"\r"
    host.adapter.send(frame(0x181, bytes(8)))
    assert host.read() == b""
    assert host.ask("t1230") == b"\a"
    assert host.ask("F") == f"F{FLAG_BUS_ERROR:02X}\r".encode()
    assert host.adapter.stats.bitrate_mismatch_drops == 2


def test_a_host_that_does_not_read_overflows_the_fifo(host: Host) -> None:
    """Frames beyond the pty's and the adapter's buffers are dropped and flagged, never
    blocking the emulator; C discards what was queued."""
    adapter = host.adapter
    assert host.ask("O") == b"\r"
    sent = 0
    while adapter.stats.overrun_drops == 0:
        adapter.send(frame(0x181, bytes(8)))
        sent += 1
        assert sent < 100_000, "the queue towards the host never filled"
    assert host.ask("C") == b"\r"                 # what was queued (pty and FIFO) is discarded
    assert host.read() == b""
    assert host.ask("O") == b"\r"
    assert host.ask("F") == f"F{FLAG_DATA_OVERRUN:02X}\r".encode()
    assert host.ask("F") == b"F00\r"              # cleared by reading them


@pytest.mark.parametrize("adapter", ["canable"], indirect=True)
def test_the_canable_dialect_answers_only_queries(host: Host) -> None:
    assert host.ask("S6") == b""
    assert host.ask("O") == b""
    assert host.ask("O") == b""                   # idempotent, as CANable's can_enable()
    assert host.ask("t0100") == b""
    assert host.ask("X") == b""                   # refused, silently
    assert host.ask("V") == b"V1013\r"
    assert host.ask("F") == b"F00\r"
    assert host.adapter.stats.refused == 1
    assert [m.arbitration_id for m in host.on_bus] == [0x010]


# -- python-can's slcan interface against the adapter -------------------------------------------

class Serving:
    """The emulator's side in a thread: polls the adapter and keeps what the host sent."""

    def __init__(self, adapter: SlcanPtyBus) -> None:
        self.adapter = adapter
        self.received: list[can.Message] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                m = self.adapter.recv(timeout=0)
            if m is not None:
                self.received.append(m)
            else:
                time.sleep(0.001)

    def send(self, msg: can.Message) -> None:
        with self._lock:
            self.adapter.send(msg)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


@pytest.mark.parametrize("dialect", ["canable", "lawicel"])
def test_python_can_slcan_talks_to_the_adapter(dialect: str) -> None:
    adapter = SlcanPtyBus(bus_bitrate=BITRATE, dialect=dialect)
    serving = Serving(adapter)
    host: Any = None
    try:
        host = can.Bus(interface="slcan", channel=adapter.tty_path, bitrate=BITRATE,
                       sleep_after_open=0)
        assert host.get_version(timeout=2) == (10, 13)
        assert host.get_serial_number(timeout=2) == "OMR1"
        assert adapter.is_open
        host.send(frame(0x101, bytes(range(8))))
        serving.send(frame(0x181, b"\x11" * 8))
        got = None
        end = time.monotonic() + 5
        while got is None and time.monotonic() < end:
            got = host.recv(timeout=0.1)
        assert got is not None
        assert (got.arbitration_id, bytes(got.data)) == (0x181, b"\x11" * 8)
        end = time.monotonic() + 5
        while not serving.received and time.monotonic() < end:
            time.sleep(0.01)
        assert [(m.arbitration_id, bytes(m.data)) for m in serving.received] == [
            (0x101, bytes(range(8)))]
        host.shutdown()
        host = None
        serving.stop()
        adapter.recv(timeout=0)                     # serve python-can's closing C
        assert not adapter.is_open
    finally:
        if host is not None:
            host.shutdown()
        serving.stop()
        adapter.shutdown()


def test_python_can_recv_returns_none_at_each_answer_line() -> None:
    """Why ``canable`` is the default dialect: with an adapter that answers every transmitted
    frame (USBtin, Lawicel CANUSB, CANable 2.0), python-can's ``recv(0)`` returns None at each
    answer even though frames follow, so a receive loop that drains "until None" stops once per
    frame it sent and falls behind the bus (seen with ``omr-fw run``: the motors' Enabled status
    arrived too late and Start was refused with MotorsNotEnabled)."""
    adapter = SlcanPtyBus(bus_bitrate=BITRATE, dialect="lawicel")
    host: Any = None
    try:
        host = can.Bus(interface="slcan", channel=adapter.tty_path, bitrate=BITRATE,
                       sleep_after_open=0)
        adapter.recv(timeout=0)          # serve python-can's opening: C, S6, O, ...
        wait_quiet(host)                 # its answers (one byte each) arrive, then drop them:
        host.flush()                     # python-can versions open with other command counts
        host.send(frame(0x101, bytes(8)))
        adapter.recv(timeout=0)          # answers z + CR
        adapter.send(frame(0x181, bytes(8)))
        wait_in_waiting(host, len(b"z\r") + len(b"t1818" + b"00" * 8 + b"\r"))
        assert host.recv(timeout=0) is None          # the answer line
        m = host.recv(timeout=0)                     # the frame behind it
        assert m is not None
        assert m.arbitration_id == 0x181
    finally:
        if host is not None:
            host.shutdown()
        adapter.shutdown()


def wait_quiet(host: Any, quiet_s: float = 0.1) -> None:
    """Until the host's tty has received nothing new for ``quiet_s`` (at most 5 s)."""
    end = time.monotonic() + 5
    seen, since = -1, time.monotonic()
    while time.monotonic() < end:
        now_waiting = host.serialPortOrig.in_waiting
        if now_waiting != seen:
            seen, since = now_waiting, time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            return
        time.sleep(0.001)


def wait_in_waiting(host: Any, n_bytes: int) -> None:
    """Until the host's tty holds ``n_bytes`` (a pty passes bytes on asynchronously)."""
    end = time.monotonic() + 5
    while host.serialPortOrig.in_waiting < n_bytes:
        assert time.monotonic() < end, f"{host.serialPortOrig.in_waiting} of {n_bytes} bytes"
        time.sleep(0.001)


# -- the link and the command line --------------------------------------------------------------

def test_link_points_at_the_pty_and_goes_with_the_adapter(tmp_path: Path) -> None:
    link = tmp_path / "ttyOMR0"
    link.symlink_to("/nonexistent")                 # a stale link from a killed run: replaced
    adapter = SlcanPtyBus(bus_bitrate=BITRATE, link=link)
    assert str(link.readlink()) == adapter.tty_path
    adapter.shutdown()
    assert not link.is_symlink()


def test_a_link_over_a_regular_file_is_refused(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "not-a-link"
    path.write_text("keep me")
    code = hil_main(["slcan", "--link", str(path), "--duration", "0.1"])
    err = capsys.readouterr().err
    assert code == 5
    assert err.startswith("error: cannot create the emulated adapter's terminal")
    assert str(path) in err
    assert path.read_text() == "keep me"


def test_a_frame_log_that_cannot_be_written_is_a_usage_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = hil_main(["slcan", "--frame-log", str(tmp_path / "no" / "such" / "dir.log"),
                     "--duration", "0.1"])
    err = capsys.readouterr().err
    assert code == 2
    assert "--frame-log" in err
    assert err.startswith("error: cannot log frames to this file")


@pytest.mark.parametrize("with_link", [False, True])
def test_the_frame_log_names_the_channel_the_host_opens(tmp_path: Path,
                                                        with_link: bool) -> None:
    link = tmp_path / "ttyOMR0" if with_link else None
    log = can.BufferedReader()
    adapter = SlcanPtyBus(bus_bitrate=BITRATE, link=link, listener=log, dialect="lawicel")
    host = Host(adapter)
    try:
        assert host.ask("O") == b"\r"
        adapter.send(frame(0x181, b"\x11"))          # towards the host
        host.ask("t1010")                            # from the host
        logged = [log.get_message(0.0) for _ in range(2)]
    finally:
        host.close()
        adapter.shutdown()
    device = str(link) if link is not None else adapter.tty_path
    channel = "".join(c for c in device if c.isalnum())
    assert channel.endswith("ttyOMR0" if with_link else device.rsplit("/", 1)[-1])
    assert [(m.arbitration_id, m.is_rx, m.channel) for m in logged if m is not None] == [
        (0x181, True, channel), (0x101, False, channel)]


def test_slcan_command_prints_the_terminal_first_and_the_adapter_counters_last(
        capsys: pytest.CaptureFixture[str]) -> None:
    code = hil_main(["slcan", "--duration", "0.2", "--plant", "ideal"])
    out = capsys.readouterr().out.splitlines()
    assert code == 0
    assert out[0].startswith("/dev/pts/")
    assert out[-2] == "final: motors disabled, setpoints in force [rad/s]: 0 0 0 0"
    assert out[-1].startswith("adapter: 0 frames to the host, 0 from it, 0 dropped")
