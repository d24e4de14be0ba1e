"""``omr-hil``: the emulator alone on a virtual bus in real time, and its error paths."""

from __future__ import annotations

import subprocess
import sys
import threading
import uuid
from pathlib import Path

import can
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc

from hil.cli import main
from hil.commands._realtime import nominal_start_pose
from hil.e2e import data_ids
from omr_fw.config import Config
from omr_fw.protocol.dbc import load_dbc
from tests.support.scripted_firmware import ScriptedFirmware


def _drive(channel: str, stop: threading.Event) -> None:
    """A firmware in another thread: a set every 10 ms and an enable every 50 ms (wall time).

    The enable repeats (as the firmware's does) because the emulator's bus may not be open yet.
    """
    bus = can.Bus(interface="virtual", channel=channel)
    fw = ScriptedFirmware(bus, load_dbc())
    try:
        k = 0
        while not stop.wait(0.01):
            if k % 5 == 0:
                fw.enable()
            fw.send_set((10.0, 10.0, 10.0, 10.0))
            k += 1
    finally:
        bus.shutdown()


def test_emulate_on_a_virtual_bus_in_real_time(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    channel = f"hil-cli-{uuid.uuid4().hex}"
    listener = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()
    driver = threading.Thread(target=_drive, args=(channel, stop))
    log = tmp_path / "truth.csv"
    driver.start()
    try:
        code = main(["emulate", "-i", "virtual", "--bus", channel, "--plant", "ideal",
                     "--duration", "0.3", "--truth-log", str(log), "--seed", "4"])
    finally:
        stop.set()
        driver.join()
    frames = []
    while (m := listener.recv(timeout=0)) is not None:
        frames.append(m)
    listener.shutdown()
    out = capsys.readouterr()
    assert code == 0, out.err
    db = load_dbc()
    names = [db.get_message_by_frame_id(m.arbitration_id).name for m in frames
             if m.arbitration_id >= 0x180]
    for name in ("WheelFb1", "WheelFb2", "WheelFb3", "WheelFb4", "PoseA", "PoseB"):
        assert 25 <= names.count(name) <= 32, name  # every 10 ms for 0.3 s
    for m in frames:
        if m.arbitration_id >= 0x180:
            msg = db.get_message_by_frame_id(m.arbitration_id)
            data = bytes(m.data)
            assert data[0] == compute_profile2_crc(data, data_ids(msg)[data[1] & 0xF])
    assert "sets_applied:" in out.out
    rows = log.read_text().splitlines()
    assert rows[0].startswith("t_s,x_m,y_m,phi_rad")
    assert len(rows) >= 25
    assert float(rows[-1].split(",")[1]) > 0.0  # the driver's sets moved the robot


def test_no_socketcan_here_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["emulate", "-i", "socketcan", "--bus", "vcan0", "--duration", "0.1"])
    err = capsys.readouterr().err
    assert code == 5
    assert err.startswith("error: ")
    assert "SocketCAN" in err
    assert err.rstrip().endswith("interface socketcan, channel vcan0")
    assert "Traceback" not in err


def test_unknown_interface_names_interface_and_channel(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["emulate", "-i", "nosuch", "--bus", "x", "--duration", "0.1"]) == 5
    assert capsys.readouterr().err.rstrip().endswith("interface nosuch, channel x")


def test_bad_plant_file_names_file_and_key(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    plant = tmp_path / "p.toml"
    plant.write_text("[plant]\nmotor_lag_s = -1\n")
    assert main(["emulate", "-i", "virtual", "--bus", "x", "--plant", str(plant)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: must be at least 0")
    assert err.rstrip().endswith(f"{plant}: plant.motor_lag_s")


def test_timeout_too_short_for_the_rate(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["emulate", "-i", "virtual", "--bus", "x", "--rate", "50",
                 "--set", "plant.motor_timeout_s=0.03"])
    assert code == 2
    assert capsys.readouterr().err.rstrip().endswith(
        "plant default with --set: plant.motor_timeout_s")


def test_error_exit_from_the_installed_entry_point() -> None:
    proc = subprocess.run([sys.executable, "-m", "hil.cli", "emulate", "-i", "socketcan",
                           "--bus", "vcan0"], capture_output=True, text=True, check=False,
                          timeout=60)
    assert proc.returncode == 5
    assert proc.stderr.count("\n") == 1
    assert proc.stderr.startswith("error: this machine has no SocketCAN")


def test_plant_list_and_show(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plant", "--list"]) == 0
    listed = capsys.readouterr().out
    for key in ("motor_lag_s", "wheel_slip", "motor_timeout_s", "pose_delay_s"):
        assert key in listed
    assert main(["plant", "--plant", "ideal", "--rate", "10"]) == 0
    shown = capsys.readouterr().out
    assert shown.startswith("[plant]\nmotor_lag_s = 0.0")
    assert "automatic: 1 s" in shown


def test_nominal_start_is_the_path_start_heading_along_it() -> None:
    assert nominal_start_pose(Config()) == (0.0, 0.0, 0.0)  # A1 = (0, 0), A2 = (6.5, 0)


def test_bad_duration_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["emulate", "-i", "virtual", "--bus", "x", "--duration", "-1"]) == 2
    assert capsys.readouterr().err.rstrip().endswith(", --duration")
