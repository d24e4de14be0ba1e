"""Wheel speed [rad/s] to a CiA 402 drive's velocity units and back, converted once.

A drive's target velocity (0x60FF) and velocity actual (0x606C) are integers in its velocity
unit: motor r/min, 0.1 r/min, or a user unit the drive's factor group (0x60A9 and the gear /
feed objects) defines, which this firmware knows only as a configured number of units per motor
r/min. The motor turns ``gear_ratio`` times per wheel turn, and ``direction`` -1 mirrors a wheel
mounted the other way round, so per wheel one factor takes rad/s to units and one back.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from omr_fw.errors import ConfigError

#: Velocity units per motor r/min of the named units.
UNITS_PER_RPM: dict[str, float] = {"rpm": 1.0, "0.1rpm": 10.0}
#: The name of a configured unit (``[motors] cia402_units_per_rpm``).
USER_UNIT = "user"
VELOCITY_UNITS: tuple[str, ...] = (*UNITS_PER_RPM, USER_UNIT)
#: The range of an INTEGER32 target velocity.
I32_MIN = -(1 << 31)
I32_MAX = (1 << 31) - 1
_RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


def units_per_rpm(unit: str, user_units_per_rpm: float) -> float:
    """Velocity units per motor r/min of ``unit``; ConfigError naming the key when unknown."""
    if unit == USER_UNIT:
        if not (user_units_per_rpm > 0.0 and math.isfinite(user_units_per_rpm)):
            raise ConfigError(f"the user velocity unit needs a positive factor, got "
                              f"{user_units_per_rpm!r}", "motors.cia402_units_per_rpm")
        return user_units_per_rpm
    try:
        return UNITS_PER_RPM[unit]
    except KeyError:
        raise ConfigError(f"unknown velocity unit {unit!r} (known: "
                          f"{', '.join(VELOCITY_UNITS)})", "motors.cia402_velocity_unit") from None


def units_per_rad_s(units_per_motor_rpm: float, gear_ratio: float, direction: int) -> float:
    """Drive velocity units per wheel rad/s (the sign includes the wheel's direction)."""
    return units_per_motor_rpm * _RPM_PER_RAD_S * gear_ratio * direction


def wheel_factors(units_per_motor_rpm: float, gear_ratios: Sequence[float],
                  directions: Sequence[int]) -> tuple[float, ...]:
    """:func:`units_per_rad_s` of every wheel."""
    return tuple(units_per_rad_s(units_per_motor_rpm, g, d)
                 for g, d in zip(gear_ratios, directions, strict=True))


def to_units(w_rad_s: float, factor: float) -> int:
    """A wheel speed as the drive's integer velocity, rounded and held in INTEGER32 (NaN: 0)."""
    x = w_rad_s * factor
    if x >= I32_MAX:
        return I32_MAX
    if x <= I32_MIN:
        return I32_MIN
    return 0 if math.isnan(x) else round(x)
