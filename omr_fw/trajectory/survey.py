"""Figures of a path that ``omr-fw path show`` prints and draws before anything is baked.

The inflections (where the signed curvature changes sign) and the curvature along the arc
length. Kept apart from the bake, which needs only the first zero of the curvature (the eq. 20
check); a user shaping a path wants every one, with its place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omr_fw.trajectory.arclength import ArcLength
from omr_fw.trajectory.bezier import Curve, FloatArray
from omr_fw.trajectory.reference import geometry
from omr_fw.trajectory.timing import DENSE_SAMPLES


@dataclass(frozen=True)
class Inflection:
    """Where the signed curvature changes sign: parameter, point [m], arc length [m]."""

    u: float
    point_m: tuple[float, float]
    s_m: float


def samples(curve: Curve, n: int = DENSE_SAMPLES) -> FloatArray:
    """``n`` parameter values over [0, 1], each segment's ends among them."""
    return np.unique(np.concatenate((np.linspace(0.0, 1.0, n), curve.breaks)))


def inflections(curve: Curve, arc: ArcLength) -> list[Inflection]:
    """Every sign change of the curvature between curved samples (straight ones skipped).

    A straight stretch between a left and a right turn counts once, at its middle: the sign
    changes across it as at a point inflection. Located to the midpoint of the two samples.
    """
    geo = geometry(curve, samples(curve))
    curved = np.flatnonzero(geo.curvature_1_m != 0.0)
    k = geo.curvature_1_m[curved]
    flips = np.flatnonzero(np.sign(k[:-1]) != np.sign(k[1:]))
    out = []
    for f in flips:
        u = 0.5 * (geo.u[curved[f]] + geo.u[curved[f + 1]])
        x, y = (float(v) for v in curve.evaluate(np.array([u]))[0])
        out.append(Inflection(float(u), (x, y), float(arc.s_of_u(np.array([u]))[0])))
    return out


def curvature_along(curve: Curve, arc: ArcLength) -> tuple[FloatArray, FloatArray]:
    """(s [m], signed κ [1/m]) on the dense samples, for the plot."""
    geo = geometry(curve, samples(curve))
    return arc.s_of_u(geo.u), geo.curvature_1_m
