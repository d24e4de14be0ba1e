"""A path made of several Bézier segments, one parameter u in [0, 1] across all of them.

Segment i covers ``u`` in ``[breaks[i], breaks[i + 1]]`` with its own parameter
``t = (u − breaks[i]) / Δu_i``, so ``dB/du = B_i'(t) / Δu_i``. The spans Δu_i are chosen so that
the parametric speed |dB/du| is continuous at every join whose tangents agree (G1):
``Δu_{i+1} / Δu_i = |B_{i+1}'(0)| / |B_i'(1)|``. Why: the paper's uniform time scaling runs at
``|dB/du| / T``, so with equal spans a G1 join of segments drawn at different parametric speeds
would be a step in the path speed; with these spans the only step left at a G1 join is the one
in curvature, which :mod:`~omr_fw.trajectory.continuity` reports. Where an end of a segment
stops (|B'| = 0 there) the ratio is undefined and the segments' lengths set it instead.

The class offers what the trajectory maths asks of a curve (:class:`~omr_fw.trajectory.bezier.
Curve`): points, exact derivatives (a composite of the segments' derivative curves), and control
points whose norms bound the curve and its derivatives (each piece lies in its own convex hull).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from omr_fw.trajectory.bezier import BezierCurve, FloatArray


class CompositeCurve:
    """Bézier segments joined end to end over one parameter (see the module docstring)."""

    __slots__ = ("_spans", "breaks", "control_points_m", "segments")

    def __init__(self, segments: Sequence[BezierCurve], breaks: FloatArray | None = None) -> None:
        """``breaks`` (len(segments) + 1, from 0 to 1): the spans; None = speed-continuous."""
        if not segments:
            raise ValueError("a composite curve needs at least one segment")
        self.segments = tuple(segments)
        edges = _speed_continuous_breaks(self.segments) if breaks is None else np.asarray(
            breaks, dtype=np.float64)
        edges.setflags(write=False)
        #: Parameter values where one segment ends and the next begins, 0 and 1 included.
        self.breaks = edges
        self._spans = np.diff(edges)
        self.control_points_m = np.concatenate([s.control_points_m for s in self.segments])

    @property
    def degree(self) -> int:
        """The highest degree of the segments."""
        return max(s.degree for s in self.segments)

    def derivative(self, order: int = 1) -> CompositeCurve:
        """dᵏB/duᵏ: each segment's derivative scaled by 1 / Δu_iᵏ, on the same breaks."""
        parts = [BezierCurve(s.derivative(order).control_points_m / span ** order)
                 for s, span in zip(self.segments, self._spans, strict=True)]
        return CompositeCurve(parts, self.breaks)

    def segment_index(self, u: FloatArray) -> npt.NDArray[np.intp]:
        """The segment each parameter value falls in (a break belongs to the later segment)."""
        last = len(self.segments) - 1
        return np.clip(np.searchsorted(self.breaks, u, side="right") - 1, 0, last)

    def evaluate(self, u: npt.ArrayLike) -> FloatArray:
        """Points ``B(u)`` [m], shape ``u.shape + (2,)``."""
        uu = np.asarray(u, dtype=np.float64)
        flat = uu.reshape(-1)
        out = np.empty((flat.size, 2), dtype=np.float64)
        idx = self.segment_index(flat)
        for i, seg in enumerate(self.segments):
            sel = np.flatnonzero(idx == i)
            if sel.size:
                out[sel] = seg.evaluate((flat[sel] - self.breaks[i]) / self._spans[i])
        return out.reshape(*uu.shape, 2)

    def speed(self, u: npt.ArrayLike) -> FloatArray:
        """|dB/du| [m per unit of u]."""
        d = self.derivative().evaluate(u)
        return np.asarray(np.hypot(d[..., 0], d[..., 1]), dtype=np.float64)

    def length_m(self, intervals: int = 256, nodes: int = 16) -> float:
        """Arc length [m]: the sum of the segments' lengths (the parameter scale cancels)."""
        return float(sum(s.length_m(intervals, nodes) for s in self.segments))


def _end_speed(seg: BezierCurve, end: int) -> float:
    pts = seg.derivative().control_points_m
    p = pts[-1] if end else pts[0]
    return float(np.hypot(p[0], p[1]))


def _speed_continuous_breaks(segments: tuple[BezierCurve, ...]) -> FloatArray:
    lengths = np.array([s.length_m() for s in segments])
    spans = np.empty(len(segments))
    spans[0] = 1.0
    for i in range(1, len(segments)):
        out_speed = _end_speed(segments[i - 1], 1)
        in_speed = _end_speed(segments[i], 0)
        if out_speed > 0.0 and in_speed > 0.0:
            spans[i] = spans[i - 1] * in_speed / out_speed
        elif lengths[i - 1] > 0.0:
            spans[i] = spans[i - 1] * lengths[i] / lengths[i - 1]
        else:
            spans[i] = spans[i - 1]
    spans = np.where(spans > 0.0, spans, np.min(spans[spans > 0.0], initial=1.0))
    edges = np.concatenate(([0.0], np.cumsum(spans)))
    edges /= edges[-1]
    edges[-1] = 1.0
    return np.asarray(edges, dtype=np.float64)
