"""A finding of the review harness: a node replay shorter than its lag replays nothing.

``fault-combinations/203`` (``python -m hil.review``) failed on
``cmd-replay:at=10.225,for=0.062,lag=11,seen=1``: the expectation said BadFrames and a stop,
but the effect replays a frame only once ``lag + 1`` frames of its ID were heard while it is
on, so a 62 ms fault with lag 11 (at 100 Hz) sends nothing and nothing can happen
(``omr-fw sim --inject cmd-replay:at=10,for=0.05,lag=11,seen=1`` exited 8).
"""

from __future__ import annotations

import pytest

from hil.faults import parse_injection
from hil.plant_config import load_plant
from hil.review.frame_attacks import sil_setup
from hil.sil import run_sil


@pytest.mark.parametrize(("for_s", "fault"), [(0.05, None), (0.10, None), (0.2, "bad_frames")])
def test_a_replay_shorter_than_its_lag_expects_nothing(for_s: float, fault: str | None) -> None:
    cfg, _plant, tables = sil_setup()
    inj = parse_injection(f"cmd-replay:at=5,for={for_s},lag=11,seen=1")
    r = run_sil(cfg, load_plant("default"), tables, inject=[inj], stop_after_s=8.0).report
    entry = r["faults"][0]
    assert entry["fault"] == fault
    assert entry["expected_fault"] == fault
    assert entry["as_expected"] is True, entry
