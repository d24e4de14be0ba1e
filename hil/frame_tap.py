"""The emulator's bus seen by its recording: every frame it sends or receives, on ``/can/frames``.

``omr-hil emulate --record``/``--foxglove`` hand the emulator a :class:`FrameTap` instead of the
bus: its ``send`` and ``recv`` are the bus's, and each frame that passes is also given to the
recording (:meth:`omr_fw.telemetry.recording.Recording.frame`), stamped with the emulator's
simulated time at that moment and named by its sending node in the DBC. Everything else
(``channel_info``, ``shutdown``, filters) is the bus's own: the emulator behaves as without it,
and the frames on the bus are the same.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import can

#: What a frame is given to: (t_ns, arbitration id, extended, payload, sender).
FrameSink = Callable[[int, int, bool, bytes, str], None]


class FrameTap:
    """A bus that also hands every frame through it to ``sink`` (module docstring).

    The emulator is built on the tap, so it is attached afterwards (:meth:`attach`): its simulated
    time stamps the frames, its DBC names their senders.
    """

    def __init__(self, bus: can.BusABC, sink: FrameSink) -> None:
        self._bus = bus
        self._sink = sink
        self._senders: dict[int, str] = {}
        self.clock: Callable[[], int] = lambda: 0

    def attach(self, emulator: Any) -> None:
        """Stamp with ``emulator.t_ns`` [ns] and name senders from ``emulator.db``."""
        self._senders = {msg.frame_id: ",".join(msg.senders) for msg in emulator.db.messages}
        self.clock = lambda: int(emulator.t_ns)

    def _tap(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        self._sink(self.clock(), fid, msg.is_extended_id, bytes(msg.data),
                   self._senders.get(fid, ""))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send ``msg`` on the bus, then record it (a frame the bus refused is not recorded)."""
        self._bus.send(msg, timeout)
        self._tap(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The bus's next frame, recorded."""
        msg = self._bus.recv(timeout)
        if msg is not None:
            self._tap(msg)
        return msg

    def __getattr__(self, name: str) -> Any:
        return getattr(self._bus, name)
