"""Running a safety sequence to its end whatever SIGINT/SIGTERM arrive meanwhile.

Two quick Ctrl-C presses are normal operator behaviour. A Python signal handler that raises
(``KeyboardInterrupt`` from the default SIGINT handler, or a loop's "second signal aborts"
handler) interrupts whatever bytecode runs, so a zero-and-disable sequence cut in the middle
would leave wheels commanded and the motors enabled. :func:`run_uninterrupted` therefore:

* swaps in, for SIGINT and SIGTERM, a handler that only records the signal, for as long as the
  sequence runs (Python runs every handler in the main thread, from the handler installed at
  the moment it runs it, so a signal already pending is recorded too);
* runs the sequence again from its start if a ``KeyboardInterrupt`` still got through (a
  signal handled before the swap took effect): the sequence must be idempotent;
* hands the recorded signals, once each, to the handlers that were installed before, after the
  sequence has completed (``redeliver``): a caller that wanted to be interrupted still is, after
  the stop. A command whose whole job is the sequence (``omr-fw safe-stop``) keeps them instead.

Signals are handled in the main thread only; from another thread the sequence simply runs
(the main thread's handlers cannot interrupt it there).

:class:`StopRequest` is the loop's own handler (``omr-fw run``): the first signal asks the loop
to stop, a further one aborts only a tick stuck for :data:`~omr_fw.reaction_times.STUCK_S`.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from types import FrameType

from omr_fw.reaction_times import STUCK_S

#: The signals that stop the firmware (``omr-fw run``, systemd's stop).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def signals_ignored(signals: Iterable[signal.Signals]) -> Iterator[None]:
    """``signals`` ignored for the block, then their handlers back: for a host tool's stop frames.

    A tool that only sends (``omr-fw host drive``, ``host hold``) has nothing to redeliver a
    signal to once its stop frames are out, so it ignores further ones while they go out rather
    than recording them (:func:`run_uninterrupted`). Outside the main thread there is nothing
    to change.
    """
    try:
        old = {s: signal.signal(s, signal.SIG_IGN) for s in signals}
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


@contextmanager
def signals_interrupt(signals: Iterable[signal.Signals]) -> Iterator[None]:
    """``signals`` raise KeyboardInterrupt for the block, as SIGINT does; then their handlers back.

    A host tool then ends through its ``except KeyboardInterrupt`` and its stop frames whichever
    of them arrives (Python's default for SIGTERM or SIGHUP would end the process without them).
    Main thread only, as :func:`signal.signal` is.
    """
    def on_signal(_sig: int, _frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    old = {s: signal.signal(s, on_signal) for s in signals}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


def run_uninterrupted(sequence: Callable[[], None], *,
                      redeliver: bool = True) -> tuple[int, ...]:
    """Run ``sequence`` to completion with :data:`STOP_SIGNALS` deferred; returns them.

    The returned tuple lists the signals that arrived while it ran (each once, in arrival
    order). With ``redeliver`` they have been re-raised to the previous handlers before
    returning, so with the default SIGINT handler this raises ``KeyboardInterrupt`` after the
    sequence completed.
    """
    if threading.current_thread() is not threading.main_thread():
        sequence()
        return ()
    caught: list[int] = []

    def record(signum: int, _frame: FrameType | None) -> None:
        if signum not in caught:
            caught.append(signum)

    previous: dict[int, Callable[[int, FrameType | None], object] | int | None] = {}
    done = False
    while not done:
        try:
            for signum in STOP_SIGNALS:
                if signum not in previous:
                    previous[signum] = signal.signal(signum, record)
            sequence()
            done = True
        except KeyboardInterrupt:
            if signal.SIGINT not in caught:
                caught.append(signal.SIGINT)
    for restored, handler in previous.items():
        signal.signal(restored, handler)
    if redeliver:
        for pending in caught:
            signal.raise_signal(pending)
    return tuple(caught)


class StopRequest:
    """The signal handler of ``omr-fw run``'s loop: the first signal asks to stop.

    A further signal raises ``KeyboardInterrupt`` (aborting the tick) only when the request is
    older than :data:`STUCK_S` and the shutdown has not begun: a loop that does not come round
    to its stop check. Once :attr:`stopping` is set every signal is only counted.
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.requested = False
        self.stopping = False
        self.signals = 0
        self._clock = clock
        self._requested_at = 0.0

    def __call__(self, _signum: int, _frame: FrameType | None) -> None:
        self.signals += 1
        now = self._clock()
        if not self.requested:
            self.requested = True
            self._requested_at = now
        elif not self.stopping and now - self._requested_at > STUCK_S:
            raise KeyboardInterrupt
