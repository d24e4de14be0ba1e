"""``omr-fw host`` on python-can's virtual bus, and how the bus settings are chosen.

These machines have no SocketCAN, so every bus here is ``virtual``: two buses on one channel in
one process see each other's frames. Frames are checked and built with cantools directly.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest
from can.interfaces import virtual
from cantools.autosar.end_to_end import apply_profile2_crc, check_profile2_crc

from omr_fw.busio import open_bus, resolve_bus
from omr_fw.config import BusConfig
from omr_fw.errors import BusError
from omr_fw.protocol.dbc import load_dbc

DB = load_dbc()
Cli = Callable[..., Any]


def ids_of(name: str) -> list[int]:
    msg = DB.get_message_by_name(name)
    return [int(x) for x in msg.dbc.attributes["E2E_DataIDs"].value.split(",")]


@pytest.fixture
def channel(request: pytest.FixtureRequest) -> str:
    """A virtual channel of its own per test."""
    return f"omr-test-{request.node.name}"


@pytest.fixture
def listener(channel: str) -> Iterator[can.BusABC]:
    with can.Bus(interface="virtual", channel=channel) as bus:
        yield bus


@pytest.fixture(autouse=True)
def no_python_can_config(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Tests must not pick up the machine's CAN_* variables or ~/.canrc."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setattr(can, "rc", {})


def received(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(timeout=0.05)) is not None:
        out.append(m)
    return out


# -- sending commands ----------------------------------------------------------------------


@pytest.mark.parametrize(("action", "code"), [("start", 1), ("stop", 2), ("estop", 3),
                                              ("reset", 4), ("heartbeat", 5),
                                              ("pause", 7), ("resume", 8), ("go-to-start", 9)])
def test_host_sends_a_protected_command(cli: Cli, listener: can.BusABC, channel: str,
                                        action: str, code: int) -> None:
    result = cli("host", action, "-i", "virtual", "-c", channel)
    assert result.code == 0, result.err
    frames = received(listener)
    expected = 2 if action == "estop" else 1  # estop is sent twice by default
    assert len(frames) == expected
    msg = DB.get_message_by_name("HostCommand")
    for k, m in enumerate(frames):
        assert m.arbitration_id == msg.frame_id
        assert not m.is_extended_id
        data = bytes(m.data)
        assert check_profile2_crc(data, ids_of("HostCommand")[data[1] & 15]) is True
        d = msg.decode(data, decode_choices=False)
        assert (d["Host_Command"], d["HostCommand_Counter"]) == (code, k)
    assert f"on virtual:{channel}" in result.out
    assert len(result.out.splitlines()) == expected


def test_host_counter_start_and_repeat(cli: Cli, listener: can.BusABC, channel: str) -> None:
    result = cli("host", "heartbeat", "-i", "virtual", "--bus", channel, "--counter", "14",
                 "--repeat", "3", "--interval", "0")
    assert result.code == 0, result.err
    counters = [m.data[1] & 15 for m in received(listener)]
    assert counters == [14, 15, 0]


@pytest.mark.parametrize(("args", "where"), [(("--counter", "16"), "flag --counter"),
                                             (("--counter", "-1"), "flag --counter"),
                                             (("--repeat", "-1"), "flag --repeat"),
                                             (("--interval", "-1"), "flag --interval")])
def test_host_flags_are_validated(cli: Cli, channel: str, args: tuple[str, ...],
                                  where: str) -> None:
    result = cli("host", "start", "-i", "virtual", "-c", channel, *args)
    assert result.code == 2
    assert result.err.startswith("error: ")
    assert where in result.err


def test_bus_from_config_file(cli: Cli, listener: can.BusABC, channel: str,
                              tmp_path: Path) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text(f'[bus]\ninterface = "virtual"\nchannel = "{channel}"\n')
    result = cli("host", "stop", "--config", str(cfg))
    assert result.code == 0, result.err
    assert len(received(listener)) == 1


# -- watching the firmware -----------------------------------------------------------------


def fw_frame(name: str, counter: int, **values: float) -> can.Message:
    msg = DB.get_message_by_name(name)
    data = {s.name: 0 for s in msg.signals} | values | {f"{name}_Counter": counter}
    payload = apply_profile2_crc(msg.encode(data, strict=True), ids_of(name)[counter])
    assert payload is not None
    return can.Message(arbitration_id=msg.frame_id, data=payload, is_extended_id=False)


def send_when_watched(channel: str, frames: list[can.Message]) -> threading.Thread:
    """Send ``frames`` once the watcher's bus has joined the channel (frames sent earlier
    would reach nobody)."""
    def run() -> None:
        with can.Bus(interface="virtual", channel=channel) as bus:
            deadline = time.monotonic() + 5.0
            while len(virtual.channels.get(channel, [])) < 2 and time.monotonic() < deadline:
                time.sleep(0.005)
            for m in frames:
                bus.send(m)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def test_watch_prints_one_line_per_frame(cli: Cli, channel: str) -> None:
    bad = fw_frame("FwStatus", 1, Fw_State=2)
    bad.data[4] ^= 0xFF
    frames = [
        fw_frame("FwStatus", 0, Fw_State=2, Fw_FaultCode=0, Fw_StartRefusal=0,
                 Fw_DbcVersion=4, Fw_Tick=1234),
        can.Message(arbitration_id=0x181, data=bytes(8), is_extended_id=False),  # not ours
        fw_frame("FwTelemetry", 0, Fw_PosErr=0.0123, Fw_HeadingErr=-0.5, Fw_Progress=45.5,
                 Fw_Overruns=2),
        bad,
        fw_frame("FwStatus", 1, Fw_State=9, Fw_FaultCode=0, Fw_StartRefusal=12,
                 Fw_DbcVersion=4, Fw_Tick=1244),
        fw_frame("FwPose", 0, Fw_PoseX=1.25, Fw_PoseY=-0.5, Fw_PosePhi=0.7854),
        fw_frame("FwVelocity", 0, Fw_Vx=0.2, Fw_Vy=-0.05, Fw_Omega=0.3),
    ]
    thread = send_when_watched(channel, frames)
    result = cli("host", "watch", "-i", "virtual", "-c", channel, "--count", "6",
                 "--timeout", "5")
    thread.join(5)
    assert result.code == 0, result.err
    assert result.out.splitlines() == [
        "FwStatus    state=Running fault=None refusal=None tick=1234 dbc=4",
        "FwTelemetry pos_err=0.0123 m heading_err=-0.500 deg progress=45.5 % overruns=2",
        "FwStatus    rejected: bad_crc",
        "FwStatus    state=GoingToStart fault=None refusal=StartTooFar tick=1244 dbc=4",
        "FwPose      x=1.250 m y=-0.500 m phi=0.7854 rad",
        "FwVelocity  vx=0.200 m/s vy=-0.050 m/s omega=0.300 rad/s",
    ]


def test_watch_times_out_on_a_silent_bus(cli: Cli, channel: str) -> None:
    started = time.monotonic()
    result = cli("host", "watch", "-i", "virtual", "-c", channel, "--timeout", "0.3")
    assert time.monotonic() - started < 3.0
    assert result.code == 5
    assert result.err.strip() == (f"error: no FwStatus/FwTelemetry frame for 0.3 s, "
                                  f"interface virtual, channel {channel}")


def test_watch_flags_are_validated(cli: Cli, channel: str) -> None:
    assert cli("host", "watch", "-i", "virtual", "-c", channel, "--count", "0").code == 2
    assert cli("host", "watch", "-i", "virtual", "-c", channel, "--timeout", "0").code == 2


# -- opening the bus -----------------------------------------------------------------------


def test_socketcan_failure_is_a_bus_error_with_a_hint(cli: Cli) -> None:
    """No SocketCAN here (no AF_CAN), or no such link where there is: both name what to do."""
    result = cli("host", "start", "-i", "socketcan", "-c", "vcanomrnone")
    assert result.code == 5
    assert "interface socketcan, channel vcanomrnone" in result.err
    assert "no SocketCAN" in result.err or "is vcanomrnone up?" in result.err
    assert "Traceback" not in result.err


def test_missing_serial_adapter_is_a_bus_error(cli: Cli) -> None:
    result = cli("host", "stop", "-i", "slcan", "-c", "/dev/ttyOMRnone")
    assert result.code == 5
    assert "interface slcan, channel /dev/ttyOMRnone" in result.err
    assert "adapter plugged in" in result.err


def test_unknown_interface_is_a_bus_error() -> None:
    with pytest.raises(BusError, match="unknown or unavailable") as info:
        open_bus("warp-drive", "x", None, BusConfig())
    assert info.value.where == "interface warp-drive, channel x"


def test_open_bus_virtual() -> None:
    bus = open_bus("virtual", "omr-open-test", 250000, BusConfig())
    try:
        assert isinstance(bus, can.BusABC)
    finally:
        bus.shutdown()


def test_settings_precedence_flag_config_python_can_default(
        monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = BusConfig(interface="", channel="vcan0", bitrate=500000)
    s = resolve_bus(None, None, None, cfg)
    assert (s.interface, s.channel, s.bitrate, s.source) == ("socketcan", "vcan0", 500000,
                                                            "default")
    monkeypatch.setenv("CAN_INTERFACE", "slcan")
    monkeypatch.setenv("CAN_CHANNEL", "/dev/ttyACM3")
    monkeypatch.setenv("CAN_BITRATE", "250000")
    s = resolve_bus(None, None, None, cfg)
    # python-can's settings travel together: its channel and bitrate, not [bus]'s defaults.
    assert (s.interface, s.channel, s.bitrate, s.source) == ("slcan", "/dev/ttyACM3", 250000,
                                                            "python-can configuration")
    s = resolve_bus(None, "/dev/ttyUSB0", 125000, cfg)
    assert (s.interface, s.channel, s.bitrate) == ("slcan", "/dev/ttyUSB0", 125000)
    cfg_virtual = BusConfig(interface="virtual", channel="bench", bitrate=1000000)
    s = resolve_bus(None, None, None, cfg_virtual)
    assert (s.interface, s.channel, s.bitrate, s.source) == ("virtual", "bench", 1000000,
                                                            "[bus] interface")
    s = resolve_bus("socketcan", None, None, cfg_virtual)
    assert (s.interface, s.channel, s.source) == ("socketcan", "bench", "flag -i")


def test_python_can_config_file_is_read(monkeypatch: pytest.MonkeyPatch,
                                        tmp_path: Path) -> None:
    (tmp_path / ".canrc").write_text("[default]\ninterface = virtual\nchannel = fromfile\n"
                                     "receive_own_messages = True\n")
    s = resolve_bus(None, None, None, BusConfig())
    assert (s.interface, s.channel, s.source) == ("virtual", "fromfile",
                                                  "python-can configuration")
    assert s.extra == {"receive_own_messages": True}
    bus = open_bus(None, None, None, BusConfig())
    try:
        bus.send(can.Message(arbitration_id=1, data=b"\x01", is_extended_id=False))
        assert bus.recv(timeout=1.0) is not None  # receive_own_messages was passed on
    finally:
        bus.shutdown()


def test_bad_bitrate_flag_is_a_bus_error() -> None:
    with pytest.raises(BusError, match="bitrate must be positive"):
        resolve_bus("virtual", "x", 0, BusConfig())
