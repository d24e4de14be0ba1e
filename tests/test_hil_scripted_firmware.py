"""A scripted firmware for the emulator tests, and the checks that it speaks the DBC correctly.

It builds frames with cantools (not with the emulator's codec) and the emulator's CRC, which
test_hil_e2e proves equal to cantools'; the tests below check the frames against cantools'
own CRC, so the emulator is never tested only against itself.
"""

from __future__ import annotations

import uuid
from collections import defaultdict
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import can
from cantools.autosar.end_to_end import compute_profile2_crc

from hil.e2e import crc8_profile2, data_ids
from hil.emulator import Emulator
from hil.plant_config import IDEAL, PlantConfig
from omr_fw.config import Config
from omr_fw.protocol.dbc import load_dbc

MS = 1_000_000


class ScriptedFirmware:
    """Plays the firmware's side of the bus: enable, setpoint sets, frame decoding."""

    def __init__(self, bus: Any, db: Any) -> None:
        self.bus = bus
        self.db = db
        self.counters: dict[str, int] = defaultdict(int)

    def frame(self, name: str, *, counter: int | None = None, corrupt_crc: bool = False,
              **signals: float) -> can.Message:
        msg = self.db.get_message_by_name(name)
        if counter is None:
            counter = self.counters[name]
            self.counters[name] = (counter + 1) % 16
        values: dict[str, float] = {s.name: 0 for s in msg.signals}
        values.update(signals)
        values[f"{name}_Counter"] = counter
        data = bytearray(msg.encode(values))
        data[0] = crc8_profile2(data, data_ids(msg)[counter])
        if corrupt_crc:
            data[0] ^= 0x5A
        return can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False)

    def send(self, name: str, **kwargs: Any) -> can.Message:
        m = self.frame(name, **kwargs)
        self.bus.send(m)
        return m

    def enable(self, *, on: bool = True, clear_fault: bool = False) -> None:
        self.send("MotorEnable", Motor_Enable=int(on), Motor_ClearFault=int(clear_fault))

    def send_set(self, wheel_rad_s: Sequence[float], *, counter: int | None = None,
                 halves: str = "AB", corrupt: str = "") -> int:
        """Send one setpoint set (wheel speeds of wheels 1..4 [rad/s]); returns its counter."""
        if counter is None:
            counter = self.counters["set"]
            self.counters["set"] = (counter + 1) % 16
        w1, w2, w3, w4 = wheel_rad_s
        for half in halves:
            if half == "A":
                self.send("MotorCmdA", counter=counter, corrupt_crc="A" in corrupt,
                          W1_SpeedCmd=w1, W2_SpeedCmd=w2)
            else:
                self.send("MotorCmdB", counter=counter, corrupt_crc="B" in corrupt,
                          W3_SpeedCmd=w3, W4_SpeedCmd=w4)
        return counter

    def drain(self) -> list[can.Message]:
        out = []
        while (m := self.bus.recv(timeout=0)) is not None:
            out.append(m)
        return out

    def decode(self, msg: can.Message) -> dict[str, Any]:
        return dict(self.db.decode_message(msg.arbitration_id, msg.data, decode_choices=False))

    def name_of(self, msg: can.Message) -> str:
        return str(self.db.get_message_by_frame_id(msg.arbitration_id).name)


@contextmanager
def rig(plant: PlantConfig = IDEAL, *, cfg: Config | None = None, rate_hz: float = 100.0,
        initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0), seed: int = 0
        ) -> Iterator[tuple[Emulator, ScriptedFirmware]]:
    """An emulator and a scripted firmware on a fresh virtual bus (timestamps = simulated)."""
    channel = f"hil-test-{uuid.uuid4().hex}"
    emu_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    fw_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    try:
        emu = Emulator(cfg or Config(), plant, emu_bus, rate_hz=rate_hz,
                       initial_pose=initial_pose, seed=seed)
        yield emu, ScriptedFirmware(fw_bus, emu.db)
    finally:
        emu_bus.shutdown()
        fw_bus.shutdown()


def test_scripted_frames_carry_cantools_crc_and_counters() -> None:
    db = load_dbc()
    fw = ScriptedFirmware(None, db)
    for name in ("MotorEnable", "MotorCmdA", "MotorCmdB"):
        msg = db.get_message_by_name(name)
        for expected_counter in range(20):
            m = fw.frame(name)
            data = bytes(m.data)
            assert data[1] & 0x0F == expected_counter % 16
            assert data[0] == compute_profile2_crc(data, data_ids(msg)[expected_counter % 16])


def test_corrupted_frame_fails_cantools_crc() -> None:
    db = load_dbc()
    fw = ScriptedFirmware(None, db)
    m = fw.frame("MotorCmdA", counter=3, corrupt_crc=True, W1_SpeedCmd=1.0)
    data = bytes(m.data)
    assert data[0] != compute_profile2_crc(data, data_ids(db.get_message_by_name("MotorCmdA"))[3])


class _ListBus:
    def __init__(self) -> None:
        self.sent: list[can.Message] = []

    def send(self, msg: can.Message) -> None:
        self.sent.append(msg)


def test_set_halves_share_one_counter_and_advance_by_one() -> None:
    bus = _ListBus()
    fw = ScriptedFirmware(bus, load_dbc())
    for _ in range(17):
        fw.send_set((1.0, 2.0, 3.0, 4.0))
    counters = [(fw.name_of(m), fw.decode(m)) for m in bus.sent]
    a = [d["MotorCmdA_Counter"] for n, d in counters if n == "MotorCmdA"]
    b = [d["MotorCmdB_Counter"] for n, d in counters if n == "MotorCmdB"]
    assert a == b == [k % 16 for k in range(17)]
    assert counters[0][1]["W1_SpeedCmd"] == 1.0
    assert counters[1][1]["W4_SpeedCmd"] == 4.0
