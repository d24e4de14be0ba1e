"""Keys to a body velocity on a simulated clock: holds, repeats, stop, speed steps, limits."""

from __future__ import annotations

import math

import pytest

from omr_fw.commands._teleop import FIRST_HOLD_S, LEVELS, REPEAT_HOLD_S, START_LEVEL, Key, Teleop

MAX_V, MAX_W = 0.3, 1.0
STEP_V, STEP_W = MAX_V * START_LEVEL / LEVELS, MAX_W * START_LEVEL / LEVELS
#: Sampling step of the simulated clock [s].
DT = 0.01


def samples(t: Teleop, start_s: float, end_s: float) -> list[tuple[float, float, float]]:
    return [t.command(start_s + i * DT) for i in range(round((end_s - start_s) / DT))]


def hold(t: Teleop, key: Key, start_s: float, end_s: float, *, delay_s: float,
         interval_s: float) -> float:
    """A key held from ``start_s`` to ``end_s`` as a terminal reports it: press, then repeats.

    Returns the time of the last repeat.
    """
    t.press(key, start_s)
    at, n = start_s + delay_s, 0
    while at < end_s:
        t.press(key, at)
        last_s = at
        n += 1
        at = start_s + delay_s + n * interval_s
    return last_s


def test_a_tap_jogs_for_the_first_hold_then_zero() -> None:
    t = Teleop(MAX_V, MAX_W)
    t.press(Key.FORWARD, 1.0)
    assert t.command(1.0) == pytest.approx((STEP_V, 0.0, 0.0))
    assert t.command(1.0 + FIRST_HOLD_S - DT) == pytest.approx((STEP_V, 0.0, 0.0))
    assert t.command(1.0 + FIRST_HOLD_S) == (0.0, 0.0, 0.0)
    assert t.command(5.0) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("delay_s", [0.25, 0.5, 0.66])      # console, desktop, X default
@pytest.mark.parametrize("interval_s", [0.03, 0.04, 0.1])
def test_a_held_key_never_drops_out_and_stops_a_repeat_hold_after_release(
        delay_s: float, interval_s: float) -> None:
    t = Teleop(MAX_V, MAX_W)
    last_s = hold(t, Key.BACK, 0.0, 2.0, delay_s=delay_s, interval_s=interval_s)
    during = samples(t, 0.0, last_s + REPEAT_HOLD_S - DT)
    assert all(c == pytest.approx((-STEP_V, 0.0, 0.0)) for c in during)
    assert t.command(last_s + REPEAT_HOLD_S) == (0.0, 0.0, 0.0)


def test_a_late_repeat_within_the_hold_keeps_going_one_beyond_it_stops() -> None:
    t = Teleop(MAX_V, MAX_W)
    assert hold(t, Key.LEFT, 0.0, 1.0, delay_s=0.5, interval_s=0.05) == pytest.approx(0.95)
    t.press(Key.LEFT, 0.95 + REPEAT_HOLD_S - 0.05)               # 0.25 s late: still held
    assert t.command(1.15) == pytest.approx((0.0, STEP_V, 0.0))
    assert t.command(1.2 + REPEAT_HOLD_S) == (0.0, 0.0, 0.0)
    t.press(Key.LEFT, 1.6)                                        # a new first press
    assert t.command(1.6 + FIRST_HOLD_S - DT) == pytest.approx((0.0, STEP_V, 0.0))


def test_space_stops_at_once_and_the_keys_drive_again_after() -> None:
    t = Teleop(MAX_V, MAX_W)
    t.press(Key.FORWARD, 0.0)
    t.press(Key.TURN_LEFT, 0.0)
    t.press(Key.STOP, 0.1)
    assert t.command(0.1) == (0.0, 0.0, 0.0)
    t.press(Key.RIGHT, 0.2)
    assert t.command(0.2) == pytest.approx((0.0, -STEP_V, 0.0))


def test_axes_hold_independently_and_the_opposite_key_reverses_at_once() -> None:
    t = Teleop(MAX_V, MAX_W)
    t.press(Key.FORWARD, 0.0)
    t.press(Key.TURN_RIGHT, 0.3)
    assert t.command(0.4) == pytest.approx((STEP_V, 0.0, -STEP_W))
    assert t.command(0.3 + FIRST_HOLD_S - DT) == pytest.approx((0.0, 0.0, -STEP_W))
    t.press(Key.TURN_LEFT, 0.5)
    assert t.command(0.5) == pytest.approx((0.0, 0.0, STEP_W))


def test_plus_and_minus_step_the_speed_within_the_limits() -> None:
    t = Teleop(MAX_V, MAX_W)
    for _ in range(LEVELS + 3):
        t.press(Key.FASTER, 0.0)
    assert t.level == LEVELS
    t.press(Key.FORWARD, 0.0)
    t.press(Key.TURN_LEFT, 0.0)
    assert t.command(0.0) == pytest.approx((MAX_V, 0.0, MAX_W))
    t.press(Key.LEFT, 0.0)
    vx, vy, _ = t.command(0.0)
    assert math.hypot(vx, vy) == pytest.approx(MAX_V)          # a diagonal is scaled back
    assert vx == pytest.approx(vy)                              # its direction kept
    for _ in range(LEVELS + 3):
        t.press(Key.SLOWER, 0.1)
    assert t.level == 1
    # below the limit a diagonal is the step on each axis
    assert t.command(0.1) == pytest.approx((MAX_V / LEVELS, MAX_V / LEVELS, MAX_W / LEVELS))
    t.press(Key.FASTER, 0.2)
    assert t.command(0.2)[2] == pytest.approx(2 * MAX_W / LEVELS)   # a step applies at once


def test_quit_zeroes_and_takes_no_more_keys() -> None:
    t = Teleop(MAX_V, MAX_W)
    t.press(Key.FORWARD, 0.0)
    t.press(Key.QUIT, 0.1)
    t.press(Key.BACK, 0.2)
    assert t.quit
    assert t.command(0.2) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(("args", "kwargs"), [
    ((0.0, 1.0), {}), ((0.3, math.nan), {}), ((0.3, 1.0), {"level": 0}),
    ((0.3, 1.0), {"level": LEVELS + 1}), ((0.3, 1.0), {"repeat_hold_s": -1.0})])
def test_bad_limits_are_refused(args: tuple[float, float], kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="must be"):
        Teleop(*args, **kwargs)  # type: ignore[arg-type]
