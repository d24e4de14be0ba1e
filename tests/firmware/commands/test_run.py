"""``omr-fw run``: every way it stops leaves zero setpoints and disabled motors on the bus."""

from __future__ import annotations

import signal
from pathlib import Path

import can
import pytest

from tests.support.fw_process import (
    assert_safe_stop,
    records,
    start_child,
    wait_running,
)


@pytest.fixture(scope="module")
def tables_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from omr_fw.cli import main
    path = tmp_path_factory.mktemp("tables") / "t.omrt"
    assert main(["bake-tables", "-o", str(path)]) == 0
    return path


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_leaves_zero_setpoints_and_disable(tables_path: Path, tmp_path: Path,
                                                  sig: signal.Signals) -> None:
    out = tmp_path / "frames.json"
    child = start_child(tables_path, out)
    wait_running(child, 2.5)
    child.send_signal(sig)
    _, err = child.communicate(timeout=30)
    assert child.returncode == 0, err
    assert "stopped at tick" in err
    assert_safe_stop(records(out))
    assert out.with_suffix(".csv").exists()            # the black box was written


def test_exception_leaves_zero_setpoints_and_disable(tables_path: Path, tmp_path: Path) -> None:
    out = tmp_path / "frames.json"
    child = start_child(tables_path, out, "150")        # 1.5 s in: running
    _, err = child.communicate(timeout=60)
    assert child.returncode != 0
    assert "injected failure in the tick" in err
    assert_safe_stop(records(out))


def test_run_without_tables_names_the_bake_command(cli, tmp_path: Path) -> None:
    res = cli("run", "-i", "virtual", "-c", "x", "--tables", str(tmp_path / "none.omrt"))
    assert res.code == 3
    assert "omr-fw bake-tables" in res.err
    assert "none.omrt" in res.err


def test_run_with_default_tables_missing(cli, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("OMR_FW_TABLES", str(tmp_path / "default.omrt"))
    res = cli("run", "-i", "virtual", "-c", "x")
    assert res.code == 3
    assert "omr-fw bake-tables" in res.err


def test_run_refuses_tables_for_another_rate(cli, tables_path: Path) -> None:
    res = cli("run", "-i", "virtual", "-c", "x", "--tables", str(tables_path),
              "--set", "controller.rate_hz=50")
    assert res.code == 3
    assert "100 Hz" in res.err
    assert "50 Hz" in res.err


def test_run_on_socketcan_without_af_can_is_a_clear_error(cli, tables_path: Path) -> None:
    import socket
    if hasattr(socket, "AF_CAN"):
        try:
            s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
            s.close()
            pytest.skip("this machine has SocketCAN")
        except OSError:
            pass
    res = cli("run", "--bus", "vcan0", "--tables", str(tables_path))
    assert res.code == 5
    assert res.err.startswith("error: ")
    assert "vcan0" in res.err
    assert "Traceback" not in res.err


def test_bad_duration_flag(cli, tables_path: Path) -> None:
    res = cli("run", "-i", "virtual", "-c", "x", "--tables", str(tables_path), "--duration=-1")
    assert res.code == 2
    assert "--duration" in res.err


def test_a_bus_that_fails_to_close_is_reported_not_raised(
        capsys: pytest.CaptureFixture[str]) -> None:
    """An unplugged serial adapter: python-can's slcan shutdown cannot write its close command.
    The safe stop went out before; the exit must not end in a traceback."""
    from omr_fw.commands.run import _close_bus

    class Unplugged:
        def shutdown(self) -> None:
            raise can.CanOperationError("Could not write to serial device")

    _close_bus(Unplugged())
    assert "warning: closing the bus failed (Could not write to serial device)" in \
        capsys.readouterr().err


def test_the_stop_line_names_rejections_by_reason_and_the_overruns() -> None:
    """A counter jump (one wrong_sequence, then one syncing frame) and a corrupt frame (bad_crc)
    fed to a real firmware's inbox, and receive errors of the bus: the stop line lists each
    reason with its count, the other counts, the overruns once, and
    tests/support/realbus.py reads every field back."""
    import uuid

    from omr_fw.bake import bake
    from omr_fw.commands.run import stop_line
    from omr_fw.config import load_config
    from omr_fw.runtime.firmware import Firmware
    from tests.support.fake_nodes import encode
    from tests.support.realbus import counts_of, parse_stop_line

    cfg = load_config(None, ["controller.rate_hz=10"])
    bus = can.Bus(interface="virtual", channel=f"stop-{uuid.uuid4().hex}")
    try:
        fw = Firmware(cfg, bake(cfg), bus)
        wheel = fw.db.get_message_by_name("WheelFb1")
        frames = [encode(wheel, {"W1_Status": 1, "W1_Speed": 0, "W1_Position": 0}, c)
                  for c in (0, 1, 5, 6, 7)]
        frames.append(bytes([frames[-1][0] ^ 0xFF]) + frames[-1][1:])
        for data in frames:
            fw.inbox.feed(can.Message(arbitration_id=wheel.frame_id, is_extended_id=False,
                                      data=data), 0)
        fw.inbox.counters["recv_error"] = 2       # as Firmware._receive counts them
        fw.ticks_skipped = 4
        line = stop_line(fw, 4)
    finally:
        bus.shutdown()
    assert "received frames rejected 3 (bad_crc 1, wrong_sequence 1, syncing 1)" in line, line
    assert ", overruns 4, frames sent " in line, line
    assert "skipped" not in line, line
    stop = parse_stop_line(line)
    assert stop is not None, line
    assert (stop["tick"], stop["overruns"], stop["rejected"]) == ("-1", "4", "3")
    assert counts_of(stop["reasons"]) == {"bad_crc": 1, "wrong_sequence": 1, "syncing": 1}
    assert counts_of(stop["extra"]) == {"recv_error": 2}
