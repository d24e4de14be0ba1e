"""Reference + gains -> tables: everything computed before the robot moves, in one pass.

Steps (all vectorised over the rows, float64 until the final cast to float32):

1. the path (eq. 10): the Bézier curve of ``trajectory.control_points_m``, the segments of
   ``trajectory.segments_m`` or the spline through ``trajectory.waypoints``
   (:mod:`omr_fw.trajectory.path`), its joins checked for continuity;
2. the time scaling (``uniform``: the smallest T keeping the speed at or below
   ``trajectory.speed_limit_m_s``; ``profile``: from rest to rest within the speed,
   acceleration and wheel limits, :mod:`omr_fw.trajectory.profile`), rounded up to a whole
   number of loop periods so the last row is the end of the path;
3. the reference on the rows t_k = k / rate (eqs. 11-15, ``trajectory.heading_mode``);
4. the curvature extremes and zero crossings, the eq. 20 check, the gains (eq. 19, with the
   design's floor on ωn);
5. the feed-forward wheel speeds of the desired body velocity (eq. 1), against
   ``limits.wheel_speed_limit_rad_s``;
6. the compensation columns the design asks for (:data:`omr_fw.tables.DELAYED_POSE_COLUMNS`:
   the reference ``controller.pose_delay_s`` earlier, what a delayed pose is compared with;
   :data:`omr_fw.tables.FEEDFORWARD_COLUMNS`: the body velocity the lagging motors must be
   told, q̇_d(t + lead) + τ q̈_d(t + lead), with τ = ``controller.lag_compensation_s`` and the
   lead half a period when ``controller.hold_compensation`` is on). Why the look-ahead works:
   a first-order speed loop ω' = (w − ω)/τ fed w = w_ref + τ w_ref' follows w_ref exactly, and
   J is constant, so the same holds for the body velocity; the zero-order hold delays a
   setpoint by half a period on average.

The design in force is :func:`omr_fw.config.effective` of the configuration.

Every refusal is a :class:`~omr_fw.errors.DesignError` naming the configuration key (through
``key_where``, so the CLI can name the flag that set it).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np

from omr_fw import __version__
from omr_fw.config import HOST_WAIT, HOST_WAIT_WORD, Config, Effective, effective
from omr_fw.errors import DesignError
from omr_fw.gains import check_design, ltv_gains
from omr_fw.kinematics import MecanumKinematics
from omr_fw.tables import (
    COLUMNS,
    DELAYED_POSE_COLUMNS,
    FEEDFORWARD_COLUMNS,
    Tables,
    bake_hash,
    bake_params,
    describe,
    summarize,
)
from omr_fw.trajectory.arclength import ArcLength
from omr_fw.trajectory.bezier import Curve, FloatArray
from omr_fw.trajectory.continuity import check_joins
from omr_fw.trajectory.heading import Heading
from omr_fw.trajectory.path import Path, path_of
from omr_fw.trajectory.profile import ProfileLimits, ProfileTiming, speed_profile
from omr_fw.trajectory.reference import Reference, curvature_summary, reference
from omr_fw.trajectory.timing import DENSE_SAMPLES, UniformTiming, speed_extremes, uniform_timing

#: Refuse bakes larger than this many rows (15 to 21 float32 columns: 1.2 to 1.7 GB at 20
#: million).
MAX_ROWS = 20_000_000

KeyWhere = Callable[[str], str]


def _default_where(key: str) -> str:
    return key


def configured_path(cfg: Config) -> Path:
    """The configured path with its joins and stops."""
    tr = cfg.trajectory
    path = path_of(tr.control_points_m, tr.segments_m, tr.waypoints)
    if tr.waypoints_file:
        return dataclasses.replace(path, key="trajectory.waypoints_file")
    return path


def curve_of(cfg: Config) -> Curve:
    """The configured path's curve (eq. 10; several Bézier segments or a spline if so given)."""
    return configured_path(cfg).curve


def check_path(cfg: Config, path: Path, key_where: KeyWhere = _default_where) -> None:
    """Refuse what the design cannot drive: broken joins, and stops or curvature jumps at speed.

    The uniform time scaling never slows down, so it can neither stop at a waypoint nor slow
    through a curvature jump (a step in the wheel speeds with the tangent heading only); the
    speed profile does both.
    """
    uniform = effective(cfg).time_scaling == "uniform"
    check_joins(list(path.joins), key_where(path.key),
                refuse_curvature_jumps=refuses_curvature_jumps(cfg))
    if uniform and path.stops:
        raise DesignError(f"{len(path.stops)} waypoint(s) are stops, which the paper design's "
                          f"uniform time scaling cannot come to rest at; use controller.design "
                          f"= \"improved\" (or trajectory.time_scaling = \"profile\")",
                          key_where(path.key))


def refuses_curvature_jumps(cfg: Config) -> bool:
    """Whether ``cfg``'s design refuses a curvature jump at a join (see :func:`check_path`).

    Only the uniform time scaling with the tangent heading does: it cannot slow through the
    step in Ωd = Vκ, and the other headings' Ωd does not depend on κ.
    """
    return effective(cfg).time_scaling == "uniform" and cfg.trajectory.heading_mode == "tangent"


#: Half-width of the central difference that gives q̈_d for the lag compensation [s]: far
#: below the motors' lag, far above float64 rounding of the reference.
DERIVATIVE_STEP_S = 1e-3


def heading_of(cfg: Config) -> Heading:
    """The configured heading mode with its parameters in radians.

    Waypoints' headings become the schedule's knots at the waypoints' fractions of the path.
    """
    tr = cfg.trajectory
    knots = tuple((f, math.radians(d)) for f, d in tr.heading_schedule)
    if tr.waypoint_headings_deg:
        curve = configured_path(cfg).curve
        arc = ArcLength(curve)
        fractions = arc.s_of_u(curve.breaks) / arc.length_m
        knots = tuple((float(fractions[int(n) - 1]), math.radians(d))
                      for n, d in tr.waypoint_headings_deg)
    return Heading(mode=tr.heading_mode,
                   constant_rad=None if tr.heading_deg is None else math.radians(tr.heading_deg),
                   schedule=knots)


def wheel_rows(cfg: Config) -> FloatArray:
    """(4, 3): body velocity -> wheel speeds [rad/s at the wheel] (eq. 1)."""
    return np.asarray(MecanumKinematics.from_config(cfg).inverse_matrix(), dtype=np.float64)


Timing = UniformTiming | ProfileTiming


def time_scaling(cfg: Config, curve: Curve, key_where: KeyWhere = _default_where,
                 arc: ArcLength | None = None, path: Path | None = None) -> Timing:
    """The design's time scaling at its limits (continuous: not rounded to periods).

    ``path`` (default: the configured one) gives the profile its curvature jumps and stops.
    """
    mode = effective(cfg).time_scaling
    where_path = configured_path(cfg) if path is None else path
    if mode == "uniform":
        return uniform_timing(curve, cfg.trajectory.speed_limit_m_s,
                              key_where(where_path.key))
    if mode != "profile":
        raise DesignError(f"time scaling {mode!r} is not implemented",
                          key_where("trajectory.time_scaling"))
    tr = cfg.trajectory
    limits = ProfileLimits(
        speed_m_s=tr.speed_limit_m_s, accel_m_s2=tr.accel_limit_m_s2,
        decel_m_s2=tr.decel_limit_m_s2, lateral_accel_m_s2=tr.lateral_accel_limit_m_s2,
        wheel_speed_rad_s=cfg.limits.wheel_speed_limit_rad_s,
        wheel_accel_rad_s2=cfg.limits.wheel_accel_limit_rad_s2,
        lag_s=effective(cfg).lag_compensation_s, period_s=1.0 / cfg.controller.rate_hz)
    return speed_profile(curve, arc if arc is not None else ArcLength(curve), heading_of(cfg),
                         wheel_rows=wheel_rows(cfg), limits=limits,
                         where=key_where("trajectory.time_scaling"),
                         curvature_steps=where_path.curvature_steps, stops=where_path.stops)


def wheel_speeds_rad_s(cfg: Config, ref: Reference) -> FloatArray:
    """Wheel speeds (n, 4) [rad/s] of the desired body velocity, wheels 1..4 (eq. 1)."""
    jac = MecanumKinematics.from_config(cfg).inverse_matrix()
    body = np.stack((ref.vx_m_s, ref.vy_m_s, ref.omega_rad_s), axis=1)
    return np.asarray(body @ jac.T, dtype=np.float64)


def max_wheel_speed_rad_s(wheel_rad_s: FloatArray) -> float:
    """Largest |wheel speed| [rad/s] of wheel speeds (n, 4), what the wheel limit applies to."""
    return float(np.max(np.abs(wheel_rad_s)))


def max_motor_speed_rad_s(cfg: Config, wheel_rad_s: FloatArray) -> float:
    """Largest |motor shaft speed| [rad/s] of wheel speeds (n, 4): wheel × gear ratio.

    Informative (what the motors must turn at); the bus and the limits are at the wheel.
    """
    gear = np.array([w.gear_ratio for w in cfg.wheels.as_tuple()])
    return float(np.max(np.abs(wheel_rad_s) * gear))


def wheel_speed_demand_rad_s(cfg: Config) -> float:
    """Largest feed-forward wheel speed [rad/s] the path needs at its speed limit.

    Evaluated on a dense parameter grid at the continuous T (the tables' T is at most one
    period longer, so their demand is at most this). Used by ``config check``.
    """
    path = configured_path(cfg)
    curve = path.curve
    heading = heading_of(cfg)
    arc = ArcLength(curve) if effective(cfg).time_scaling == "profile" or \
        heading.needs_arc_length else None
    check_path(cfg, path)
    timing = time_scaling(cfg, curve, arc=arc, path=path)
    t = np.linspace(0.0, timing.duration_s, DENSE_SAMPLES)
    ref = reference(curve, timing, t, heading=heading, arc=arc)
    return max_wheel_speed_rad_s(wheel_speeds_rad_s(cfg, ref))


def _zero_curvature_text(curve: Curve, ref: Reference, u0: float) -> str:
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
    from omr_fw.protocol.dbc import dbc_identity  # noqa: PLC0415 (cantools is slow to import)

    rate = cfg.controller.rate_hz
    ctl = cfg.controller
    eff = effective(cfg)
    path = configured_path(cfg)
    curve = path.curve
    check_path(cfg, path, key_where)
    heading = heading_of(cfg)
    arc = ArcLength(curve) if eff.time_scaling == "profile" or heading.needs_arc_length \
        else None
    t_min = time_scaling(cfg, curve, key_where, arc, path)
    timing = t_min.on_grid(rate)
    n_rows = round(timing.duration_s * rate) + 1
    if n_rows > MAX_ROWS:
        raise DesignError(f"{n_rows} rows ({timing.duration_s:.6g} s at {rate:g} Hz) exceed "
                          f"the {MAX_ROWS} a bake allows; lower the rate or raise the speed "
                          f"limit", key_where("controller.rate_hz"))
    t = np.arange(n_rows) / rate
    where_path = key_where(path.key)

    def ref_at(times: FloatArray) -> Reference:
        return reference(curve, timing, times, where=where_path, heading=heading, arc=arc)

    ref = ref_at(t)
    curv = curvature_summary(curve, ref)
    where_text = (None if curv.zero_u is None
                  else _zero_curvature_text(curve, ref, curv.zero_u))
    bound = check_design(zeta=ctl.zeta, g=ctl.g, rho_max_m=curv.rho_max_m,
                         fallback=ctl.gain_fallback, inflection=where_text,
                         where_g=key_where("controller.g"),
                         where_zeta=key_where("controller.zeta"),
                         omega_n_floor_1_s=eff.omega_n_floor_1_s,
                         still_heading=_still_heading_text(cfg, ref))
    gains = ltv_gains(ref.speed_m_s, ref.omega_rad_s, zeta=ctl.zeta, g=ctl.g,
                      fallback=ctl.gain_fallback, where=key_where("controller.g"),
                      omega_n_floor_1_s=eff.omega_n_floor_1_s)
    wheels = wheel_speeds_rad_s(cfg, ref)
    columns = [ref.x_m, ref.y_m, ref.phi_rad, ref.vx_m_s, ref.vy_m_s, ref.omega_rad_s,
               gains.k1_1_s, gains.k2_1_s, gains.k3_1_s, ref.speed_m_s, ref.curvature_1_m,
               *wheels.T]
    names = list(COLUMNS)
    if eff.pose_delay_s > 0.0:
        late = ref_at(t - eff.pose_delay_s)
        columns += [late.x_m, late.y_m, late.phi_rad]
        names += DELAYED_POSE_COLUMNS
    ff_wheels = wheels
    if eff.lag_compensation_s > 0.0 or eff.hold_compensation:
        ff = _feedforward(ref_at, t, eff, rate)
        columns += [ff[:, 0], ff[:, 1], ff[:, 2]]
        names += FEEDFORWARD_COLUMNS
        ff_wheels = np.concatenate((wheels, ff @ MecanumKinematics.from_config(cfg)
                                    .inverse_matrix().T))
    w_max = max_wheel_speed_rad_s(ff_wheels)
    limit = cfg.limits.wheel_speed_limit_rad_s
    if w_max > limit:
        fits = cfg.trajectory.speed_limit_m_s * limit / w_max
        raise DesignError(
            f"the path needs {w_max:.4g} rad/s at a wheel, above the {limit:g} rad/s limit; "
            f"raise limits.wheel_speed_limit_rad_s or lower trajectory.speed_limit_m_s to "
            f"{math.floor(fits * 1e4) / 1e4:g} m/s or less",
            key_where("limits.wheel_speed_limit_rad_s"))
    data = np.column_stack(columns)
    if not np.all(np.isfinite(data)):  # a bug here, never the user's input
        raise DesignError("the bake produced non-finite values", "omr_fw.bake")
    corners = [w.corner for w in cfg.wheels.as_tuple()]
    header: dict[str, Any] = {
        "format": "omr-fw tables",
        "rate_hz": rate,
        "columns": [{"name": n, "unit": u,
                     "doc": d + (f" ({corners[int(n[1]) - 1]})" if _is_wheel_column(n)
                                 else "")} for n, u, d in names],
        "duration_s": timing.duration_s,
        "min_duration_s": t_min.duration_s,
        "path_length_m": arc.length_m if arc is not None else curve.length_m(),
        "heading_mode": cfg.trajectory.heading_mode,
        "time_scaling": eff.time_scaling,
        "v_max_m_s": cfg.trajectory.speed_limit_m_s,
        **_speed_range(curve, t_min, timing, ref),
        "controller_design": eff.design,
        "zeta": ctl.zeta,
        "g": ctl.g,
        "gain_fallback": ctl.gain_fallback,
        "g_bound": None if math.isinf(bound) else bound,
        "fallback_rows": gains.fallback_rows,
        "omega_n_floor_1_s": eff.omega_n_floor_1_s,
        "lag_compensation_s": eff.lag_compensation_s,
        "pose_delay_s": eff.pose_delay_s,
        "hold_compensation": eff.hold_compensation,
        "rho_min_m": _finite_or_none(curv.rho_min_m),
        "rho_max_m": _finite_or_none(curv.rho_max_m),
        "zero_curvature": where_text,
        "max_wheel_speed_rad_s": w_max,
        "max_motor_speed_rad_s": max_motor_speed_rad_s(cfg, ff_wheels),
        "wheel_speed_limit_rad_s": limit,
        **({"joins": [j.as_json() for j in path.joins]} if path.joins else {}),
        **({"stops": [{"u": u, "wait_s": HOST_WAIT_WORD if w == HOST_WAIT else w}
                      for u, w in path.stops]} if path.stops else {}),
        # The rows where the loop holds until the host sends Resume (the profile is at rest
        # there): the firmware reads them from here.
        **({"host_stop_rows": host_rows} if (host_rows := [
            min(n_rows - 1, round(t_s * rate))
            for t_s in getattr(timing, "host_stops_t_s", ())]) else {}),
        "design": bake_params(cfg),
        "config_hash": bake_hash(cfg),
        # The DBC the configuration was checked against; run refuses tables of another one.
        "dbc_sha256": dbc_identity(cfg.bus).sha256,
        "tool_version": __version__,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    return Tables(header, data)


def _still_heading_text(cfg: Config, ref: Reference) -> str | None:
    """Where a constant or scheduled heading holds still on a moving row (Ωd = 0), if anywhere.

    A tangent heading turns with the path: its zero-Ωd rows are the path's straight segments
    and inflections, which the curvature check names.
    """
    mode = cfg.trajectory.heading_mode
    if mode == "tangent":
        return None
    still = np.flatnonzero((ref.omega_rad_s == 0.0) & (ref.speed_m_s > 0.0))
    if still.size == 0:
        return None
    k = int(still[0])
    every = " on every moving row" if still.size == np.count_nonzero(ref.speed_m_s > 0.0) else (
        f" from t = {ref.t_s[k]:.2f} s on {still.size} rows")
    return f"the {mode} heading (trajectory.heading_mode) holds still{every}"


def _is_wheel_column(name: str) -> bool:
    """``w1_ff_rad_s`` .. ``w4_ff_rad_s``: their doc names the wheel's corner."""
    return len(name) == 11 and name[0] == "w" and name[1] in "1234" and \
        name.endswith("_ff_rad_s")


def _speed_range(curve: Curve, t_min: Timing, timing: Timing, ref: Reference
                 ) -> dict[str, float]:
    """The speed range of the header: refined on the curve (uniform) or of the rows (profile).

    A profile starts and ends at rest, so its minimum is 0 and its maximum is the rows'.
    """
    if isinstance(t_min, UniformTiming):
        ext = speed_extremes(curve)
        return {"speed_min_m_s": ext.min_m / timing.duration_s,
                "speed_max_m_s": ext.max_m / timing.duration_s}
    return {"speed_min_m_s": float(np.min(ref.speed_m_s)),
            "speed_max_m_s": float(np.max(ref.speed_m_s))}


def _feedforward(ref_at: Callable[[FloatArray], Reference], t: FloatArray, eff: Effective,
                 rate_hz: float) -> FloatArray:
    """(n, 3): q̇_d(t + lead) + τ q̈_d(t + lead), body frame (see the module docstring)."""
    lead = 0.5 / rate_hz if eff.hold_compensation else 0.0
    now = ref_at(t + lead)
    body = np.stack((now.vx_m_s, now.vy_m_s, now.omega_rad_s), axis=1)
    tau = eff.lag_compensation_s
    if tau == 0.0:
        return np.asarray(body, dtype=np.float64)
    h = DERIVATIVE_STEP_S
    ahead, behind = ref_at(t + lead + h), ref_at(t + lead - h)
    rate = (np.stack((ahead.vx_m_s, ahead.vy_m_s, ahead.omega_rad_s), axis=1)
            - np.stack((behind.vx_m_s, behind.vy_m_s, behind.omega_rad_s), axis=1)) / (2 * h)
    return np.asarray(body + tau * rate, dtype=np.float64)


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
