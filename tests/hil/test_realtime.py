"""The real-time runner on a fake clock: absolute deadlines, catch-up, stop, truth log."""

from __future__ import annotations

import io
import threading

import pytest

from hil.plant_config import IDEAL
from hil.realtime import run_realtime
from hil.truth_log import COLUMNS, TruthLog
from tests.support.scripted_firmware import MS, rig


class FakeClock:
    """Monotonic time that only moves when waited on, or when a hiccup is injected."""

    def __init__(self) -> None:
        self.now = 1000.0
        self.waits: list[float] = []
        self.hiccup_at: int | None = None
        self.stop: threading.Event | None = None
        self.stop_after: int | None = None

    def __call__(self) -> float:
        return self.now

    def wait(self, seconds: float) -> None:
        self.waits.append(seconds)
        self.now += seconds
        if self.hiccup_at is not None and len(self.waits) == self.hiccup_at:
            self.now += 0.005  # the process was descheduled for 5 ms
        if self.stop is not None and len(self.waits) == self.stop_after:
            self.stop.set()


def test_steps_on_absolute_deadlines_and_catches_up_after_a_hiccup() -> None:
    clock = FakeClock()
    clock.hiccup_at = 10
    with rig(IDEAL) as (emu, fw):
        result = run_realtime(emu, duration_s=0.05, clock=clock, wait=clock.wait)
        frames = fw.drain()
    assert result.steps == 50
    assert result.simulated_s == pytest.approx(0.05)
    assert emu.t_ns == 50 * MS
    # Absolute deadlines: the hiccup does not make the run longer, later waits absorb it.
    assert result.wall_s == pytest.approx(0.05, abs=1e-9)
    assert len(clock.waits) < 50
    assert result.late_steps == 3  # 4, 3 and 2 ms behind; 1 ms and less is not late
    assert len(frames) == 6 * 6  # t = 0, 10, ..., 50 ms


def test_commands_arriving_during_a_step_apply_at_its_end() -> None:
    clock = FakeClock()
    with rig(IDEAL) as (emu, fw):
        fw.enable()
        fw.send_set((4.0, 4.0, 4.0, 4.0))
        run_realtime(emu, duration_s=0.003, clock=clock, wait=clock.wait)
        # Received at the end of the first step (1 ms), then 2 ms of motion.
        assert emu.truth.wheel_rad_s == pytest.approx((4.0,) * 4)
        assert emu.truth.x_m == pytest.approx(4.0 * 0.030 * 0.002, rel=1e-5)


def test_stop_event_ends_the_run() -> None:
    clock = FakeClock()
    stop = threading.Event()
    clock.stop, clock.stop_after = stop, 7
    with rig(IDEAL) as (emu, _):
        result = run_realtime(emu, stop=stop, clock=clock, wait=clock.wait)
    assert result.steps == 6
    assert emu.t_ns == 6 * MS


def test_truth_log_writes_a_row_every_period() -> None:
    clock = FakeClock()
    out = io.StringIO()
    with rig(IDEAL) as (emu, fw):
        fw.enable()
        fw.send_set((10.0, 10.0, 10.0, 10.0))
        log = TruthLog(out)
        run_realtime(emu, duration_s=0.05, clock=clock, wait=clock.wait, truth_log=log)
    lines = out.getvalue().splitlines()
    assert lines[0] == ",".join(COLUMNS)
    assert len(lines) == 1 + 6 == 1 + log.rows
    t, x = (float(v) for v in lines[-1].split(",")[:2])
    assert t == pytest.approx(0.05)
    assert x == pytest.approx(10.0 * 0.030 * 0.049, rel=1e-6)


def test_bad_step_is_refused() -> None:
    with rig(IDEAL) as (emu, _), pytest.raises(ValueError, match="step"):
        run_realtime(emu, step_s=0.0)
