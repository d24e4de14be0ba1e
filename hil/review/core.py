"""What every class of the review shares: a case, its verdict, and the summary of a run.

A case is a named, deterministic check (its name alone reproduces it:
``python -m hil.review --case NAME``). Running it returns a :class:`Verdict`; a case that
raises is a failed case, with the exception as its reason, so that one broken case cannot hide
the others.
"""

from __future__ import annotations

import json
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

#: The command that reproduces one case (its name is appended).
REPRO = "python -m hil.review --case"


@dataclass
class Verdict:
    """The outcome of one case: passed or not, why not, and what it counted."""

    ok: bool
    reason: str = ""
    #: Runs (subprocesses, SIL runs) the case made.
    runs: int = 1
    #: Frames the case crafted and sent (frame attacks), for the summary.
    frames: int = 0
    #: A shell command that shows the failure outside the harness ("" = only ``--case``).
    command: str = ""


@dataclass(frozen=True)
class Case:
    """One check of one class: ``run()`` does it and judges it."""

    klass: str
    name: str
    run: Callable[[], Verdict]


@dataclass
class ClassSummary:
    """The figures of one class of cases."""

    cases: int = 0
    passed: int = 0
    runs: int = 0
    frames: int = 0
    wall_s: float = 0.0
    failures: list[dict[str, str]] = field(default_factory=list)


def run_case(case: Case) -> Verdict:
    """Run one case; an exception out of it is a failure naming the exception."""
    try:
        return case.run()
    except Exception as exc:
        where = traceback.extract_tb(exc.__traceback__)[-1]
        return Verdict(ok=False, reason=f"the harness case raised {exc!r} at "
                                        f"{where.filename}:{where.lineno}")


def run_all(cases: Sequence[Case], *, progress: bool = False) -> dict[str, ClassSummary]:
    """Run every case in order; the summary per class (in the order the classes came)."""
    out: dict[str, ClassSummary] = {}
    for case in cases:
        summary = out.setdefault(case.klass, ClassSummary())
        t0 = time.perf_counter()
        verdict = run_case(case)
        summary.wall_s += time.perf_counter() - t0
        summary.cases += 1
        summary.runs += verdict.runs
        summary.frames += verdict.frames
        if verdict.ok:
            summary.passed += 1
        else:
            summary.failures.append({"case": case.name, "reason": verdict.reason,
                                     "reproduce": f"{REPRO} {case.name}",
                                     "command": verdict.command})
        if progress:
            sys.stderr.write("." if verdict.ok else "F")
            sys.stderr.flush()
    if progress:
        sys.stderr.write("\n")
    return out


def report(summaries: dict[str, ClassSummary]) -> dict[str, Any]:
    """The JSON-ready report of a run."""
    classes = {
        name: {"cases": s.cases, "passed": s.passed, "failed": s.cases - s.passed,
               "runs": s.runs, "frames": s.frames, "wall_s": round(s.wall_s, 3),
               "failures": s.failures}
        for name, s in summaries.items()}
    ok = all(s.passed == s.cases for s in summaries.values())
    return {"ok": ok, "cases": sum(s.cases for s in summaries.values()),
            "failed": sum(s.cases - s.passed for s in summaries.values()), "classes": classes}


def format_report(r: dict[str, Any]) -> str:
    """The human-readable summary: one line per class, then every failure with its command."""
    lines = []
    for name, c in r["classes"].items():
        extra = f", {c['frames']} crafted frames" if c["frames"] else ""
        lines.append(f"{name}: {c['cases']} cases ({c['runs']} runs{extra}), {c['passed']} "
                     f"passed, {c['failed']} failed, {c['wall_s']:.1f} s")
    for c in r["classes"].values():
        for f in c["failures"]:
            lines.append(f"FAILED {f['case']}: {f['reason']}")
            lines.append(f"  reproduce: {f['reproduce']}")
            if f["command"]:
                lines.append(f"  command:   {f['command']}")
    lines.append(f"review: {'ok' if r['ok'] else 'FAILED'}, {r['cases']} cases, "
                 f"{r['failed']} failed")
    return "\n".join(lines)


def dumps(r: dict[str, Any]) -> str:
    """The report as one JSON line."""
    return json.dumps(r, sort_keys=True, separators=(",", ":"))
