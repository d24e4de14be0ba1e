"""SocketCAN for real on the cia402 backend: ``omr-hil emulate`` as four CiA 402 drives and
``omr-fw run`` as two processes on ``vcan0``.

Run where ``vcan0`` exists, and in the VM of ``tests/system/test_socketcan_vm.py`` (``pytest -m
socketcan``) elsewhere. Nothing is timed: the checks are on the frames of a ``candump -L``
capture from before the firmware's start, read by their CANopen COB-IDs (the standard's
pre-defined connection set, node IDs 1..4, the firmware's heartbeat 0x77F), on the firmware's
stop line and on the emulator's final state.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from tests.support.realbus import (
    MOVE_LIMIT_S,
    MOVE_TARGET_M,
    START_LIMIT_S,
    STOP_LIMIT_S,
    WATCHDOG_S,
    Proc,
    Processes,
    TruthFollower,
    bake_tables,
    emulator_final,
    firmware_stop_line,
    has_line,
    report,
    script,
    set_args,
    wait_for,
)
from tests.support.vcan import CHANNEL, vcan0_missing

_MISSING = vcan0_missing()
pytestmark = [
    pytest.mark.socketcan,
    pytest.mark.skipif(_MISSING is not None,
                       reason=f"SocketCAN tests need {CHANNEL}: {_MISSING}; on a kernel without "
                              "CAN, tests/system/test_socketcan_vm.py runs them in a VM"),
]
pytest.importorskip("canopen")

NODES = (1, 2, 3, 4)
#: The drives' heartbeat consumer time and the start-up's wait for each SDO answer: the
#: real-bus runs' watchdog (an emulated CPU stalls a process for over a second, and a drive's
#: answer with it: the VM once missed the 0.3 s default; the heartbeat reactions are tested on
#: the simulated clock).
CIA402 = ("--set", "motors.protocol=cia402",
          "--set", f"motors.cia402_heartbeat_timeout_ms={round(WATCHDOG_S * 1000)}",
          "--set", f"motors.cia402_sdo_timeout_ms={round(WATCHDOG_S * 1000)}")
NMT, SYNC, FW_HEARTBEAT = 0x000, 0x080, 0x77F
#: Statusword masks (CiA 402): operation enabled xxxx xxxx x01x 0111, switch on disabled
#: xxxx xxxx x1xx 0000; bit 3 is fault.
OP_ENABLED = (0x6F, 0x27)
SWITCH_ON_DISABLED = (0x4F, 0x40)
FAULT_BIT = 0x08


def candump() -> str:
    found = shutil.which("candump")
    if found is None:
        pytest.fail("candump is not installed (apt-get install can-utils)")
    return found


def read_capture(path: Path) -> list[tuple[int, bytes]]:
    """``candump -L``'s frames as (ID, payload): ``(ts) vcan0 181#3700...``."""
    frames = []
    for line in path.read_text().splitlines():
        fid, _, data = line.split()[2].partition("#")
        frames.append((int(fid, 16), bytes.fromhex(data)))
    assert frames, f"the capture {path} is empty"
    return frames


def check_sdo_start_up(frames: list[tuple[int, bytes]]) -> int:
    """Each node: 0x6060:00 = 3 (profile velocity) written by SDO and confirmed, no abort, then
    NMT start; returns the SDO requests seen."""
    requests = 0
    for n in NODES:
        req = [d for fid, d in frames if fid == 0x600 + n]
        resp = [d for fid, d in frames if fid == 0x580 + n]
        requests += len(req)
        assert bytes([0x2F, 0x60, 0x60, 0x00, 0x03]) in (d[:5] for d in req), \
            f"node {n}: no SDO download of modes of operation = 3 in {len(req)} requests"
        assert bytes([0x60, 0x60, 0x60, 0x00]) in (d[:4] for d in resp), \
            f"node {n}: the download of 0x6060 was not confirmed"
        aborts = [d.hex() for d in resp if d[0] == 0x80]
        assert not aborts, f"node {n} aborted SDO transfers: {aborts}"
    starts = [d for fid, d in frames if fid == NMT and d[:1] == b"\x01"]
    assert {d[1] for d in starts} >= set(NODES) or 0 in {d[1] for d in starts}, \
        f"no NMT start for every node: {[d.hex() for d in starts]}"
    return requests


def statuswords(frames: list[tuple[int, bytes]], n: int) -> list[int]:
    """Node ``n``'s statuswords in its TPDO1 (0x180 + n: statusword, velocity actual)."""
    return [int.from_bytes(d[:2], "little") for fid, d in frames if fid == 0x180 + n]


def is_state(sw: int, mask_value: tuple[int, int]) -> bool:
    return sw & mask_value[0] == mask_value[1]


def check_wire(frames: list[tuple[int, bytes]]) -> int:
    """The capture of a run: SDO start-up, operation enabled, no fault, the stop by the
    firmware's exit sequence; returns the SDO requests seen."""
    requests = check_sdo_start_up(frames)
    # Up to the firmware's last frame (its exit heartbeat): every drive in operation enabled
    # at some point, none faulted, no EMCY but an error reset (code 0).
    end = max(i for i, (fid, _) in enumerate(frames) if fid == FW_HEARTBEAT)
    running = frames[:end + 1]
    for n in NODES:
        words = statuswords(running, n)
        assert any(is_state(sw, OP_ENABLED) for sw in words), \
            f"node {n} never reported operation enabled: {sorted(set(words))}"
        assert not any(sw & FAULT_BIT for sw in words), f"node {n} faulted: {set(words)}"
        emcy = [d.hex() for fid, d in running if fid == 0x80 + n and d[:2] != b"\x00\x00"]
        assert not emcy, f"node {n} sent EMCY {emcy}"
    # The exit sequence: its RPDOs disable every drive with velocity 0, and its SYNC's TPDOs
    # say switch on disabled (stopped by the firmware, not by a fault reaction).
    last_sync = max(i for i, (fid, _) in enumerate(running) if fid == SYNC)
    after = frames[last_sync + 1:]
    for n in NODES:
        cw_vel = [d for fid, d in running if fid == 0x200 + n][-1]
        cw, velocity = int.from_bytes(cw_vel[:2], "little"), int.from_bytes(cw_vel[2:6], "little")
        assert (cw & 0x0F != 0x0F, velocity) == (True, 0), f"node {n}: last RPDO1 {cw_vel.hex()}"
        words = statuswords(after, n)
        assert words, f"node {n} did not answer the exit sequence's SYNC"
        assert is_state(words[-1], SWITCH_ON_DISABLED), f"node {n}: statusword {words[-1]:#06x}"
    return requests


def test_the_firmware_arms_runs_and_stops_emulated_cia402_drives_on_vcan0(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tables = bake_tables(tmp_path / "t20.omrt")
    truth, capture = tmp_path / "truth.csv", tmp_path / "candump.log"
    dump: subprocess.Popen[bytes] | None = None
    try:
        with Processes() as run:
            emu = run.add(Proc("omr-hil emulate", [
                script("omr-hil"), "emulate", "--bus", CHANNEL, "--truth-log", str(truth),
                "--step", "0.05", *set_args(), *CIA402]))
            wait_for("the emulated drives", has_line(emu, "CiA 402 drives"), run.procs,
                     START_LIMIT_S)
            # From before the firmware's start: the SDO start-up is on the wire.
            with capture.open("wb") as out:
                dump = subprocess.Popen([candump(), "-L", CHANNEL], stdout=out)
            fw = run.add(Proc("omr-fw run", [
                script("omr-fw"), "run", "--bus", CHANNEL, "--autostart",
                "--tables", str(tables), "--blackbox", str(tmp_path / "blackbox.csv"),
                *set_args(), *CIA402]))
            wait_for("omr-fw run's loop", has_line(fw, "running;"), run.procs, START_LIMIT_S)
            follower = TruthFollower(truth)
            wait_for(f"robot {MOVE_TARGET_M} m from its start",
                     lambda: follower.distance_from_start_m() >= MOVE_TARGET_M, run.procs,
                     START_LIMIT_S + MOVE_LIMIT_S)
            assert fw.signal_and_wait() == 0, fw.text()
            rows_at_stop = len(follower.poll())
            wait_for("robot at rest after the stop",
                     lambda: follower.at_rest_after(rows_at_stop), [emu], STOP_LIMIT_S)
            dump.terminate()
            dump.wait(timeout=STOP_LIMIT_S)
            assert emu.signal_and_wait() == 0, emu.text()
    finally:
        if dump is not None and dump.poll() is None:
            dump.kill()
            dump.wait()

    stop = firmware_stop_line(fw)
    assert (stop["state"], stop["fault"]) == ("RUNNING", "NONE"), fw.text()
    assert emulator_final(emu) == "final: motors disabled, setpoints in force [rad/s]: 0 0 0 0"
    frames = read_capture(capture)
    requests = check_wire(frames)
    report(capsys, f"vcan0 cia402: SDO start-up of nodes {NODES} ({requests} requests, no "
                   f"abort), NMT start, all in operation enabled, robot "
                   f"{follower.distance_from_start_m():.2f} m along the path; firmware stopped "
                   f"at tick {stop['tick']}, the drives in switch on disabled after its exit "
                   f"SYNC; candump {len(frames)} frames; emulator {emulator_final(emu)}")
