"""What a results table says: failure rate, spread of the errors, worst runs.

The worst runs come with the commands that replay them.

The interval is Wilson's score interval (95 %): unlike the normal approximation it stays inside
[0, 1] and is honest at 0 failures, the usual case of a campaign that goes well.
"""

from __future__ import annotations

import math
from typing import Any

#: Two-sided 95 % normal quantile.
Z_95 = 1.959963984540054
#: The error columns whose quantiles the report gives.
ERROR_COLUMNS = ("max_pos_err_m", "rms_pos_err_m", "max_heading_err_deg", "max_speed_err_m_s",
                 "max_yaw_rate_err_rad_s")
QUANTILES = (0.5, 0.9, 0.99, 1.0)
#: How many worst runs the report names.
WORST = 5


def wilson(failures: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a proportion ``failures / n`` (``(0, 1)`` for no runs)."""
    if n == 0:
        return 0.0, 1.0
    p = failures / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # at 0 or n failures one bound is exactly 0 or 1; rounding must not move it
    low = 0.0 if failures == 0 else max(0.0, centre - half)
    high = 1.0 if failures == n else min(1.0, centre + half)
    return low, high


def quantile(values: list[float], q: float) -> float:
    """The ``q`` quantile, linear between order statistics (numpy's default)."""
    s = sorted(values)
    pos = q * (len(s) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def summarise(rows: list[dict[str, str]], runs: int) -> dict[str, Any]:
    """The campaign summary of table rows (CSV text) out of ``runs`` asked for."""
    n = len(rows)
    failed = [r for r in rows if r["failed"] == "true"]
    low, high = wilson(len(failed), n)
    errors: dict[str, dict[str, float]] = {}
    for col in ERROR_COLUMNS:
        values = [float(r[col]) for r in rows if r.get(col, "") != ""]
        if values:
            errors[col] = {f"q{round(q * 100)}": quantile(values, q) for q in QUANTILES}
    ranked = sorted(rows, key=lambda r: (r["failed"] != "true",
                                         -float(r.get("max_pos_err_m") or 0.0)))
    worst = [{"index": int(r["index"]), "outcome": r["outcome"],
              "max_pos_err_m": float(r.get("max_pos_err_m") or 0.0), "design": r["design"],
              "command": r["command"]} for r in ranked[:WORST]]
    by_design: dict[str, dict[str, Any]] = {}
    for design in sorted({r["design"] for r in rows}):
        mine = [r for r in rows if r["design"] == design]
        k = sum(r["failed"] == "true" for r in mine)
        d_low, d_high = wilson(k, len(mine))
        by_design[design] = {"runs": len(mine), "failures": k, "failure_rate_ci95": [d_low,
                                                                                     d_high]}
    outcomes: dict[str, int] = {}
    for r in rows:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    knobs = knob_means(rows) if failed and len(failed) < n else {}
    return {"runs": runs, "done": n, "failures": len(failed),
            "failure_rate": len(failed) / n if n else None,
            "failure_rate_ci95": [low, high], "outcomes": outcomes, "errors": errors,
            "by_design": by_design, "worst": worst, "knobs_failed_vs_not": knobs}


def knob_means(rows: list[dict[str, str]]) -> dict[str, dict[str, float]]:
    """Each drawn plant knob's mean over the failed runs and over the others.

    A first look at what the failures depend on: a knob whose two means lie far apart against
    its spread is worth a plot. A per-wheel knob counts as the mean of its four values.
    """
    out: dict[str, dict[str, float]] = {}
    for col in sorted(k for k in rows[0] if k.startswith("plant.")):
        split: dict[bool, list[float]] = {True: [], False: []}
        for r in rows:
            try:
                values = [float(v) for v in r[col].split()]
            except ValueError:
                break
            split[r["failed"] == "true"].append(sum(values) / len(values))
        else:
            out[col] = {"failed": sum(split[True]) / len(split[True]),
                        "not_failed": sum(split[False]) / len(split[False])}
    return out


def format_summary(s: dict[str, Any]) -> str:
    """The summary as text."""
    low, high = s["failure_rate_ci95"]
    rate = "—" if s["failure_rate"] is None else f"{s['failure_rate']:.1%}"
    lines = [(f"{s['done']} of {s['runs']} runs, {s['failures']} failed: failure rate {rate} "
              f"(95 % Wilson interval {low:.1%} to {high:.1%})"),
             "outcomes: " + ", ".join(f"{k} {v}" for k, v in sorted(s["outcomes"].items()))]
    for design, d in s["by_design"].items():
        d_low, d_high = d["failure_rate_ci95"]
        lines.append(f"  {design}: {d['failures']} of {d['runs']} failed "
                     f"({d_low:.1%} to {d_high:.1%})")
    if s["errors"]:
        lines.append(f"{'':24}" + "".join(f"{k:>12}" for k in next(iter(s["errors"].values()))))
        for col, qs in s["errors"].items():
            lines.append(f"{col:24}" + "".join(f"{v:12.4g}" for v in qs.values()))
    if s["knobs_failed_vs_not"]:
        lines.append("mean knob value, failed runs / the others:")
        lines += [f"  {col}: {m['failed']:.4g} / {m['not_failed']:.4g}"
                  for col, m in s["knobs_failed_vs_not"].items()]
    lines.append("worst runs:")
    lines += [f"  run {w['index']} ({w['design']}, {w['outcome']}, max position error "
              f"{w['max_pos_err_m'] * 100:.3g} cm): {w['command']}" for w in s["worst"]]
    if s.get("results"):
        lines.append(f"results: {s['results']}"
                     + (f" and {s['parquet']}" if s.get("parquet") else ""))
    return "\n".join(lines)
