"""The LTV gains of paper eqs. 18-20, per table row (paper-notes.md, "Gains").

``A − K`` has the characteristic polynomial ``(s + K3)(s² + (K1 + K2) s + K1 K2 + Ωd²)``;
matching ``(s + 2ζωn)(s² + 2ζωn s + ωn²)`` with ``ωn = sqrt(Ωd² + g V²)`` gives

    K3 = 2ζωn,   K1,2 = ζωn ± sqrt(ζ²Ωd² + g V² (ζ² − 1))      (eq. 19)

The radicand is ≥ 0 on every row iff ``g ≤ ζ² / ((1 − ζ²) ρ_max²)`` (eq. 20) for ζ < 1, and
always for ζ ≥ 1. The bound is a precondition, not a hint: a design that violates it is refused
with the largest admissible g, never computed with the square root of a negative number. A
path with a straight segment or an inflection (ρ = ∞, Ωd = 0) admits no g > 0 with ζ < 1; the
ways out are ζ ≥ 1 or ``gain_fallback = "critical"``, which sets ``K1 = K2 = ζωn`` on the rows
where the radicand is negative (still stable: poles −ζωn ± jΩd; eq. 18 is then not exact).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omr_fw.errors import DesignError
from omr_fw.trajectory.bezier import FloatArray

FALLBACKS = ("none", "critical")

#: A radicand this far below zero, relative to its terms, is rounding (g at the bound exactly).
RADICAND_ROUNDING_REL = 1e-12


def g_bound(zeta: float, rho_max_m: float) -> float:
    """The largest g [1/m²] of eq. 20: ∞ for ζ ≥ 1, 0 for ζ < 1 on a path with ρ_max = ∞."""
    if zeta >= 1.0:
        return math.inf
    if math.isinf(rho_max_m):
        return 0.0
    return zeta * zeta / ((1.0 - zeta * zeta) * rho_max_m * rho_max_m)


@dataclass(frozen=True)
class Gains:
    """K1, K2, K3 [1/s] per row and how many rows used the critical fallback."""

    k1_1_s: FloatArray
    k2_1_s: FloatArray
    k3_1_s: FloatArray
    fallback_rows: int


def ltv_gains(speed_m_s: FloatArray, omega_rad_s: FloatArray, *, zeta: float, g: float,
              fallback: str = "none", where: str = "controller.g") -> Gains:
    """Eq. 19 on every row; V = 0 rows get K = 0 (no correction at standstill).

    Rows whose radicand is negative beyond rounding get ``K1 = K2 = ζωn`` with
    ``fallback="critical"``; with ``"none"`` they raise :class:`DesignError` at ``where``
    (callers check eq. 20 first, see :func:`check_design`, so this names a row only when the
    per-row velocities break the bound the path's geometry satisfies).
    """
    if fallback not in FALLBACKS:
        raise DesignError(f"unknown gain fallback {fallback!r} (known: {', '.join(FALLBACKS)})",
                          "controller.gain_fallback")
    v2 = speed_m_s * speed_m_s
    w2 = omega_rad_s * omega_rad_s
    wn = np.sqrt(w2 + g * v2)
    zw = zeta * wn
    radicand = zeta * zeta * w2 + g * v2 * (zeta * zeta - 1.0)
    scale = zeta * zeta * w2 + g * v2
    negative = radicand < -RADICAND_ROUNDING_REL * scale
    if np.any(negative) and fallback == "none":
        k = int(np.argmax(negative))
        raise DesignError(
            f"eq. 19's radicand is negative on row {k} (V = {speed_m_s[k]:.6g} m/s, "
            f"Ωd = {omega_rad_s[k]:.6g} rad/s, ζ = {zeta:g}, g = {g:g}); lower g, raise ζ to 1 "
            f"or set controller.gain_fallback = \"critical\"", where)
    root = np.sqrt(np.where(negative, 0.0, np.maximum(radicand, 0.0)))
    k1 = zw + root
    # K2 = ζωn − root loses every digit when gV² ≪ ζ²Ωd²; K1 K2 = gV² gives it exactly
    # (the stable root of the quadratic). Fallback rows: K1 = K2 = ζωn.
    k2 = np.divide(g * v2, k1, out=np.zeros_like(k1), where=k1 > 0.0)
    k2 = np.where(negative, zw, k2)
    return Gains(k1_1_s=k1, k2_1_s=k2, k3_1_s=2.0 * zw,
                 fallback_rows=int(np.count_nonzero(negative)))


def ways_out(zeta: float) -> str:
    """The documented remedies for a design eq. 20 refuses, as one phrase."""
    return (f"a damping ratio ζ >= 1 (controller.zeta or --zeta, now {zeta:g}), or "
            f"controller.gain_fallback = \"critical\" (K1 = K2 = ζωn where eq. 19's radicand "
            f"is negative)")


def check_design(*, zeta: float, g: float, rho_max_m: float, fallback: str,
                 inflection: str | None, where_g: str, where_zeta: str) -> float:
    """Check eq. 20 before any gain is computed; returns the g bound [1/m²].

    ``inflection`` describes where the path has zero curvature (None if nowhere). With
    ``fallback="critical"`` nothing is refused: negative radicands become fallback rows.
    """
    bound = g_bound(zeta, rho_max_m)
    if fallback == "critical" or zeta >= 1.0:
        return bound
    if inflection is not None:
        raise DesignError(
            f"the path has a straight segment or an inflection point ({inflection}): there "
            f"Ωd = 0 and the curvature radius is infinite, so eq. 20 admits no g > 0 with "
            f"ζ = {zeta:g} < 1; ways out: {ways_out(zeta)}", where_zeta)
    if g > bound:
        raise DesignError(
            f"g = {g:g} 1/m² is above the eq. 20 bound for ζ = {zeta:g} on this path "
            f"(ρmax = {rho_max_m:.6g} m): the largest admissible g is {bound:.4g} 1/m²; lower "
            f"controller.g to it or below, or use {ways_out(zeta)}", where_g)
    return bound
