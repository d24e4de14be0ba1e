"""The LTV state-feedback control law (paper eqs. 4, 9 and 1), one allocation-free step.

Modelled on PX4's rate controller: this class is the pure control law — tables and gains in,
preallocated state, ``step()`` takes the pose and the row index and returns the four motor
setpoints. Reading the bus, judging freshness, bounding time and publishing belong to the loop
shell (:mod:`omr_fw.runtime.firmware`).

Per tick, with table row k = (x_d, y_d, φ_d, Vxd, Vyd, Ωd, K1, K2, K3):

    e      = q_d − q                       (world frame)
    e_r    = R(φ)ᵀ e                       (robot frame, eq. 4), e_φ wrapped to [−π, π)
    Vx     = Vxd cos e_φ − Vyd sin e_φ + K1 e_xr     (eq. 9: u = −K e_r with the paper's
    Vy     = Vxd sin e_φ + Vyd cos e_φ + K2 e_yr      input u = Q(e_φ) q̇_d − q̇ of eqs. 6
    Ω      = Ωd + K3 e_φ                              and 8, signs as docs/derivation.md)

(``feedforward="linear"`` drops the rotation, Vx = Vxd + K1 e_xr: the same to first order; on
the ideal plant at 10 Hz it gives 1.56 cm instead of 1.46 cm, see the README.)
    ω      = J (Vx, Vy, Ω)                 (eq. 1, the configured corners; wheel speeds)

then saturation to the wheel-speed limit scales all four together (the direction of motion is
kept), and an optional rate limit scales the change of all four together. This saturation is the
only limiter on the way to the motors: the setpoints are wheel speeds, which the bus carries as
they are (``config check`` refuses a limit beyond the DBC's range), and each motor controller
applies its own gear ratio and direction.

Compensation (the improved design; baked, so the step is the same arithmetic): when the tables
carry ``x_delayed_m, y_delayed_m, phi_delayed_rad`` the error is taken against them (the
reference at the time the delayed pose was sampled), and when they carry ``vx_ff_m_s,
vy_ff_m_s, omega_ff_rad_s`` those replace (Vxd, Vyd, Ωd) in the feedforward (ahead by the hold's
lead, plus τ times their rate: what lagging motors must be told). The gains and the row index
stay those of row k. Choosing the columns once, in the constructor, keeps the step free of
branches and allocations.

Why it allocates nothing: table columns are strided memoryviews, so ``col[k]`` makes a Python
float from the float32 (CPython's float free list, no malloc) without integer index arithmetic;
outputs go into a preallocated list; no tuples, no numpy scalars.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np

from omr_fw.angles import wrap_angle_rad
from omr_fw.errors import TablesError
from omr_fw.kinematics import MecanumKinematics, saturate_jointly

#: Table columns the control law reads, in the order it unpacks them.
REQUIRED_COLUMNS = ("x_m", "y_m", "phi_rad", "vx_m_s", "vy_m_s", "omega_rad_s",
                    "k1_1_s", "k2_1_s", "k3_1_s")
#: Optional column groups and the required columns each replaces, all or none of a group
#: (:data:`omr_fw.tables.DELAYED_POSE_COLUMNS`, :data:`omr_fw.tables.FEEDFORWARD_COLUMNS`).
COMPENSATION_COLUMNS: dict[str, tuple[tuple[str, str], ...]] = {
    "pose delay": (("x_m", "x_delayed_m"), ("y_m", "y_delayed_m"),
                   ("phi_rad", "phi_delayed_rad")),
    "feedforward": (("vx_m_s", "vx_ff_m_s"), ("vy_m_s", "vy_ff_m_s"),
                    ("omega_rad_s", "omega_ff_rad_s")),
}


class LtvController:
    """Eq. 9 on baked table rows, with saturation and an optional setpoint rate limit.

    After :meth:`step`, ``e_xr_m``, ``e_yr_m``, ``e_phi_rad`` hold the robot-frame error used,
    ``saturated`` whether the speed limit scaled the set, and ``nonfinite`` whether the input was
    rejected (zero setpoints were returned instead). ``compensation`` names the optional column
    groups in use (see the module docstring).
    """

    __slots__ = ("_cols", "_kin", "_prev", "_rate_limit_per_tick", "_rotated",
                 "_speed_limit", "body", "compensation", "e_phi_rad", "e_xr_m", "e_yr_m",
                 "n_rows", "nonfinite", "out_rad_s", "saturated")

    def __init__(self, data: np.ndarray, columns: tuple[str, ...], kinematics: MecanumKinematics,
                 *, wheel_speed_limit_rad_s: float, setpoint_accel_limit_rad_s2: float,
                 period_s: float, feedforward: str = "rotated") -> None:
        """``data`` is the (n_rows, n_cols) float32 table, ``columns`` its column names."""
        missing = [c for c in REQUIRED_COLUMNS if c not in columns]
        if missing:
            raise TablesError(f"tables lack column(s) {', '.join(missing)}", "tables")
        if data.ndim != 2 or data.shape[0] < 1 or data.shape[1] != len(columns):
            raise TablesError(f"tables have shape {data.shape} for {len(columns)} columns",
                              "tables")
        if not np.all(np.isfinite(data)):
            raise TablesError("tables contain non-finite values", "tables")
        if feedforward not in ("linear", "rotated"):
            raise ValueError(f"unknown feedforward {feedforward!r}")
        source = {c: c for c in REQUIRED_COLUMNS}
        used: list[str] = []
        for group, pairs in COMPENSATION_COLUMNS.items():
            present = [alt for _, alt in pairs if alt in columns]
            if present and len(present) != len(pairs):
                absent = [alt for _, alt in pairs if alt not in columns]
                raise TablesError(f"tables have {', '.join(present)} but lack "
                                  f"{', '.join(absent)} ({group} compensation needs all of "
                                  f"them)", "tables")
            if present:
                source.update(pairs)
                used.append(group)
        self.compensation: tuple[str, ...] = tuple(used)
        self._cols = [memoryview(cast(Any, data[:, columns.index(source[c])]))
                      for c in REQUIRED_COLUMNS]
        self.n_rows = int(data.shape[0])
        self._kin = kinematics
        self._speed_limit = wheel_speed_limit_rad_s
        self._rate_limit_per_tick = setpoint_accel_limit_rad_s2 * period_s
        self._rotated = feedforward == "rotated"
        self.out_rad_s = [0.0, 0.0, 0.0, 0.0]
        self._prev = [0.0, 0.0, 0.0, 0.0]
        self.body = [0.0, 0.0, 0.0]
        self.e_xr_m = 0.0
        self.e_yr_m = 0.0
        self.e_phi_rad = 0.0
        self.saturated = False
        self.nonfinite = False

    def reset(self) -> None:
        """Forget the previous set (the rate limit starts from standstill)."""
        p = self._prev
        p[0] = p[1] = p[2] = p[3] = 0.0
        o = self.out_rad_s
        o[0] = o[1] = o[2] = o[3] = 0.0

    def step(self, k: int, x_m: float, y_m: float, phi_rad: float) -> list[float]:
        """Wheel-speed setpoints [rad/s] for table row ``k`` and the pose estimate; allocation-free.

        Returns ``out_rad_s`` (owned by the controller, overwritten by the next step).
        Non-finite pose input returns zeros and sets ``nonfinite``.
        """
        out = self.out_rad_s
        isfinite = math.isfinite
        if not (isfinite(x_m) and isfinite(y_m) and isfinite(phi_rad)):
            return self._reject()
        cx, cy, cphi, cvx, cvy, com, ck1, ck2, ck3 = self._cols
        ex = cx[k] - x_m
        ey = cy[k] - y_m
        c = math.cos(phi_rad)
        s = math.sin(phi_rad)
        exr = c * ex + s * ey
        eyr = c * ey - s * ex
        eph = wrap_angle_rad(cphi[k] - phi_rad)
        vxd = cvx[k]
        vyd = cvy[k]
        if self._rotated:
            ce = math.cos(eph)
            se = math.sin(eph)
            vx = vxd * ce - vyd * se + ck1[k] * exr
            vy = vxd * se + vyd * ce + ck2[k] * eyr
        else:
            vx = vxd + ck1[k] * exr
            vy = vyd + ck2[k] * eyr
        om = com[k] + ck3[k] * eph
        self.e_xr_m = exr
        self.e_yr_m = eyr
        self.e_phi_rad = eph
        body = self.body
        body[0] = vx
        body[1] = vy
        body[2] = om
        self._kin.inverse_into(vx, vy, om, out)
        self._limit(out)
        if not (isfinite(out[0]) and isfinite(out[1]) and isfinite(out[2])
                and isfinite(out[3])):
            return self._reject()
        self.nonfinite = False
        return out

    def _limit(self, out: list[float]) -> None:
        """Saturate all four together, then rate-limit the change of all four together."""
        self.saturated = saturate_jointly(out, self._speed_limit)
        prev = self._prev
        step_max = self._rate_limit_per_tick
        if step_max > 0.0:
            d0 = out[0] - prev[0]
            d1 = out[1] - prev[1]
            d2 = out[2] - prev[2]
            d3 = out[3] - prev[3]
            dpeak = max(abs(d0), abs(d1), abs(d2), abs(d3))
            if dpeak > step_max:
                scale = step_max / dpeak
                out[0] = prev[0] + d0 * scale
                out[1] = prev[1] + d1 * scale
                out[2] = prev[2] + d2 * scale
                out[3] = prev[3] + d3 * scale
        prev[0] = out[0]
        prev[1] = out[1]
        prev[2] = out[2]
        prev[3] = out[3]

    def _reject(self) -> list[float]:
        self.nonfinite = True
        self.reset()
        return self.out_rad_s
