"""The review's soak: :func:`hil.soak.run_soak` as one case (its own checks are the verdict)."""

from __future__ import annotations

from collections.abc import Callable

from hil.review.core import Case, Verdict
from hil.soak import run_soak
from omr_fw.bake import bake
from omr_fw.config import load_config

KLASS = "soak"
#: Simulated minutes of a full run and of ``--quick``, and the loop rate [Hz].
FULL_MINUTES = 15.0
QUICK_MINUTES = 1.0
RATE_HZ = 100.0


def run(minutes: float, seed: int, rate_hz: float = RATE_HZ) -> Verdict:
    """Soak for ``minutes`` of simulated time; failed when any of the soak's checks failed."""
    cfg = load_config(None, [f"controller.rate_hz={rate_hz:g}"])
    # A short soak sees more faults with no mission-long pauses (as tests/hil/test_soak.py does).
    result = run_soak(cfg, bake(cfg), duration_s=60.0 * minutes, seed=seed,
                      rss_every_s=10.0 if minutes < 5 else 60.0,
                      long_gap_share=0.0 if minutes < 5 else 0.3)
    r = result.report
    summary = (f"{r['faults_injected']} faults, {r['stops_in_time']}/{r['stops_required']} "
               f"stops in time, RSS growth {r['rss_growth_mb']:.1f} MB")
    return Verdict(ok=result.ok, reason="; ".join(result.failures) + f" ({summary})",
                   command=f"python -m hil.soak --minutes {minutes:g} --rate {rate_hz:g} "
                           f"--seed {seed}")


def cases(*, quick: bool = False, seed: int = 0, minutes: float | None = None) -> list[Case]:
    """The one soak case."""
    m = minutes if minutes is not None else (QUICK_MINUTES if quick else FULL_MINUTES)
    return [Case(KLASS, f"{KLASS}/{m:g}min", _bind(m, seed))]


def _bind(minutes: float, seed: int) -> Callable[[], Verdict]:
    def go() -> Verdict:
        return run(minutes, seed)
    return go
