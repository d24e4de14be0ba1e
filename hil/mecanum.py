"""The emulator's own mecanum kinematics, derived from the config's corners (not the firmware's).

Rollers in the X arrangement, robot x forward, y left, yaw counter-clockwise positive,
``k = (L + d) / 2``. The surface speed ``r·ω`` of the wheel at each corner is

    front-left  vx − vy − kΩ        front-right  vx + vy + kΩ
    rear-left   vx + vy − kΩ        rear-right   vx − vy + kΩ

so a wheel's row follows from its ``corner`` in the config, whatever number it has. The body
velocity the wheels produce is the least-squares solution (pseudo-inverse) of those four rows:
with four wheels and three degrees of freedom, wheels that disagree (radius error, slip) give
the body velocity that best fits them, as a rigid robot on a real floor settles to.

The bus carries wheel speeds; the motor shaft turns ``direction × gear_ratio`` times the wheel
([wheels.wN]), which is what the encoder counts (:func:`shaft_factors`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omr_fw.config import Config

#: Signs of (vx, vy, kΩ) in the surface speed of the wheel at each corner.
CORNER_SIGNS: dict[str, tuple[float, float, float]] = {
    "front-left": (1.0, -1.0, -1.0),
    "front-right": (1.0, 1.0, 1.0),
    "rear-left": (1.0, 1.0, -1.0),
    "rear-right": (1.0, -1.0, 1.0),
}

Vec4 = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Mecanum:
    """Rows of the wheel Jacobian (surface speed per body velocity) and their pseudo-inverse.

    ``rows[i]`` maps (vx [m/s], vy [m/s], Ω [rad/s]) to the surface speed of wheel i+1 [m/s];
    ``pinv`` (3 rows of 4) maps the four surface speeds back to the body velocity.
    """

    rows: tuple[Vec3, Vec3, Vec3, Vec3]
    pinv: tuple[Vec4, Vec4, Vec4]

    @classmethod
    def from_config(cls, cfg: Config) -> Mecanum:
        """The robot of ``cfg``: corners from ``[wheels.wN]``, k from ``[robot]``."""
        k = (cfg.robot.wheelbase_m + cfg.robot.track_width_m) / 2.0
        rows = []
        for wheel in cfg.wheels.as_tuple():
            sx, sy, sw = CORNER_SIGNS[wheel.corner]
            rows.append((sx, sy, sw * k))
        pinv = np.linalg.pinv(np.array(rows, dtype=float))
        return cls(rows=(rows[0], rows[1], rows[2], rows[3]),
                   pinv=(_vec4(pinv[0]), _vec4(pinv[1]), _vec4(pinv[2])))

    def surface_speeds_m_s(self, vx_m_s: float, vy_m_s: float, omega_rad_s: float) -> Vec4:
        """Surface speed of each wheel for a body velocity (inverse kinematics × r)."""
        out = [a * vx_m_s + b * vy_m_s + c * omega_rad_s for a, b, c in self.rows]
        return (out[0], out[1], out[2], out[3])

    def body_velocity(self, surface: Vec4) -> Vec3:
        """Least-squares body velocity (vx, vy, Ω) of four wheel surface speeds [m/s]."""
        s0, s1, s2, s3 = surface
        p = self.pinv
        return (p[0][0] * s0 + p[0][1] * s1 + p[0][2] * s2 + p[0][3] * s3,
                p[1][0] * s0 + p[1][1] * s1 + p[1][2] * s2 + p[1][3] * s3,
                p[2][0] * s0 + p[2][1] * s1 + p[2][2] * s2 + p[2][3] * s3)


def _vec4(row: np.ndarray) -> Vec4:
    return (float(row[0]), float(row[1]), float(row[2]), float(row[3]))


def shaft_factors(cfg: Config) -> Vec4:
    """Motor-shaft turns per wheel turn, signed: ``direction × gear_ratio`` of wheels 1..4."""
    w = [float(wheel.direction) * wheel.gear_ratio for wheel in cfg.wheels.as_tuple()]
    return (w[0], w[1], w[2], w[3])
