"""The CiA 402 robot on a real bus in real time (``omr-hil emulate``): drives that answer at once.

A drive on a bus answers an SDO request or a SYNC within its own cycle, whenever it comes, and
the firmware's SDO start-up waits 0.3 s for each answer: the lockstep's once-a-step
:meth:`~hil.cia402.plant_side.Cia402Emulator.receive` would answer a step late (50 ms at the
real-bus tests' 20 Hz, seconds on a stalled emulated CPU). So every frame is dispatched on a
listener thread as it arrives, and the real-time loop's steps (plant, ramps, heartbeats) and
that dispatch take one lock: each sees the drives whole, as the lockstep does.
"""

from __future__ import annotations

import threading
from types import TracebackType
from typing import Any

import can

from hil.cia402.plant_side import Cia402Emulator


class _Dispatch(can.Listener):
    def __init__(self, emulator: LiveCia402Emulator) -> None:
        self.emulator = emulator

    def on_message_received(self, msg: can.Message) -> None:
        self.emulator.take(msg)


class LiveCia402Emulator(Cia402Emulator):
    """:class:`Cia402Emulator` whose drives take each frame on arrival; use it as a context.

    Entering powers the drives on (boot-up messages, pre-operational) and starts the listener;
    leaving stops it, after which :meth:`receive` drains what came meanwhile, as the lockstep's.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._lock = threading.Lock()
        self._notifier: can.Notifier | None = None

    def __enter__(self) -> LiveCia402Emulator:
        with self._lock:
            self.drives.boot()
        self._notifier = can.Notifier(self.bus, [_Dispatch(self)], 0.05)
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        notifier, self._notifier = self._notifier, None
        if notifier is not None:
            notifier.stop(1.0)

    def take(self, msg: can.Message) -> None:
        """Act on one frame now (the listener thread's)."""
        with self._lock:
            self.drives.take(msg)

    def run_until(self, t_ns: int) -> None:
        with self._lock:
            super().run_until(t_ns)

    def receive(self) -> None:
        """Nothing while the listener takes the frames; after it, drain the bus."""
        if self._notifier is None:
            with self._lock:
                super().receive()
