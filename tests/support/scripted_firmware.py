"""A scripted firmware for the emulator tests: the firmware's side of the bus, built with
cantools and the emulator's CRC (not with the emulator's codec).

tests/support/test_scripted_firmware.py checks that it speaks the DBC correctly."""

from __future__ import annotations

import uuid
from collections import defaultdict
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import can

from hil.e2e import crc8_profile2, data_ids
from hil.emulator import Emulator
from hil.plant_config import IDEAL, PlantConfig
from omr_fw.config import Config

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
