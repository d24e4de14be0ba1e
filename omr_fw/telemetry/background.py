"""``omr-fw run --record``/``--foxglove``: telemetry written by a thread of its own.

The loop hands each tick over with :meth:`TickRecorder.submit`: a copy of the black-box row
and the status it already took, appended to a bounded deque (an append never waits on a lock
the writer holds). A full queue drops the tick and counts it: the loop never waits for the
file. The writer thread polls the queue and writes through
:class:`~omr_fw.telemetry.recording.Recording`; :meth:`TickRecorder.close` writes what is still
queued and finishes the file. The counts go into ``run``'s stop line (:meth:`describe`).

Both threads share the interpreter lock: the writer gives it up after every tick it writes, so
that a loop waking while the writer is busy need not wait out the interpreter's switch interval
(5 ms by default, half a period at 100 Hz).
"""

from __future__ import annotations

import threading
import time
from array import array
from collections import deque
from typing import Any

from omr_fw.runtime.status import FirmwareStatus
from omr_fw.telemetry.recording import Recording, reference_of
from omr_fw.telemetry.scene import Footprint, scene_every

#: Ticks the queue holds before it drops [s of loop time]: a writer stalled this long loses
#: ticks, the loop nothing.
QUEUE_S = 5.0
#: How long the writer sleeps on an empty queue [s].
POLL_S = 0.02


class TickRecorder:
    """Queue of ticks from the loop to a writer thread that records them (module docstring)."""

    def __init__(self, fw: Any, recording: Any, *, period_ns: int, t0_ns: int,
                 capacity: int) -> None:
        """``t0_ns``: the stamp of tick 0; tick k is stamped ``t0_ns + k × period_ns``."""
        self._fw = fw
        self._rec = recording
        self._period_ns = period_ns
        self.t0_ns = t0_ns
        self.capacity = max(1, capacity)
        self._queue: deque[tuple[int, array[float], FirmwareStatus]] = deque()
        self._row = fw.blackbox.new_row()
        self.submitted = 0
        self.dropped = 0
        self.written = 0
        self.error = ""
        #: The live view's ``ws://`` address ("" when only recording to a file).
        self.url = str(getattr(recording, "url", ""))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._write_loop, name="omr-record",
                                        daemon=True)
        self._thread.start()

    def submit(self, k: int, st: FirmwareStatus) -> None:
        """Hand tick ``k`` (just run; ``st`` its status) to the writer, or count it dropped."""
        self.submitted += 1
        if len(self._queue) >= self.capacity or not self._fw.blackbox.latest_into(self._row):
            self.dropped += 1
            return
        self._queue.append((self.t0_ns + k * self._period_ns, array("d", self._row), st))

    def _write_loop(self) -> None:
        queue = self._queue
        stop = self._stop
        try:
            while True:
                if queue:
                    t_ns, row, st = queue.popleft()
                    self._rec.tick(t_ns, row, st)
                    self.written += 1
                    time.sleep(0)   # hand the GIL to a loop that woke meanwhile
                elif stop.is_set():
                    return
                else:
                    stop.wait(POLL_S)
        except Exception as exc:  # a full disk: the run goes on, the stop line says so
            self.error = f"{type(exc).__name__}: {exc}"

    def close(self) -> None:
        """Write what is queued, finish the file and end the thread."""
        self._stop.set()
        self._thread.join()
        try:
            self._rec.close()
        except Exception as exc:  # reported in the stop line, not raised past the safe stop
            self.error = self.error or f"{type(exc).__name__}: {exc}"

    def describe(self, path: str) -> str:
        """The stop line's part: what was written (to the file or server ``path``) and dropped."""
        lost = self.submitted - self.written - self.dropped
        text = f"recorded {self.written} ticks to {path}, dropped {self.dropped}"
        if self.error:
            text += f", recording failed ({self.error}; {lost} ticks lost)"
        return text


def open_recorder(path: str | None, fw: Any, *, period_ns: int, t0_ns: int,
                  serve: tuple[str, int] | None = None) -> TickRecorder:
    """The recorder of ``run --record PATH`` and/or ``--foxglove`` (``serve``).

    Raises the one-line error without the extra, or when the file or the address cannot be had.
    """
    recording = Recording(path, reference_of(fw.tables), serve=serve,
                          footprint=Footprint.of(fw.cfg),
                          scene_every=scene_every(1e9 / period_ns))
    capacity = round(QUEUE_S * 1e9 / period_ns)
    return TickRecorder(fw, recording, period_ns=period_ns, t0_ns=t0_ns, capacity=capacity)


