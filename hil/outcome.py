"""What a simulated run came to, and the exit code ``omr-fw sim`` gives it.

A run succeeds when the mission finished (the firmware reached FINISHED and no fault came
after), or, with injected faults, when every judged injection got its expected reaction
(:class:`hil.faults.Expectation`: the firmware's fault and the stop within its bound) and no
fault came that none of them caused. Every other end is a failure with its own exit code
(:data:`EXIT_CODES`), apart from the codes of errors in the input (:mod:`omr_fw.errors`:
1-5) and of an interrupt (130):

===  =====================  ==============================================================
  0  finished               the mission ran to its end
  0  faults_as_expected     every judged injected fault got its expected reaction
  6  faulted                the firmware faulted, and no injected fault explains it
  7  not_started            the Start was refused, or never issued (pose or feedback missing)
  8  unexpected_reaction    an injected fault did not get its expected reaction
  9  incomplete             the run ended (its time limit) before the mission finished
===  =====================  ==============================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: Exit code of each outcome (the module docstring says what each means).
EXIT_CODES = {"finished": 0, "faults_as_expected": 0, "faulted": 6, "not_started": 7,
              "unexpected_reaction": 8, "incomplete": 9}

#: The whole exit-code table, for the commands' help epilog.
EXIT_CODE_HELP = """\
exit codes:
  0    the mission finished, or every judged injected fault got its expected reaction
  1    an error (the message says which)
  2    bad flags or configuration
  3    bad tables, or no controller design for this trajectory
  4    the DBC lacks what the firmware needs
  5    the CAN bus cannot be opened or used
  6    the firmware faulted and no injected fault explains it
  7    the mission never started (Start refused, or pose/feedback never fresh)
  8    an injected fault did not get its expected reaction
  9    the run ended before the mission finished
  130  interrupted (Ctrl-C)"""


@dataclass(frozen=True)
class Outcome:
    """A run's outcome: its name (:data:`EXIT_CODES`), and why, in words."""

    name: str
    reason: str

    @property
    def exit_code(self) -> int:
        """The exit code of ``omr-fw sim`` for this outcome."""
        return EXIT_CODES[self.name]

    @property
    def ok(self) -> bool:
        """Whether the run did what was asked of it."""
        return self.exit_code == 0


def judge(report: dict[str, Any], *, n_rows: int) -> Outcome:
    """The outcome of a :func:`hil.sil.run_sil` report (``finished``, ``faults`` included)."""
    fault = report["final_fault"]
    faulted = report["final_state"] in ("fault", "emergency_stop")
    at = report.get("fault_at_s")
    when = f" at {at:.3f} s" if at is not None else ""
    injections = report.get("faults", [])
    if report["running_ticks"] == 0:
        refusal = report["start_refusal"]
        detail = report.get("start_refusal_detail", "")
        why = f"{refusal}: {detail}" if detail else refusal
        if any(f["as_expected"] and f["expected_fault"] == refusal for f in injections) \
                and not any(f["as_expected"] is False for f in injections):
            return Outcome("faults_as_expected", f"the Start was refused ({why}) as an "
                                                 "injected fault should make it")
        if refusal != "none":
            return Outcome("not_started", f"the firmware refused the Start ({why})")
        if faulted:
            return Outcome("not_started", f"the firmware faulted ({fault}){when} before it "
                                          "started")
        return Outcome("not_started", "the firmware never started: pose and wheel feedback "
                                      "were not fresh within the arming allowance")
    wrong = [f for f in injections if f["as_expected"] is False]
    if wrong:
        f = wrong[0]
        want = f["expected_fault"] or "no fault"
        if f["expected_stop"]:
            want += f", a stop within {f['expected_stop_within_s']:.3g} s"
        got = f["fault"] or "no fault"
        stop = f["stop_latency_s"]
        got += ", no stop" if stop is None else f", stopped {stop:.3g} s after"
        return Outcome("unexpected_reaction", f"injected {f['injection']}: expected {want}, "
                                              f"got {got}")
    explained = any(f["fault"] is not None for f in injections)
    if faulted and not explained:
        cause = "with no fault injected" if not injections else "that no injected fault caused"
        return Outcome("faulted", f"the firmware faulted ({fault}){when}, {cause}")
    if injections and any(f["as_expected"] for f in injections):
        return Outcome("faults_as_expected", "every judged injected fault got its expected "
                                             "reaction")
    if report["finished"] and not faulted:
        return Outcome("finished", f"the mission finished ({n_rows} rows)")
    if faulted:
        return Outcome("faults_as_expected", f"the firmware faulted ({fault}){when}, caused by "
                                             "an injected fault")
    return Outcome("incomplete", f"the run ended at {report['sim_time_s']:.3f} s, before the "
                                 "mission finished")
