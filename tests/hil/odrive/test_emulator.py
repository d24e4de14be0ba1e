"""The ODrive emulator (hil/odrive): states, velocity loop, watchdog per firmware, errors, rates.

Frames are built with ``struct`` here; time is simulated (``run_until``), never the wall clock.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import struct
from collections import Counter

import can
import pytest

from hil.odrive.axes import OdriveSettings
from hil.odrive.emulator import OdriveEmulator
from hil.plant_config import load_plant
from omr_fw.config import Config

MS = 1_000_000
NODES = (1, 2, 3, 4)
_channels = itertools.count()


class Rig:
    def __init__(self, **settings: object) -> None:
        cfg = Config()
        wheels = cfg.wheels
        self.cfg = dataclasses.replace(cfg, wheels=dataclasses.replace(
            wheels, w2=dataclasses.replace(wheels.w2, direction=-1, gear_ratio=4.0)))
        channel = f"odrive-emu-{next(_channels)}"
        self.host = can.Bus(interface="virtual", channel=channel)
        self.emu = OdriveEmulator(self.cfg, load_plant("default"),
                                  can.Bus(interface="virtual", channel=channel),
                                  initial_pose=(0.0, 0.0, 0.0),
                                  settings=OdriveSettings(**settings))  # type: ignore[arg-type]
        self.got: list[can.Message] = []

    def send(self, node: int, cmd: int, data: bytes = b"", *, remote: bool = False) -> None:
        self.host.send(can.Message(arbitration_id=node << 5 | cmd, is_extended_id=False,
                                   data=data, is_remote_frame=remote,
                                   dlc=8 if remote else len(data)))

    def step(self, t_ms: float) -> None:
        self.emu.receive()
        self.emu.run_until(round(t_ms * MS))
        while (msg := self.host.recv(0)) is not None:
            self.got.append(msg)

    def last(self, node: int, cmd: int) -> bytes:
        return next(bytes(m.data) for m in reversed(self.got)
                    if m.arbitration_id == node << 5 | cmd)

    def beat(self, node: int) -> tuple[int, int]:
        err, state = struct.unpack_from("<IB", self.last(node, 1))
        return err, state

    def arm(self, mode: int = 1) -> None:
        for n in NODES:
            self.send(n, 0x0B, struct.pack("<II", 2, mode))
            self.send(n, 0x07, struct.pack("<I4x", 8))


def test_heartbeat_and_encoder_rates_and_off() -> None:
    rig = Rig(heartbeat_ms=100, encoder_ms=10)
    rig.step(1000)
    ids = Counter(m.arbitration_id for m in rig.got)
    for n in NODES:
        assert ids[n << 5 | 1] == 11            # t = 0, 100, ..., 1000 ms
        assert ids[n << 5 | 9] == 101
    quiet = Rig(heartbeat_ms=0, encoder_ms=20)
    quiet.step(100)
    ids = Counter(m.arbitration_id for m in quiet.got)
    assert all(ids[n << 5 | 1] == 0 and ids[n << 5 | 9] == 6 for n in NODES)


def test_closed_loop_drives_the_wheel_at_motor_turns_per_second() -> None:
    rig = Rig()
    rig.step(0)
    assert rig.beat(2) == (0, 1)
    rig.arm()
    rig.send(2, 0x0D, struct.pack("<ff", 2.0, 0.0))        # 2 motor turns/s on wheel 2
    rig.step(1)
    rig.step(2000)
    assert rig.beat(2) == (0, 8)
    wheel = rig.emu.truth.wheel_rad_s[1]
    assert wheel == pytest.approx(2.0 * 2 * math.pi * -1 / 4.0, rel=1e-6)
    pos, vel = struct.unpack("<ff", rig.last(2, 9))
    assert vel == pytest.approx(2.0, rel=1e-5)
    assert pos > 2.0
    rig.send(2, 0x07, struct.pack("<I4x", 1))                # idle: the wheel stops
    rig.step(2001)
    rig.step(4000)
    assert rig.beat(2) == (0, 1)
    assert rig.emu.truth.wheel_rad_s[1] == 0.0


def test_vel_ramp_limits_the_acceleration() -> None:
    rig = Rig(vel_ramp_rate_turns_s2=1.0)
    rig.arm(mode=2)
    rig.send(1, 0x0D, struct.pack("<ff", 2.0, 0.0))
    rig.step(1)
    rig.step(1001)
    assert rig.emu.truth.wheel_rad_s[0] == pytest.approx(2 * math.pi * 1.0, rel=0.02)


@pytest.mark.parametrize("fw", ["0.5", "0.6"])
def test_the_watchdog_latches_and_clear_errors_releases(fw: str) -> None:
    bit = {"0.5": 0x800, "0.6": 0x01000000}[fw]
    rig = Rig(firmware=fw, watchdog_timeout_s=0.1)
    for t in range(0, 300, 10):                    # setpoints every 10 ms: fed
        for n in NODES:
            rig.send(n, 0x0D, struct.pack("<ff", 0.0, 0.0))
        rig.step(t)
    rig.arm()
    rig.step(300)
    assert rig.beat(1) == (0, 8)
    for t in range(310, 600, 10):                   # node 1 hears only heartbeat requests
        rig.send(1, 0x01, remote=True)
        for n in NODES[1:]:
            rig.send(n, 0x0D, struct.pack("<ff", 0.0, 0.0))
        rig.step(t)
    if fw == "0.5":
        assert rig.beat(1) == (0, 8)                  # every frame to the node feeds it
        assert rig.emu.watchdog_trips == 0
        for t in range(600, 800, 10):                 # then silence on node 1 only
            for n in NODES[1:]:
                rig.send(n, 0x0D, struct.pack("<ff", 0.0, 0.0))
            rig.step(t)
    assert rig.beat(1) == (bit, 1)
    assert rig.beat(2) == (0, 8)
    assert rig.emu.watchdog_trips == 1
    rig.send(1, 0x07, struct.pack("<I4x", 8))         # refused while latched
    rig.send(1, 0x01, remote=True)                    # the answer shows the state at once
    rig.step(801)
    assert rig.beat(1) == (bit, 1)
    assert rig.emu.axes.axes[0].stats.refused == 1
    rig.send(1, 0x18, b"" if fw == "0.5" else b"\x00")
    rig.send(1, 0x07, struct.pack("<I4x", 8))
    for t in range(811, 1011, 10):                  # fed again
        rig.send(1, 0x0D, struct.pack("<ff", 0.0, 0.0))
        rig.step(t)
    assert rig.beat(1) == (0, 8)


def test_estop_refusal_rtr_and_bad_length() -> None:
    rig = Rig(refuse_closed_loop=(3,))
    rig.arm()
    rig.step(1)
    rig.step(100)
    assert rig.beat(3) == (0, 1)                       # a drive that refuses closed loop
    assert rig.beat(4) == (0, 8)
    rig.send(4, 0x02)
    rig.send(2, 0x0D, b"\x00" * 4)                     # ignored: not CAN Simple's length
    rig.send(1, 0x09, remote=True)
    rig.step(101)
    rig.step(200)
    assert rig.beat(4) == (0x02000000, 1)
    assert rig.emu.axes.axes[1].stats.bad_length == 1
    assert rig.emu.rtr_answered == 1


def test_the_emulator_does_not_use_the_firmwares_odrive_layouts() -> None:
    from pathlib import Path

    import hil.odrive

    for path in Path(hil.odrive.__file__).parent.glob("*.py"):
        text = path.read_text(encoding="utf-8")
        assert "omr_fw.protocol.odrive" not in text, path
        assert "odrive-cansimple" not in text, path
