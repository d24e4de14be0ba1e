"""Plausibility of a tables file's rows: what the CRC and the config hash cannot prove.

The CRC proves the file is the one written, the config hash that it was baked for this
configuration: neither says its rows make sense. A file rewritten with valid CRC and hash but
edited rows (a negative gain, a jump in the reference, the rows of a faster mission, a
feedforward that does not match the reference, an absurd velocity) would be driven as it is.
:func:`check_tables_plausible` refuses such rows when the tables are loaded (``run``, ``sim``,
``doctor``), before anything moves. Every check compares the rows with each other and with the
configuration, with a tolerance derived from float32 storage and the sampling, never from the
rows under test:

* **wheel speeds**: every row's desired body velocity (and the feedforward one, when stored)
  through the kinematics is within ``limits.wheel_speed_limit_rad_s`` at every wheel, and the
  stored ``w*_ff_rad_s`` columns are that kinematics of the row;
* **speed**: the row's speed column is |(Vxd, Vyd)| and within ``trajectory.speed_limit_m_s``;
* **continuity**: consecutive reference poses are no further apart than the speed limit (the
  wheels' yaw-rate limit for the heading) allows in one period;
* **derivative**: the reference moves between two rows as its velocity columns say. Over one
  period the position advances by the integral of the world velocity; the trapezoid of the two
  rows' velocities differs from it by at most ``a · Ts / 4`` where the acceleration ``a`` jumps
  (a speed profile's phase switches; elsewhere by ``Ts² |v''| / 12``, far less), with ``a``
  bounded by what the wheels can do (:func:`_accel_bounds`);
* **gains**: K1, K2, K3 are the design's (eq. 19 with ``controller.zeta``, ``g``, the ωn floor
  and the critical fallback) for the row's own speed and yaw rate, so never negative;
* **compensation**: the delayed reference is the reference ``pose_delay_s`` earlier, and the
  feedforward is q̇_d(t + lead) + τ q̈_d(t + lead) of the row's own velocities: the derivative
  is a central difference of the rows, off by at most half an acceleration jump (<= r α, the
  body acceleration the wheels allow), times τ; the lead, at most half a period, is
  interpolated between rows, off by at most r α Ts. On the shipped designs the feedforward
  differs from this by 0.025 m/s at most (100 Hz; the profile's acceleration switches), the
  tolerance r α (τ + Ts) is 0.108 m/s there.

All arithmetic is float64 on the float32 rows. A row that fails is named with the column,
the value and the bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from omr_fw.config import Config, effective
from omr_fw.errors import TablesError
from omr_fw.gains import ltv_gains
from omr_fw.kinematics import MecanumKinematics
from omr_fw.tables import Tables

Array = npt.NDArray[np.float64]

#: Relative rounding of a float32 value (2^-24), doubled for one operation on it.
F32_REL = 2.0 ** -23
#: Relative slack on a limit a baked row may reach exactly (float32 rounding of the row).
LIMIT_REL = 1e-5
#: Relative and absolute tolerance of a gain against the design's value for its row: the
#: float32 speed and yaw rate move eq. 19's result by a few float32 ulps; 1e-4 is far above
#: that and far below any gain a design would choose differently.
GAIN_REL = 1e-4
GAIN_ABS_1_S = 1e-6


def check_tables_plausible(tables: Tables, cfg: Config, where: str) -> None:
    """Refuse tables whose rows are not plausible for ``cfg`` (module docstring); TablesError.

    Call after :func:`omr_fw.tables.check_tables_match` (the design parameters in ``cfg`` are
    then the ones the tables were baked with).
    """
    for problem in _problems(tables, cfg):
        raise TablesError(f"implausible rows: {problem}", where)


def _col(t: Tables, name: str) -> Array:
    return np.asarray(t.column(name), dtype=np.float64)


def _ulp(values: Array) -> float:
    """An upper bound on the float32 rounding of any of ``values``."""
    return float(np.max(np.abs(values), initial=1.0)) * F32_REL


def _first(bad: npt.NDArray[np.bool_]) -> int:
    return int(np.argmax(bad))


def _accel_bounds(cfg: Config, kin: MecanumKinematics) -> tuple[float, float, float]:
    """Largest accelerations of a reference the robot can follow.

    World-frame translational [m/s²], body-frame translational [m/s²] and yaw [rad/s²].
    Each wheel's acceleration is at most ``limits.wheel_accel_limit_rad_s2`` = α, and eq. 1
    gives |ax| + |ay| + k|Ω̇| <= r α for the derivative of the body velocity, so |a_body| <= r α
    and |Ω̇| <= r α / k. The world frame adds the rotation of the body velocity, at most |Ω| V
    (the wheels' yaw-rate limit times the speed limit).
    """
    r = cfg.robot.wheel_radius_m
    k = kin.half_span_m
    alpha = cfg.limits.wheel_accel_limit_rad_s2
    yaw_max = r * cfg.limits.wheel_speed_limit_rad_s / k
    a_body = r * alpha
    return a_body + yaw_max * cfg.trajectory.speed_limit_m_s, a_body, a_body / k


@dataclass(frozen=True)
class _Rows:
    """What every check reads: the tables, the kinematics, the period, the desired velocity."""

    t: Tables
    kin: MecanumKinematics
    ts: float
    vx: Array
    vy: Array
    om: Array


def _problems(t: Tables, cfg: Config) -> list[str]:
    """Every failed check, in the order of the module docstring (the first one is raised)."""
    r = _Rows(t, MecanumKinematics.from_config(cfg), 1.0 / t.rate_hz, _col(t, "vx_m_s"),
              _col(t, "vy_m_s"), _col(t, "omega_rad_s"))
    bodies = [("desired", r.vx, r.vy, r.om)]
    if "vx_ff_m_s" in t.columns:
        bodies.append(("feedforward", _col(t, "vx_ff_m_s"), _col(t, "vy_ff_m_s"),
                       _col(t, "omega_ff_rad_s")))
    out = _wheel_problems(t, cfg, r.kin, bodies)
    out += _speed_problems(t, cfg, r.vx, r.vy)
    out += _motion_problems(r, cfg)
    out += _gain_problems(t, cfg)
    out += _compensation_problems(r, cfg)
    return out


def _wheel_problems(t: Tables, cfg: Config, kin: MecanumKinematics,
                    bodies: list[tuple[str, Array, Array, Array]]) -> list[str]:
    out: list[str] = []
    jac = kin.inverse_matrix()
    limit = cfg.limits.wheel_speed_limit_rad_s
    for what, vx, vy, om in bodies:
        wheel_rad_s = np.stack((vx, vy, om), axis=1) @ jac.T
        wheel = np.abs(wheel_rad_s)
        bad = wheel > limit * (1.0 + LIMIT_REL)
        if np.any(bad):
            k, i = (int(v) for v in np.argwhere(bad)[0])
            out.append(f"row {k}: the {what} velocity needs {wheel[k, i]:.6g} rad/s at wheel "
                       f"{i + 1}, above limits.wheel_speed_limit_rad_s = {limit:g}")
        if what == "desired":
            stored = np.stack([_col(t, f"w{i}_ff_rad_s") for i in range(1, 5)], axis=1)
            tol = _ulp(stored) * 4 + wheel * LIMIT_REL
            bad = np.abs(stored - wheel_rad_s) > tol
            if np.any(bad):
                k, i = (int(v) for v in np.argwhere(bad)[0])
                out.append(f"row {k}: w{i + 1}_ff_rad_s = {stored[k, i]:.6g}, the kinematics "
                           f"of the row's velocity give {wheel_rad_s[k, i]:.6g}")
    return out


def _speed_problems(t: Tables, cfg: Config, vx: Array, vy: Array) -> list[str]:
    out: list[str] = []
    speed = _col(t, "speed_m_s")
    norm = np.hypot(vx, vy)
    bad = np.abs(speed - norm) > _ulp(speed) * 4 + norm * LIMIT_REL
    if np.any(bad):
        k = _first(bad)
        out.append(f"row {k}: speed_m_s = {speed[k]:.6g}, |(vx, vy)| = {norm[k]:.6g}")
    v_lim = cfg.trajectory.speed_limit_m_s
    bad = norm > v_lim * (1.0 + LIMIT_REL)
    if np.any(bad):
        k = _first(bad)
        out.append(f"row {k}: speed {norm[k]:.6g} m/s above trajectory.speed_limit_m_s = "
                   f"{v_lim:g}")
    return out


def _motion_problems(r: _Rows, cfg: Config) -> list[str]:
    """Continuity and the derivative of the reference (module docstring)."""
    t, kin, ts, vx, vy, om = r.t, r.kin, r.ts, r.vx, r.vy, r.om
    out: list[str] = []
    if t.n_rows < 2:
        return out
    x, y, phi = _col(t, "x_m"), _col(t, "y_m"), _col(t, "phi_rad")
    pos_ulp = 2.0 * max(_ulp(x), _ulp(y))
    phi_ulp = 2.0 * _ulp(phi)
    v_lim = cfg.trajectory.speed_limit_m_s
    yaw_lim = cfg.robot.wheel_radius_m * cfg.limits.wheel_speed_limit_rad_s / kin.half_span_m
    step = np.hypot(np.diff(x), np.diff(y))
    bad = step > v_lim * ts * (1.0 + LIMIT_REL) + 2.0 * pos_ulp
    if np.any(bad):
        k = _first(bad)
        out.append(f"rows {k}-{k + 1}: the reference moves {step[k]:.6g} m in one period, "
                   f"the speed limit allows {v_lim * ts:.6g} m")
    dphi = np.abs(np.diff(phi))
    bad = dphi > yaw_lim * ts * (1.0 + LIMIT_REL) + 2.0 * phi_ulp
    if np.any(bad):
        k = _first(bad)
        out.append(f"rows {k}-{k + 1}: the heading turns {math.degrees(dphi[k]):.6g}° in one "
                   f"period, the wheels allow {math.degrees(yaw_lim * ts):.6g}°")
    a_lin, _, a_yaw = _accel_bounds(cfg, kin)
    c, s = np.cos(phi), np.sin(phi)
    vwx, vwy = c * vx - s * vy, s * vx + c * vy
    mean_x = 0.5 * (vwx[1:] + vwx[:-1])
    mean_y = 0.5 * (vwy[1:] + vwy[:-1])
    # The velocity columns' own float32 rounding and the heading's, through the rotation.
    v_round = _ulp(np.concatenate((vx, vy))) * 4 + float(np.max(np.hypot(vx, vy),
                                                               initial=0.0)) * phi_ulp
    tol_v = a_lin * ts / 4.0 + 2.0 * pos_ulp / ts + v_round
    err = np.hypot(np.diff(x) / ts - mean_x, np.diff(y) / ts - mean_y)
    bad = err > tol_v
    if np.any(bad):
        k = _first(bad)
        out.append(f"rows {k}-{k + 1}: the reference moves at {math.hypot(*_dxy(x, y, k, ts)):.6g}"
                   f" m/s, its velocity columns say {math.hypot(mean_x[k], mean_y[k]):.6g} m/s "
                   f"(tolerance {tol_v:.3g} m/s)")
    tol_w = a_yaw * ts / 4.0 + 2.0 * phi_ulp / ts + _ulp(om) * 4
    err_w = np.abs(np.diff(phi) / ts - 0.5 * (om[1:] + om[:-1]))
    bad = err_w > tol_w
    if np.any(bad):
        k = _first(bad)
        out.append(f"rows {k}-{k + 1}: the heading turns at {(phi[k + 1] - phi[k]) / ts:.6g} "
                   f"rad/s, omega_rad_s says {0.5 * (om[k] + om[k + 1]):.6g} rad/s (tolerance "
                   f"{tol_w:.3g} rad/s)")
    return out


def _dxy(x: Array, y: Array, k: int, ts: float) -> tuple[float, float]:
    return float(x[k + 1] - x[k]) / ts, float(y[k + 1] - y[k]) / ts


def _gain_problems(t: Tables, cfg: Config) -> list[str]:
    out: list[str] = []
    names = ("k1_1_s", "k2_1_s", "k3_1_s")
    stored = [_col(t, n) for n in names]
    for name, col in zip(names, stored, strict=True):
        bad = col < 0.0
        if np.any(bad):
            k = _first(bad)
            out.append(f"row {k}: {name} = {col[k]:.6g}, a gain is never negative")
    ctl = cfg.controller
    design = ltv_gains(_col(t, "speed_m_s"), _col(t, "omega_rad_s"), zeta=ctl.zeta, g=ctl.g,
                       fallback="critical",
                       omega_n_floor_1_s=effective(cfg).omega_n_floor_1_s)
    for name, col, want in zip(names, stored, (design.k1_1_s, design.k2_1_s, design.k3_1_s),
                               strict=True):
        bad = np.abs(col - want) > GAIN_REL * np.abs(want) + GAIN_ABS_1_S
        if np.any(bad):
            k = _first(bad)
            out.append(f"row {k}: {name} = {col[k]:.6g}, the design (ζ = {ctl.zeta:g}, g = "
                       f"{ctl.g:g}) gives {want[k]:.6g} for the row's speed and yaw rate")
    return out


def _compensation_problems(r: _Rows, cfg: Config) -> list[str]:
    t, kin, ts, vx, vy, om = r.t, r.kin, r.ts, r.vx, r.vy, r.om
    out: list[str] = []
    eff = effective(cfg)
    a_lin, a_body, a_yaw = _accel_bounds(cfg, kin)
    rows = np.arange(t.n_rows, dtype=np.float64)
    if "x_delayed_m" in t.columns:
        back = rows - eff.pose_delay_s / ts
        # Linear interpolation between rows: off by at most a Ts² / 8.
        tol = a_lin * ts * ts / 8.0
        for name, col in (("x_delayed_m", "x_m"), ("y_delayed_m", "y_m")):
            ref = _col(t, col)
            want = np.interp(back, rows, ref)
            got = _col(t, name)
            bad = np.abs(got - want) > tol + 4.0 * _ulp(ref)
            if np.any(bad):
                k = _first(bad)
                out.append(f"row {k}: {name} = {got[k]:.6g}, the reference "
                           f"{eff.pose_delay_s:g} s earlier is {want[k]:.6g}")
        phi = _col(t, "phi_rad")
        want = np.interp(back, rows, phi)
        got = _col(t, "phi_delayed_rad")
        bad = np.abs(got - want) > a_yaw * ts * ts / 8.0 + 4.0 * _ulp(phi)
        if np.any(bad):
            k = _first(bad)
            out.append(f"row {k}: phi_delayed_rad = {got[k]:.6g}, the reference "
                       f"{eff.pose_delay_s:g} s earlier is {want[k]:.6g}")
    if "vx_ff_m_s" in t.columns:
        lead = 0.5 * ts if eff.hold_compensation else 0.0
        tau = eff.lag_compensation_s
        ahead = rows + lead / ts
        for name, vel, a_max in (("vx_ff_m_s", vx, a_body), ("vy_ff_m_s", vy, a_body),
                                 ("omega_ff_rad_s", om, a_yaw)):
            rate = np.gradient(vel, ts)
            want = np.interp(ahead, rows, vel) + tau * np.interp(ahead, rows, rate)
            got = _col(t, name)
            # Interpolation within a period (a lead of at most half of one), the central
            # difference across an acceleration jump (at most half the jump), rounding.
            tol = a_max * (tau + ts) + 4.0 * (_ulp(vel) * (1.0 + tau / ts) + _ulp(got))
            bad = np.abs(got - want) > tol
            if np.any(bad):
                k = _first(bad)
                out.append(f"row {k}: {name} = {got[k]:.6g}, the row's velocity with the "
                           f"lag (τ = {tau:g} s) and hold compensation gives {want[k]:.6g} "
                           f"(tolerance {tol:.3g})")
    return out
