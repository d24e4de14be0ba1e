"""``omr-fw host hold`` and the deployed host deadman, on the simulated clock where possible.

The hold loop runs with a fake clock (its ``wait`` advances the clock), so the frame times are
exact; the firmware side runs in the SIL rig (virtual bus, simulated ticks) with the heartbeat
timeout that ``deploy/install.sh`` writes into the robot's configuration.
"""

from __future__ import annotations

import io
import itertools
import math
import os
import re
import signal
import subprocess
import sys
from functools import cache
from pathlib import Path

import can
import pytest

from hil.plant_config import load_plant
from hil.sil import Rig
from omr_fw.bake import bake
from omr_fw.commands._host_hold import HoldSession, StatusWatch, hold_loop
from omr_fw.config import Config, load_config
from omr_fw.protocol.codec import build_codecs
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.host_link import (
    HostCommandReceiver,
    HostCommandTransmitter,
    StatusTransmitter,
)
from omr_fw.runtime.states import Fault, State
from omr_fw.tables import Tables

DB = load_dbc()
CODECS = build_codecs(DB)
REPO = Path(__file__).resolve().parents[3]


def deployed_timeout_s() -> float:
    """The heartbeat timeout install.sh writes into /etc/omr-fw/robot.toml."""
    text = (REPO / "deploy" / "install.sh").read_text()
    m = re.search(r"^HOST_HEARTBEAT_TIMEOUT_S=([0-9.]+)$", text, re.MULTILINE)
    assert m, "install.sh sets no HOST_HEARTBEAT_TIMEOUT_S"
    assert "monitor.host_heartbeat_timeout_s=$HOST_HEARTBEAT_TIMEOUT_S" in text
    return float(m.group(1))


class FakeTime:
    """A clock that moves only when the loop waits; frames are stamped with it."""

    def __init__(self, inbox: list[tuple[float, can.Message]] | None = None,
                 interrupt_at_s: float | None = None) -> None:
        self.now = 0.0
        self.sent: list[tuple[float, str, bytearray]] = []
        self.inbox = sorted(inbox or [], key=lambda m: m[0])
        self.interrupt_at_s = interrupt_at_s

    def clock(self) -> float:
        return self.now

    def wait(self, timeout_s: float) -> can.Message | None:
        until = self.now + timeout_s
        if self.inbox and self.inbox[0][0] <= until:
            t, msg = self.inbox.pop(0)
            self.now = max(self.now, t)
            return msg
        if self.interrupt_at_s is not None and until >= self.interrupt_at_s:
            self.now = self.interrupt_at_s
            raise KeyboardInterrupt
        self.now = until
        return None

    def send(self, frame: tuple[int, bytearray], what: str) -> None:
        self.sent.append((self.now, what, bytearray(frame[1])))


def received(sent: list[tuple[float, str, bytearray]]) -> list[tuple[float, str]]:
    """What the firmware's host receiver makes of the frames (E2E and counter checked)."""
    rx = HostCommandReceiver(DB, CODECS, period_s=0.01)
    out = []
    for t, _what, data in sent:
        assert rx.accept(rx.frame_ids[0], data, round(t / 0.01)) == 0
        out.append((t, rx.codes.names[rx.command]))
    return out


def test_hold_sends_start_then_heartbeats_at_its_interval_then_stop() -> None:
    ft = FakeTime()
    session = HoldSession(HostCommandTransmitter(DB, CODECS), 0.1)
    code = hold_loop(session, None, send=ft.send, wait=ft.wait, clock=ft.clock, duration_s=1.0)
    assert code == 0
    got = received(ft.sent)
    names = [n for _, n in got]
    assert names == ["Start", *["Heartbeat"] * 10, "Stop", "Stop"]
    times = [t for t, n in got if n == "Heartbeat"]
    assert all(math.isclose(b - a, 0.1, abs_tol=1e-9) for a, b in itertools.pairwise(times))
    assert math.isclose(times[0], 0.1)
    assert got[-1][0] == pytest.approx(1.0)
    assert session.heartbeats == 10


def test_ctrl_c_ends_the_hold_with_stop() -> None:
    ft = FakeTime(interrupt_at_s=0.55)
    session = HoldSession(HostCommandTransmitter(DB, CODECS), 0.1)
    assert hold_loop(session, None, send=ft.send, wait=ft.wait, clock=ft.clock) == 0
    got = received(ft.sent)
    assert [n for _, n in got][-2:] == ["Stop", "Stop"]
    assert [n for _, n in got].count("Heartbeat") == 5
    assert got[-1][0] == pytest.approx(0.55)


def test_a_late_loop_sends_one_heartbeat_not_a_burst() -> None:
    session = HoldSession(HostCommandTransmitter(DB, CODECS), 0.1)
    assert [w for _, w in session.due(0.0)] == ["Start"]
    assert session.due(0.05) == []
    assert [w for _, w in session.due(0.75)] == ["Heartbeat"]
    assert session.due(0.8) == []
    assert session.next_s == pytest.approx(0.85)


def status_msg(tx: StatusTransmitter, state: State, fault: Fault = Fault.NONE,
               refusal: int = 0) -> can.Message:
    fid, data = tx.status_frame(state, fault, refusal, 0)
    return can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=False)


@pytest.mark.parametrize(("states", "code", "ends_s"), [
    ([(0.1, State.ARMED), (0.5, State.RUNNING), (0.9, State.FAULT)], 1, 0.9),
    ([(0.1, State.ARMED), (0.5, State.RUNNING), (0.7, State.EMERGENCY_STOP)], 1, 0.7),
    ([(0.1, State.ARMED), (0.5, State.RUNNING), (0.8, State.FINISHED)], 0, 0.8),
    ([(0.1, State.IDLE), (0.2, State.IDLE), (0.3, State.IDLE), (0.4, State.IDLE)], 1, 0.3),
])
def test_the_hold_ends_with_stop_when_the_firmware_cannot_go_on(
        states: list[tuple[float, State]], code: int, ends_s: float) -> None:
    stx = StatusTransmitter(DB, CODECS)
    ft = FakeTime([(t, status_msg(stx, s)) for t, s in states])
    out = io.StringIO()
    session = HoldSession(HostCommandTransmitter(DB, CODECS), 0.1)
    assert hold_loop(session, StatusWatch(DB, out), send=ft.send, wait=ft.wait,
                     clock=ft.clock, duration_s=5.0) == code
    assert ft.sent[-1][0] == pytest.approx(ends_s)
    assert [w for _, w, _ in ft.sent][-2:] == ["Stop", "Stop"]
    assert out.getvalue()


# ------------------------------------------------------------- the firmware, deadman deployed


@cache
def deployed() -> tuple[Config, Tables]:
    cfg = load_config(None, [f"monitor.host_heartbeat_timeout_s={deployed_timeout_s()}"])
    return cfg, bake(cfg)


def held_rig(host_dies_at_s: float | None, hold_ends_at_s: float | None,
             until_s: float) -> list[tuple[int, State, Fault]]:
    cfg, tables = deployed()
    rig = Rig(cfg, load_plant("default"), tables, with_node=True)
    session = HoldSession(HostCommandTransmitter(DB, CODECS), 0.1)
    period = cfg.period_s
    seen: list[tuple[int, State, Fault]] = []
    try:
        for k in range(round(until_s / period)):
            t = k * period
            frames: list[tuple[tuple[int, bytearray], str]] = []
            if hold_ends_at_s is not None and abs(t - hold_ends_at_s) < period / 2:
                frames = session.stop_frames()
            elif k >= 30 and (host_dies_at_s is None or t < host_dies_at_s) and (
                    hold_ends_at_s is None or t < hold_ends_at_s):
                frames = session.due(t)
            assert rig.bus_node is not None
            for (fid, data), _ in frames:
                rig.bus_node.send(can.Message(arbitration_id=fid, data=bytes(data),
                                              is_extended_id=False))
            rig.step(k)
            seen.append((k, rig.fw.sm.state, rig.fw.sm.fault))
    finally:
        rig.shutdown()
    return seen


def test_the_robot_runs_while_the_host_holds_it() -> None:
    seen = held_rig(None, None, until_s=6.0)
    assert seen[-1][1] == State.RUNNING
    assert all(f == Fault.NONE for _, _, f in seen)


def test_the_robot_stops_within_the_timeout_when_the_host_dies() -> None:
    timeout_s = deployed_timeout_s()
    seen = held_rig(host_dies_at_s=4.0, hold_ends_at_s=None, until_s=6.0)
    running = [k for k, s, _ in seen if s == State.RUNNING]
    assert running
    assert running[0] * 0.01 < 4.0
    faulted = next(k for k, s, _ in seen if s == State.FAULT)
    assert seen[faulted][2] == Fault.HOST_TIMEOUT
    last_heartbeat_tick = 390  # every 0.1 s from the Start at 0.3 s, the last before 4.0 s
    timeout_ticks = round(timeout_s / 0.01)
    # More than the timeout after the last heartbeat, and at most two ticks more (the frame is
    # read at the next tick, the fault is taken at the tick after the timeout).
    assert timeout_ticks < faulted - last_heartbeat_tick <= timeout_ticks + 2


def test_ending_the_hold_stops_the_robot_without_a_fault() -> None:
    seen = held_rig(host_dies_at_s=None, hold_ends_at_s=4.0, until_s=8.0)
    assert any(s == State.RUNNING for _, s, _ in seen)
    after = [(s, f) for k, s, f in seen if k >= 401]
    assert after[0][0] in (State.STOPPING, State.IDLE)
    assert after[-1] == (State.IDLE, Fault.NONE)
    assert all(f == Fault.NONE for _, f in after)


# ------------------------------------------------------------------------- the real command


def test_host_hold_command_ends_on_sigint_with_stop(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "OMR_FW_CONFIG"}
    (tmp_path / "robot.toml").write_text("[monitor]\nhost_heartbeat_timeout_s = 0.5\n")
    env["OMR_FW_CONFIG"] = str(tmp_path / "robot.toml")
    proc = subprocess.Popen(
        [sys.executable, "-m", "omr_fw.cli", "host", "hold", "-i", "virtual", "-c",
         f"hold-{os.getpid()}", "--interval", "0.05"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert first.startswith("sent HostCommand Start"), first + proc.stderr.read() \
            if proc.stderr else first
        proc.send_signal(signal.SIGINT)
        rest, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "warning" not in err  # the configuration has a deadman
    lines = rest.splitlines()
    assert lines[-3:-1] == [ln for ln in lines if ln.startswith("sent HostCommand Stop")]
    assert len(lines[-3:-1]) == 2
    assert lines[-1].startswith("held ")


@pytest.mark.parametrize("flag", [["--interval", "0"], ["--interval", "inf"],
                                  ["--duration", "-1"], ["--duration", "1e300"],
                                  ["--interval", "1e300", "--set",
                                   "monitor.host_heartbeat_timeout_s=0"],
                                  ["--counter", "16"],
                                  ["--interval", "0.5", "--set",
                                   "monitor.host_heartbeat_timeout_s=0.5"]])
def test_host_hold_refuses_bad_flags(flag: list[str], capsys: pytest.CaptureFixture[str],
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("OMR_FW_CONFIG", raising=False)
    from omr_fw.cli import main
    assert main(["host", "hold", "-i", "virtual", *flag]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:")
    assert flag[0] in err


def test_host_hold_warns_when_the_configuration_has_no_deadman(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    from omr_fw.cli import main
    from omr_fw.commands import _common
    monkeypatch.delenv("OMR_FW_CONFIG", raising=False)
    monkeypatch.setattr(_common, "SYSTEM_CONFIG", tmp_path / "none.toml")
    assert main(["host", "hold", "-i", "virtual", "-c", "hold-warn", "--duration", "0.05"]) == 0
    captured = capsys.readouterr()
    assert "warning: monitor.host_heartbeat_timeout_s is 0" in captured.err
    assert captured.out.splitlines()[:3] == ["sent HostCommand Start on virtual:hold-warn",
                                             *["sent HostCommand Stop on virtual:hold-warn"] * 2]


def test_hold_at_start_begins_with_the_start_pose_assertion() -> None:
    """With ``--at-start`` (odometry mode) the first frame is StartAtStartPose, then as usual."""
    ft = FakeTime()
    session = HoldSession(HostCommandTransmitter(DB, CODECS), 0.1, at_start=True)
    assert hold_loop(session, None, send=ft.send, wait=ft.wait, clock=ft.clock,
                     duration_s=0.35) == 0
    names = [n for _, n in received(ft.sent)]
    assert names == ["StartAtStartPose", "Heartbeat", "Heartbeat", "Heartbeat", "Stop", "Stop"]
