"""``omr-hil emulate`` as four ODrive drives in a process of its own, on python-can's udp_multicast.

The firmware (``omr-fw run``) drives the emulated ODrive robot along the path, and ``omr-fw
motors scan`` finds the four drives, each a separate process on one bus. As in
:mod:`tests.system.test_udp_multicast`, udp_multicast only ever runs inside a network namespace that
has nothing but loopback: :func:`test_odrive_udp_in_a_loopback_only_namespace` re-executes this file
under ``unshare`` (:mod:`tests.support.loopback_ns`), and every other test skips itself unless the
process sees only ``lo``.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from tests.support.loopback_ns import needs_namespace, rerun_in_loopback_namespace
from tests.support.realbus import (
    EMULATOR_STEP_S,
    MOVE_LIMIT_S,
    START_LIMIT_S,
    CpuShare,
    Proc,
    Processes,
    TruthFollower,
    bake_tables,
    emulator_final,
    firmware_stop_line,
    has_line,
    judge_rejections,
    pace,
    report,
    script,
    set_args,
    wait_for,
)
from tests.system.test_udp_multicast import GROUP, _start_from_the_host

#: How far the robot must get along the path for the run to count as driven [m].
DRIVE_M = 0.5
#: The backend of every run here.
ODRIVE = ("--set", "motors.protocol=odrive")
BUS = ("-i", "udp_multicast", "-c", GROUP)
_HERE = Path(__file__).resolve()


def test_odrive_udp_in_a_loopback_only_namespace(capsys: pytest.CaptureFixture[str]) -> None:
    """This file again, under ``unshare``: every test in it must pass there, none skip."""
    rerun_in_loopback_namespace(_HERE, capsys, passed=4, report_marker="odrive on udp_multicast")


@needs_namespace
def test_udp_the_emulated_drives_ignore_their_own_echoes() -> None:
    """On 0.5 every frame to a node feeds its watchdog: its own heartbeats must not.

    Nobody else is on the group, so each watchdog expires once, and every frame the emulator
    received was one of its own, handed back.
    """
    import time

    import can

    from hil.odrive.axes import OdriveSettings
    from hil.odrive.emulator import OdriveEmulator
    from hil.plant_config import load_plant
    from omr_fw.config import load_config

    bus = can.Bus(interface="udp_multicast", channel=GROUP)
    try:
        emu = OdriveEmulator(load_config(None, []), load_plant("default"), bus,
                             initial_pose=(0.0, 0.0, 0.0),
                             settings=OdriveSettings(firmware="0.5", watchdog_timeout_s=0.05))
        for k in range(1, 41):
            emu.run_until(k * 10_000_000)
            time.sleep(0.01)
            emu.receive()
        time.sleep(0.1)
        emu.receive()
    finally:
        bus.shutdown()
    assert emu.watchdog_trips == 4
    assert emu.frames_received == 0
    assert emu.own_echoes == emu.frames_sent > 0


@needs_namespace
def test_udp_firmware_drives_the_emulated_odrive_robot(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``omr-hil emulate`` on odrive, ``omr-fw run`` on odrive, ``omr-fw host start``."""
    tables = bake_tables(tmp_path / "t20.omrt")
    truth = tmp_path / "truth.csv"
    with Processes() as run:
        emu = run.add(Proc("omr-hil emulate", [
            script("omr-hil"), "emulate", *BUS, "--truth-log", str(truth),
            "--step", str(EMULATOR_STEP_S), *set_args(), *ODRIVE]))
        wait_for("the emulator", has_line(emu, "ODrive drives"), run.procs, START_LIMIT_S)
        fw = run.add(Proc("omr-fw run", [
            script("omr-fw"), "run", *BUS, "--tables", str(tables), "--blackbox",
            str(tmp_path / "blackbox.csv"), *set_args(), *ODRIVE]))
        wait_for("the firmware's loop", has_line(fw, "running; SIGINT"), run.procs,
                 START_LIMIT_S)
        cpu = CpuShare(fw, emu)
        cpu.start()
        follower = TruthFollower(truth)
        wait_for("the emulator's truth log", lambda: bool(follower.poll()), run.procs,
                 START_LIMIT_S)
        _start_from_the_host(list(BUS), follower, run.procs)
        wait_for(f"robot {DRIVE_M} m from its start",
                 lambda: follower.distance_from_start_m() >= DRIVE_M, run.procs,
                 START_LIMIT_S + MOVE_LIMIT_S)
        shares = cpu.shares()
        assert fw.signal_and_wait() == 0, fw.text()
        assert emu.signal_and_wait() == 0, emu.text()
    stop = firmware_stop_line(fw)
    assert (stop["state"], stop["fault"]) == ("RUNNING", "NONE"), fw.text()
    # Only what a stall of either process explains (a pose counter jump), nothing else.
    rejections = judge_rejections(stop, pace(stop, emu.out, EMULATOR_STEP_S, shares))
    assert emulator_final(emu).startswith("final: motors disabled"), emu.text()
    # The drives' watchdog never tripped: every setpoint got through, no own echo fed it.
    assert any(line == "timeouts: 0" for line in emu.out), emu.text()
    report(capsys, f"odrive on udp_multicast {GROUP}: firmware and emulated drives; robot "
                   f"{follower.distance_from_start_m():.2f} m along the path; {rejections}")


@needs_namespace
def test_udp_motors_scan_finds_the_four_emulated_drives(
        capsys: pytest.CaptureFixture[str]) -> None:
    """``omr-fw motors scan`` beside ``omr-hil emulate`` on odrive: four nodes, exit 0."""
    with Processes() as run:
        emu = run.add(Proc("omr-hil emulate", [
            script("omr-hil"), "emulate", *BUS, "--step", "0.02", *set_args(), *ODRIVE]))
        wait_for("the emulator", has_line(emu, "ODrive drives"), run.procs, START_LIMIT_S)
        scan = subprocess.run([script("omr-fw"), "motors", "scan", *BUS, *set_args(), *ODRIVE,
                               "--for", "1"], check=False, capture_output=True, text=True,
                              timeout=START_LIMIT_S)
        assert emu.signal_and_wait() == 0, emu.text()
    assert scan.returncode == 0, scan.stdout + scan.stderr
    nodes = [line for line in scan.stdout.splitlines() if "(node " in line]
    # Found, in whatever state: with nothing feeding them, the watchdogs may have expired.
    for n in (1, 2, 3, 4):
        assert sum(f"wheel {n} (node {n}): IDLE" in line for line in nodes) == 1, scan.stdout
    assert not any("never heard" in line for line in nodes), scan.stdout
    report(capsys, f"odrive on udp_multicast {GROUP}: motors scan: " + "; ".join(nodes))


_IDENTIFIED = re.compile(r"^wheel 1: lag (?P<lag_ms>[\d.]+) ms, acceleration "
                         r"(?P<accel>[\d.]+) rad/s\^2")


@needs_namespace
def test_udp_motors_test_and_identify_against_the_emulated_drives(
        capsys: pytest.CaptureFixture[str]) -> None:
    """``motors test`` finds wheel 2 following its setpoint; ``motors identify`` measures the
    emulated plant's lag (``plant.motor_lag_s`` 50 ms) and acceleration limit (60 rad/s²)."""
    # At 100 Hz (the real-bus runs' 20 Hz would sample the 50 ms lag only once per period).
    bus = [*BUS, *set_args(), *ODRIVE, "--set", "controller.rate_hz=100"]
    with Processes() as run:
        emu = run.add(Proc("omr-hil emulate", [
            script("omr-hil"), "emulate", *bus, "--step", "0.005"]))
        wait_for("the emulator", has_line(emu, "ODrive drives"), run.procs, START_LIMIT_S)
        test = subprocess.run([script("omr-fw"), "motors", "test", *bus, "--wheel", "2",
                               "--i-am-on-blocks"], check=False, capture_output=True,
                              text=True, timeout=START_LIMIT_S)
        ident = subprocess.run([script("omr-fw"), "motors", "identify", *bus, "--wheel", "1",
                                "--i-am-on-blocks"], check=False, capture_output=True,
                               text=True, timeout=START_LIMIT_S)
        assert emu.signal_and_wait() == 0, emu.text()
    assert test.returncode == 0, test.stdout + test.stderr
    assert any(line.startswith("ok      wheel 2 follows its setpoint")
               for line in test.stdout.splitlines()), test.stdout
    assert ident.returncode == 0, ident.stdout + ident.stderr
    m = next(filter(None, map(_IDENTIFIED.match, ident.stdout.splitlines())), None)
    assert m is not None, ident.stdout
    # Within 10 %: both processes run in real time on a shared machine (measured: exact).
    assert float(m["lag_ms"]) == pytest.approx(50.0, rel=0.1), ident.stdout
    assert float(m["accel"]) == pytest.approx(60.0, rel=0.1), ident.stdout
    report(capsys, f"odrive on udp_multicast {GROUP}: motors identify: {m.group(0)}")
