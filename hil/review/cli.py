"""``python -m hil.review [--quick] [--json] [--only CLASS] [--case NAME]``.

Runs the review's classes of cases (:mod:`hil.review`), prints one line per class and every
failure with the command that reproduces it, then the report as one JSON line (``--json``:
only that line). Exit status: 0 when every case passed, 1 when one failed, 2 for bad flags.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from hil.review import bad_inputs, combos, frame_attacks, process_faults, soak_case
from hil.review.core import Case, dumps, format_report, report, run_all

CLASSES = (bad_inputs.KLASS, frame_attacks.KLASS, combos.KLASS, process_faults.KLASS,
           soak_case.KLASS)


def build_parser() -> argparse.ArgumentParser:
    """The options."""
    p = argparse.ArgumentParser(prog="python -m hil.review", description=(
        "The adversarial review's scripted cases: bad inputs, frame attacks, fault "
        "combinations, process faults, a soak."))
    p.add_argument("--quick", action="store_true",
                   help="a few cases of each class (seconds, not minutes)")
    p.add_argument("--json", action="store_true", help="print only the JSON line")
    p.add_argument("--only", action="append", choices=CLASSES, metavar="CLASS",
                   help=f"run only this class (repeatable): {', '.join(CLASSES)}")
    p.add_argument("--case", action="append", metavar="NAME",
                   help="run only the case of this name (repeatable; from a failure's line)")
    p.add_argument("--seed", type=int, default=0, metavar="N",
                   help="seed of the random draws (fault combinations, attacks, soak)")
    p.add_argument("--combinations", type=int, default=None, metavar="N",
                   help=f"fault combinations of a full run (default {combos.FULL_CASES})")
    p.add_argument("--soak-minutes", type=float, default=None, metavar="M",
                   help=f"simulated minutes of the soak (default {soak_case.FULL_MINUTES:g}, "
                        f"{soak_case.QUICK_MINUTES:g} with --quick)")
    p.add_argument("--list", action="store_true", help="list the cases' names and exit")
    return p


def collect(args: argparse.Namespace, ws: bad_inputs.Workspace) -> list[Case]:
    """The cases the options select (``--case`` looks in the full lists)."""
    quick = bool(args.quick) and not args.case
    by_class = {
        bad_inputs.KLASS: lambda: bad_inputs.cases(ws, quick=quick),
        frame_attacks.KLASS: lambda: frame_attacks.cases(quick=quick, seed=args.seed),
        combos.KLASS: lambda: combos.cases(quick=quick, seed=args.seed,
                                           count=args.combinations),
        process_faults.KLASS: lambda: process_faults.cases(quick=quick),
        soak_case.KLASS: lambda: soak_case.cases(quick=quick, seed=args.seed,
                                                 minutes=args.soak_minutes),
    }
    wanted = args.only or list(CLASSES)
    if args.case:
        wanted = [k for k in CLASSES if any(c.startswith(k + "/") for c in args.case)]
    out: list[Case] = []
    for klass in wanted:
        out += by_class[klass]()
    if args.case:
        names = set(args.case)
        out = [c for c in out if c.name in names]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Run the review; the exit status (module docstring)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.combinations is not None and args.combinations < 0:
        parser.error("--combinations must be >= 0")
    if args.soak_minutes is not None and not 0 < args.soak_minutes < 1e4:
        parser.error("--soak-minutes must be positive")
    ws = bad_inputs.Workspace()
    try:
        cases = collect(args, ws)
        if args.case and len(cases) != len(set(args.case)):
            known = {c.name for c in cases}
            missing = [n for n in args.case if n not in known]
            sys.stderr.write(f"error: no such case: {missing[0]}, --case\n")
            return 2
        if args.list:
            sys.stdout.write("".join(f"{case.name}\n" for case in cases))
            return 0
        r = report(run_all(cases, progress=not args.json))
    finally:
        ws.cleanup()
    if not args.json:
        sys.stdout.write(format_report(r) + "\n")
    sys.stdout.write(dumps(r) + "\n")
    return 0 if r["ok"] else 1
