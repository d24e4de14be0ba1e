"""A black-box recorder: the last N seconds of inputs, state and outputs, one row per tick.

Preallocated at start-up (one ``array('d')`` of ``capacity × len(FIELDS)`` slots, a row per
tick), so recording a tick is one slice assignment into existing slots and allocates nothing;
the ring is written to a CSV file on a fault and on exit, oldest row first, so the seconds before
an incident are kept whatever happened after.
"""

from __future__ import annotations

import math
from array import array
from pathlib import Path

#: Recorded fields, in CSV column order.
FIELDS = (
    "tick", "state", "fault", "row", "x_m", "y_m", "phi_rad", "pose_age_ticks",
    "fb_w1_rad_s", "fb_w2_rad_s", "fb_w3_rad_s", "fb_w4_rad_s",
    "e_xr_m", "e_yr_m", "e_phi_rad",
    "cmd_w1_rad_s", "cmd_w2_rad_s", "cmd_w3_rad_s", "cmd_w4_rad_s", "enabled", "rx_rejected",
)


class BlackBox:
    """Ring buffer of the last ``capacity`` ticks; :meth:`dump` writes it oldest first."""

    def __init__(self, capacity: int) -> None:
        """``capacity`` ticks are kept (e.g. 10 s × rate)."""
        self.capacity = max(1, capacity)
        self.width = len(FIELDS)
        self._ring = array("d", bytes(8 * self.width * self.capacity))
        self._next = 0
        self.count = 0

    def new_row(self) -> array[float]:
        """A row buffer of the right width for :meth:`record` (the caller fills and reuses it)."""
        return array("d", bytes(8 * self.width))

    def record(self, values: array[float] | list[float]) -> None:
        """Store one tick (``values`` in :data:`FIELDS` order).

        An ``array('d')`` row (:meth:`new_row`) is copied with one slice assignment, the tick
        path's way; a list is accepted too, converted first (allocates: tests, tools).
        """
        if not isinstance(values, array):
            values = array("d", values)
        if len(values) != self.width:
            raise ValueError(f"a black-box row has {self.width} fields, got {len(values)}")
        i = self._next
        start = i * self.width
        self._ring[start:start + self.width] = values
        i += 1
        self._next = 0 if i == self.capacity else i
        if self.count < self.capacity:
            self.count += 1

    def rows(self) -> list[list[float]]:
        """The recorded ticks, oldest first."""
        w = self.width
        ring = self._ring
        first = (self._next - self.count) % self.capacity
        out = []
        for n in range(self.count):
            start = ((first + n) % self.capacity) * w
            out.append(ring[start:start + w].tolist())
        return out

    def dump(self, path: str | Path) -> Path:
        """Write the ring as CSV (header row = :data:`FIELDS`); returns the path."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        with p.open("w", encoding="utf-8") as fh:
            fh.write(",".join(FIELDS) + "\n")
            for row in self.rows():
                fh.write(",".join(_fmt(v) for v in row) + "\n")
        return p


def _fmt(v: float) -> str:
    if math.isfinite(v) and v == int(v) and abs(v) < 1e15:
        return str(int(v))
    return repr(v)
