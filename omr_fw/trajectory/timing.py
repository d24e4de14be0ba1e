"""Time scaling: how the curve parameter u advances with time t, so the speed limit holds.

The paper's mode ``uniform`` is ``u = t / T`` with the smallest T whose largest path speed
``max |B'(u)| / T`` equals the speed limit. Finding that maximum by row samples alone would
misplace it by O(Δu²); it is found on a dense grid and refined (:func:`refine_extremum`).

Other profiles (a ramp from rest, a curvature-dependent speed) fit the same :class:`Timing`
protocol: the reference needs only u(t) and du/dt(t).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from omr_fw.errors import DesignError
from omr_fw.trajectory.bezier import Curve, FloatArray, refine_extremum

#: Parameter samples used to bracket speed extrema before refinement.
DENSE_SAMPLES = 8193


class Timing(Protocol):
    """A monotonic map from time [s] to the curve parameter, over ``[0, duration_s]``."""

    @property
    def duration_s(self) -> float:
        """Time to run the whole curve [s]."""
        ...

    def u(self, t_s: npt.ArrayLike) -> FloatArray:
        """Curve parameter at times ``t_s``."""
        ...

    def du_dt_1_s(self, t_s: npt.ArrayLike) -> FloatArray:
        """du/dt [1/s] at times ``t_s``."""
        ...


@dataclass(frozen=True)
class UniformTiming:
    """The paper's uniform scaling ``u = t / T`` [T in s]."""

    duration_s: float

    def u(self, t_s: npt.ArrayLike) -> FloatArray:
        """``t / T``, clipped to [0, 1] so the last row is the curve's end point exactly."""
        return np.clip(np.asarray(t_s, dtype=np.float64) / self.duration_s, 0.0, 1.0)

    def du_dt_1_s(self, t_s: npt.ArrayLike) -> FloatArray:
        """The constant ``1 / T``."""
        return np.full(np.shape(t_s), 1.0 / self.duration_s)

    def on_grid(self, rate_hz: float) -> UniformTiming:
        """T rounded up to a whole number of periods at ``rate_hz``.

        Rounding up keeps every speed at or below the limit (scaled by at most one period / T)
        and puts the table's last row exactly on the curve's end point.
        """
        # (1 - 1e-12): a product that is an integer but for rounding does not add a period.
        periods = max(1, math.ceil(self.duration_s * rate_hz * (1.0 - 1e-12)))
        return UniformTiming(periods / rate_hz)


@dataclass(frozen=True)
class SpeedExtremes:
    """Extremes of the parametric speed |B'(u)| [m per unit u] and where they are."""

    u_min: float
    min_m: float
    u_max: float
    max_m: float


def speed_extremes(curve: Curve, samples: int = DENSE_SAMPLES) -> SpeedExtremes:
    """Smallest and largest |B'(u)| over [0, 1]: dense samples, then golden-section refinement."""
    u = np.linspace(0.0, 1.0, samples)
    s = curve.speed(u)
    u_lo, s_lo = refine_extremum(curve.speed, u, s, maximum=False)
    u_hi, s_hi = refine_extremum(curve.speed, u, s, maximum=True)
    return SpeedExtremes(u_lo, s_lo, u_hi, s_hi)


def uniform_timing(curve: Curve, speed_limit_m_s: float,
                   where: str = "trajectory.control_points_m") -> UniformTiming:
    """The smallest T for which ``u = t / T`` never exceeds ``speed_limit_m_s``.

    Raises :class:`DesignError` (at ``where``) for a curve that does not move.
    """
    top = speed_extremes(curve).max_m
    if not top > 0.0:
        raise DesignError("all control points coincide: the path has zero length", where)
    return UniformTiming(top / speed_limit_m_s)
