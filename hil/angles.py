"""Angles on the emulator's side: the one wrap of a heading into one turn.

Written independently of :func:`omr_fw.angles.wrap_angle_rad`: the emulator judges the firmware,
so a bug in a shared wrap would hide on both sides. A test holds the two to the same values.
"""

from __future__ import annotations

import math


def wrap_angle_rad(angle_rad: float) -> float:
    """``angle_rad`` wrapped to [−π, π).

    The float remainder of an angle a rounding below an odd multiple of π lands on 2π, so the
    wrapped value can come out as +π: that is folded onto −π, keeping the interval half-open.
    """
    wrapped = (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
    return -math.pi if wrapped >= math.pi else wrapped
