"""A scripted fake of the motor controllers and pose source, for tests of ``omr-fw run``.

Deliberately dumb and independent of the firmware's codec: cantools encodes and decodes, cantools
computes the E2E CRC. It answers Enable with Enabled status, reports the last commanded speeds as
measured speeds, publishes a fixed pose, and records every frame the firmware sends.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

import can
import cantools
from cantools.autosar.end_to_end import compute_profile2_crc

from omr_fw.protocol.dbc import default_dbc_path


def data_ids(msg: Any) -> list[int]:
    return [int(x) for x in str(msg.dbc.attributes["E2E_DataIDs"].value).split(",")]


def encode(msg: Any, values: dict[str, float], counter: int) -> bytes:
    prefix = msg.name
    full: dict[str, float] = {s.name: 0 for s in msg.signals}
    full.update(values)
    full[f"{prefix}_Counter"] = counter & 0xF
    full[f"{prefix}_CRC"] = 0
    payload = bytearray(msg.encode(full, strict=False))
    crc = compute_profile2_crc(bytes(payload), data_ids(msg)[counter & 0xF])
    assert crc is not None
    payload[0] = crc
    return bytes(payload)


@dataclass
class Recorded:
    t_s: float
    name: str
    values: dict[str, Any]


@dataclass
class FakeRobot:
    """Motor controllers and pose source on ``channel`` of python-can's virtual bus."""

    channel: str
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    cycle_s: float = 0.01
    records: list[Recorded] = field(default_factory=list)
    enabled: bool = False
    speeds: list[float] = field(default_factory=lambda: [0.0] * 4)

    def __post_init__(self) -> None:
        self.db: Any = cantools.database.load_file(str(default_dbc_path()))
        self.bus = can.Bus(interface="virtual", channel=self.channel)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._counters: dict[str, int] = {}

    def start(self) -> FakeRobot:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        while (msg := self.bus.recv(timeout=0)) is not None:   # what arrived before the stop
            self._on_frame(msg)
        self.bus.shutdown()

    def _send(self, name: str, values: dict[str, float]) -> None:
        msg = self.db.get_message_by_name(name)
        c = self._counters.get(name, 0)
        self._counters[name] = (c + 1) & 0xF
        self.bus.send(can.Message(arbitration_id=msg.frame_id, is_extended_id=False,
                                  data=encode(msg, values, c)))

    def _publish(self) -> None:
        for n in range(1, 5):
            self._send(f"WheelFb{n}", {f"W{n}_Status": 1 if self.enabled else 0,
                                       f"W{n}_Speed": self.speeds[n - 1] if self.enabled else 0,
                                       f"W{n}_Position": 0})
        x, y, phi = self.pose
        counter = self._counters.get("PoseA", 0)
        self._counters["PoseB"] = counter
        self._send("PoseA", {"Pose_Valid": 1, "Pose_X": x, "Pose_Y": y})
        self._send("PoseB", {"Pose_Phi": phi, "Pose_Age": 0.0})

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            while (msg := self.bus.recv(timeout=0)) is not None:
                self._on_frame(msg)
            now = time.monotonic()
            if now >= next_t:
                self._publish()
                next_t += self.cycle_s
            time.sleep(0.001)

    def _on_frame(self, frame: can.Message) -> None:
        try:
            msg: Any = self.db.get_message_by_frame_id(frame.arbitration_id)
        except KeyError:
            return
        values: dict[str, Any] = dict(msg.decode(bytes(frame.data), decode_choices=False))
        self.records.append(Recorded(time.monotonic(), msg.name, dict(values)))
        if msg.name == "MotorEnable":
            self.enabled = bool(values["Motor_Enable"])
        elif msg.name == "MotorCmdA":
            self.speeds[0], self.speeds[1] = values["W1_SpeedCmd"], values["W2_SpeedCmd"]
        elif msg.name == "MotorCmdB":
            self.speeds[2], self.speeds[3] = values["W3_SpeedCmd"], values["W4_SpeedCmd"]

    def last(self, name: str) -> dict[str, Any]:
        for rec in reversed(self.records):
            if rec.name == name:
                return rec.values
        raise AssertionError(f"no {name} frame recorded")
