"""The judgement the real-bus tests share (tests/support/realbus.py): what a stall explains, what
not.

A real-time run on a slow machine may lose frames in the firmware's receive queue while a
process stalls; the counter jumps that follow are tolerated only as far as the run's stalls
explain them. Everything else a rejection can say is a defect and fails, with the reasons and
the overruns in the message.
"""

from __future__ import annotations

import pytest

from tests.support.realbus import (
    Pace,
    Tracking,
    judge_rejections,
    judge_tracking,
    pace,
    parse_stop_line,
)


def stop(reasons: str, overruns: int, tick: int = 199) -> dict[str, str]:
    rejected = sum(int(r.rpartition(" ")[2]) for r in reasons.split(", ") if r)
    line = (f"stopped at tick {tick}: state RUNNING, fault NONE, overruns {overruns}, frames "
            f"sent 900, received frames rejected {rejected}"
            + (f" ({reasons})" if reasons else ""))
    fields = parse_stop_line(line)
    assert fields is not None, line
    return fields


def run(overruns: int, emulator_late: int = 0) -> Pace:
    return Pace(ticks=200, overruns=overruns, emulator_steps=200, emulator_late=emulator_late,
                firmware_cpu=0.3, emulator_cpu=0.5)


def test_a_clean_run_passes_and_says_so() -> None:
    assert judge_rejections(stop("", 0), run(0)).startswith(
        "0 received frames rejected (none); firmware 0 overruns in 200 ticks (0.0%)")


def test_counter_jumps_explained_by_stalls_pass_and_are_reported_by_reason() -> None:
    summary = judge_rejections(stop("wrong_sequence 12, syncing 11", 1), run(1, 1))
    assert "23 received frames rejected (wrong_sequence 12, syncing 11)" in summary
    assert "firmware 1 overruns in 200 ticks (0.5%)" in summary
    assert "emulator 1 late steps of 200 (0.5%)" in summary


def test_a_counter_jump_without_any_stall_fails() -> None:
    with pytest.raises(AssertionError, match="than 6 streams x 0 stalls explain") as err:
        judge_rejections(stop("wrong_sequence 1", 0), run(0))
    assert "wrong_sequence 1" in str(err.value)
    assert "0 overruns" in str(err.value)


@pytest.mark.parametrize("reason", ["bad_crc", "repeated", "out_of_range", "unknown_id",
                                    "internal_error"])
def test_any_other_reason_fails_however_slow_the_run(reason: str) -> None:
    with pytest.raises(AssertionError, match=f"no stall explains.*{reason}") as err:
        judge_rejections(stop(f"wrong_sequence 1, {reason} 1", 150), run(150, 400))
    assert "150 overruns" in str(err.value)


def test_more_jumps_than_the_stalls_can_cause_fail() -> None:
    judge_rejections(stop("wrong_sequence 12", 2), run(2))            # 6 streams x 2 stalls
    with pytest.raises(AssertionError, match="more counter jumps"):
        judge_rejections(stop("wrong_sequence 13", 2), run(2))


def test_more_syncing_frames_than_jumps_fail() -> None:
    with pytest.raises(AssertionError, match="more syncing frames"):
        judge_rejections(stop("wrong_sequence 2, syncing 3", 5), run(5))


def test_reasons_that_do_not_add_up_fail() -> None:
    fields = stop("wrong_sequence 2", 5)
    fields["rejected"] = "3"
    with pytest.raises(AssertionError, match="do not add up"):
        judge_rejections(fields, run(5))


def test_pace_reads_the_stop_line_and_the_emulators_summary() -> None:
    out = ["simulated 9.800 s in 10.000 s (7 late steps)", "frames_sent: 5880"]
    got = pace(stop("", 3, tick=199), out, 0.05, (0.25, 0.5))
    assert got == Pace(ticks=200, overruns=3, emulator_steps=196, emulator_late=7,
                       firmware_cpu=0.25, emulator_cpu=0.5, emulator_pace=9.8 / 10.0)
    assert got.figures()["overrun_fraction"] == pytest.approx(0.015)


def test_a_missing_emulator_summary_fails() -> None:
    with pytest.raises(AssertionError, match="no run summary"):
        pace(stop("", 0), ["final: motors disabled"], 0.05, (0.0, 0.0))


def track(path_dist_m: float, progress_m: float = 2.6) -> Tracking:
    return Tracking(rows=150, moved_m=2.6, progress_m=progress_m, max_path_dist_m=path_dist_m,
                    rms_path_dist_m=path_dist_m / 2, max_heading_err_deg=1.0)


def test_the_path_is_judged_when_the_emulator_kept_up() -> None:
    kept_up = Pace(200, 0, 200, 0, 0.3, 0.5, emulator_pace=0.95)
    assert judge_tracking(track(0.05), kept_up, "ctx").startswith("distance to the path judged")
    with pytest.raises(AssertionError, match="ctx"):
        judge_tracking(track(0.45), kept_up, "ctx")


def test_the_path_is_reported_not_judged_when_the_emulator_fell_behind() -> None:
    behind = Pace(200, 120, 150, 150, 0.8, 0.9, emulator_pace=0.6)
    assert judge_tracking(track(0.45), behind, "ctx") == (
        "distance to the path not judged: the emulator simulated only 60% of wall time "
        "(below 80%)")
    assert behind.figures()["tracking_judged"] is False
    with pytest.raises(AssertionError, match="ctx"):       # progress is judged all the same
        judge_tracking(track(0.45, progress_m=1.0), behind, "ctx")
