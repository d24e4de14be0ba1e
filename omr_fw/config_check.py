"""All cross-field checks of a configuration, including those that need the DBC.

Kept apart from :mod:`omr_fw.config` so that the config module itself depends on nothing but the
standard library: the checks here pull in the DBC (cycle times, bus load, signal ranges).
"""

from __future__ import annotations

import math
from typing import Any

from omr_fw.config import Config, Problem, cross_check
from omr_fw.errors import DesignError, ProtocolError
from omr_fw.protocol.busload import bus_load, max_rate_hz
from omr_fw.protocol.dbc import message, source_cycles

#: The coarsest wheel-speed step the bus may have [rad/s]: the step the tracking figures were
#: measured with (a coarser one shows in the yaw-rate error).
MAX_WHEEL_QUANTUM_RAD_S = 1e-5
#: (message, speed signal) of each wheel's setpoint and feedback, wheels 1..4.
_SPEED_SIGNALS = tuple((m, s) for n in (1, 2, 3, 4)
                       for m, s in ((("MotorCmdA" if n <= 2 else "MotorCmdB"), f"W{n}_SpeedCmd"),
                                    (f"WheelFb{n}", f"W{n}_Speed")))


def check_config(cfg: Config, db: Any, with_trajectory: bool = True) -> list[Problem]:
    """Every contradiction in ``cfg`` given the frame set of ``db``; empty when it is usable.

    ``with_trajectory=False`` skips :func:`check_trajectory` (the robot, which loads baked
    tables, neither needs nor loads the trajectory maths).
    """
    problems = cross_check(cfg, source_cycles(db))
    problems.extend(check_bus_range(cfg, db))
    load = bus_load(db, cfg.controller.rate_hz, cfg.bus.bitrate)
    if load.fraction > 1.0:
        problems.append(Problem(
            "controller.rate_hz",
            f"{cfg.controller.rate_hz:g} Hz needs {load.fraction:.0%} of a "
            f"{cfg.bus.bitrate} bit/s bus; the highest rate that fits is "
            f"{max_rate_hz(db, cfg.bus.bitrate):.0f} Hz"))
    if with_trajectory:
        problems.extend(check_trajectory(cfg))
    return problems


def check_trajectory(cfg: Config) -> list[Problem]:
    """The wheel-speed limit against what the trajectory needs at its speed limit.

    The trajectory maths is imported here, not at module level, so the on-target path that
    imports this module does not load it.
    """
    from omr_fw.bake import wheel_speed_demand_rad_s  # noqa: PLC0415 (offline maths, lazily)

    try:
        need = wheel_speed_demand_rad_s(cfg)
    except DesignError as exc:
        return [Problem(exc.where or "trajectory.control_points_m", exc.what)]
    limit = cfg.limits.wheel_speed_limit_rad_s
    if need <= limit:
        return []
    vmax = cfg.trajectory.speed_limit_m_s
    return [Problem(
        "limits.wheel_speed_limit_rad_s",
        f"{limit:g} rad/s is below the {need:.4g} rad/s the trajectory needs at its speed "
        f"limit of {vmax:g} m/s (trajectory.speed_limit_m_s); at this wheel limit the speed "
        f"limit can be at most {math.floor(vmax * limit / need * 1e4) / 1e4:g} m/s")]


def _signal(db: Any, message_name: str, signal_name: str) -> Any:
    try:
        return message(db, message_name).get_signal_by_name(signal_name)
    except KeyError:
        raise ProtocolError(f"DBC message {message_name} has no signal {signal_name}",
                            "DBC") from None


def _carried_rad_s(sig: Any) -> tuple[float, float]:
    """(lowest, highest) physical value a speed signal carries: its DBC range within its bits."""
    length = int(sig.length)
    raw_lo, raw_hi = ((-(1 << (length - 1)), (1 << (length - 1)) - 1) if sig.is_signed
                      else (0, (1 << length) - 1))
    ends = sorted((raw_lo * sig.scale + sig.offset, raw_hi * sig.scale + sig.offset))
    lo = ends[0] if sig.minimum is None else max(ends[0], float(sig.minimum))
    hi = ends[1] if sig.maximum is None else min(ends[1], float(sig.maximum))
    return lo, hi


def check_bus_range(cfg: Config, db: Any) -> list[Problem]:
    """Wheel speeds and encoder counts the configuration can produce against the DBC's signals.

    The bus carries wheel speeds (the motor controllers apply gear and direction), so every
    wheel speed up to ``limits.wheel_speed_limit_rad_s``, both signs, must fit each wheel's
    ``W<n>_SpeedCmd`` and ``W<n>_Speed`` at a step of at most :data:`MAX_WHEEL_QUANTUM_RAD_S`;
    the codec then never has to clip one wheel (the controller's joint saturation is the only
    limiter). The encoder count ``W<n>_Position`` counts the motor shaft, gear_ratio times the
    wheel: at the speed limit it must move less than half its wrap per feedback cycle, or the
    turns between two frames cannot be told apart.
    """
    limit = cfg.limits.wheel_speed_limit_rad_s
    wheels = cfg.wheels.as_tuple()
    problems: list[Problem] = []
    carried = []
    for msg_name, sig_name in _SPEED_SIGNALS:
        sig = _signal(db, msg_name, sig_name)
        lo, hi = _carried_rad_s(sig)
        carried.append((min(-lo, hi), abs(sig.scale), lo, hi, f"{sig_name} of {msg_name}"))
    top = max(range(4), key=lambda i: wheels[i].gear_ratio)
    gear = (f"gear ratio {wheels[top].gear_ratio:g} of wheels.w{top + 1}: "
            f"{limit * wheels[top].gear_ratio:.6g} rad/s at its motor shaft")
    reach, _, lo, hi, where = min(carried, key=lambda c: c[0])
    if reach < limit:
        problems.append(Problem(
            "limits.wheel_speed_limit_rad_s",
            f"{limit:g} rad/s at the wheel ({gear}) is outside the [{lo:.8g}, {hi:.8g}] rad/s "
            f"that {where} carries (wheel units, whatever the gear); lower the limit to "
            f"{reach:.8g} rad/s or less"))
    _, step, _, _, where = max(carried, key=lambda c: c[1])
    if step > MAX_WHEEL_QUANTUM_RAD_S:
        problems.append(Problem(
            "limits.wheel_speed_limit_rad_s",
            f"{where} steps by {step:g} rad/s at the wheel ({gear}), coarser than the "
            f"{MAX_WHEEL_QUANTUM_RAD_S:g} rad/s a wheel speed on the bus must resolve"))
    cpr = cfg.robot.encoder_counts_per_rev
    for n, wheel in enumerate(wheels, start=1):
        msg_name = f"WheelFb{n}"
        cycle_s = (message(db, msg_name).cycle_time or 0) / 1000.0
        pos = _signal(db, msg_name, f"W{n}_Position")
        half_wrap = 1 << (int(pos.length) - 1)
        counts = limit * wheel.gear_ratio * cpr / (2.0 * math.pi) * cycle_s
        if counts >= half_wrap:
            problems.append(Problem(
                f"wheels.w{n}.gear_ratio",
                f"gear ratio {wheel.gear_ratio:g} at {limit:g} rad/s at the wheel "
                f"(limits.wheel_speed_limit_rad_s) turns the {cpr} counts/rev encoder "
                f"{counts:.0f} counts per {cycle_s * 1e3:g} ms {msg_name} cycle, not below the "
                f"{half_wrap} that W{n}_Position ({pos.length} bits, wrapping) can tell apart"))
    return problems
