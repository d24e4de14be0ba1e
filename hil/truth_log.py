"""Ground truth as CSV, one row per period of simulated time (default: the feedback cycle).

Errors are measured against this, not against what the firmware believes.
"""

from __future__ import annotations

from typing import TextIO

from hil.plant import Truth

COLUMNS = ("t_s", "x_m", "y_m", "phi_rad", "vx_m_s", "vy_m_s", "omega_rad_s",
           "w1_rad_s", "w2_rad_s", "w3_rad_s", "w4_rad_s")


class TruthLog:
    """Writes a header, then a row whenever the simulated time reaches the next period."""

    def __init__(self, stream: TextIO, period_ns: int = 10_000_000) -> None:
        if period_ns <= 0:
            raise ValueError(f"period must be positive, got {period_ns} ns")
        self.stream = stream
        self.period_ns = period_ns
        self._next_ns = 0
        self.rows = 0
        stream.write(",".join(COLUMNS) + "\n")

    def maybe_write(self, truth: Truth) -> None:
        """Write ``truth`` if its time is at or past the next row's time."""
        if truth.t_ns < self._next_ns:
            return
        self._next_ns = (truth.t_ns // self.period_ns + 1) * self.period_ns
        values = (truth.t_ns / 1e9, truth.x_m, truth.y_m, truth.phi_rad, truth.vx_m_s,
                  truth.vy_m_s, truth.omega_rad_s, *truth.wheel_rad_s)
        self.stream.write(",".join(f"{v:.9g}" for v in values) + "\n")
        self.rows += 1
