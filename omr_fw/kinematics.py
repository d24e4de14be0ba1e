"""Mecanum wheel kinematics (paper eq. 1) for the configured geometry and wheel mounting.

Rollers in the X arrangement, robot frame x forward, y left, yaw counter-clockwise positive,
k = (L + d) / 2. The wheel speed of each corner (positive = drives the robot forward) is

    front-left  (vx - vy - kΩ) / r        front-right (vx + vy + kΩ) / r
    rear-left   (vx + vy - kΩ) / r        rear-right  (vx - vy + kΩ) / r

so the paper's rows 1..4 are rear-left, rear-right, front-right, front-left. These wheel speeds are
what goes on the bus (``W<n>_SpeedCmd``, ``W<n>_Speed``): the motor controllers apply their motor's
direction and gear ratio (``[wheels.wN]``) themselves, so a mirrored or geared motor changes nothing
here. The per-wheel rows are built from the config's corners, so a remapped wheel is a config
change.

The per-tick methods write into caller-owned lists and allocate nothing (float arithmetic reuses
CPython's float free list); the matrix methods are for offline, vectorised use.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from omr_fw.config import Config

#: (sign of vx, sign of vy, sign of kΩ) of each corner's wheel speed, X-arrangement rollers.
CORNER_SIGNS: dict[str, tuple[float, float, float]] = {
    "front-left": (1.0, -1.0, -1.0),
    "front-right": (1.0, 1.0, 1.0),
    "rear-left": (1.0, 1.0, -1.0),
    "rear-right": (1.0, -1.0, 1.0),
}


class MecanumKinematics:
    """Inverse (body velocity -> wheel speeds) and forward (wheel speeds -> body velocity) maps."""

    __slots__ = (
        "_aw",
        "_ax",
        "_ay",
        "_fw",
        "_fx",
        "_fy",
        "half_span_m",
        "radius_m",
    )

    def __init__(self, radius_m: float, half_span_m: float, corners: tuple[str, ...]) -> None:
        """``half_span_m`` is k = (L + d)/2; ``corners[i]`` is the corner of wheel i + 1."""
        if len(corners) != 4:
            raise ValueError("a mecanum robot has four wheels")
        self.radius_m = radius_m
        self.half_span_m = half_span_m
        signs = [CORNER_SIGNS[c] for c in corners]
        # Inverse rows: wheel_i = s_i/r * (ax vx + ay vy + aw Ω).
        self._ax = [s[0] / radius_m for s in signs]
        self._ay = [s[1] / radius_m for s in signs]
        self._aw = [s[2] * half_span_m / radius_m for s in signs]
        # Forward (pseudo-inverse): the base columns are orthogonal with norms 4, 4, 4k².
        self._fx = [s[0] * radius_m / 4.0 for s in signs]
        self._fy = [s[1] * radius_m / 4.0 for s in signs]
        self._fw = [s[2] * radius_m / (4.0 * half_span_m) for s in signs]

    @classmethod
    def from_config(cls, cfg: Config) -> MecanumKinematics:
        """Kinematics of the configured robot."""
        wheels = cfg.wheels.as_tuple()
        return cls(
            radius_m=cfg.robot.wheel_radius_m,
            half_span_m=0.5 * (cfg.robot.wheelbase_m + cfg.robot.track_width_m),
            corners=tuple(w.corner for w in wheels),
        )

    def inverse_into(self, vx_m_s: float, vy_m_s: float, omega_rad_s: float,
                     out_rad_s: list[float]) -> None:
        """Wheel speeds [rad/s] for a body velocity, written into ``out_rad_s[0:4]``."""
        ax, ay, aw = self._ax, self._ay, self._aw
        out_rad_s[0] = ax[0] * vx_m_s + ay[0] * vy_m_s + aw[0] * omega_rad_s
        out_rad_s[1] = ax[1] * vx_m_s + ay[1] * vy_m_s + aw[1] * omega_rad_s
        out_rad_s[2] = ax[2] * vx_m_s + ay[2] * vy_m_s + aw[2] * omega_rad_s
        out_rad_s[3] = ax[3] * vx_m_s + ay[3] * vy_m_s + aw[3] * omega_rad_s

    def forward_into(self, wheel_rad_s: list[float], out_body: list[float]) -> None:
        """Body velocity ``[vx m/s, vy m/s, Ω rad/s]`` (least squares) from four wheel speeds."""
        fx, fy, fw = self._fx, self._fy, self._fw
        w0, w1, w2, w3 = wheel_rad_s[0], wheel_rad_s[1], wheel_rad_s[2], wheel_rad_s[3]
        out_body[0] = fx[0] * w0 + fx[1] * w1 + fx[2] * w2 + fx[3] * w3
        out_body[1] = fy[0] * w0 + fy[1] * w1 + fy[2] * w2 + fy[3] * w3
        out_body[2] = fw[0] * w0 + fw[1] * w1 + fw[2] * w2 + fw[3] * w3

    def inverse_matrix(self) -> npt.NDArray[np.float64]:
        """The 4×3 matrix J (wheel speeds = J @ [vx, vy, Ω]), for vectorised offline use."""
        return np.array([self._ax, self._ay, self._aw], dtype=np.float64).T

    def forward_matrix(self) -> npt.NDArray[np.float64]:
        """The 3×4 pseudo-inverse J⁺ (body velocity = J⁺ @ wheel speeds)."""
        return np.array([self._fx, self._fy, self._fw], dtype=np.float64)


def saturate_jointly(out_rad_s: list[float], limit_rad_s: float) -> bool:
    """Scale all four wheel speeds by one factor so that none exceeds ``limit_rad_s``.

    One factor keeps the ratios of the wheels, and so the direction of the body velocity and
    its curvature: clipping wheels one by one would turn the robot off its course. Returns
    whether it scaled.
    """
    peak = max(abs(out_rad_s[0]), abs(out_rad_s[1]), abs(out_rad_s[2]), abs(out_rad_s[3]))
    if not peak > limit_rad_s:     # written so: a NaN peak is left to the caller's check
        return False
    scale = limit_rad_s / peak
    out_rad_s[0] *= scale
    out_rad_s[1] *= scale
    out_rad_s[2] *= scale
    out_rad_s[3] *= scale
    return True
