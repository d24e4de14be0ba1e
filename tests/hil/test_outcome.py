"""``omr-fw sim``'s exit code and last line say what the run came to (hil.outcome).

A run that faulted with no fault injected, never started or was refused at start exits non-zero
(6, 7: distinct from the usage errors' 2), says why on its last line, prints no paper figures
beside its numbers, and its ``--json`` report stays one line with an ``outcome`` key; a run with
an injected fault that got its expected reaction is a success.
"""

from __future__ import annotations

import json
from typing import Any

import pytest

FAST = ("--rate", "10", "--plant", "ideal")


def one_json_line(out: str) -> dict[str, Any]:
    lines = out.strip().splitlines()
    assert len(lines) == 1
    report: dict[str, Any] = json.loads(lines[0])
    return report


def test_a_run_refused_at_start(cli: Any) -> None:
    res = cli("sim", *FAST, "--set", "plant.start_offset_x_m=1", "--json")
    assert res.code == 7
    r = one_json_line(res.out)
    assert r["outcome"] == "not_started"
    assert res.err.strip().splitlines()[-1] == (
        "error: the firmware refused the Start (far_from_start), omr-fw sim (outcome "
        "not_started)")


def test_a_run_that_never_started(cli: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """A pose source that never has a fix (Pose_Valid = 0): the autostart waits it out."""
    from hil import pose_source

    real: Any = getattr(pose_source, "choice_value")  # noqa: B009  (not re-exported)

    def no_fix(msg: Any, signal: str, name: str) -> int:
        return 0 if signal == "Pose_Valid" else int(real(msg, signal, name))

    monkeypatch.setattr(pose_source, "choice_value", no_fix)
    res = cli("sim", *FAST)
    assert res.code == 7
    last = res.err.strip().splitlines()[-1]
    assert last.startswith("error: the firmware never started: pose and wheel feedback")
    assert "paper" not in res.out


def test_a_fault_without_injection_is_a_failure_without_the_papers_figures(cli: Any) -> None:
    res = cli("sim", *FAST, "--set", "plant.wheel_slip=0.5")
    assert res.code == 6
    assert res.err.strip().splitlines()[-1] == (
        "error: the firmware faulted (wheel_slip) at 0.800 s, with no fault injected, omr-fw "
        "sim (outcome faulted)")
    assert "paper" not in res.out
    assert "1.7 cm" not in res.out
    res = cli("sim", *FAST, "--set", "plant.wheel_slip=0.5", "--json")
    assert res.code == 6
    assert one_json_line(res.out)["outcome"] == "faulted"


def test_an_injected_fault_with_its_expected_reaction_is_a_success(cli: Any) -> None:
    res = cli("sim", *FAST, "--inject", "feedback-loss:at=2", "--json")
    assert res.code == 0, res.err
    r = one_json_line(res.out)
    assert r["outcome"] == "faults_as_expected"
    assert r["final_state"] == "fault"
    assert [f["as_expected"] for f in r["faults"]] == [True]


def test_an_injected_fault_with_another_reaction_is_a_failure(
        cli: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """The expectation machinery says PoseTimeout; the feedback loss gives FeedbackTimeout."""
    import dataclasses

    from hil import faults

    real = faults.FaultSpec.expectation

    def wrong(self: faults.FaultSpec, p: Any, for_s: float, ctx: Any) -> Any:
        exp = real(self, p, for_s, ctx)
        return dataclasses.replace(exp, fault="pose_timeout") if self.name == "feedback-loss" \
            else exp

    monkeypatch.setattr(faults.FaultSpec, "expectation", wrong)
    res = cli("sim", *FAST, "--inject", "feedback-loss:at=2")
    assert res.code == 8
    last = res.err.strip().splitlines()[-1]
    assert last.startswith("error: injected feedback-loss")
    assert "expected pose_timeout" in last
    assert "got feedback_timeout" in last


def test_a_finished_run_is_compared_with_the_paper(cli: Any) -> None:
    res = cli("sim", *FAST)
    assert res.code == 0, res.err
    assert "paper" in res.out
    assert not res.err.strip().splitlines()[-1].startswith("error:")


def test_the_exit_codes_are_in_the_help(cli: Any) -> None:
    res = cli("sim", "--help")
    assert res.code == 0
    assert "exit codes:" in res.out
    for code in ("0 ", "2 ", "6 ", "7 ", "8 ", "9 ", "130"):
        assert f"\n  {code}" in res.out


def test_tune_never_picks_a_point_that_did_not_finish(cli: Any) -> None:
    """Every point faults (wheel slip): no sweep has a best, and the exit code says so."""
    res = cli("tune", "--plant", "ideal", "--rate", "10", "--sweep", "zeta", "--zetas",
              "0.19,0.5", "--workers", "0", "--set", "plant.wheel_slip=0.5", "--json")
    assert res.code == 6
    result = one_json_line(res.out)
    points = result["sweeps"][0]["points"]
    assert [p["outcome"] for p in points] == ["faulted", "faulted"]
    assert result["sweeps"][0]["best"] is None
    assert res.err.strip().splitlines()[-1] == (
        "error: no point of the zeta sweep finished the mission, omr-fw tune")


def test_compare_fails_when_a_design_did_not_finish(cli: Any) -> None:
    res = cli("sim", "--compare", *FAST, "--set", "plant.wheel_slip=0.5")
    assert res.code == 6
    assert res.err.strip().splitlines()[-1].startswith(
        "error: paper design: the firmware faulted (wheel_slip)")


def test_another_robots_run_has_no_paper_column(cli: Any) -> None:
    """The paper's figures belong beside the paper's robot and path only."""
    res = cli("sim", *FAST, "--set", "robot.wheel_radius_m=0.05")
    assert res.code == 0, res.err
    header = next(line for line in res.out.splitlines() if "this run" in line)
    assert "paper" not in header
    res = cli("sim", *FAST)
    header = next(line for line in res.out.splitlines() if "this run" in line)
    assert "paper" in header
