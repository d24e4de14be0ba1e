"""Injected clocks: time in the loop is an integer tick, never the wall clock.

:class:`RealTimeClock` keeps absolute deadlines (tick n is due at t0 + n·Ts, so jitter never
accumulates) and keeps the reference on time: when the loop wakes up a whole period or more late,
the ticks it missed are skipped and counted as overruns, and the late tick uses the row for *now*.
:class:`SimClock` is driven by the SIL harness, which steps the emulator and the firmware in
lockstep; the same inputs then give bit-identical frames at any speed-up.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass
class LatenessStats:
    """Wake-up lateness of each tick [ns] (a bounded ring of the most recent) and overruns."""

    capacity: int = 100_000
    samples_ns: list[int] = field(default_factory=list)
    overruns: int = 0
    max_ns: int = 0
    _next: int = 0

    def add(self, late_ns: int) -> None:
        """Record one tick's lateness, overwriting the oldest once full."""
        self.max_ns = max(self.max_ns, late_ns)
        if len(self.samples_ns) < self.capacity:
            self.samples_ns.append(late_ns)
        else:
            self.samples_ns[self._next] = late_ns
            self._next = (self._next + 1) % self.capacity


class RealTimeClock:
    """Absolute deadlines on a monotonic nanosecond time source (injected for tests)."""

    def __init__(self, period_s: float, now_ns: Callable[[], int] = time.monotonic_ns,
                 sleep_s: Callable[[float], None] = time.sleep) -> None:
        """``now_ns`` and ``sleep_s`` are injected so deadline arithmetic is testable."""
        if not period_s > 0.0:
            raise ValueError("period must be positive")
        self.period_ns = round(period_s * 1e9)
        self._now_ns = now_ns
        self._sleep_s = sleep_s
        self.t0_ns = 0
        self.next_tick = 0
        self.stats = LatenessStats()

    def start(self) -> None:
        """Tick 0 is due now."""
        self.t0_ns = self._now_ns()
        self.next_tick = 0

    def deadline_ns(self, tick: int) -> int:
        """Absolute due time of ``tick``."""
        return self.t0_ns + tick * self.period_ns

    def wait_next(self) -> int:
        """Sleep until the next tick is due and return its index.

        A wake-up one or more whole periods late skips the missed ticks (each one counted as an
        overrun) and returns the tick that is due now, so the reference stays on time.
        """
        deadline = self.deadline_ns(self.next_tick)
        now = self._now_ns()
        if now < deadline:
            self._sleep_s((deadline - now) / 1e9)
            now = self._now_ns()
        late = now - deadline
        if late >= self.period_ns:
            missed = late // self.period_ns
            self.stats.overruns += missed
            self.next_tick += missed
            late -= missed * self.period_ns
        self.stats.add(max(0, late))
        tick = self.next_tick
        self.next_tick += 1
        return tick


class SimClock:
    """Lockstep clock: every call returns the next tick at once; simulated time is k·Ts."""

    def __init__(self, period_s: float) -> None:
        """The period only converts ticks to simulated seconds."""
        self.period_s = period_s
        self.next_tick = 0
        self.stats = LatenessStats()

    def start(self) -> None:
        """Restart at tick 0."""
        self.next_tick = 0

    def wait_next(self) -> int:
        """The next tick, without waiting."""
        tick = self.next_tick
        self.next_tick += 1
        return tick
