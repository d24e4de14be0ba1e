"""The recorder's read of the black box: the last tick recorded, wherever the ring stands."""

from __future__ import annotations

from omr_fw.runtime.blackbox import FIELDS, BlackBox


def test_latest_into_copies_the_last_row_after_the_ring_wrapped() -> None:
    box = BlackBox(capacity=3)
    out = box.new_row()
    assert not box.latest_into(out)
    for k in range(5):
        box.record([float(k)] + [float(10 * k + i) for i in range(1, len(FIELDS))])
        assert box.latest_into(out)
        assert out.tolist() == box.rows()[-1]
        assert out[0] == k
