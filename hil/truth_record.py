"""``omr-hil emulate --record FILE.mcap``: the emulator's ground truth as MCAP for Foxglove.

The same interface as :class:`hil.truth_log.TruthLog` (``maybe_write(truth)``, a row whenever
the simulated time reaches the next period), written through
:class:`omr_fw.telemetry.recording.Recording` without the firmware's topics: ``/truth/pose``
(``foxglove.PoseInFrame``) and ``/truth/motion`` (body velocity and wheel speeds), stamped with
the emulator's simulated time from its start. Beside a firmware's own ``run --record`` of the
same run, Foxglove shows estimate and truth together (both files opened at once).
"""

from __future__ import annotations

from pathlib import Path

from hil.plant import Truth
from omr_fw.telemetry.recording import Recording


class TruthRecording:
    """Ground truth to an MCAP file, one message per period of simulated time per topic."""

    def __init__(self, path: str | Path, period_ns: int = 10_000_000) -> None:
        if period_ns <= 0:
            raise ValueError(f"period must be positive, got {period_ns} ns")
        self._rec = Recording(path, {}, firmware=False)
        self.period_ns = period_ns
        self._next_ns = 0
        self.rows = 0

    def maybe_write(self, truth: Truth) -> None:
        """Write ``truth`` if its time is at or past the next row's time."""
        if truth.t_ns < self._next_ns:
            return
        self._next_ns = (truth.t_ns // self.period_ns + 1) * self.period_ns
        self._rec.truth_motion(truth.t_ns, (truth.x_m, truth.y_m, truth.phi_rad),
                               (truth.vx_m_s, truth.vy_m_s, truth.omega_rad_s),
                               truth.wheel_rad_s)
        self.rows += 1

    def close(self) -> None:
        """Finish the file."""
        self._rec.close()


class BothLogs:
    """``--truth-log`` and ``--record`` together: each row to both."""

    def __init__(self, *logs: object) -> None:
        self._logs = [log for log in logs if log is not None]

    def maybe_write(self, truth: Truth) -> None:
        """Hand ``truth`` to each log (each decides by its own period)."""
        for log in self._logs:
            log.maybe_write(truth)  # type: ignore[attr-defined]
