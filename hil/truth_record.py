"""``omr-hil emulate --record FILE.mcap`` and ``--foxglove``: the emulator's ground truth.

The same interface as :class:`hil.truth_log.TruthLog` (``maybe_write(truth)``, a row whenever
the simulated time reaches the next period), written through
:class:`omr_fw.telemetry.recording.Recording` without the firmware's topics: ``/truth/pose``
(``foxglove.PoseInFrame``), ``/truth/motion`` (body velocity and wheel speeds) and the robot
drawn at the true pose (``/truth/scene``), stamped with the emulator's simulated time from its
start, to a file, to a live WebSocket server, or to both. Beside a firmware's own ``run
--record`` (or ``--foxglove``) of the same run, Foxglove shows estimate and truth together.
"""

from __future__ import annotations

from pathlib import Path

from hil.plant import Truth
from omr_fw.telemetry.recording import Recording
from omr_fw.telemetry.scene import Footprint, scene_every


class TruthRecording:
    """Ground truth to an MCAP file and/or a live view, one message per period per topic.

    The scene goes out every :func:`~omr_fw.telemetry.scene.scene_every` samples (25 Hz at the
    default 10 ms period). ``serve``: the live view's address
    (:func:`omr_fw.telemetry.live.parse_address`).
    """

    def __init__(self, path: str | Path | None, footprint: Footprint,
                 period_ns: int = 10_000_000, *,
                 serve: tuple[str, int] | None = None) -> None:
        if period_ns <= 0:
            raise ValueError(f"period must be positive, got {period_ns} ns")
        self._rec = Recording(path, {}, firmware=False, serve=serve, footprint=footprint,
                              scene_every=scene_every(1e9 / period_ns))
        #: The live view's ``ws://`` address ("" without ``serve``).
        self.url = self._rec.url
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

    def frame(self, t_ns: int, arbitration_id: int, extended: bool, data: bytes,
              sender: str) -> None:
        """One frame the emulator sent or received (:class:`hil.frame_tap.FrameTap`'s sink)."""
        self._rec.frame(t_ns, arbitration_id, extended, data, sender)

    def close(self) -> None:
        """Finish the file and stop the server."""
        self._rec.close()


class BothLogs:
    """``--truth-log`` and ``--record`` together: each row to both."""

    def __init__(self, *logs: object) -> None:
        self._logs = [log for log in logs if log is not None]

    def maybe_write(self, truth: Truth) -> None:
        """Hand ``truth`` to each log (each decides by its own period)."""
        for log in self._logs:
            log.maybe_write(truth)  # type: ignore[attr-defined]
