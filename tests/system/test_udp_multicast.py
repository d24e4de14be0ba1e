"""Several processes on one machine without SocketCAN: python-can's ``udp_multicast``.

``udp_multicast`` has no option to choose the network interface and otherwise follows the
default route off the machine, so these tests run only inside a network namespace that has
nothing but loopback: :func:`test_udp_multicast_in_a_loopback_only_namespace` re-executes this
file under ``unshare`` (:mod:`tests.support.loopback_ns`), where ``ip link set lo up`` and
``ip route add 224.0.0.0/4 dev lo`` give the IPv4 group a route onto loopback.
Every other test here skips itself unless the process sees only ``lo`` (so none of them ever sends
onto a real network).

On udp_multicast every process receives its own datagrams too, marked as received
(``is_rx = True``; python-can has no ``receive_own_messages=False`` for it): the firmware must
tell its own echoes (:mod:`omr_fw.protocol.own_echo`) from another node's frames.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import pytest

from tests.support.loopback_ns import needs_namespace, rerun_in_loopback_namespace
from tests.support.realbus import (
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

#: python-can's default IPv4 group of udp_multicast.
GROUP = "239.74.163.2"
#: The emulator's step [s] (its late steps are judged against it).
EMULATOR_STEP_S = 0.02
#: How far the robot must get along the path for the run to count as driven [m].
DRIVE_M = 0.5
_HERE = Path(__file__).resolve()


def test_udp_multicast_in_a_loopback_only_namespace(capsys: pytest.CaptureFixture[str]) -> None:
    """This file again, under ``unshare -n``: every test in it must pass there, none skip."""
    rerun_in_loopback_namespace(_HERE, capsys, passed=None, report_marker=f"udp_multicast {GROUP}")


def _tick_until(fw: Any, k: int, done: Callable[[], bool], limit_s: float = 10.0) -> int:
    """Tick every 20 ms of wall time from tick ``k`` until ``done``; the next tick index.

    The datagrams cross the kernel between two ticks: how soon is the machine's business, so
    the ticks go on until the condition holds (the limit ends a hang).
    """
    end = time.monotonic() + limit_s
    while True:
        fw.tick(k)
        k += 1
        if done():
            return k
        if time.monotonic() > end:
            raise AssertionError(f"not reached within {limit_s:g} s: {fw.inbox.counters}")
        time.sleep(0.02)


@needs_namespace
def test_udp_the_firmware_tells_its_own_echoes_from_another_nodes_frames() -> None:
    from omr_fw.bake import bake
    from omr_fw.config import load_config
    from omr_fw.runtime.firmware import Firmware
    from tests.support.scripted_firmware import ScriptedFirmware

    cfg = load_config(None, ["controller.rate_hz=10"])
    bus = can.Bus(interface="udp_multicast", channel=GROUP)
    other = can.Bus(interface="udp_multicast", channel=GROUP)
    try:
        fw = Firmware(cfg, bake(cfg), bus)
        k = _tick_until(fw, 0, lambda: fw.inbox.counters.get("own_echo", 0) >= 5 * 3)
        assert fw.own_id_frames == 0                        # setpoints A, B and the enable
        assert fw.inbox.rejected_total == 0
        spoofer = ScriptedFirmware(other, fw.db)
        other.send(spoofer.frame("MotorCmdA", counter=9, W1_SpeedCmd=5.0))
        _tick_until(fw, k, lambda: fw.own_id_frames > 0)
        assert fw.own_id_frames == 1
    finally:
        bus.shutdown()
        other.shutdown()


def _start_from_the_host(bus: list[str], follower: TruthFollower, procs: list[Proc]) -> None:
    """``omr-fw host start`` until the robot moves.

    A Start is refused while the firmware has no fresh pose and feedback yet (the processes
    come up in their own time), so the host asks again, a second apart, as an operator would.
    """
    end = time.monotonic() + START_LIMIT_S
    while True:
        host = subprocess.run([script("omr-fw"), "host", "start", *bus], check=False,
                              capture_output=True, text=True, timeout=START_LIMIT_S)
        assert host.returncode == 0, host.stdout + host.stderr
        moving = time.monotonic() + 3.0
        while time.monotonic() < moving:
            if follower.distance_from_start_m() > 0.01:
                return
            time.sleep(0.2)
        dead = [p.text() for p in procs if not p.alive()]
        assert not dead, "\n".join(dead)
        assert time.monotonic() < end, "the robot never started"


@needs_namespace
@pytest.mark.parametrize("kernel_filter", ["--no-kernel-filter", "--kernel-filter"])
def test_udp_firmware_emulator_and_host_as_three_processes(
        kernel_filter: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The emulator, the firmware and ``omr-fw host start``: the robot drives the path.

    With ``--kernel-filter`` python-can drops the firmware's own echoes (and the host's) in
    user space, where ``recv(0)`` returns None at each: the drain must read on past them.
    """
    tables = bake_tables(tmp_path / "t20.omrt")
    truth = tmp_path / "truth.csv"
    bus = ["-i", "udp_multicast", "-c", GROUP]
    with Processes() as run:
        emu = run.add(Proc("omr-hil emulate", [
            script("omr-hil"), "emulate", *bus, "--truth-log", str(truth), "--step",
            str(EMULATOR_STEP_S),
            *set_args()]))
        fw = run.add(Proc("omr-fw run", [
            script("omr-fw"), "run", *bus, "--tables", str(tables),
            "--blackbox", str(tmp_path / "blackbox.csv"), kernel_filter, *set_args()]))
        wait_for("the firmware's loop", has_line(fw, "running; SIGINT"), run.procs,
                 START_LIMIT_S)
        cpu = CpuShare(fw, emu)          # over the loop, not the start-up's imports
        cpu.start()
        follower = TruthFollower(truth)
        wait_for("the emulator's truth log", lambda: bool(follower.poll()), run.procs,
                 START_LIMIT_S)
        _start_from_the_host(bus, follower, run.procs)
        wait_for(f"robot {DRIVE_M} m from its start",
                 lambda: follower.distance_from_start_m() >= DRIVE_M, run.procs,
                 START_LIMIT_S + MOVE_LIMIT_S)
        shares = cpu.shares()
        assert fw.signal_and_wait() == 0, fw.text()
        assert emu.signal_and_wait() == 0, emu.text()
    stop = firmware_stop_line(fw)
    run_pace = pace(stop, emu.out, EMULATOR_STEP_S, shares)
    assert (stop["state"], stop["fault"]) == ("RUNNING", "NONE"), f"{stop}; {run_pace}"
    judge_rejections(stop, run_pace)     # only what the run's stalls explain
    assert emulator_final(emu).startswith("final: motors disabled"), emu.text()
    report(capsys, f"udp_multicast {GROUP} (loopback-only namespace, {kernel_filter}): "
                   f"firmware, emulator and host; robot "
                   f"{follower.distance_from_start_m():.2f} m along the path; firmware {stop}")
