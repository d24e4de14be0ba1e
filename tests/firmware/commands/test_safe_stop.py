"""``omr-fw safe-stop`` on python-can's virtual bus, checked by an independent decoder.

What arrives is decoded with cantools straight from ``dbc/omr.dbc`` and its E2E CRC recomputed
with ``cantools.autosar.end_to_end.compute_profile2_crc`` (data ID = ``E2E_DataIDs[counter]``),
not with the firmware's codec; and the emulator's motor controllers (``hil``) show that the
repeats get a stop through a counter check that rejects a new sender's first frame.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import can
import cantools
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc

from omr_fw.commands.safe_stop import DEFAULT_REPEAT, INTERVAL_S, send_safe_stop
from omr_fw.protocol import motor_link
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.omr_motors import Frame, OmrMotorLink

DBC_PATH = Path(__file__).resolve().parents[3] / "dbc" / "omr.dbc"
_channels = itertools.count()


@pytest.fixture(scope="module")
def ref_db() -> Any:
    return cantools.database.load_file(str(DBC_PATH))


@pytest.fixture
def channel() -> str:
    return f"omr-safe-stop-test-{next(_channels)}"


def drain(bus: Any) -> list[Any]:
    out = []
    while (msg := bus.recv(timeout=0.2)) is not None:
        out.append(msg)
    return out


def check_frame(db: Any, msg: Any) -> tuple[str, int, dict[str, float]]:
    """Decode with cantools and verify the E2E CRC independently; (name, counter, signals)."""
    m = db.get_message_by_frame_id(msg.arbitration_id)
    data = bytes(msg.data)
    assert not msg.is_extended_id
    assert len(data) == m.length
    counter = data[1] & 0x0F
    data_ids = [int(x) for x in m.dbc.attributes["E2E_DataIDs"].value.split(",")]
    assert data[0] == compute_profile2_crc(data, data_ids[counter]), m.name
    values = m.decode(data, decode_choices=False, scaling=True)
    assert values[f"{m.name}_Counter"] == counter
    return m.name, counter, values


def safe_stop_on(cli: Any, channel: str, *flags: str) -> tuple[Any, list[Any]]:
    """``omr-fw safe-stop -i virtual -c channel *flags``: its result and the frames it sent."""
    rx = can.Bus(interface="virtual", channel=channel)
    try:
        res = cli("safe-stop", "-i", "virtual", "-c", channel, *flags)
        msgs = drain(rx)
    finally:
        rx.shutdown()
    return res, msgs


def test_cli_sends_zero_setpoints_and_disable_on_a_virtual_bus(cli: Any, ref_db: Any,
                                                               channel: str) -> None:
    res, msgs = safe_stop_on(cli, channel, "--repeat", "4")
    assert res.code == 0, res.err
    assert "sent 4 times (12 frames)" in res.err
    frames = [check_frame(ref_db, m) for m in msgs]
    assert [name for name, _, _ in frames] == ["MotorCmdA", "MotorCmdB", "MotorEnable"] * 4
    for k in range(4):
        (_, ca, a), (_, cb, b), (_, ce, e) = frames[3 * k:3 * k + 3]
        assert ca == cb == ce == k          # one counter per set; each message counts by one
        assert a["W1_SpeedCmd"] == a["W2_SpeedCmd"] == 0
        assert b["W3_SpeedCmd"] == b["W4_SpeedCmd"] == 0
        assert e["Motor_Enable"] == 0
        assert e["Motor_ClearFault"] == 0
    starts = [msgs[3 * k].timestamp for k in range(4)]
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    assert all(g >= 0.8 * INTERVAL_S for g in gaps), gaps


class ClearingLink(OmrMotorLink):
    """A backend told apart on the bus: its disarm frame also asks to clear the faults."""

    def disarm_frames(self, *, clear_fault: bool = False, estop: bool = False) -> tuple[Frame]:
        return super().disarm_frames(clear_fault=True, estop=estop)


def test_the_configured_motor_protocol_builds_the_frames(cli: Any, ref_db: Any, channel: str,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(motor_link.BACKENDS, "omr", (__name__, ClearingLink.__name__))
    res, msgs = safe_stop_on(cli, channel, "--repeat", "1")
    assert res.code == 0, res.err
    (_, _, _), (_, _, _), (name, _, e) = [check_frame(ref_db, m) for m in msgs]
    assert name == "MotorEnable"
    assert (e["Motor_Enable"], e["Motor_ClearFault"]) == (0, 1)


def test_cli_default_repeat(cli: Any, ref_db: Any, channel: str) -> None:
    rx = can.Bus(interface="virtual", channel=channel)
    try:
        res = cli("safe-stop", "--interface", "virtual", "--bus", channel)
        msgs = drain(rx)
    finally:
        rx.shutdown()
    assert res.code == 0, res.err
    assert len(msgs) == 3 * DEFAULT_REPEAT
    assert {check_frame(ref_db, m)[0] for m in msgs} == {"MotorCmdA", "MotorCmdB", "MotorEnable"}


def test_a_broken_config_does_not_stop_the_stop(cli: Any, tmp_path: Path,
                                                channel: str) -> None:
    bad = tmp_path / "robot.toml"
    bad.write_text("[bus\n")
    res, msgs = safe_stop_on(cli, channel, "--config", str(bad), "--repeat", "1")
    assert res.code == 0
    assert "warning: the configuration does not load" in res.err
    assert len(msgs) == 3


def test_repeat_must_be_positive(cli: Any) -> None:
    res = cli("safe-stop", "-i", "virtual", "-c", "unused", "--repeat", "0")
    assert res.code == 2
    assert "--repeat must be 1..1000, got 0" in res.err


def test_an_unknown_interface_is_a_bus_error(cli: Any) -> None:
    res = cli("safe-stop", "-i", "no-such-interface", "-c", "x")
    assert res.code == 5
    assert res.err.startswith("error: cannot open the CAN bus")


class FlakyBus:
    """Records what is sent; the sends numbered in ``fail`` raise as a full queue does."""

    def __init__(self, fail: set[int] | None = None) -> None:
        self.fail = fail or set()
        self.sent: list[Any] = []
        self.n = 0

    def send(self, msg: Any, timeout: float | None = None) -> None:
        self.n += 1
        if self.n in self.fail:
            raise can.CanOperationError("Transmit buffer full [Error Code 105]")
        self.sent.append(msg)


def test_send_failures_are_counted_and_the_rounds_go_on(ref_db: Any) -> None:
    bus = FlakyBus(fail={1, 5})
    sleeps: list[float] = []
    report = send_safe_stop(bus, OmrMotorLink(load_dbc()), 3, sleep=sleeps.append)
    assert (report.sent, report.failed) == (7, 2)
    assert "Transmit buffer full" in report.last_error
    assert sleeps == [INTERVAL_S, INTERVAL_S]
    names = [check_frame(ref_db, m)[0] for m in bus.sent]
    assert names == ["MotorCmdB", "MotorEnable", "MotorCmdA", "MotorEnable", "MotorCmdA",
                     "MotorCmdB", "MotorEnable"]


def _controllers(db: Any) -> Any:
    from hil.controllers import MotorControllers
    from hil.motors import WheelDrive

    drives = tuple(WheelDrive(0.0, 0.0, 0.0) for _ in range(4))
    return MotorControllers(db, drives, timeout_ns=10**9, max_delta=2)


def _enabled_by_a_dead_firmware(db: Any) -> Any:
    """Motor controllers enabled at 5 rad/s by a sender whose counters stopped at 8."""
    mc = _controllers(db)
    old = OmrMotorLink(load_dbc())
    t = 0
    for _ in range(9):
        t += 10_000_000
        for fid, data in (old.enable_frame(enabled=True), *old.setpoint_frames([5.0] * 4)):
            mc.on_frame(t, fid, bytes(data))
    assert mc.enabled
    assert mc.setpoints_wheel_rad_s == (5.0, 5.0, 5.0, 5.0)
    return mc


@pytest.mark.parametrize(("repeat", "stopped"), [(1, False), (2, True), (DEFAULT_REPEAT, True)])
def test_repeats_get_through_a_motors_counter_check(ref_db: Any, repeat: int,
                                                    stopped: bool) -> None:
    mc = _enabled_by_a_dead_firmware(ref_db)
    bus = FlakyBus()
    send_safe_stop(bus, OmrMotorLink(load_dbc()), repeat, sleep=lambda _s: None)
    t = 10**9
    for msg in bus.sent:
        t += 1_000_000
        mc.on_frame(t, msg.arbitration_id, bytes(msg.data))
    assert mc.stats.rejected["wrong_sequence"] == 3    # the first frame of each message
    assert mc.stats.rejected["crc"] == 0
    assert (not mc.enabled) is stopped
    if stopped:
        assert mc.setpoints_wheel_rad_s == (0.0, 0.0, 0.0, 0.0)


def test_a_repeat_no_burst_needs_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    """``--repeat 10**400`` would send for ever: a safe stop is a burst of at most 1000 rounds."""
    from omr_fw.cli import main

    assert main(["safe-stop", "-i", "virtual", "--repeat", str(10**400)]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("error: --repeat must be")
