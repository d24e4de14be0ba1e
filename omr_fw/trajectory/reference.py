"""The reference q_d(t) of paper eqs. 11-15: desired pose, body-frame velocities, curvature.

Heading mode ``tangent`` (the paper's mapping T, eq. 15): the robot faces along the path, so
``Vxd = V``, ``Vyd = 0``, ``Ωd = V κ`` and ``φd`` is the tangent direction, unwrapped (continuous
over the whole path, never wrapped to ±π: the controller subtracts headings, and a wrap inside a
table would read as a 2π error). Modes ``constant`` and ``scheduled``
(:mod:`~omr_fw.trajectory.heading`) drop into the same model: with δ = θ − φd the angle between
the path's direction θ and the heading, ``Vxd = V cos δ``, ``Vyd = V sin δ``, ``Ωd = dφd/dt``.

Where the path speed is zero the tangent is undefined and the heading is held: the last defined
tangent, or at the start the first defined one. The curvature is stored signed and exactly zero
on a straight segment, never as a radius: ρ = 1/|κ| is infinite there and appears only in
reported ranges (:class:`CurvatureSummary`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from omr_fw.config import HEADING_MODES
from omr_fw.errors import DesignError
from omr_fw.trajectory.arclength import ArcLength
from omr_fw.trajectory.bezier import BezierCurve, FloatArray, refine_extremum
from omr_fw.trajectory.heading import (
    Heading,
    scheduled_heading,
    start_tangent_rad,
)
from omr_fw.trajectory.timing import DENSE_SAMPLES, Timing

#: |B'| below this fraction of its bound (the largest derivative control point) is "not moving".
ZERO_SPEED_REL = 1e-12
#: |B' × B''| below this fraction of |B'| max|B''| is a straight line (κ = 0 exactly); max|B''|
#: (its largest control point) is the scale of the rounding error of B'' anywhere on the curve.
ZERO_CURVATURE_REL = 1e-12
#: A heading step between rows above this [rad] is a reversal of the path (or far too low a rate).
MAX_HEADING_STEP_RAD = math.pi / 2


@dataclass(frozen=True)
class Geometry:
    """Rate-independent properties of the curve at parameter values ``u``."""

    u: FloatArray
    point_m: FloatArray          # (m, 2) B(u)
    tangent_m: FloatArray        # (m, 2) B'(u) [m per unit u]
    speed_m: FloatArray          # |B'(u)|
    curvature_1_m: FloatArray    # signed κ; 0 where not moving or straight
    moving: npt.NDArray[np.bool_]


def geometry(curve: BezierCurve, u: npt.ArrayLike) -> Geometry:
    """Points, tangents and signed curvature ``κ = (B' × B'') / |B'|³`` at ``u``."""
    uu = np.asarray(u, dtype=np.float64).reshape(-1)
    d1, speed, kappa, moving = _differential(curve, uu)
    return Geometry(uu, curve.evaluate(uu), d1, speed, kappa, moving)


def curvature_1_m(curve: BezierCurve, u: npt.ArrayLike) -> FloatArray:
    """Signed curvature [1/m] at ``u``: 0 on a straight line and where the curve stops."""
    return _differential(curve, np.asarray(u, dtype=np.float64).reshape(-1))[2]


def _differential(curve: BezierCurve, u: FloatArray) -> tuple[
        FloatArray, FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    d1c = curve.derivative()
    d2c = d1c.derivative()
    d1 = d1c.evaluate(u)
    d2 = d2c.evaluate(u)
    speed = np.hypot(d1[:, 0], d1[:, 1])
    moving = speed > ZERO_SPEED_REL * _largest(d1c)
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    straight = np.abs(cross) <= ZERO_CURVATURE_REL * speed * _largest(d2c)
    kappa = np.zeros_like(speed)
    ok = moving & ~straight
    kappa[ok] = cross[ok] / speed[ok] ** 3
    return d1, speed, kappa, moving


def _largest(c: BezierCurve) -> float:
    """The largest control point's norm: a bound on |c(u)| over [0, 1] (convex hull)."""
    return float(np.max(np.hypot(c.control_points_m[:, 0], c.control_points_m[:, 1])))


@dataclass(frozen=True)
class CurvatureSummary:
    """Curvature extremes of the path and whether it is ever straight.

    ``zero_u`` is the first parameter where the signed curvature is exactly zero or changes sign
    between consecutive samples (a straight segment or an inflection, ρ = ∞ there), else None.
    """

    kappa_abs_min_1_m: float
    kappa_abs_max_1_m: float
    zero_u: float | None

    @property
    def straight_or_inflection(self) -> bool:
        """True when the path has a point of zero curvature."""
        return self.zero_u is not None

    @property
    def rho_min_m(self) -> float:
        """Smallest curvature radius [m] (∞ for a straight path)."""
        k = self.kappa_abs_max_1_m
        return 1.0 / k if k > 0.0 else math.inf

    @property
    def rho_max_m(self) -> float:
        """Largest curvature radius [m]: ∞ with a straight segment or an inflection."""
        if self.straight_or_inflection or self.kappa_abs_min_1_m <= 0.0:
            return math.inf
        return 1.0 / self.kappa_abs_min_1_m


def curvature_summary(curve: BezierCurve, rows: Reference | None = None) -> CurvatureSummary:
    """Curvature extremes over a dense parameter grid and the table ``rows``, refined.

    Zero curvature is detected from signs (an exact zero or a sign change between consecutive
    moving samples, rows included), not from a sampled ρ, which stays finite unless a sample
    lands on the inflection exactly.
    """
    dense = np.linspace(0.0, 1.0, DENSE_SAMPLES)
    _, _, k_dense, mov_dense = _differential(curve, dense)
    if rows is not None:
        order = np.argsort(np.concatenate((dense, rows.u)), kind="stable")
        u = np.concatenate((dense, rows.u))[order]
        kappa = np.concatenate((k_dense, rows.curvature_1_m))[order]
        moving = np.concatenate((mov_dense, rows.speed_m_s > 0.0))[order]
    else:
        u, kappa, moving = dense, k_dense, mov_dense
    um, km = u[moving], kappa[moving]
    if um.size == 0:
        return CurvatureSummary(0.0, 0.0, 0.0)
    zero = np.flatnonzero(km == 0.0)
    change = np.flatnonzero(np.sign(km[:-1]) * np.sign(km[1:]) < 0.0)
    zero_u: float | None = None
    if zero.size or change.size:
        zero_u = float(min(um[zero[0]] if zero.size else 2.0,
                           0.5 * (um[change[0]] + um[change[0] + 1]) if change.size else 2.0))

    def abs_kappa(x: FloatArray) -> FloatArray:
        return np.abs(curvature_1_m(curve, x))

    k_abs = np.abs(km)
    _, kmax = refine_extremum(abs_kappa, um, k_abs, maximum=True)
    kmin = 0.0 if zero_u is not None else refine_extremum(abs_kappa, um, k_abs,
                                                          maximum=False)[1]
    return CurvatureSummary(kmin, kmax, zero_u)


@dataclass(frozen=True)
class Reference:
    """The desired trajectory at times ``t_s`` (rows of the tables, float64).

    World pose x_m, y_m, phi_rad (unwrapped); body-frame desired velocities vx_m_s, vy_m_s,
    omega_rad_s; path speed speed_m_s = |(Vxd, Vyd)|; signed curvature curvature_1_m.
    """

    t_s: FloatArray
    u: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    phi_rad: FloatArray
    vx_m_s: FloatArray
    vy_m_s: FloatArray
    omega_rad_s: FloatArray
    speed_m_s: FloatArray
    curvature_1_m: FloatArray


def _held_heading(tangent: FloatArray, moving: npt.NDArray[np.bool_]) -> FloatArray:
    """Tangent direction, held over rows that do not move; unwrapped."""
    phi = np.arctan2(tangent[:, 1], tangent[:, 0])
    idx = np.where(moving, np.arange(moving.size), 0)
    np.maximum.accumulate(idx, out=idx)      # last moving row at or before each row
    first = int(np.argmax(moving))
    idx[:first] = first                      # before any motion: the first defined tangent
    return np.unwrap(phi[idx])


def reference(curve: BezierCurve, timing: Timing, t_s: npt.ArrayLike,
              heading_mode: str = "tangent",
              where: str = "trajectory.control_points_m", *, heading: Heading | None = None,
              arc: ArcLength | None = None) -> Reference:
    """The reference at times ``t_s`` (sorted) for ``heading`` (default: ``heading_mode``).

    ``arc`` is the curve's arc length, needed by a scheduled heading (built when not given).
    Raises :class:`DesignError` at ``where`` for a path that never moves or, in tangent mode,
    whose heading jumps between rows (the path stops and reverses: a tangent heading would
    have to turn about 180° in no time; a constant or scheduled heading does not care).
    """
    spec = heading if heading is not None else Heading(heading_mode)
    if spec.mode not in HEADING_MODES:
        raise DesignError(f"heading mode {spec.mode!r} is not implemented (known: "
                          f"{', '.join(HEADING_MODES)})", "trajectory.heading_mode")
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    u = timing.u(t)
    geo = geometry(curve, u)
    if not np.any(geo.moving):
        raise DesignError("all control points coincide: the path has zero length", where)
    theta = _held_heading(geo.tangent_m, geo.moving)
    speed = np.where(geo.moving, geo.speed_m * timing.du_dt_1_s(t), 0.0)
    common = {"t_s": t, "u": u, "x_m": geo.point_m[:, 0].copy(),
              "y_m": geo.point_m[:, 1].copy(), "speed_m_s": speed,
              "curvature_1_m": geo.curvature_1_m}
    if spec.mode == "tangent":
        _check_heading_steps(theta, t, geo, where)
        return Reference(phi_rad=theta, vx_m_s=speed, vy_m_s=np.zeros_like(speed),
                         omega_rad_s=speed * geo.curvature_1_m, **common)
    if spec.mode == "constant":
        phi0 = spec.constant_rad if spec.constant_rad is not None else start_tangent_rad(curve)
        phi = np.full_like(speed, phi0)
        omega = np.zeros_like(speed)
    else:
        lengths = arc if arc is not None else ArcLength(curve)
        fraction = lengths.s_of_u(u) / lengths.length_m
        phi, dphi_dfrac = scheduled_heading(fraction, spec.schedule)
        omega = speed * dphi_dfrac / lengths.length_m
    delta = theta - phi
    return Reference(phi_rad=phi, vx_m_s=speed * np.cos(delta), vy_m_s=speed * np.sin(delta),
                     omega_rad_s=omega, **common)


def _check_heading_steps(phi: FloatArray, t: FloatArray, geo: Geometry, where: str) -> None:
    steps = np.abs(np.diff(phi))
    if steps.size and float(np.max(steps)) > MAX_HEADING_STEP_RAD:
        k = int(np.argmax(steps))
        raise DesignError(
            f"the tangent heading turns {math.degrees(float(steps[k])):.0f}° between rows "
            f"{k} and {k + 1} (t = {t[k]:.3f} s, at x = {geo.point_m[k, 0]:.3f} m, y = "
            f"{geo.point_m[k, 1]:.3f} m): the path stops and reverses there, or the rate is "
            f"too low for its turns; move the control points or raise controller.rate_hz, or "
            f"use a constant or scheduled trajectory.heading_mode", where)
