"""The LTV gains of paper eqs. 18-20, per table row (docs/derivation.md, "The gains").

``A − K`` has the characteristic polynomial ``(s + K3)(s² + (K1 + K2) s + K1 K2 + Ωd²)``;
matching ``(s + 2ζωn)(s² + 2ζωn s + ωn²)`` with ``ωn = sqrt(Ωd² + g V²)`` gives

    K3 = 2ζωn,   K1,2 = ζωn ± sqrt(ζ²Ωd² + g V² (ζ² − 1))      (eq. 19)

The radicand is ≥ 0 on every row iff ``g ≤ ζ² / ((1 − ζ²) ρ_max²)`` (eq. 20) for ζ < 1, and
always for ζ ≥ 1. The bound is a precondition, not a hint: a design that violates it is refused
with the largest admissible g, never computed with the square root of a negative number. A
path with a straight segment or an inflection (ρ = ∞, Ωd = 0) admits no g > 0 with ζ < 1; the
ways out are ζ ≥ 1 or ``gain_fallback = "critical"``, which sets ``K1 = K2 = ζωn`` on the rows
where the radicand is negative (still stable: poles −ζωn ± jΩd; eq. 18 is then not exact).

A floor on ωn (``controller.omega_n_floor_1_s``, the improved design's way to correct errors at
standstill and on straight segments, where ``sqrt(Ωd² + g V²)`` is 0 or tiny) keeps the same
pole placement with ``ωn = max(floor, sqrt(Ωd² + g V²))``: matching the polynomial in general
gives ``K1 + K2 = 2ζωn`` and ``K1 K2 = ωn² − Ωd²``, so

    K1,2 = ζωn ± sqrt(ζ²ωn² − ωn² + Ωd²)

which is eq. 19 where the floor is not active. With ζ = 1 the radicand is Ωd² >= 0 on every
row (K1,2 = ωn ± |Ωd|): no fallback and no bound on g is needed, whatever the heading mode.
With ζ < 1 and a floor it is negative wherever |Ωd| < ωn sqrt(1 − ζ²), so that is refused
unless the critical fallback is chosen.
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
              fallback: str = "none", where: str = "controller.g",
              omega_n_floor_1_s: float = 0.0) -> Gains:
    """Eq. 19 on every row; V = 0 rows get K = 0 (no correction at standstill) unless floored.

    Rows whose radicand is negative beyond rounding get ``K1 = K2 = ζωn`` with
    ``fallback="critical"``; with ``"none"`` they raise :class:`DesignError` at ``where``
    (callers check eq. 20 first, see :func:`check_design`, so this names a row only when the
    per-row velocities break the bound the path's geometry satisfies). ``omega_n_floor_1_s``
    > 0 uses the general form of the module docstring (the paper's arithmetic is kept as it is
    when it is 0, so the paper's tables stay bit for bit the same).
    """
    if fallback not in FALLBACKS:
        raise DesignError(f"unknown gain fallback {fallback!r} (known: {', '.join(FALLBACKS)})",
                          "controller.gain_fallback")
    v2 = speed_m_s * speed_m_s
    w2 = omega_rad_s * omega_rad_s
    if omega_n_floor_1_s > 0.0:
        wn = np.maximum(omega_n_floor_1_s, np.sqrt(w2 + g * v2))
        product = np.maximum(wn * wn - w2, 0.0)            # K1 K2
        radicand = zeta * zeta * wn * wn - product
        scale = zeta * zeta * wn * wn + product
    else:
        wn = np.sqrt(w2 + g * v2)
        product = g * v2
        radicand = zeta * zeta * w2 + g * v2 * (zeta * zeta - 1.0)
        scale = zeta * zeta * w2 + g * v2
    zw = zeta * wn
    negative = radicand < -RADICAND_ROUNDING_REL * scale
    if np.any(negative) and fallback == "none":
        k = int(np.argmax(negative))
        floor = (f", ωn floor {omega_n_floor_1_s:g} 1/s" if omega_n_floor_1_s > 0.0 else "")
        raise DesignError(
            f"eq. 19's radicand is negative on row {k} (V = {speed_m_s[k]:.6g} m/s, "
            f"Ωd = {omega_rad_s[k]:.6g} rad/s, ζ = {zeta:g}, g = {g:g}{floor}); lower g, raise "
            f"ζ to 1 or set controller.gain_fallback = \"critical\"", where)
    root = np.sqrt(np.where(negative, 0.0, np.maximum(radicand, 0.0)))
    k1 = zw + root
    # K2 = ζωn − root loses every digit when gV² ≪ ζ²Ωd²; K1 K2 = gV² gives it exactly
    # (the stable root of the quadratic). Fallback rows: K1 = K2 = ζωn.
    k2 = np.divide(product, k1, out=np.zeros_like(k1), where=k1 > 0.0)
    k2 = np.where(negative, zw, k2)
    return Gains(k1_1_s=k1, k2_1_s=k2, k3_1_s=2.0 * zw,
                 fallback_rows=int(np.count_nonzero(negative)))


def ways_out(zeta: float) -> str:
    """The documented remedies for a design eq. 20 refuses, as one phrase."""
    return (f"a damping ratio ζ >= 1 (controller.zeta or --zeta, now {zeta:g}), or "
            f"controller.gain_fallback = \"critical\" (K1 = K2 = ζωn where eq. 19's radicand "
            f"is negative)")


def check_design(*, zeta: float, g: float, rho_max_m: float, fallback: str,
                 inflection: str | None, where_g: str, where_zeta: str,
                 omega_n_floor_1_s: float = 0.0, still_heading: str | None = None) -> float:
    """Check eq. 20 before any gain is computed; returns the g bound [1/m²].

    ``inflection`` describes where the path has zero curvature (None if nowhere). With
    ``fallback="critical"`` nothing is refused: negative radicands become fallback rows. A
    floor on ωn with ζ < 1 is refused: the radicand is then negative wherever the floor is
    active and |Ωd| < ωn sqrt(1 − ζ²) (at standstill and on straight segments at least).
    ``still_heading`` describes moving rows whose heading does not turn (Ωd = 0 with a constant
    or scheduled heading, whatever the path's curvature), None if there are none.
    """
    bound = g_bound(zeta, rho_max_m)
    if fallback == "critical" or zeta >= 1.0:
        return bound
    if still_heading is not None:
        raise DesignError(
            f"{still_heading}: there Ωd = 0 while V > 0, so eq. 19's radicand gV²(ζ² − 1) is "
            f"negative for ζ = {zeta:g} < 1 whatever g; ways out: {ways_out(zeta)}, or the "
            f"improved design (controller.design = \"improved\": ζ = 1 with a floor on ωn)",
            where_zeta)
    if omega_n_floor_1_s > 0.0:
        raise DesignError(
            f"a floor on ωn (controller.omega_n_floor_1_s = {omega_n_floor_1_s:g} 1/s) with "
            f"ζ = {zeta:g} < 1 makes eq. 19's radicand ζ²ωn² − ωn² + Ωd² negative wherever "
            f"|Ωd| < ωn sqrt(1 − ζ²), at standstill and on straight segments at least; ways "
            f"out: {ways_out(zeta)}, or no floor", where_zeta)
    if inflection is not None:
        # Most real paths have an inflection or a straight piece: the design made for them
        # comes first.
        raise DesignError(
            f"the path has a straight segment or an inflection point ({inflection}): there "
            f"Ωd = 0 and the curvature radius is infinite, so eq. 20 admits no g > 0 with "
            f"ζ = {zeta:g} < 1; ways out: first the improved design, made for such paths "
            f"(--design improved, or controller.design = \"improved\": ζ = 1 with a floor on "
            f"ωn), else {ways_out(zeta)}", where_zeta)
    if g > bound:
        raise DesignError(
            f"g = {g:g} 1/m² is above the eq. 20 bound for ζ = {zeta:g} on this path "
            f"(ρmax = {rho_max_m:.6g} m): the largest admissible g is {bound:.4g} 1/m²; lower "
            f"controller.g to it or below, or use {ways_out(zeta)}", where_g)
    return bound
