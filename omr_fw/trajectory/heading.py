"""How the robot's heading is chosen along the path (``trajectory.heading_mode``).

* ``tangent`` (the paper's mapping T, eq. 15): face along the path; Vyd = 0, Ωd = V κ.
* ``constant``: keep one heading while driving the path, as a mecanum robot can; the body-frame
  velocity turns instead (Vyd != 0) and Ωd = 0 on every row.
* ``scheduled``: the heading as a function of the fraction σ = s / L of the path's length,
  given as knots (σ_i, φ_i). Between knots it is blended by smoothstep,
  φ = φ_i + (φ_{i+1} − φ_i) h(x), h(x) = 3x² − 2x³: the yaw rate Ωd = V dφ/ds is continuous
  and zero at every knot, so the wheels never see a step in their demanded speed. A function
  of the path and not of time keeps the wheel-speed limit of the speed profile linear in V
  (Ωd / V = dφ/ds does not depend on the timing).

The last two need ζ >= 1, the critical fallback or a floor on ωn for their gains: with Ωd = 0,
eq. 19's radicand is negative for ζ < 1 (docs/derivation.md, "The gains").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omr_fw.trajectory.bezier import BezierCurve, FloatArray


@dataclass(frozen=True)
class Heading:
    """A heading mode and its parameters (radians).

    ``constant_rad`` None means the path's tangent at its start; ``schedule`` holds
    (path fraction, heading [rad]) knots for ``scheduled``.
    """

    mode: str = "tangent"
    constant_rad: float | None = None
    schedule: tuple[tuple[float, float], ...] = ()

    @property
    def needs_arc_length(self) -> bool:
        """Whether the heading is a function of the distance travelled."""
        return self.mode == "scheduled"


def start_tangent_rad(curve: BezierCurve) -> float:
    """Direction of the path where it starts moving [rad] (the first defined tangent)."""
    d1 = curve.derivative()
    pts = d1.control_points_m
    scale = float(np.max(np.hypot(pts[:, 0], pts[:, 1])))
    u = np.linspace(0.0, 1.0, 8193)
    d = d1.evaluate(u)
    moving = np.flatnonzero(np.hypot(d[:, 0], d[:, 1]) > 1e-12 * scale)
    if moving.size == 0:
        return 0.0
    i = int(moving[0])
    return math.atan2(float(d[i, 1]), float(d[i, 0]))


def scheduled_heading(fraction: FloatArray, schedule: tuple[tuple[float, float], ...]
                      ) -> tuple[FloatArray, FloatArray]:
    """Heading φ [rad] and dφ/dσ [rad per unit fraction] at path fractions ``fraction``.

    ``schedule`` is (σ_i, φ_i [rad]) with increasing σ_i in [0, 1] (the config checks that).
    """
    knots = np.array([k[0] for k in schedule], dtype=np.float64)
    values = np.array([k[1] for k in schedule], dtype=np.float64)
    sigma = np.asarray(fraction, dtype=np.float64)
    phi = np.full(sigma.shape, values[0])
    rate = np.zeros(sigma.shape)
    phi[sigma >= knots[-1]] = values[-1]
    for i in range(knots.size - 1):
        a, b = knots[i], knots[i + 1]
        inside = (sigma >= a) & (sigma < b)
        x = (sigma[inside] - a) / (b - a)
        step = values[i + 1] - values[i]
        phi[inside] = values[i] + step * x * x * (3.0 - 2.0 * x)
        rate[inside] = step * 6.0 * x * (1.0 - x) / (b - a)
    return phi, rate
