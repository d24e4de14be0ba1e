"""Two processes through a serial CAN adapter: ``omr-fw run -i slcan -c /dev/pts/N --autostart``
drives the robot that ``omr-hil slcan`` emulates behind an emulated slcan adapter on a pty.

This is the firmware's serial path end to end: python-can's ``slcan`` interface and pyserial in
the firmware process, the Lawicel ASCII protocol on a real tty, the emulator's adapter on the
other end. A few seconds of real time at 20 Hz; then SIGTERM, and the judgement of
:mod:`tests.support.realbus` on the adapter's frame log and the truth log.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.support.realbus import (
    EMULATOR_FRAMES,
    EMULATOR_STEP_S,
    FIRMWARE_FRAMES,
    MOVE_LIMIT_S,
    MOVE_TARGET_M,
    START_LIMIT_S,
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


@pytest.fixture(scope="module")
def tables20(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return bake_tables(tmp_path_factory.mktemp("tables") / "t20.omrt")


@pytest.mark.parametrize("dialect", ["canable", "lawicel"])
def test_firmware_drives_the_emulated_robot_through_a_serial_adapter(
        dialect: str, tables20: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """``lawicel``: the adapter answers every frame sent with ``z`` + CR, where python-can's
    ``recv(0)`` returns None with frames still waiting (omr_fw.busio.rx_pending_probe)."""
    truth, capture = tmp_path / "truth.csv", tmp_path / "adapter.log"
    with Processes() as run:
        emu = run.add(Proc("omr-hil slcan", [
            script("omr-hil"), "slcan", "--dialect", dialect, "--frame-log", str(capture),
            "--truth-log", str(truth), "--step", str(EMULATOR_STEP_S), *set_args()]))
        wait_for("terminal path from omr-hil slcan", lambda: bool(emu.out), run.procs,
                 START_LIMIT_S)
        pty = emu.out[0]
        assert pty.startswith("/dev/pts/"), emu.text()
        fw = run.add(Proc("omr-fw run", [
            script("omr-fw"), "run", "-i", "slcan", "-c", pty, "--autostart",
            "--tables", str(tables20), "--blackbox", str(tmp_path / "blackbox.csv"),
            *set_args()]))
        wait_for("omr-fw run's loop", has_line(fw, "running;"), run.procs, START_LIMIT_S)
        cpu = CpuShare(fw, emu)          # over the loop, not the start-up's imports
        cpu.start()
        follower = TruthFollower(truth)
        wait_for(f"robot {MOVE_TARGET_M} m from its start",
                 lambda: follower.distance_from_start_m() >= MOVE_TARGET_M, run.procs,
                 START_LIMIT_S + MOVE_LIMIT_S)
        shares = cpu.shares()
        assert fw.signal_and_wait() == 0, fw.text()
        rows_at_stop = len(follower.poll())
        wait_for("robot at rest after the stop", lambda: follower.at_rest_after(rows_at_stop),
                 [emu], STOP_LIMIT_S)
        assert emu.signal_and_wait() == 0, emu.text()

    stop = firmware_stop_line(fw)
    run_pace = pace(stop, emu.out, EMULATOR_STEP_S, shares)
    assert (stop["state"], stop["fault"]) == ("RUNNING", "NONE"), f"{stop}; {run_pace}"
    rejections = judge_rejections(stop, run_pace)
    assert emulator_final(emu) == "final: motors disabled, setpoints in force [rad/s]: 0 0 0 0"
    assert "timeouts: 0" in emu.out, emu.text()                   # no command timeout tripped
    adapter = next(line for line in emu.out if line.startswith("adapter: "))
    assert ", 0 dropped (host not reading), 0 not exchanged (wrong bitrate), 1 opens" in adapter

    cap = decode_capture(capture)
    check_safe_stop_on_the_wire(cap)
    n_e2e = check_e2e(cap, FIRMWARE_FRAMES)
    track = tracking(follower, tables20)
    judged = judge_tracking(track, run_pace, f"{track}; {rejections}")
    counts = ", ".join(f"{n} {cap.count(n)}" for n in (*FIRMWARE_FRAMES, *EMULATOR_FRAMES))
    report(capsys, f"slcan ({dialect}) {pty}: {track}; {cap.lines} frames through the adapter, "
                   f"all decode with cantools ({counts}); {n_e2e} firmware frames E2E-valid; "
                   f"firmware stopped at tick {stop['tick']} ({stop['sent']} sent); "
                   f"{rejections}; {judged}; {emulator_pace(emu)}; last "
                   f"MotorCmdA/B 0 rad/s, last MotorEnable 0; emulator {emulator_final(emu)}")
