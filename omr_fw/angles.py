"""Angles: the one wrap of a heading or heading difference into one turn.

The firmware's headings (estimate, error, jump and slip checks) are compared only after this
wrap. The emulator has its own (:func:`hil.angles.wrap_angle_rad`): it must not share code with
the firmware, and a test holds both to the same values.
"""

from __future__ import annotations

import math

_PI = math.pi
_TWO_PI = 2.0 * math.pi


def wrap_angle_rad(angle_rad: float) -> float:
    """``angle_rad`` wrapped to [−π, π).

    The float remainder of an angle a rounding below an odd multiple of π is 2π, which would
    give +π; it is folded onto −π so that a heading error of half a turn has one sign.
    """
    wrapped = (angle_rad + _PI) % _TWO_PI - _PI
    return -_PI if wrapped >= _PI else wrapped
