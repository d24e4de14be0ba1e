"""The review harness (``python -m hil.review``): a bounded subset of its cases, and its judges.

The subset is one run of the command line over a few cases of each class (about 20 s); the
judges are checked against inputs that must fail them, so that a harness that passes
everything is caught.
"""

from __future__ import annotations

import json
from typing import Any

import pytest

from hil.review import frame_attacks
from hil.review.child import ChildResult, judge_error_run
from hil.review.cli import main
from hil.review.core import Case, Verdict, format_report, report, run_all
from hil.review.safety import TickWatch, end_state_problem
from omr_fw.runtime.states import State

#: Bad inputs the firmware refuses as promised on main: one file of each kind.
BAD_INPUTS = ("bad-inputs/tables/crc-flipped", "bad-inputs/config/controller.g=nan",
              "bad-inputs/dbc/duplicate-frame-id")
#: The in-process classes' quick cases, by name.
SIL_CASES = ("frame-attacks/bad-crc/feedback", "frame-attacks/own-valid/MotorCmdA",
             "frame-attacks/fd-valid/pose", "frame-attacks/flood/unknown-beyond-bound",
             "fault-combinations/000", "fault-combinations/003",
             "process-faults/int/before-send-3", "process-faults/term/black-box",
             "process-faults/tick-exception", "soak/0.5min")


@pytest.fixture(scope="module")
def review_run() -> tuple[int, dict[str, Any], list[str]]:
    import contextlib
    import io
    out = io.StringIO()
    err = io.StringIO()
    args = [a for name in (*BAD_INPUTS, *SIL_CASES) for a in ("--case", name)]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([*args, "--soak-minutes", "0.5"])
    lines = out.getvalue().strip().splitlines()
    return code, json.loads(lines[-1]), lines


def test_the_subset_passes_and_reports_every_class(
        review_run: tuple[int, dict[str, Any], list[str]]) -> None:
    code, r, lines = review_run
    assert code == 0, "\n".join(lines)
    assert r["ok"]
    classes = r["classes"]
    assert set(classes) == {"bad-inputs", "frame-attacks", "fault-combinations",
                            "process-faults", "soak"}
    assert classes["bad-inputs"]["runs"] >= 7        # each input under several commands
    assert classes["frame-attacks"]["frames"] > 10_000
    assert all(c["failed"] == 0 for c in classes.values())
    assert lines[-2].startswith("review: ok,")


def test_a_failed_case_is_reported_with_its_reproduction() -> None:
    cases = [Case("demo", "demo/ok", lambda: Verdict(ok=True)),
             Case("demo", "demo/bad", lambda: Verdict(ok=False, reason="it broke",
                                                       command="omr-fw sim --seed 3")),
             Case("demo", "demo/raises", lambda: 1 // 0)]  # type: ignore[arg-type,return-value]
    r = report(run_all(cases))
    assert not r["ok"]
    assert r["classes"]["demo"]["failed"] == 2
    text = format_report(r)
    assert "FAILED demo/bad: it broke" in text
    assert "reproduce: python -m hil.review --case demo/bad" in text
    assert "command:   omr-fw sim --seed 3" in text
    assert "ZeroDivisionError" in text


def test_an_unknown_case_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--case", "frame-attacks/nonsense"]) == 2
    assert capsys.readouterr().err.strip() == \
        "error: no such case: frame-attacks/nonsense, --case"


@pytest.mark.parametrize(("result", "why"), [
    (ChildResult(1, "", "Traceback (most recent call last):\n  x\nValueError: y\n",
                 timed_out=False),
     "a traceback (ValueError: y)"),
    (ChildResult(0, "", "", timed_out=False), "exit status 0"),
    (ChildResult(-9, "", "error: x\n", timed_out=False), "exit status -9"),
    (ChildResult(None, "", "", timed_out=True), "no exit within the timeout"),
    (ChildResult(2, "", "error: a\nerror: b\n", timed_out=False), "2 error: lines"),
    (ChildResult(2, "", "error: a\nwarning: later\n", timed_out=False), "not the last line"),
    (ChildResult(1, "", "MemoryError\n", timed_out=False), "MemoryError"),
])
def test_the_error_judge_refuses_what_breaks_the_promise(result: ChildResult, why: str) -> None:
    assert why in judge_error_run(result)


def test_the_error_judge_accepts_one_error_line() -> None:
    result = ChildResult(2, "", "warning: first\nerror: bad, --x\n", timed_out=False)
    assert judge_error_run(result) == ""


class _FakeSm:
    def __init__(self, state: State) -> None:
        self.state = state


class _FakeFw:
    def __init__(self, state: State, cmd: list[float], enabled: bool) -> None:
        self.sm = _FakeSm(state)
        self.cmd_rad_s = cmd
        self.enable_sent = enabled


@pytest.mark.parametrize(("state", "cmd", "enabled"), [
    (State.FAULT, [0.0, 1.0, 0.0, 0.0], False),
    (State.EMERGENCY_STOP, [0.0, 0.0, 0.0, 0.0], True),
    (State.IDLE, [0.0, 0.0, -2.0, 0.0], False),
    (State.FINISHED, [0.5, 0.0, 0.0, 0.0], False),
])
def test_the_tick_watch_sees_a_wheel_commanded_where_none_may_turn(
        state: State, cmd: list[float], enabled: bool) -> None:
    watch = TickWatch(0.01)
    watch(5, _FakeFw(state, cmd, enabled), None)  # type: ignore[arg-type]
    assert watch.violations == 1
    assert state.name in watch.problem()
    ok = TickWatch(0.01)
    ok(5, _FakeFw(State.RUNNING, cmd, enabled=True), None)  # type: ignore[arg-type]
    assert ok.problem() == ""


def test_the_end_state_judge_needs_a_stop_after_a_fault() -> None:
    moving = _FakeFw(State.FAULT, [0.0] * 4, enabled=False)
    assert "still moves" in end_state_problem(moving, 0.2, faulted=True)  # type: ignore[arg-type]
    assert end_state_problem(moving, 0.0, faulted=True) == ""  # type: ignore[arg-type]
    running = _FakeFw(State.RUNNING, [1.0] * 4, enabled=True)
    problem = end_state_problem(running, 0.0, faulted=True)  # type: ignore[arg-type]
    assert "ends in RUNNING" in problem
    assert "enabled" in problem


def test_a_frame_attack_with_the_wrong_expectation_fails() -> None:
    """The counting check can fail: bad-CRC feedback frames are not counted as bad lengths."""
    attack = next(a for a in frame_attacks.attacks(quick=True) if a.name == "bad-crc/feedback")
    attack.reason = "bad_length"
    verdict = frame_attacks.run_attack(attack)
    assert not verdict.ok
    assert "counted as bad_length" in verdict.reason
    attack.reason, attack.fault = "bad_crc", "bad_frames"
    verdict = frame_attacks.run_attack(attack)
    assert not verdict.ok
    assert "fault none, expected bad_frames" in verdict.reason
