"""A bring-up tool and an emulator of ``hil`` in lockstep on python-can's virtual bus.

The tool's configuration and the emulator's may differ: the emulator's ``[wheels]`` is how the
motors are really mounted, the tool's what the user configured.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can

from hil.emulator import Emulator
from hil.odrive.axes import OdriveSettings
from hil.odrive.emulator import OdriveEmulator, odrive_settings
from hil.plant_config import PlantConfig, load_plant, resolve_motor_timeout_s
from omr_fw.bringup.driver import MotorDriver
from omr_fw.config import Config, load_config
from omr_fw.protocol.dbc import load_dbc_for
from omr_fw.protocol.motor_link import open_motor_link

_channels = itertools.count()


def config(protocol: str, *sets: str) -> Config:
    """The default configuration on ``protocol``; ``odrive-0.5`` is ODrive on firmware 0.5."""
    if protocol == "odrive-0.5":
        return load_config(None, ["motors.protocol=odrive", 'motors.odrive_firmware="0.5"',
                                  *sets])
    return load_config(None, [f"motors.protocol={protocol}", *sets])


@dataclass
class Lockstep:
    """The driver's clock: before tick k the emulator takes the frames of tick k-1, then runs
    to t_k (the SIL's order); it integrates the true wheel angles from the plant's truth."""

    emu: Any
    period_ns: int
    on_tick: Callable[[int], None] | None = None
    next_tick: int = 0
    angle_rad: list[float] = field(default_factory=lambda: [0.0] * 4)
    #: The emulator runs this far ahead of the tool: :meth:`stall` models a host that stops.
    offset_ns: int = 0

    def stall(self, seconds: float) -> None:
        """The tool's process stops for ``seconds`` (the plant and its controllers run on)."""
        self.offset_ns += round(seconds * 1e9)

    def start(self) -> None:
        """Time only runs forward: a second run continues where the first ended."""

    def wait_next(self) -> int:
        k = self.next_tick
        before = self.emu.truth.wheel_rad_s
        self.emu.receive()
        self.emu.run_until(k * self.period_ns + self.offset_ns)
        after = self.emu.truth.wheel_rad_s
        dt = self.period_ns * 1e-9 if k else 0.0
        for i in range(4):
            self.angle_rad[i] += 0.5 * (before[i] + after[i]) * dt
        self.next_tick = k + 1
        if self.on_tick is not None:
            self.on_tick(k)
        return k


class DroppingBus(can.BusABC):
    """The tool's side of the bus, losing every frame on ``drop`` (an unplugged controller)."""

    def __init__(self, inner: can.BusABC, drop: frozenset[int]) -> None:
        self.inner = inner
        self.drop = drop
        super().__init__(channel=inner.channel_info)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        while True:
            msg = self.inner.recv(timeout)
            if msg is None or msg.arbitration_id not in self.drop:
                return msg, False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


@dataclass
class Rig:
    driver: MotorDriver
    emu: Any
    clock: Lockstep
    buses: tuple[can.BusABC, ...]
    channel: str

    def close(self) -> None:
        for bus in self.buses:
            bus.shutdown()


def rig(tool_cfg: Config, true_cfg: Config | None = None, *, plant: PlantConfig | None = None,
        settings: OdriveSettings | None = None, drop: frozenset[int] = frozenset(),
        echo: bool = False, fail_at: int = 0) -> Rig:
    true_cfg = true_cfg if true_cfg is not None else tool_cfg
    plant = plant if plant is not None else load_plant("default")
    channel = f"omr-motors-{next(_channels)}"
    bus_tool = can.Bus(interface="virtual", channel=channel)
    bus_emu = can.Bus(interface="virtual", channel=channel)
    db = load_dbc_for(tool_cfg.bus)
    rate = true_cfg.controller.rate_hz
    emu: Any
    if true_cfg.motors.protocol == "odrive":
        emu = OdriveEmulator(true_cfg, plant, bus_emu, initial_pose=(0.0, 0.0, 0.0), db=db,
                             settings=settings or odrive_settings(
                                 true_cfg, resolve_motor_timeout_s(plant, rate, true_cfg)))
    else:
        emu = Emulator(true_cfg, plant, bus_emu, rate_hz=rate, initial_pose=(0.0, 0.0, 0.0),
                       db=db)
    clock = Lockstep(emu, round(tool_cfg.period_s * 1e9))
    link = open_motor_link(tool_cfg.motors.protocol, db, cfg=tool_cfg)
    tool_bus: can.BusABC = DroppingBus(bus_tool, drop) if drop else bus_tool
    if echo:
        tool_bus = EchoingBus(tool_bus)
    if fail_at:
        tool_bus = FailingBus(tool_bus, fail_at)
    driver = MotorDriver(tool_bus, link, clock, tool_cfg.period_s)
    return Rig(driver, emu, clock, (tool_bus, bus_emu), channel)


class FailingBus(can.BusABC):
    """The tool's side of the bus, whose receive fails from the ``fail_at``-th call on."""

    def __init__(self, inner: can.BusABC, fail_at: int) -> None:
        self.inner = inner
        self.fail_at = fail_at
        self.calls = 0
        self.sent: list[can.Message] = []
        super().__init__(channel=inner.channel_info)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self.calls += 1
        if self.calls >= self.fail_at:
            raise can.CanOperationError("adapter gone")
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


class EchoingBus(can.BusABC):
    """A bus that hands back every frame this process sends, as python-can's udp_multicast
    does (:func:`omr_fw.busio.echoes_own_frames` tells such a bus by its module)."""

    __module__ = "can.interfaces.udp_multicast.bus"

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.echoes: list[can.Message] = []
        super().__init__(channel=inner.channel_info)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        self.echoes.append(can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data),
                                       is_extended_id=msg.is_extended_id,
                                       is_remote_frame=msg.is_remote_frame, dlc=msg.dlc))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.echoes:
            return self.echoes.pop(0), False
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()
