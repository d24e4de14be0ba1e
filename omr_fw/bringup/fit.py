"""Fitting a speed step: a first-order lag whose rate is limited, behind a dead time.

The model is the one a velocity-controlled motor usually fits, and the one the firmware's
feedforward (``controller.lag_compensation_s``) and speed profile
(``limits.wheel_accel_limit_rad_s2``) assume: from ``w0`` toward ``u``,

    dω/dt = clamp((u − ω) / τ, −a, a),   starting ``d`` after the step

(a straight ramp at ``a`` while ``|u − ω| > aτ``, then the exponential). It is fitted to the
measured samples by least squares over a grid of (τ, a) per dead time, refined twice around the
best point. ``a`` is only observable when the step is larger than ``aτ``
(:attr:`StepFit.ramp_seen`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Grid of the first pass: τ [s] and a [rad/s²] (log-spaced), points per axis.
TAU_RANGE_S = (0.001, 1.0)
ACCEL_RANGE_RAD_S2 = (0.5, 5000.0)
GRID_POINTS = 48
#: Refinements, each a grid of the same size spanning ``ZOOM`` grid steps around the best.
REFINE_PASSES = 2
ZOOM = 4.0
#: Dead times tried, in sample periods of the loop.
DEAD_TIME_STEPS = 12


@dataclass(frozen=True)
class StepFit:
    """The fitted lag τ [s], acceleration limit a [rad/s²], dead time d [s], and RMS residual."""

    tau_s: float
    accel_rad_s2: float
    dead_time_s: float
    rms_rad_s: float
    #: The step was larger than aτ, so part of the response is a ramp at ``a``.
    ramp_seen: bool


def response(t_s: np.ndarray, w0: float, u: float, tau: np.ndarray,
             accel: np.ndarray) -> np.ndarray:
    """ω(t) of the model for arrays of τ and a (broadcast against ``t_s``), dead time removed."""
    t = np.maximum(t_s, 0.0)
    err = u - w0
    sign = 1.0 if err >= 0.0 else -1.0
    mag = abs(err)
    knee = accel * tau
    ramped = mag > knee
    t_ramp = np.where(ramped, (mag - knee) / accel, 0.0)
    start = np.where(ramped, knee, mag)           # |u − ω| when the exponential takes over
    ramp = w0 + sign * accel * t
    # Clipped at 0: before the knee the ramp is taken, and the exponent would overflow.
    expo = u - sign * start * np.exp(np.minimum(-(t - t_ramp) / np.maximum(tau, 1e-9), 0.0))
    out: np.ndarray = np.where(t < t_ramp, ramp, expo)
    return out


def fit_step(t_s: np.ndarray, w_rad_s: np.ndarray, w0: float, u: float,
             period_s: float) -> StepFit:
    """Fit the model to samples ``w_rad_s`` at ``t_s`` (seconds after the step command)."""
    best = (np.inf, 0.0, 0.0, 0.0)
    for k in range(DEAD_TIME_STEPS + 1):
        d = k * period_s / 2.0
        tt = t_s - d
        lo_t, hi_t = np.log(TAU_RANGE_S[0]), np.log(TAU_RANGE_S[1])
        lo_a, hi_a = np.log(ACCEL_RANGE_RAD_S2[0]), np.log(ACCEL_RANGE_RAD_S2[1])
        for _ in range(REFINE_PASSES + 1):
            taus = np.exp(np.linspace(lo_t, hi_t, GRID_POINTS))
            accels = np.exp(np.linspace(lo_a, hi_a, GRID_POINTS))
            model = response(tt[None, None, :], w0, u, taus[:, None, None],
                             accels[None, :, None])
            cost = np.mean((model - w_rad_s[None, None, :]) ** 2, axis=2)
            i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
            step_t = (hi_t - lo_t) / (GRID_POINTS - 1) * ZOOM
            step_a = (hi_a - lo_a) / (GRID_POINTS - 1) * ZOOM
            lo_t, hi_t = np.log(taus[i]) - step_t, np.log(taus[i]) + step_t
            lo_a, hi_a = np.log(accels[j]) - step_a, np.log(accels[j]) + step_a
            if cost[i, j] < best[0]:
                best = (float(cost[i, j]), float(taus[i]), float(accels[j]), d)
    mse, tau, accel, d = best
    return StepFit(tau_s=tau, accel_rad_s2=accel, dead_time_s=d, rms_rad_s=float(np.sqrt(mse)),
                   ramp_seen=abs(u - w0) > accel * tau)
