"""A speed profile from rest to rest: ``trajectory.time_scaling = "profile"``.

Why: the paper's uniform scaling starts and ends at full speed (0.6 m/s at t = 0). A real robot
starts at rest, and with the emulator's default plant (60 rad/s² at the wheel) reaching that
speed costs about v²/2a ≈ 10 cm of tracking error whatever the controller (docs/derivation.md).

The path speed V(s) is a function of the arc length s, found by the classic forward/backward
pass (as in time-optimal path parameterisation, constraints linear in the acceleration and V²):

1. a cap V_cap(s), the smallest of the speed limit, sqrt(a_lat / |κ|) (lateral acceleration),
   the wheel-speed limit ω_max / max_i |c_i(s)| and a wheel-acceleration cap (below), where
   c_i = dω_i/dV is wheel i's speed per unit path speed for the heading mode (tangent:
   (Vx, Vy, Ω)/V = (1, 0, κ); constant: (cos δ, sin δ, 0); scheduled: (cos δ, sin δ, dφ/ds));
   with the X-arrangement rows this is |vx| + |vy| + k|Ω| <= r·ω_max, per unit speed;
2. forward from V(0) = 0: V²(s + ds) = min(V_cap², V²(s) + 2 a(s) ds);
3. backward from V(L) = 0 with the deceleration limit the same way.

The wheels' acceleration is dω_i/dt = c_i dV/dt + c_i' V² (c_i' = dc_i/ds). The profile keeps
|c_i| |dV/dt| + |c_i'| V² <= the wheel acceleration limit: the cap holds |c_i'| V² to half of it
(the part of a turn's onset that no choice of dV/dt avoids) and the passes bound |dV/dt| by
what is left. On the paper's curve at the default limits this never binds (the tangential
limits do): it is a guarantee for sharper curves, schedules and tighter motors.

With lag compensation (τ = ``lag_s``) the wheels are told ω + τ dω/dt, not ω: while a wheel
speeds up it is told more than it turns. The profile keeps that command within the wheel-speed
limit too, |c_i| V + τ (|c_i| dV/dt + |c_i'| V²) <= ω_max, in the cap (dV/dt = 0) and in the
forward pass (slowing down only lowers it), so a profile that reaches the wheel-speed limit
approaches it exponentially with time constant τ instead of running into it.

Between grid points the acceleration is constant (V² is linear in s), so s(t) and V(t) are
closed form on each piece and consistent with each other: ds/dt is exactly V.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from omr_fw.config import HOST_WAIT
from omr_fw.errors import DesignError
from omr_fw.trajectory.arclength import ArcLength
from omr_fw.trajectory.bezier import Curve, FloatArray
from omr_fw.trajectory.heading import Heading, scheduled_heading, start_tangent_rad
from omr_fw.trajectory.reference import geometry

#: The profile's grid spacing along the path [m] (at least MIN_INTERVALS intervals).
GRID_SPACING_M = 0.005
MIN_INTERVALS = 8192
MAX_INTERVALS = 2_000_000
#: Share of the wheel acceleration limit the curvature term c' V² may use (the rest is for dV/dt).
CURVATURE_SHARE = 0.5
#: The profile stays this fraction below the wheel-speed limit, so the bake's check of the
#: baked (float64, then finite-differenced) feedforward against the limit never trips on rounding.
WHEEL_SPEED_MARGIN = 1e-6


@dataclass(frozen=True)
class ProfileLimits:
    """What the profile respects: path speed, accelerations, and the wheels' limits."""

    speed_m_s: float
    accel_m_s2: float
    decel_m_s2: float
    lateral_accel_m_s2: float
    wheel_speed_rad_s: float
    wheel_accel_rad_s2: float
    lag_s: float = 0.0
    #: The control period [s]: a step in the wheel speeds (a curvature jump at a join) is held
    #: to what the wheel acceleration limit delivers in one period, the size of the steps the
    #: zero-order hold makes anyway.
    period_s: float = 0.0


class ProfileTiming:
    """u(t) of a speed profile V(s); piecewise-constant acceleration between grid points.

    ``stretch`` >= 1 slows the whole profile down uniformly (:meth:`on_grid`): speeds scale by
    1/stretch and accelerations by 1/stretch², so every limit still holds.
    """

    __slots__ = ("_a", "_arc", "_d1", "_s", "_t", "_v", "duration_s", "host_stops_t_s",
                 "stretch")

    def __init__(self, arc: ArcLength, curve: Curve, *, s_m: FloatArray,
                 v_m_s: FloatArray, t_s: FloatArray, stretch: float = 1.0) -> None:
        """``s_m``, ``v_m_s``, ``t_s``: the grid of the unstretched profile."""
        self._arc = arc
        self._d1 = curve.derivative()
        self._s = s_m
        self._v = v_m_s
        self._t = t_s
        ds = np.diff(s_m)
        self._a = np.divide(v_m_s[1:] ** 2 - v_m_s[:-1] ** 2, 2.0 * ds,
                            out=np.zeros_like(ds), where=ds > 0.0)
        self.stretch = stretch
        #: Time to run the whole path [s].
        self.duration_s = float(t_s[-1]) * stretch
        #: When the profile comes to rest at each stop that waits for the host [s], ascending.
        self.host_stops_t_s: tuple[float, ...] = ()

    def on_grid(self, rate_hz: float) -> ProfileTiming:
        """The same profile slowed to a whole number of periods at ``rate_hz``.

        Rounding up (as :meth:`UniformTiming.on_grid` does) keeps every limit and puts the
        table's last row on the end of the path, at rest.
        """
        base = float(self._t[-1])
        # (1 - 1e-12): a product that is an integer but for rounding does not add a period.
        periods = max(1, math.ceil(base * rate_hz * (1.0 - 1e-12)))
        out = object.__new__(ProfileTiming)
        out._arc, out._d1 = self._arc, self._d1
        out._s, out._v, out._t, out._a = self._s, self._v, self._t, self._a
        out.stretch = periods / rate_hz / base
        out.duration_s = periods / rate_hz
        out.host_stops_t_s = tuple(t * out.stretch / self.stretch for t in self.host_stops_t_s)
        return out

    def distance_m(self, t_s: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Arc length s [m] and path speed V [m/s] at times ``t_s`` (held outside the run)."""
        t = np.asarray(t_s, dtype=np.float64).reshape(-1) / self.stretch
        tc = np.clip(t, 0.0, float(self._t[-1]))
        n = self._t.size - 1
        i = np.clip(np.searchsorted(self._t, tc, side="right") - 1, 0, n - 1)
        tau = tc - self._t[i]
        a = self._a[i]
        v = self._v[i] + a * tau
        s = np.minimum(self._s[i] + self._v[i] * tau + 0.5 * a * tau * tau, self._s[i + 1])
        v = np.where((t < 0.0) | (t > self._t[-1]), 0.0, np.maximum(v, 0.0))
        return s, v / self.stretch

    def u(self, t_s: npt.ArrayLike) -> FloatArray:
        """Curve parameter at times ``t_s``: the parameter at the distance travelled."""
        s, _ = self.distance_m(t_s)
        return self._arc.u_of_s(s).reshape(np.shape(t_s))

    def du_dt_1_s(self, t_s: npt.ArrayLike) -> FloatArray:
        """du/dt = V / |B'(u)| [1/s] (0 where the curve stops, |B'| = 0)."""
        s, v = self.distance_m(t_s)
        d = self._d1.evaluate(self._arc.u_of_s(s))
        speed = np.hypot(d[:, 0], d[:, 1])
        out = np.divide(v, speed, out=np.zeros_like(v), where=speed > 0.0)
        return out.reshape(np.shape(t_s))


def speed_profile(curve: Curve, arc: ArcLength, heading: Heading, *,
                  wheel_rows: npt.ArrayLike, limits: ProfileLimits,
                  where: str = "trajectory.time_scaling",
                  curvature_steps: tuple[tuple[float, float], ...] = (),
                  stops: tuple[tuple[float, float], ...] = ()) -> ProfileTiming:
    """The profile of ``curve`` for ``heading`` within ``limits``.

    ``wheel_rows`` (4 × 3) maps a body velocity (vx [m/s], vy [m/s], Ω [rad/s]) to the four
    wheel speeds [rad/s at the wheel] (eq. 1). ``curvature_steps`` are (u, Δκ [1/m]) of the
    joins where the curvature jumps: with a tangent heading the wheels' speed per unit path
    speed steps by ``wheel_rows[:, 2] Δκ`` there, so the speed at the join is capped to make
    that step at most ``wheel_accel_rad_s2 · period_s``. ``stops`` are (u, wait [s]): the
    profile comes to rest (V = 0) at the grid point nearest to u (within half of
    :data:`GRID_SPACING_M` along the path) and stays there for the wait; a wait of
    :data:`~omr_fw.config.HOST_WAIT` is none in time (the loop holds there until the host says
    go on), and its time of rest is in :attr:`ProfileTiming.host_stops_t_s`.
    """
    length = arc.length_m
    if not length > 0.0:
        raise DesignError("all control points coincide: the path has zero length",
                          "trajectory.control_points_m")
    n = int(min(MAX_INTERVALS, max(MIN_INTERVALS, math.ceil(length / GRID_SPACING_M))))
    s = np.linspace(0.0, length, n + 1)
    ds = length / n
    u = arc.u_of_s(s)
    geo = geometry(curve, u)
    theta = np.unwrap(np.arctan2(geo.tangent_m[:, 1], geo.tangent_m[:, 0]))
    kappa = geo.curvature_1_m
    if heading.mode == "tangent":
        per_v = np.stack((np.ones_like(s), np.zeros_like(s), kappa))
    else:
        if heading.mode == "constant":
            c0 = heading.constant_rad
            phi = np.full_like(s, start_tangent_rad(curve) if c0 is None else c0)
            dphi_ds = np.zeros_like(s)
        else:
            phi, dphi_dfrac = scheduled_heading(s / length, heading.schedule)
            dphi_ds = dphi_dfrac / length
        delta = theta - phi
        per_v = np.stack((np.cos(delta), np.sin(delta), dphi_ds))
    wheel = np.asarray(wheel_rows, dtype=np.float64) @ per_v          # (4, n + 1) rad/s per m/s
    cw = np.abs(wheel)
    dcw = np.abs(np.gradient(wheel, ds, axis=1))
    w_max = limits.wheel_speed_rad_s * (1.0 - WHEEL_SPEED_MARGIN)
    cap2 = np.full_like(s, limits.speed_m_s ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        cap2 = np.minimum(cap2, np.where(kappa != 0.0, limits.lateral_accel_m_s2 / np.abs(kappa),
                                         np.inf))
        tau = limits.lag_s
        if tau > 0.0:
            # |c| V + τ |c'| V² <= ω_max per wheel: the positive root of the quadratic in V.
            q = tau * dcw
            root = np.where(q > 0.0, (np.sqrt(cw * cw + 4.0 * q * w_max) - cw) / (2.0 * q),
                            w_max / cw)
            cap2 = np.minimum(cap2, np.min(root, axis=0) ** 2)
        else:
            cap2 = np.minimum(cap2, (w_max / np.max(cw, axis=0)) ** 2)
        top = np.max(dcw, axis=0)
        cap2 = np.minimum(cap2, np.where(top > 0.0, CURVATURE_SHARE * limits.wheel_accel_rad_s2
                                         / top, np.inf))
    rows = np.asarray(wheel_rows, dtype=np.float64)
    for u_join, jump in curvature_steps if heading.mode == "tangent" else ():
        step = float(np.max(np.abs(rows[:, 2]))) * abs(jump)   # rad/s per m/s
        v_join = limits.wheel_accel_rad_s2 * limits.period_s / step
        _cap_at(cap2, float(arc.s_of_u(u_join)[0]), ds, v_join * v_join)
    stop_at = [(min(n, round(float(arc.s_of_u(u_stop)[0]) / ds)), wait_s)
               for u_stop, wait_s in stops]
    for k, _ in stop_at:
        cap2[k] = 0.0
    v2 = _passes(cap2, cw, dcw, ds=ds, limits=limits, w_max=w_max)
    v = np.sqrt(v2)
    dt = np.divide(2.0 * ds, v[:-1] + v[1:], out=np.full(n, np.inf), where=(v[:-1] + v[1:]) > 0)
    if not np.all(np.isfinite(dt)):
        k = int(np.argmax(~np.isfinite(dt)))
        raise DesignError(f"the speed profile comes to a stop at s = {s[k]:.3f} m of "
                          f"{length:.3f} m; the limits allow no motion there", where)
    t = np.concatenate(([0.0], np.cumsum(dt)))
    # A wait is a piece of zero length and the wait's duration, at rest.
    host_t = sorted(float(t[k]) for k, wait_s in stop_at if wait_s == HOST_WAIT)
    for k, wait_s in sorted(stop_at, reverse=True):
        if wait_s > 0.0 and 0 < k < n:
            t = np.concatenate((t[:k + 1], t[k:] + wait_s))
            s = np.concatenate((s[:k + 1], s[k:]))
            v = np.concatenate((v[:k + 1], v[k:]))
            host_t = [h + wait_s if h > float(t[k]) else h for h in host_t]
    timing = ProfileTiming(arc, curve, s_m=s, v_m_s=v, t_s=t)
    timing.host_stops_t_s = tuple(host_t)
    return timing


def _cap_at(cap2: FloatArray, s_m: float, ds: float, value: float) -> None:
    """Cap V² at the grid points on either side of ``s_m``: V² is linear between them."""
    lo = min(math.floor(s_m / ds), cap2.size - 1)
    hi = min(lo + 1, cap2.size - 1)
    if s_m == lo * ds:
        hi = lo
    cap2[lo] = min(cap2[lo], value)
    cap2[hi] = min(cap2[hi], value)


def _passes(cap2: FloatArray, cw: FloatArray, dcw: FloatArray, *, ds: float,
            limits: ProfileLimits, w_max: float) -> FloatArray:
    """Forward (acceleration) then backward (deceleration) pass over V², from rest to rest.

    Plain Python floats in the loops: one step needs a handful of operations, which numpy
    would spend on dispatch.
    """
    n = cap2.size
    caps = cap2.tolist()
    c = [row.tolist() for row in cw]
    d = [row.tolist() for row in dcw]
    a_wheel = limits.wheel_accel_rad_s2
    tau = limits.lag_s

    def allowed(i: int, v2: float, a_lim: float) -> float:
        """The largest |dV/dt| the wheel-acceleration limit leaves at grid point i."""
        a = a_lim
        for w in range(4):
            ci = c[w][i]
            if ci > 0.0:
                a = min(a, (a_wheel - d[w][i] * v2) / ci)
        return max(a, 0.0)

    def lag_bound(j: int, v2: float) -> float:
        """The largest dV/dt on the piece ending at grid point j, for the compensated command.

        c V + τ (c a + c' V²) stays within ω_max at j, solved exactly for the piece's a with
        V(j)² = v2 + 2 a ds: a bound taken at the piece's start would overshoot by c a Δt.
        """
        a = math.inf
        for w in range(4):
            cj = c[w][j]
            if cj > 0.0:
                dj = d[w][j]
                room = (w_max - tau * dj * v2) / cj
                cc = room * room - v2 if room > 0.0 else -1.0
                if cc <= 0.0:
                    return 0.0
                t2 = tau * (1.0 + 2.0 * dj * ds / cj)
                b = room * t2 + ds
                # b² − t2² cc, expanded: no cancellation for a wheel that hardly turns (tiny c).
                disc = ds * ds + 2.0 * room * t2 * ds + t2 * t2 * v2
                a = min(a, cc / (b + math.sqrt(disc)))
        return a

    v2 = [0.0] * n
    for i in range(n - 1):
        a = allowed(i, v2[i], limits.accel_m_s2)
        if tau > 0.0:
            a = min(a, lag_bound(i + 1, v2[i]))
        v2[i + 1] = min(caps[i + 1], v2[i] + 2.0 * a * ds)
    v2[-1] = 0.0
    for i in range(n - 2, -1, -1):
        a = allowed(i + 1, v2[i + 1], limits.decel_m_s2)
        v2[i] = min(v2[i], v2[i + 1] + 2.0 * a * ds)
    v2[0] = 0.0
    return np.array(v2)
