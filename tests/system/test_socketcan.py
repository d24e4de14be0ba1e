"""SocketCAN for real, on ``vcan0``: the firmware and the emulator as two processes, and the
kernel receive filter of ``omr-fw run --kernel-filter``.

These run where ``vcan0`` exists (a developer's Linux box: ``sudo modprobe vcan && sudo ip link
add dev vcan0 type vcan && sudo ip link set up vcan0``) and are skipped elsewhere with the reason.
On a machine whose kernel has no CAN at all, ``tests/system/test_socketcan_vm.py`` boots one VM with
a stock Debian kernel and runs exactly these tests inside it (``pytest -m socketcan``): the same
tests, not a second copy, as python-can's ``back2back_test.py`` runs one suite on several buses.

Under qemu's emulated CPU a second of Python can take a minute, so nothing here is timed: the
assertions are on frames (decoded by cantools from a ``candump -L`` capture), on states (the
firmware's stop line, the emulator's final state) and on the truth log.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import can
import cantools
import pytest

from omr_fw.busio import describe_filters, firmware_rx_filters, firmware_rx_ids
from tests.support.fake_nodes import encode
from tests.support.realbus import (
    DBC,
    EMULATOR_FRAMES,
    EMULATOR_STEP_S,
    FIRMWARE_FRAMES,
    HEADROOM_MARK,
    MOVE_LIMIT_S,
    MOVE_TARGET_M,
    START_LIMIT_S,
    STATUS_ENABLED,
    STOP_LIMIT_S,
    CpuShare,
    Proc,
    Processes,
    TruthFollower,
    bake_tables,
    check_e2e,
    check_safe_stop_on_the_wire,
    decode_capture,
    emulator_final,
    emulator_pace,
    firmware_stop_line,
    has_line,
    judge_rejections,
    judge_tracking,
    pace,
    report,
    script,
    set_args,
    tracking,
    wait_for,
)
from tests.support.vcan import CHANNEL, vcan0_missing

STATE_FAULT = 5
STATE_EMERGENCY_STOP = 6
FW_STATUS_ID = 0x300


_MISSING = vcan0_missing()
pytestmark = [
    pytest.mark.socketcan,
    pytest.mark.skipif(_MISSING is not None,
                       reason=f"SocketCAN tests need {CHANNEL}: {_MISSING}; on a kernel without "
                              "CAN, tests/system/test_socketcan_vm.py runs them in a VM"),
]


@pytest.fixture(scope="module")
def tables20(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return bake_tables(tmp_path_factory.mktemp("tables") / "t20.omrt")


def candump() -> str:
    found = shutil.which("candump")
    if found is None:
        pytest.fail("candump is not installed (apt-get install can-utils)")
    return found


class FwStatusWatch:
    """FwStatus frames on vcan0 (kernel-filtered: ten a second), to fail early on a fault."""

    def __init__(self, db: Any) -> None:
        self.db = db
        self.bus = can.Bus(interface="socketcan", channel=CHANNEL,
                           can_filters=[{"can_id": FW_STATUS_ID, "can_mask": 0x7FF,
                                         "extended": False}])
        self.states: list[tuple[int, int]] = []

    def drain(self) -> None:
        while (m := self.bus.recv(timeout=0)) is not None:
            if m.arbitration_id != FW_STATUS_ID or m.is_error_frame or m.is_extended_id:
                continue     # queued between the socket's bind and its filter (python-can)
            v = self.db.decode_message(m.arbitration_id, bytes(m.data), decode_choices=False)
            self.states.append((int(v["Fw_State"]), int(v["Fw_FaultCode"])))

    def no_fault(self) -> None:
        self.drain()
        bad = [s for s in self.states if s[0] in (STATE_FAULT, STATE_EMERGENCY_STOP)]
        if bad:
            raise AssertionError(f"the firmware reported state {bad[0][0]}, fault code "
                                 f"{bad[0][1]} (DBC value tables of Fw_State, Fw_FaultCode)")

    def close(self) -> None:
        self.bus.shutdown()


def test_firmware_and_emulator_as_two_processes_on_vcan0(
        tables20: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    truth, capture = tmp_path / "truth.csv", tmp_path / "candump.log"
    watch = FwStatusWatch(cantools.database.load_file(str(DBC)))
    dump: subprocess.Popen[bytes] | None = None
    try:
        with Processes() as run:
            emu = run.add(Proc("omr-hil emulate", [
                script("omr-hil"), "emulate", "--bus", CHANNEL, "--truth-log", str(truth),
                "--step", str(EMULATOR_STEP_S), *set_args()]))
            fw = run.add(Proc("omr-fw run", [
                script("omr-fw"), "run", "--bus", CHANNEL, "--autostart",
                "--tables", str(tables20), "--blackbox", str(tmp_path / "blackbox.csv"),
                *set_args()]))
            # Record from the firmware's first ticks on (not the emulator's start-up: under
            # qemu that is a minute of frames nobody needs).
            wait_for("omr-fw run's loop", has_line(fw, "running;"), run.procs, START_LIMIT_S)
            cpu = CpuShare(fw, emu)          # over the loop, not the start-up's imports
            cpu.start()
            with capture.open("wb") as out:
                dump = subprocess.Popen([candump(), "-L", CHANNEL], stdout=out)
            follower = TruthFollower(truth)
            wait_for(f"robot {MOVE_TARGET_M} m from its start",
                     lambda: follower.distance_from_start_m() >= MOVE_TARGET_M, run.procs,
                     START_LIMIT_S + MOVE_LIMIT_S, check=watch.no_fault)
            watch.no_fault()
            shares = cpu.shares()
            assert fw.signal_and_wait() == 0, fw.text()
            rows_at_stop = len(follower.poll())
            wait_for("robot at rest after the stop",
                     lambda: follower.at_rest_after(rows_at_stop), [emu], STOP_LIMIT_S)
            dump.terminate()
            dump.wait(timeout=STOP_LIMIT_S)
            assert emu.signal_and_wait() == 0, emu.text()
    finally:
        watch.close()
        if dump is not None and dump.poll() is None:
            dump.kill()
            dump.wait()

    stop = firmware_stop_line(fw)
    run_pace = pace(stop, emu.out, EMULATOR_STEP_S, shares)
    assert (stop["state"], stop["fault"]) == ("RUNNING", "NONE"), f"{stop}; {run_pace}"
    rejections = judge_rejections(stop, run_pace)
    assert emulator_final(emu) == "final: motors disabled, setpoints in force [rad/s]: 0 0 0 0"
    assert "timeouts: 0" in emu.out, emu.text()
    assert "send_errors: 0" in emu.out, emu.text()

    cap = decode_capture(capture)
    check_safe_stop_on_the_wire(cap)
    n_e2e = check_e2e(cap, FIRMWARE_FRAMES)
    # The motor controllers' own word: after the last disable, each one's last feedback says
    # it is not Enabled (the first few after it may still: the emulator applies a command at
    # the end of its step).
    after = cap.frames[cap.index_of_last("MotorEnable") + 1:]
    last_status = {n: v[f"W{n[-1]}_Status"] for n, _, v in after if n.startswith("WheelFb")}
    assert sorted(last_status) == [f"WheelFb{i}" for i in range(1, 5)], last_status
    assert all(s != STATUS_ENABLED for s in last_status.values()), last_status
    track = tracking(follower, tables20)
    judged = judge_tracking(track, run_pace, f"{track}; {rejections}")
    counts = ", ".join(f"{n} {cap.count(n)}" for n in (*FIRMWARE_FRAMES, *EMULATOR_FRAMES))
    report(capsys, f"vcan0: {track}; candump captured {cap.lines} frames, all decode with "
                   f"cantools ({counts}); {n_e2e} firmware frames E2E-valid; firmware stopped "
                   f"at tick {stop['tick']} ({stop['sent']} sent); {rejections}; {judged}; "
                   f"{emulator_pace(emu)}; last MotorCmdA/B 0 rad/s, last "
                   f"MotorEnable 0, then W1..4_Status {sorted(set(last_status.values()))}; "
                   f"emulator {emulator_final(emu)}")
    report(capsys, f"{HEADROOM_MARK} {json.dumps(run_pace.figures())}")


def test_the_receive_filter_is_installed_in_the_kernel() -> None:
    """python-can puts the firmware's filters into the socket (``CAN_RAW_FILTER``)."""
    db = cantools.database.load_file(str(DBC))
    filters = firmware_rx_filters(db)
    rx = can.Bus(interface="socketcan", channel=CHANNEL, can_filters=filters)
    tx = can.Bus(interface="socketcan", channel=CHANNEL)
    try:
        assert describe_filters(rx, filters).endswith("in the kernel/driver")
        for fid, ext in ((0x123, False), (0x181, True), (0x181, False)):
            tx.send(can.Message(arbitration_id=fid, is_extended_id=ext, data=bytes(8)))
        got = []
        while (m := rx.recv(timeout=2.0)) is not None:
            got.append((m.arbitration_id, m.is_extended_id))
        assert got == [(0x181, False)]
    finally:
        rx.shutdown()
        tx.shutdown()


N_FOREIGN = 10


@pytest.mark.parametrize("kernel_filter", [True, False], ids=["filter-on", "filter-off"])
def test_kernel_filter_keeps_foreign_frames_from_the_firmware(
        kernel_filter: bool, tables20: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """A firmware process on vcan0 gets foreign frames (another node's ID, a 29-bit frame with a
    consumed ID's low bits), one corrupt frame with a consumed ID, then an EmergencyStop. The
    EmergencyStop is the marker: once the firmware reports it, it has read every frame before
    it. With the filter only the corrupt frame reaches its counters; without, all do."""
    rx_log = tmp_path / "firmware.log"
    db: Any = cantools.database.load_file(str(DBC))
    with Processes() as run:
        fw = run.add(Proc("omr-fw run", [
            script("omr-fw"), "run", "--bus", CHANNEL, "--tables", str(tables20),
            "--log", str(rx_log), "--blackbox", str(tmp_path / "blackbox.csv"), *set_args(),
            "--kernel-filter" if kernel_filter else "--no-kernel-filter"]))
        wait_for("omr-fw run's loop", has_line(fw, "running;"), [fw], START_LIMIT_S)
        bus = can.Bus(interface="socketcan", channel=CHANNEL,
                      can_filters=[{"can_id": FW_STATUS_ID, "can_mask": 0x7FF,
                                    "extended": False}])
        try:
            for i in range(N_FOREIGN):
                bus.send(can.Message(arbitration_id=0x123, is_extended_id=False,
                                     data=bytes([i] * 8)))
                bus.send(can.Message(arbitration_id=0x181, is_extended_id=True,
                                     data=bytes([i] * 8)))
            wheel = db.get_message_by_name("WheelFb1")
            good = encode(wheel, {"W1_Status": 1, "W1_Speed": 0, "W1_Position": 0}, 0)
            corrupt = bytes([good[0] ^ 0xFF]) + good[1:]            # the CRC is wrong
            bus.send(can.Message(arbitration_id=wheel.frame_id, is_extended_id=False,
                                 data=corrupt))
            host = db.get_message_by_name("HostCommand")
            for counter in (0, 1):
                bus.send(can.Message(arbitration_id=host.frame_id, is_extended_id=False,
                                     data=encode(host, {"Host_Command": 3}, counter)))
            wait_for("FwStatus EmergencyStop", lambda: _reports_estop(bus, db), [fw],
                     START_LIMIT_S)
        finally:
            bus.shutdown()
        assert fw.signal_and_wait() == 0, fw.text()

    stop = firmware_stop_line(fw)
    expected = 1 if kernel_filter else 2 * N_FOREIGN + 1
    assert int(stop["rejected"]) == expected, fw.text()
    lines = rx_log.read_text().splitlines()
    foreign = [ln for ln in lines if " 123#" in ln or " 00000181#" in ln]
    seen_ids = {int(ln.split()[2].split("#")[0], 16) for ln in lines}
    if kernel_filter:
        assert foreign == []
    else:
        assert len(foreign) == 2 * N_FOREIGN
    assert set(firmware_rx_ids(db)) & seen_ids >= {0x010, 0x181}     # consumed IDs got through
    filt = next(ln.strip() for ln in fw.err if "receive filter" in ln)
    report(capsys, f"vcan0 --{'' if kernel_filter else 'no-'}kernel-filter: {filt}; "
                   f"{2 * N_FOREIGN} foreign + 1 corrupt WheelFb1 sent, firmware rejected "
                   f"{stop['rejected']}, its log holds {len(foreign)} foreign frames")


def _reports_estop(bus: can.BusABC, db: Any) -> bool:
    while (m := bus.recv(timeout=0.1)) is not None:
        if m.arbitration_id != FW_STATUS_ID or m.is_error_frame or m.is_extended_id:
            continue         # queued between the socket's bind and its filter (python-can)
        values = db.decode_message(m.arbitration_id, bytes(m.data), decode_choices=False)
        if values["Fw_State"] == STATE_EMERGENCY_STOP:
            return True
    return False
