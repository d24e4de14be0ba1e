"""Every problem of a configuration, in one place: :func:`problems`, and each policy once.

A configuration that loaded has every key typed and in range (:mod:`omr_fw.schema`); what is
found here are the contradictions between keys and with what the configuration meets: the DBC
(cycle times, signal ranges, bus load) and, in a simulation, the emulated plant
(:func:`problems`), and the baked tables (:func:`tables_problems`). They are collected, errors
and warnings, so a user fixes a file in one round; :func:`refuse` words them the one way every
command prints them and refuses on an error. Each policy (the bus-load limits, the safety
bounds of resolved timeouts) is a constant or a check here and nowhere else.

Kept apart from :mod:`omr_fw.config` so that the config module itself depends on nothing but the
standard library: the checks here pull in the DBC.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from omr_fw.config import (
    BLACKBOX_MAX_ROWS,
    MAX_WATCHDOG_S,
    Config,
    SourceCycles,
    resolve_timeouts,
)
from omr_fw.errors import ConfigError, DesignError, ProtocolError
from omr_fw.protocol.busload import bus_load, max_rate_hz, motor_traffic
from omr_fw.protocol.dbc import message, source_cycles
from omr_fw.schema import lift_hint

if TYPE_CHECKING:
    from omr_fw.tables import Tables

#: The coarsest wheel-speed step the bus may have [rad/s]: the step the tracking figures were
#: measured with (a coarser one shows in the yaw-rate error).
MAX_WHEEL_QUANTUM_RAD_S = 1e-5
#: Bus load above which a real bus gets a warning: the rest is room for retransmissions.
BUS_LOAD_WARN_FRACTION = 0.70
#: Bus load above which a real bus is refused: its frames no longer fit the bitrate.
BUS_LOAD_MAX_FRACTION = 1.0
#: The interface whose bus has no bitrate to saturate (python-can's in-process bus).
VIRTUAL_INTERFACE = "virtual"
#: (message, speed signal) of each wheel's setpoint and feedback, wheels 1..4.
_SPEED_SIGNALS = tuple((m, s) for n in (1, 2, 3, 4)
                       for m, s in ((("MotorCmdA" if n <= 2 else "MotorCmdB"), f"W{n}_SpeedCmd"),
                                    (f"WheelFb{n}", f"W{n}_Speed")))

ERROR = "error"
WARNING = "warning"


@dataclass(frozen=True)
class Problem:
    """One finding: the dotted key it is about, why, and whether it refuses (``error``).

    A ``warning`` is printed and the command goes on (less margin, not a wrong robot).
    """

    key: str
    reason: str
    severity: str = ERROR


class PlantChecks(Protocol):
    """What :func:`problems` needs of an emulated plant: its own contradictions.

    The plant is the emulator's (``hil.plant_config.PlantConfig``); the firmware never imports
    the emulator, so it asks the plant through this method.
    """

    def problems(self, cfg: Config, db: Any) -> list[Problem]:
        """The plant's contradictions with ``cfg`` and the frame set of ``db``."""
        ...


def problems(cfg: Config, db: Any, plant: PlantChecks | None = None, *,
             trajectory: bool = False) -> list[Problem]:
    """Every problem of ``cfg`` with the DBC ``db``, and with the emulated ``plant`` if given.

    The bus load is judged on ``cfg.bus`` (a caller with a ``--bitrate`` or ``--interface``
    flag passes the config with them), not at all on the virtual bus. ``trajectory=True``
    adds :func:`check_trajectory`, the wheel-speed demand of the path: it loads the trajectory
    maths, which the robot (running baked tables) neither needs nor loads. Baked tables are
    judged apart, by :func:`tables_problems`, once the configuration they were baked from is
    known to be sound (``run`` refuses a bad configuration before it looks for tables).
    """
    found = cross_check(cfg, source_cycles(db))
    found += check_bus_range(cfg, db)
    found += motor_link_problems(cfg, db)
    if cfg.bus.interface != VIRTUAL_INTERFACE:
        found += bus_load_problems(cfg, db)
    if trajectory:
        found += check_trajectory(cfg)
    if plant is not None:
        found += plant.problems(cfg, db)
    return found


def refuse(found: Sequence[Problem], where: Callable[[str], str]) -> list[str]:
    """Raise the first error of ``found``; return the warnings' lines when there is none.

    Every problem reads ``error: REASON, WHERE`` or ``warning: REASON, WHERE``, where ``where``
    turns a key into a place (``FILE: key``, or the flag that set it). The first error is raised
    as a :class:`ConfigError` (exit 2) with the other problems' lines as its notes, which the CLI
    prints before it: the first error is the last line, the one a script reads.
    """
    errors = [p for p in found if p.severity == ERROR]
    lines = [f"{p.severity}: {p.reason}, {where(p.key)}" for p in found
             if not errors or p is not errors[0]]
    if errors:
        exc = ConfigError(errors[0].reason, where(errors[0].key))
        for line in lines:
            exc.add_note(line)
        raise exc
    return lines


def cross_check(cfg: Config, cycles: SourceCycles) -> list[Problem]:
    """Contradictions between keys that each look fine alone, given the DBC's cycle times."""
    found = safety_problems(cfg, cycles)
    found += go_to_start_problems(cfg)
    ts = cfg.period_s
    t = cfg.timeouts
    if t.pose_timeout_s is not None and t.pose_timeout_s < 2 * cycles.pose_s:
        found.append(Problem("timeouts.pose_timeout_s",
                             f"{t.pose_timeout_s} s is shorter than two pose cycles "
                             f"({2 * cycles.pose_s:g} s): one late frame would trip it"))
    if t.feedback_timeout_s is not None and t.feedback_timeout_s < 2 * cycles.feedback_s:
        found.append(Problem("timeouts.feedback_timeout_s",
                             f"{t.feedback_timeout_s} s is shorter than two feedback cycles "
                             f"({2 * cycles.feedback_s:g} s): one late frame would trip it"))
    mon = cfg.monitor
    if mon.path_tolerance_m <= cfg.start.position_tolerance_m:
        found.append(Problem("monitor.path_tolerance_m",
                             f"{mon.path_tolerance_m:g} m is not above "
                             f"start.position_tolerance_m ({cfg.start.position_tolerance_m:g}"
                             f" m): a robot started within the start tolerance would fault"))
    if mon.path_tolerance_deg <= cfg.start.heading_tolerance_deg:
        found.append(Problem("monitor.path_tolerance_deg",
                             f"{mon.path_tolerance_deg:g}° is not above "
                             f"start.heading_tolerance_deg ({cfg.start.heading_tolerance_deg:g}"
                             f"°): a robot started within the start tolerance would fault"))
    if t.motor_cmd_timeout_s is not None and t.motor_cmd_timeout_s < 2 * ts:
        found.append(Problem("timeouts.motor_cmd_timeout_s",
                             f"{t.motor_cmd_timeout_s} s is shorter than two loop periods "
                             f"({2 * ts:g} s at {cfg.controller.rate_hz:g} Hz)"))
    return found


def go_to_start_problems(cfg: Config) -> list[Problem]:
    """``[go_to_start]`` against the start tolerances, the loop rate and the wheels."""
    found: list[Problem] = []
    g = cfg.go_to_start
    if g.max_distance_m < cfg.start.position_tolerance_m:
        found.append(Problem("go_to_start.max_distance_m",
                             f"{g.max_distance_m:g} m is shorter than start.position_tolerance_m "
                             f"({cfg.start.position_tolerance_m:g} m): every robot that needs "
                             f"the way to the start would be refused"))
    if g.arrive_tolerance_m > cfg.start.position_tolerance_m:
        found.append(Problem("go_to_start.arrive_tolerance_m",
                             f"{g.arrive_tolerance_m:g} m is looser than "
                             f"start.position_tolerance_m ({cfg.start.position_tolerance_m:g} "
                             f"m): the robot could arrive where Start refuses it"))
    if g.arrive_tolerance_deg > cfg.start.heading_tolerance_deg:
        found.append(Problem("go_to_start.arrive_tolerance_deg",
                             f"{g.arrive_tolerance_deg:g} deg is looser than "
                             f"start.heading_tolerance_deg ({cfg.start.heading_tolerance_deg:g} "
                             f"deg): the robot could arrive where Start refuses it"))
    if g.gain_1_s * cfg.period_s > 0.5:
        found.append(Problem("go_to_start.gain_1_s",
                             f"{g.gain_1_s:g} 1/s closes more than half the error per loop "
                             f"period ({cfg.period_s:g} s): the discrete law would overshoot"))
    top_m_s = cfg.robot.wheel_radius_m * cfg.limits.wheel_speed_limit_rad_s
    if g.speed_m_s > top_m_s:
        found.append(Problem("go_to_start.speed_m_s",
                             f"{g.speed_m_s:g} m/s is faster than the wheel speed limit allows "
                             f"({top_m_s:.3g} m/s straight ahead)"))
    return found


def safety_problems(cfg: Config, cycles: SourceCycles) -> list[Problem]:
    """The safety and resource bounds of values no single key holds.

    Timeouts left automatic are resolved from the loop rate and the DBC's cycle times (a DBC
    with ``GenMsgCycleTime`` 65535 gives a 196 s feedback timeout), so the resolved ones are
    checked against :data:`~omr_fw.config.MAX_WATCHDOG_S`, as are the ticks of
    ``monitor.send_error_ticks``; the key's entry in ``[unsafe] allow`` lifts its bound. The
    black box's preallocated ticks are bounded by :data:`~omr_fw.config.BLACKBOX_MAX_ROWS`,
    without exception.
    """
    found: list[Problem] = []
    allowed = set(cfg.unsafe.allow)
    tmo = resolve_timeouts(cfg, cycles)
    ts = cfg.period_s
    for key, value_s, origin in (
            ("timeouts.pose_timeout_s", tmo.pose_s, cfg.timeouts.pose_timeout_s),
            ("timeouts.feedback_timeout_s", tmo.feedback_s, cfg.timeouts.feedback_timeout_s),
            ("timeouts.motor_cmd_timeout_s", tmo.motor_cmd_s, cfg.timeouts.motor_cmd_timeout_s)):
        if key not in allowed and value_s > MAX_WATCHDOG_S:
            how = ("" if origin is not None else
                   " (automatic: from the loop rate, the DBC's cycle times and pose.max_age_s)")
            found.append(Problem(key, f"{value_s:g} s{how} is beyond the "
                                      f"{MAX_WATCHDOG_S:g} s safety bound{lift_hint(key)}"))
    send_s = cfg.monitor.send_error_ticks * ts
    key = "monitor.send_error_ticks"
    if key not in allowed and send_s > MAX_WATCHDOG_S * (1 + 1e-9):
        found.append(Problem(key, f"{cfg.monitor.send_error_ticks} ticks are {send_s:g} s at "
                                  f"{cfg.controller.rate_hz:g} Hz, beyond the "
                                  f"{MAX_WATCHDOG_S:g} s safety bound{lift_hint(key)}"))
    rows = cfg.runtime.blackbox_s * cfg.controller.rate_hz
    if rows > BLACKBOX_MAX_ROWS:
        found.append(Problem("runtime.blackbox_s",
                             f"{cfg.runtime.blackbox_s:g} s are {rows:.0f} ticks at "
                             f"{cfg.controller.rate_hz:g} Hz, more than the black box's "
                             f"{BLACKBOX_MAX_ROWS} (it is preallocated)"))
    return found


def motor_link_problems(cfg: Config, db: Any) -> list[Problem]:
    """Why the configured motor link cannot be built, if it cannot.

    An unknown or unavailable protocol; node IDs whose frames are the firmware's own (an ODrive
    acts on every ID of its node).
    """
    try:
        motor_traffic(cfg, db)
    except ConfigError as exc:
        return [Problem(exc.where or "motors.protocol", exc.what)]
    return []


def bus_load_problems(cfg: Config, db: Any) -> list[Problem]:
    """The loop rate's frames against ``cfg.bus.bitrate``: an error or a warning, or nothing.

    Refused above :data:`BUS_LOAD_MAX_FRACTION`, a warning above :data:`BUS_LOAD_WARN_FRACTION`.
    The rates named are whole hertz rounded down, so the one said to fit does.
    """
    rate, bitrate = cfg.controller.rate_hz, cfg.bus.bitrate
    try:
        traffic = motor_traffic(cfg, db)
    except ConfigError:
        return []               # the motor link's own problem: :func:`motor_link_problems`
    load = bus_load(db, rate, bitrate, traffic)
    fits = math.floor(max_rate_hz(db, bitrate, BUS_LOAD_MAX_FRACTION, traffic))
    if load.fraction > BUS_LOAD_MAX_FRACTION:
        return [Problem("controller.rate_hz",
                        f"{rate:g} Hz needs {load.fraction:.0%} of a {bitrate} bit/s bus; the "
                        f"highest rate that fits is {fits} Hz")]
    if load.fraction > BUS_LOAD_WARN_FRACTION:
        margin = math.floor(max_rate_hz(db, bitrate, BUS_LOAD_WARN_FRACTION, traffic))
        return [Problem("controller.rate_hz",
                        f"{rate:g} Hz puts {load.fraction:.0%} on a {bitrate} bit/s bus, above "
                        f"{BUS_LOAD_WARN_FRACTION:.0%}: little room for retransmissions; "
                        f"{margin} Hz stays below it (at most {fits} Hz fits)", WARNING)]
    return []


def tables_problems(cfg: Config, tables: Tables) -> list[Problem]:
    """Baked tables against the configuration's wheel-speed limit.

    The tables record the largest wheel speed their rows need (``max_wheel_speed_rad_s``);
    above the limit the controller's saturation would cut the feedforward on every such row.
    """
    need = float(tables.header.get("max_wheel_speed_rad_s", 0.0))
    limit = cfg.limits.wheel_speed_limit_rad_s
    if need > limit:
        return [Problem("limits.wheel_speed_limit_rad_s",
                        f"the tables need {need:.2f} rad/s but the wheel-speed limit is "
                        f"{limit:g} rad/s")]
    return []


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
    found: list[Problem] = []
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
        found.append(Problem(
            "limits.wheel_speed_limit_rad_s",
            f"{limit:g} rad/s at the wheel ({gear}) is outside the [{lo:.8g}, {hi:.8g}] rad/s "
            f"that {where} carries (wheel units, whatever the gear); lower the limit to "
            f"{reach:.8g} rad/s or less"))
    _, step, _, _, where = max(carried, key=lambda c: c[1])
    if step > MAX_WHEEL_QUANTUM_RAD_S:
        found.append(Problem(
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
            found.append(Problem(
                f"wheels.w{n}.gear_ratio",
                f"gear ratio {wheel.gear_ratio:g} at {limit:g} rad/s at the wheel "
                f"(limits.wheel_speed_limit_rad_s) turns the {cpr} counts/rev encoder "
                f"{counts:.0f} counts per {cycle_s * 1e3:g} ms {msg_name} cycle, not below the "
                f"{half_wrap} that W{n}_Position ({pos.length} bits, wrapping) can tell apart"))
    return found
