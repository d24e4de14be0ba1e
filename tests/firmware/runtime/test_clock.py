"""Deadline arithmetic of the real-time clock on a fake time source; the lockstep clock."""

from __future__ import annotations

from omr_fw.runtime.clock import RealTimeClock, SimClock


class FakeTime:
    def __init__(self) -> None:
        self.now = 1_000_000_000
        self.sleeps: list[float] = []
        self.oversleep_ns = 0

    def now_ns(self) -> int:
        return self.now

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.now += round(s * 1e9) + self.oversleep_ns


def test_absolute_deadlines_do_not_drift() -> None:
    ft = FakeTime()
    ft.oversleep_ns = 37_000            # every sleep wakes up 37 µs late
    clock = RealTimeClock(0.01, now_ns=ft.now_ns, sleep_s=ft.sleep)
    clock.start()
    t0 = ft.now
    ticks = [clock.wait_next() for _ in range(10_001)]
    assert ticks == list(range(10_001))
    assert clock.deadline_ns(10_000) == t0 + 10_000 * 10_000_000
    # the 10,000th tick woke at its own deadline plus one oversleep, not 10,000 of them
    assert ft.now - clock.deadline_ns(10_000) == 37_000
    assert clock.stats.overruns == 0
    assert max(clock.stats.samples_ns) == 37_000


def test_late_tick_skips_missed_ticks_and_counts_overruns() -> None:
    ft = FakeTime()
    clock = RealTimeClock(0.01, now_ns=ft.now_ns, sleep_s=ft.sleep)
    clock.start()
    assert clock.wait_next() == 0
    assert clock.wait_next() == 1
    ft.now = clock.deadline_ns(4) + 2_000_000   # the loop stalled: 4.2 periods after tick 1
    assert clock.wait_next() == 4               # the row for now, not tick 2
    assert clock.stats.overruns == 2            # ticks 2 and 3 never ran
    assert clock.stats.samples_ns[-1] == 2_000_000
    assert clock.wait_next() == 5
    assert ft.now == clock.deadline_ns(5)


def test_no_sleep_when_already_due() -> None:
    ft = FakeTime()
    clock = RealTimeClock(0.001, now_ns=ft.now_ns, sleep_s=ft.sleep)
    clock.start()
    clock.wait_next()
    assert ft.sleeps == []


def test_sim_clock_counts_ticks() -> None:
    clock = SimClock(0.1)
    assert [clock.wait_next() for _ in range(3)] == [0, 1, 2]
    clock.start()
    assert clock.wait_next() == 0
