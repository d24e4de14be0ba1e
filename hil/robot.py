"""The robot body: exact integration of the body velocity in the world frame (paper eq. 2).

A constant body velocity (vx, vy, Ω) over an interval moves the robot along an arc, in closed
form: with Δφ = Ω·h and the body-frame displacement (vx·h, vy·h),

    forward = S·vx·h − C·vy·h,   left = C·vx·h + S·vy·h,   S = sin Δφ / Δφ,  C = (1 − cos Δφ) / Δφ

rotated by the heading at the start. S and C are evaluated by their Taylor series for small Δφ,
so the straight-line limit Ω → 0 is exact and nothing is divided by a tiny number. The paper's
figures need exactly this: an Euler integration with 10 sub-steps is 10 % off.
"""

from __future__ import annotations

import math

#: Below this |Δφ| [rad] S and C come from their series (error below 1e-28 relative).
SERIES_BELOW_RAD = 1e-4


def arc_factors(dphi_rad: float) -> tuple[float, float]:
    """``S = sin Δφ / Δφ`` and ``C = (1 − cos Δφ) / Δφ``, well-behaved at Δφ = 0."""
    if abs(dphi_rad) < SERIES_BELOW_RAD:
        p2 = dphi_rad * dphi_rad
        return (1.0 - p2 / 6.0 + p2 * p2 / 120.0,
                dphi_rad * (0.5 - p2 / 24.0 + p2 * p2 / 720.0))
    half = math.sin(0.5 * dphi_rad)
    return math.sin(dphi_rad) / dphi_rad, 2.0 * half * half / dphi_rad


def arc_step(pose: tuple[float, float, float], forward_m: float, left_m: float,
             dphi_rad: float) -> tuple[float, float, float]:
    """The pose (x [m], y [m], φ [rad]) after the arc of a constant body velocity.

    ``forward_m = vx·h``, ``left_m = vy·h`` and ``dphi_rad = Ω·h`` are the body-frame integrals
    over the interval (for a velocity that varies, their exact integrals give the arc of the
    mean velocity). :meth:`hil.plant.Plant.advance_to` has this written out for speed; a test
    keeps the two bit-identical, so change both together.
    """
    x_m, y_m, phi_rad = pose
    s, c = arc_factors(dphi_rad)
    dx_b = s * forward_m - c * left_m
    dy_b = c * forward_m + s * left_m
    cos_p = math.cos(phi_rad)
    sin_p = math.sin(phi_rad)
    return (x_m + cos_p * dx_b - sin_p * dy_b, y_m + sin_p * dx_b + cos_p * dy_b,
            phi_rad + dphi_rad)


def offset_pose(nominal: tuple[float, float, float], forward_m: float, left_m: float,
                dphi_rad: float) -> tuple[float, float, float]:
    """``nominal`` moved by an offset given in its own robot frame (the start offsets)."""
    x, y, phi = nominal
    cos_p, sin_p = math.cos(phi), math.sin(phi)
    return (x + cos_p * forward_m - sin_p * left_m, y + sin_p * forward_m + cos_p * left_m,
            phi + dphi_rad)
