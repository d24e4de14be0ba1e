"""Reference + gains -> tables: everything computed before the robot moves, in one pass.

Steps (all vectorised over the rows, float64 until the final cast to float32):

1. the Bézier curve of ``trajectory.control_points_m`` (eq. 10);
2. the time scaling ``trajectory.time_scaling`` (``uniform``: the smallest T keeping the speed
   at or below ``trajectory.speed_limit_m_s``), rounded up to a whole number of loop periods so
   the last row is the end of the path;
3. the reference on the rows t_k = k / rate (eqs. 11-15, ``trajectory.heading_mode``);
4. the curvature extremes and zero crossings, the eq. 20 check, the gains (eq. 19);
5. the feed-forward motor speeds of the desired body velocity (eq. 1), and the wheel speeds
   (motor speed / gear ratio) against ``limits.wheel_speed_limit_rad_s``.

Every refusal is a :class:`~omr_fw.errors.DesignError` naming the configuration key (through
``key_where``, so the CLI can name the flag that set it).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np

from omr_fw import __version__
from omr_fw.config import Config
from omr_fw.errors import DesignError
from omr_fw.gains import check_design, ltv_gains
from omr_fw.kinematics import MecanumKinematics
from omr_fw.tables import COLUMNS, Tables, bake_hash, bake_params, describe, summarize
from omr_fw.trajectory.bezier import BezierCurve, FloatArray
from omr_fw.trajectory.reference import Reference, curvature_summary, reference
from omr_fw.trajectory.timing import DENSE_SAMPLES, UniformTiming, speed_extremes, uniform_timing

#: Refuse bakes larger than this many rows (15 float32 columns: 1.2 GB at 20 million).
MAX_ROWS = 20_000_000

KeyWhere = Callable[[str], str]


def _default_where(key: str) -> str:
    return key


def curve_of(cfg: Config) -> BezierCurve:
    """The configured Bézier curve (eq. 10)."""
    return BezierCurve(cfg.trajectory.control_points_m)


def time_scaling(cfg: Config, curve: BezierCurve,
                 key_where: KeyWhere = _default_where) -> UniformTiming:
    """The configured time scaling at its speed limit (continuous: not rounded to periods)."""
    mode = cfg.trajectory.time_scaling
    if mode != "uniform":
        raise DesignError(f"time scaling {mode!r} is not implemented",
                          key_where("trajectory.time_scaling"))
    return uniform_timing(curve, cfg.trajectory.speed_limit_m_s,
                          key_where("trajectory.control_points_m"))


def wheel_speeds_rad_s(cfg: Config, ref: Reference) -> FloatArray:
    """Motor shaft speeds (n, 4) [rad/s] of the desired body velocity, wheels 1..4 (eq. 1)."""
    jac = MecanumKinematics.from_config(cfg).inverse_matrix()
    body = np.stack((ref.vx_m_s, ref.vy_m_s, ref.omega_rad_s), axis=1)
    return np.asarray(body @ jac.T, dtype=np.float64)


def max_wheel_speed_rad_s(cfg: Config, motor_rad_s: FloatArray) -> float:
    """Largest |wheel speed| [rad/s] of motor shaft speeds (n, 4): motor / gear ratio.

    ``limits.wheel_speed_limit_rad_s`` is a limit on the wheel, so a geared motor's shaft
    speed is divided by its gear ratio before the comparison.
    """
    gear = np.array([w.gear_ratio for w in cfg.wheels.as_tuple()])
    return float(np.max(np.abs(motor_rad_s) / gear))


def wheel_speed_demand_rad_s(cfg: Config) -> float:
    """Largest feed-forward wheel speed [rad/s] the path needs at its speed limit.

    Evaluated on a dense parameter grid at the continuous T (the tables' T is at most one
    period longer, so their demand is at most this). Used by ``config check``.
    """
    curve = curve_of(cfg)
    timing = time_scaling(cfg, curve)
    t = np.linspace(0.0, timing.duration_s, DENSE_SAMPLES)
    ref = reference(curve, timing, t, cfg.trajectory.heading_mode)
    return max_wheel_speed_rad_s(cfg, wheel_speeds_rad_s(cfg, ref))


def _zero_curvature_text(curve: BezierCurve, ref: Reference, u0: float) -> str:
    if not np.any(ref.curvature_1_m[ref.speed_m_s > 0.0]):
        return "the whole path is a straight line"
    t0 = float(np.interp(u0, ref.u, ref.t_s))
    x0, y0 = (float(v) for v in curve.evaluate(np.array([u0]))[0])
    return (f"the signed curvature is zero or changes sign near t = {t0:.2f} s, at x = "
            f"{x0:.3f} m, y = {y0:.3f} m")


def bake(cfg: Config, key_where: KeyWhere = _default_where) -> Tables:
    """The tables for ``cfg``, in memory (``omr-fw bake-tables`` writes them, ``sim`` uses them).

    ``key_where`` maps a dotted config key to the place to name in an error (a file and key,
    or the flag that set it).
    """
    rate = cfg.controller.rate_hz
    ctl = cfg.controller
    curve = curve_of(cfg)
    t_min = time_scaling(cfg, curve, key_where)
    timing = t_min.on_grid(rate)
    n_rows = round(timing.duration_s * rate) + 1
    if n_rows > MAX_ROWS:
        raise DesignError(f"{n_rows} rows ({timing.duration_s:.6g} s at {rate:g} Hz) exceed "
                          f"the {MAX_ROWS} a bake allows; lower the rate or raise the speed "
                          f"limit", key_where("controller.rate_hz"))
    ref = reference(curve, timing, np.arange(n_rows) / rate, cfg.trajectory.heading_mode,
                    key_where("trajectory.control_points_m"))
    curv = curvature_summary(curve, ref)
    where_text = (None if curv.zero_u is None
                  else _zero_curvature_text(curve, ref, curv.zero_u))
    bound = check_design(zeta=ctl.zeta, g=ctl.g, rho_max_m=curv.rho_max_m,
                         fallback=ctl.gain_fallback, inflection=where_text,
                         where_g=key_where("controller.g"),
                         where_zeta=key_where("controller.zeta"))
    gains = ltv_gains(ref.speed_m_s, ref.omega_rad_s, zeta=ctl.zeta, g=ctl.g,
                      fallback=ctl.gain_fallback, where=key_where("controller.g"))
    wheels = wheel_speeds_rad_s(cfg, ref)
    w_max = max_wheel_speed_rad_s(cfg, wheels)
    limit = cfg.limits.wheel_speed_limit_rad_s
    if w_max > limit:
        fits = cfg.trajectory.speed_limit_m_s * limit / w_max
        raise DesignError(
            f"the path needs {w_max:.4g} rad/s at a wheel, above the {limit:g} rad/s limit; "
            f"raise limits.wheel_speed_limit_rad_s or lower trajectory.speed_limit_m_s to "
            f"{math.floor(fits * 1e4) / 1e4:g} m/s or less",
            key_where("limits.wheel_speed_limit_rad_s"))
    data = np.column_stack((ref.x_m, ref.y_m, ref.phi_rad, ref.vx_m_s, ref.vy_m_s,
                            ref.omega_rad_s, gains.k1_1_s, gains.k2_1_s, gains.k3_1_s,
                            ref.speed_m_s, ref.curvature_1_m, wheels))
    if not np.all(np.isfinite(data)):  # a bug here, never the user's input
        raise DesignError("the bake produced non-finite values", "omr_fw.bake")
    ext = speed_extremes(curve)
    corners = [w.corner for w in cfg.wheels.as_tuple()]
    header: dict[str, Any] = {
        "format": "omr-fw tables",
        "rate_hz": rate,
        "columns": [{"name": n, "unit": u,
                     "doc": d + (f" ({corners[int(n[1]) - 1]})" if n.endswith("_ff_rad_s")
                                 else "")} for n, u, d in COLUMNS],
        "duration_s": timing.duration_s,
        "min_duration_s": t_min.duration_s,
        "path_length_m": curve.length_m(),
        "heading_mode": cfg.trajectory.heading_mode,
        "time_scaling": cfg.trajectory.time_scaling,
        "v_max_m_s": cfg.trajectory.speed_limit_m_s,
        "speed_min_m_s": ext.min_m / timing.duration_s,
        "speed_max_m_s": ext.max_m / timing.duration_s,
        "zeta": ctl.zeta,
        "g": ctl.g,
        "gain_fallback": ctl.gain_fallback,
        "g_bound": None if math.isinf(bound) else bound,
        "fallback_rows": gains.fallback_rows,
        "rho_min_m": _finite_or_none(curv.rho_min_m),
        "rho_max_m": _finite_or_none(curv.rho_max_m),
        "zero_curvature": where_text,
        "max_wheel_speed_rad_s": w_max,
        "max_motor_speed_rad_s": float(np.max(np.abs(wheels))),
        "wheel_speed_limit_rad_s": limit,
        "design": bake_params(cfg),
        "config_hash": bake_hash(cfg),
        "tool_version": __version__,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    return Tables(header, data)


def _finite_or_none(v: float) -> float | None:
    return v if math.isfinite(v) else None


@dataclass(frozen=True)
class BakeReport:
    """A bake and what to say about it: the tables, their summary and the time it took [s]."""

    tables: Tables
    elapsed_s: float

    @property
    def summary(self) -> dict[str, Any]:
        """:func:`omr_fw.tables.summarize` of the tables."""
        return summarize(self.tables)

    def text(self) -> str:
        """One paragraph for the terminal."""
        return f"{describe(self.summary)} Baked in {self.elapsed_s:.3f} s."


def bake_report(cfg: Config, key_where: KeyWhere = _default_where) -> BakeReport:
    """:func:`bake`, timed."""
    start = time.perf_counter()
    tables = bake(cfg, key_where)
    return BakeReport(tables, time.perf_counter() - start)
