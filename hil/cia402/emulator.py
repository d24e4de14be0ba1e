"""CiA 402 drives on one bus, on the simulated clock: what the firmware's cia402 link talks to.

The lockstep contract of :mod:`hil.emulator`: :meth:`Cia402Drives.run_until` advances every
drive (ramps, heartbeat consumer, heartbeat producer) to ``t_ns``; :meth:`Cia402Drives.receive`
drains the bus and hands each frame to ``canopen``'s dispatch (:meth:`canopen.Network.notify`),
where the LocalNodes answer SDO and NMT and the drives take RPDOs and answer SYNC, all now.
:meth:`Cia402Drives.serving` runs the same dispatch on a listener thread instead, for a master's
blocking SDO start-up; the lockstep resumes when it ends.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import can

from hil.cia402.drive import DriveSpec, EmulatedDrive


def _discarded(msg: can.Message) -> bool:
    """A frame a CiA 301 device's CAN stack drops before any service sees it.

    The predefined connection set is 11-bit and data frames only; an NMT command is two bytes
    and an SDO request eight (CiA 301), and ``canopen``'s handlers raise on shorter ones.
    """
    if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
        return True
    fid, n = msg.arbitration_id, len(msg.data)
    return (fid == 0x000 and n != 2) or (0x601 <= fid <= 0x67F and n != 8)


class _Dispatch(can.Listener):
    def __init__(self, drives: Cia402Drives) -> None:
        self.drives = drives

    def on_message_received(self, msg: can.Message) -> None:
        self.drives.served += 1
        self.drives.network.notify(msg.arbitration_id, msg.data, msg.timestamp)


@functools.cache
def _counting_network() -> Any:
    """The counting ``canopen.Network`` class, defined when the first drives are built.

    ``canopen`` is the cia402 extra: importing this module must not need it.
    """
    import canopen  # noqa: PLC0415

    class CountingNetwork(canopen.Network):
        """A network whose sends are counted by ID (a send the bus refuses is counted, not raised).

        The drives send on the simulated clock from the SIL's loop, which must not die on a bus
        error any more than a real drive stops for one.
        """

        def __init__(self, bus: can.BusABC) -> None:
            super().__init__(bus)
            self.own_bus = bus
            self.sent = 0
            self.send_errors = 0
            self.by_id: dict[int, int] = {}
            self.stamp_s = 0.0

        def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
            self.send_raw(can.Message(is_extended_id=can_id > 0x7FF, arbitration_id=can_id,
                                      data=data, is_remote_frame=remote,
                                      timestamp=self.stamp_s))

        def send_raw(self, msg: can.Message) -> None:
            """Send ``msg`` as it is, counted."""
            try:
                with self.send_lock:
                    self.own_bus.send(msg)
            except can.CanError:
                self.send_errors += 1
                return
            self.sent += 1
            fid = msg.arbitration_id
            self.by_id[fid] = self.by_id.get(fid, 0) + 1

    return CountingNetwork


class Cia402Drives:
    """The drives of ``specs`` on ``bus``; call :meth:`boot` to power them on."""

    def __init__(self, bus: can.BusABC, specs: Sequence[DriveSpec]) -> None:
        self.bus = bus
        self.network = _counting_network()(bus)
        self.drives = tuple(EmulatedDrive(self.network, s) for s in specs)
        self.by_node = {d.spec.node_id: d for d in self.drives}
        self.now_ns = 0
        self.frames_received = 0
        #: Frames taken on the listener thread (:meth:`serving`) and by :meth:`settle`.
        self.served = 0
        #: Simulated time [ns] of the last SYNC taken (-1: none): the TPDOs' sample time.
        self.sync_ns = -1

    @property
    def frames_sent(self) -> int:
        """Every frame the drives sent (SDO answers included)."""
        return int(self.network.sent)

    @property
    def send_errors(self) -> int:
        """Sends the bus refused."""
        return int(self.network.send_errors)

    def sent_by_id_name(self) -> dict[str, int]:
        """Frames sent per COB-ID, named ``0x<id>``."""
        return {f"0x{fid:03X}": n for fid, n in sorted(self.network.by_id.items())}

    def send(self, msg: can.Message) -> None:
        """Send another frame of this side of the bus (the SIL's pose source), counted."""
        self.network.send_raw(msg)

    def boot(self) -> None:
        """Every drive powers on: boot-up message, pre-operational."""
        for d in self.drives:
            d.boot()

    def run_until(self, t_ns: int) -> None:
        """Advance every drive to ``t_ns``."""
        self.now_ns = t_ns
        self.network.stamp_s = t_ns * 1e-9
        for d in self.drives:
            d.run_until(t_ns)

    def receive(self) -> None:
        """Take every frame waiting on the bus now.

        ``canopen.Network.notify``'s dispatch, its callbacks found once per frame here (every
        frame of the lockstep passes): the subscribers of the ID in order, then the scanner.
        """
        recv = self.bus.recv
        network = self.network
        subscribers = network.subscribers
        scanned = network.scanner.on_message_received
        stamp_s = self.now_ns * 1e-9
        while (msg := recv(0.0)) is not None:
            self.frames_received += 1
            if _discarded(msg):
                continue
            fid = msg.arbitration_id
            if fid == 0x080:
                self.sync_ns = self.now_ns
            callbacks = subscribers.get(fid)
            if callbacks:
                data = msg.data
                for callback in callbacks:
                    callback(fid, data, stamp_s)
            scanned(fid)

    def take(self, msg: can.Message) -> None:
        """One frame now, as :meth:`receive` takes each (the live emulator's listener thread).

        :meth:`receive` keeps its own loop with the look-ups made once per drain: it is the
        lockstep's per-tick path; a frame dropped here is dropped there.
        """
        self.frames_received += 1
        if _discarded(msg):
            return
        if msg.arbitration_id == 0x080:
            self.sync_ns = self.now_ns
        self.network.notify(msg.arbitration_id, msg.data, self.now_ns * 1e-9)

    def settle(self) -> int:
        """Take what a master's start-up left on the bus after :meth:`serving`; how many."""
        n = 0
        while (msg := self.bus.recv(0.0)) is not None:
            n += 1
            self.network.notify(msg.arbitration_id, msg.data, self.now_ns * 1e-9)
        return n

    @contextmanager
    def serving(self) -> Iterator[None]:
        """Answer frames on a listener thread while the block runs (a master's SDO start-up)."""
        notifier = can.Notifier(self.bus, [_Dispatch(self)], 0.05)
        try:
            yield
        finally:
            notifier.stop(1.0)
