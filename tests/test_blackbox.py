"""The black box keeps the last N ticks, oldest first, and writes a CSV."""

from __future__ import annotations

import csv
from pathlib import Path

from omr_fw.runtime.blackbox import FIELDS, BlackBox


def test_ring_keeps_the_most_recent_ticks_in_order(tmp_path: Path) -> None:
    bb = BlackBox(capacity=5)
    for k in range(12):
        bb.record([float(k)] + [k * 0.5] * (len(FIELDS) - 1))
    rows = bb.rows()
    assert [r[0] for r in rows] == [7, 8, 9, 10, 11]
    path = bb.dump(tmp_path / "sub" / "bb.csv")
    with path.open() as fh:
        table = list(csv.reader(fh))
    assert tuple(table[0]) == FIELDS
    assert [int(r[0]) for r in table[1:]] == [7, 8, 9, 10, 11]
    assert float(table[-1][4]) == 5.5


def test_partial_ring(tmp_path: Path) -> None:
    bb = BlackBox(capacity=100)
    bb.record([1.0] * len(FIELDS))
    assert bb.count == 1
    assert len(bb.rows()) == 1
