"""CiA 402 drives on one bus, on the simulated clock: what the firmware's cia402 link talks to.

The lockstep contract of :mod:`hil.emulator`: :meth:`Cia402Drives.run_until` advances every
drive (ramps, heartbeat consumer, heartbeat producer) to ``t_ns``; :meth:`Cia402Drives.receive`
drains the bus and hands each frame to ``canopen``'s dispatch (:meth:`canopen.Network.notify`),
where the LocalNodes answer SDO and NMT and the drives take RPDOs and answer SYNC, all now.
:meth:`Cia402Drives.serving` runs the same dispatch on a listener thread instead, for a master's
blocking SDO start-up; the lockstep resumes when it ends.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import can
import canopen

from hil.cia402.drive import DriveSpec, EmulatedDrive


class _Dispatch(can.Listener):
    def __init__(self, network: Any) -> None:
        self.network = network

    def on_message_received(self, msg: can.Message) -> None:
        self.network.notify(msg.arbitration_id, msg.data, msg.timestamp)


class Cia402Drives:
    """The drives of ``specs`` on ``bus``; call :meth:`boot` to power them on."""

    def __init__(self, bus: can.BusABC, specs: Sequence[DriveSpec]) -> None:
        self.bus = bus
        self.network = canopen.Network(bus)
        self.drives = tuple(EmulatedDrive(self.network, s) for s in specs)
        self.by_node = {d.spec.node_id: d for d in self.drives}
        self.now_ns = 0
        self.frames_received = 0

    def boot(self) -> None:
        """Every drive powers on: boot-up message, pre-operational."""
        for d in self.drives:
            d.boot()

    def run_until(self, t_ns: int) -> None:
        """Advance every drive to ``t_ns``."""
        self.now_ns = t_ns
        for d in self.drives:
            d.run_until(t_ns)

    def receive(self) -> None:
        """Take every frame waiting on the bus now."""
        while True:
            msg = self.bus.recv(0.0)
            if msg is None:
                return
            self.frames_received += 1
            self.network.notify(msg.arbitration_id, msg.data, self.now_ns * 1e-9)

    @contextmanager
    def serving(self) -> Iterator[None]:
        """Answer frames on a listener thread while the block runs (a master's SDO start-up)."""
        notifier = can.Notifier(self.bus, [_Dispatch(self.network)], 0.05)
        try:
            yield
        finally:
            notifier.stop(1.0)
