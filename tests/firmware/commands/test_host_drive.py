"""``omr-fw host drive``: the schedule on a simulated clock, every exit ends with zero and Stop,
its flags, and its frames driving the firmware in SIL."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from typing import Any

import can
import pytest

from hil.plant_config import load_plant
from hil.sil import Rig
from omr_fw.bake import bake
from omr_fw.commands._host_drive import drive_loop
from omr_fw.config import load_config
from omr_fw.protocol.codec import build_codecs
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.host_link import HostCommandReceiver, HostCommandTransmitter
from omr_fw.protocol.host_velocity import HostVelocityReceiver, HostVelocityTransmitter
from omr_fw.runtime.states import State

DB = load_dbc()
CODECS = build_codecs(DB)


class FakeTime:
    """A clock that moves only when the loop waits; frames are stamped with it."""

    def __init__(self, interrupt_at_s: float | None = None) -> None:
        self.now = 0.0
        self.sent: list[tuple[float, str, int, bytearray]] = []
        self.interrupt_at_s = interrupt_at_s

    def clock(self) -> float:
        return self.now

    def wait(self, seconds: float) -> None:
        until = self.now + seconds
        if self.interrupt_at_s is not None and until >= self.interrupt_at_s:
            self.now = self.interrupt_at_s
            raise KeyboardInterrupt
        self.now = until

    def send(self, frame: tuple[int, bytearray], what: str) -> None:
        self.sent.append((self.now, what, frame[0], bytearray(frame[1])))


def run(ft: FakeTime, velocity: tuple[float, float, float], duration_s: float) -> int:
    return drive_loop(HostVelocityTransmitter(DB, CODECS), HostCommandTransmitter(DB, CODECS),
                      velocity, duration_s=duration_s, interval_s=0.05, send=ft.send,
                      wait=ft.wait, clock=ft.clock)


def decoded(sent: list[tuple[float, str, int, bytearray]]) -> list[tuple[float, object]]:
    """What the firmware's receivers make of the frames (E2E and counters checked)."""
    vel = HostVelocityReceiver(DB, CODECS, period_s=0.01)
    cmd = HostCommandReceiver(DB, CODECS, period_s=0.01)
    out: list[tuple[float, object]] = []
    for t, _what, fid, data in sent:
        tick = round(t / 0.01)
        if fid == vel.frame_ids[0]:
            assert vel.accept(fid, data, tick) == 0
            out.append((t, (round(vel.vx_m_s, 4), round(vel.vy_m_s, 4),
                            round(vel.omega_rad_s, 4))))
        else:
            assert cmd.accept(fid, data, tick) == 0
            out.append((t, cmd.codes.names[cmd.command]))
    return out


def test_drive_sends_its_velocity_at_the_interval_then_zero_and_stop() -> None:
    ft = FakeTime()
    assert run(ft, (0.2, -0.1, 0.5), 1.0) == 20
    got = decoded(ft.sent)
    assert [v for _, v in got] == [(0.2, -0.1, 0.5)] * 20 + [(0.0, 0.0, 0.0), "Stop", "Stop"]
    times = [t for t, _ in got[:20]]
    assert all(math.isclose(b - a, 0.05, abs_tol=1e-9) for a, b in itertools.pairwise(times))
    assert got[-1][0] == pytest.approx(1.0)


def test_ctrl_c_ends_the_drive_with_zero_and_stop() -> None:
    ft = FakeTime(interrupt_at_s=0.33)
    assert run(ft, (0.2, 0.0, 0.0), 10.0) == 7
    got = decoded(ft.sent)
    assert [v for _, v in got][-3:] == [(0.0, 0.0, 0.0), "Stop", "Stop"]
    assert got[-1][0] == pytest.approx(0.33)


def test_a_send_error_still_tries_the_stop_frames() -> None:
    ft = FakeTime()
    tries: list[str] = []

    def send(frame: tuple[int, bytearray], what: str) -> None:
        tries.append(what)
        if len(tries) == 3:
            raise OSError("bus gone")
        ft.send(frame, what)

    with pytest.raises(OSError, match="bus gone"):
        drive_loop(HostVelocityTransmitter(DB, CODECS), HostCommandTransmitter(DB, CODECS),
                   (0.2, 0.0, 0.0), duration_s=1.0, interval_s=0.05, send=send,
                   wait=ft.wait, clock=ft.clock)
    assert tries == ["velocity"] * 4 + ["Stop", "Stop"]


@pytest.mark.parametrize(("flag", "where"), [
    (["--for", "0"], "flag --for"), (["--for", "1", "--vx", "nan"], "flag --vx"),
    (["--for", "1", "--interval", "2"], "flag --interval"),
    (["--for", "1", "--counter", "16"], "flag --counter")])
def test_host_drive_refuses_bad_flags(flag: list[str], cli: Callable[..., Any],
                                      where: str) -> None:
    result = cli("host", "drive", "-i", "virtual", "-c", "omr-drive-flags", *flag)
    assert result.code != 0
    err = result.err.strip()
    assert err.startswith("error: ")
    assert err.endswith(where)
    assert "\n" not in err


def test_the_drive_schedule_drives_the_firmware_and_its_stop_stops_it() -> None:
    cfg = load_config(None, ["drive.velocity_mode=true"])
    rig = Rig(cfg, load_plant("default"), bake(cfg), with_node=True)
    ft = FakeTime()
    run(ft, (0.15, 0.0, 0.0), 1.0)
    frames: dict[int, list[tuple[int, bytearray]]] = {}
    for t, _what, fid, data in ft.sent:       # the script starts 0.2 s into the simulation
        frames.setdefault(round((t + 0.2) / cfg.period_s), []).append((fid, data))
    states = []
    try:
        for k in range(250):
            for fid, data in frames.get(k, []):
                assert rig.bus_node is not None
                rig.bus_node.send(can.Message(arbitration_id=fid, data=bytes(data),
                                              is_extended_id=False))
            rig.step(k)
            states.append(rig.fw.sm.state)
            if k == 110:
                assert rig.emu.truth.vx_m_s == pytest.approx(0.15, abs=0.01)
        assert State.VELOCITY in states
        stop_k = round(1.2 / cfg.period_s)
        assert states[stop_k + 1] == State.STOPPING     # Stop, not the deadman
        assert states[-1] == State.IDLE
        assert rig.robot_speed_m_s() < 1e-3
    finally:
        rig.shutdown()
