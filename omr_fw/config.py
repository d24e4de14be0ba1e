"""The robot-and-mission configuration: one TOML file, defaults = the paper at a 100 Hz loop.

One source of truth for geometry, wheel mounting, limits, trajectory, controller and bus settings.
Every key is typed and bounded (:mod:`omr_fw.schema`); contradictions between keys, and with the
DBC, the tables and the plant, are found by :func:`omr_fw.config_check.problems`.

Wheel numbering is the paper's (eq. 1): 1 = rear-left, 2 = rear-right, 3 = front-right,
4 = front-left for rollers in the X arrangement. A motor mounted mirrored is fixed with
``direction = -1`` in its ``[wheels.wN]`` table, not in code.

``controller.design`` (``paper``, the default, or ``improved``) is a preset: the design's
feature keys left automatic (None) are resolved by :func:`effective`, and ``controller.zeta``
takes the design's value when left out (:data:`DESIGN_PRESETS`). Each feature stays a key of its
own, so a user can also mix (the paper's gains with a speed profile, say).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from omr_fw.errors import ConfigError
from omr_fw.protocol.cia402.profiles import PROFILES as CIA402_PROFILES
from omr_fw.protocol.cia402.profiles import ZLAC8015D
from omr_fw.protocol.cia402.units import VELOCITY_UNITS as CIA402_VELOCITY_UNITS
from omr_fw.protocol.motor_link import MOTOR_PROTOCOLS
from omr_fw.protocol.odrive.dbc_source import FIRMWARES as ODRIVE_FIRMWARES
from omr_fw.schema import (
    apply_overrides,
    build_section,
    load_toml,
    safety_bounds,
    spec,
    to_toml,
)

CORNERS = ("rear-left", "rear-right", "front-right", "front-left")

#: Table 1 of the paper: the 14 control points A1..A14 of the degree-13 Bézier curve [m].
PAPER_CONTROL_POINTS_M: tuple[tuple[float, float], ...] = (
    (0.0, 0.0), (6.5, 0.0), (6.5, 5.0), (3.0, 5.0), (3.0, 8.0), (6.5, 8.0), (6.5, 13.0),
    (-6.5, 13.0), (-6.5, 8.0), (-3.0, 8.0), (-3.0, 5.0), (-6.5, 5.0), (-6.5, 0.0), (0.0, 0.0),
)


@dataclass(frozen=True)
class RobotConfig:
    """Geometry of the paper's robot (eq. 1): r, L (x-distance of axles), d (y-distance)."""

    wheel_radius_m: float = spec(0.030, "m", "wheel radius r", gt=0.0)
    wheelbase_m: float = spec(0.316, "m", "L: distance between front and rear axles", gt=0.0)
    track_width_m: float = spec(0.270, "m", "d: distance between left and right wheels", gt=0.0)
    encoder_counts_per_rev: int = spec(4096, "counts/rev", "encoder resolution at the motor "
                                       "shaft", gt=0, le=1 << 24)


@dataclass(frozen=True)
class WheelConfig:
    """Mounting of one wheel: its corner, the sign of its motor and the gear between them."""

    corner: str = spec("rear-left", "", "corner of the robot", choices=CORNERS)
    direction: int = spec(1, "", "+1, or -1 for a motor mounted mirrored")
    gear_ratio: float = spec(1.0, "", "motor shaft turns per wheel turn", gt=0.0)

    def __post_init__(self) -> None:
        if self.direction not in (1, -1):
            raise ConfigError(f"direction must be 1 or -1, got {self.direction}")


@dataclass(frozen=True)
class WheelsConfig:
    """The four wheels in the paper's numbering."""

    w1: WheelConfig = WheelConfig(corner="rear-left")
    w2: WheelConfig = WheelConfig(corner="rear-right")
    w3: WheelConfig = WheelConfig(corner="front-right")
    w4: WheelConfig = WheelConfig(corner="front-left")

    def __post_init__(self) -> None:
        corners = [w.corner for w in self.as_tuple()]
        if sorted(corners) != sorted(CORNERS):
            raise ConfigError(
                f"each corner must be used by exactly one wheel, got {', '.join(corners)}")

    def as_tuple(self) -> tuple[WheelConfig, WheelConfig, WheelConfig, WheelConfig]:
        """Wheels 1..4 in order."""
        return (self.w1, self.w2, self.w3, self.w4)


@dataclass(frozen=True)
class LimitsConfig:
    """Physical limits the firmware respects."""

    wheel_speed_limit_rad_s: float = spec(30.0, "rad/s", "largest wheel speed commanded; all "
                                          "four are scaled together above it", gt=0.0)
    wheel_accel_limit_rad_s2: float = spec(60.0, "rad/s^2", "wheel acceleration the motors "
                                           "can deliver (used by speed profiles)", gt=0.0)
    setpoint_accel_limit_rad_s2: float = spec(0.0, "rad/s^2", "rate limit on commanded wheel "
                                              "speed; 0 = off (the paper's design)", ge=0.0)


#: The controller designs ``controller.design`` selects (see :func:`effective`).
DESIGNS = ("paper", "improved")
#: How the robot's heading is chosen along the path (``trajectory.heading_mode``).
HEADING_MODES = ("tangent", "constant", "scheduled")
#: How the curve parameter maps to time (``trajectory.time_scaling``).
TIME_SCALINGS = ("uniform", "profile")


#: Most control points of the trajectory's Bézier curve. Evaluating a curve of degree n costs
#: O(n²) (de Casteljau's convex combinations, kept for their rounding, see
#: :mod:`omr_fw.trajectory.bezier`), so the bake's time grows with the square of the count:
#: 64 points bake in about 1.3 s at 100 Hz, 2000 would take many minutes. The paper's path has
#: 14; a longer path is better split into missions than drawn as one curve of high degree.
MAX_CONTROL_POINTS = 64
#: Most knots of ``trajectory.heading_schedule``.
MAX_HEADING_KNOTS = 1000
#: Most segments of ``trajectory.segments_m`` (each up to MAX_CONTROL_POINTS points); the bake
#: evaluates the segments one after another, so its time grows with their number.
MAX_SEGMENTS = 500
#: Most ``trajectory.waypoints`` (a spline of one cubic segment per pair of neighbours).
MAX_WAYPOINTS = 500
#: A stop's wait in ``trajectory.waypoints`` that is "host": the loop holds at the stop until
#: the host sends Resume. The file says ``"host"`` (:func:`config_from_dict` turns it into this
#: number, and refuses any other negative wait); in memory it is this one negative value.
HOST_WAIT = -1.0
#: The word a waypoint's wait (TOML row, CSV ``wait_s`` cell) gives for :data:`HOST_WAIT`.
HOST_WAIT_WORD = "host"


@dataclass(frozen=True)
class TrajectoryConfig:
    """The reference path: a Bézier curve, the robot's heading along it and how it is timed."""

    control_points_m: tuple[tuple[float, float], ...] = spec(
        PAPER_CONTROL_POINTS_M, "m", "Bézier control points [[x, y], ...] (Table 1)")
    segments_m: tuple[tuple[tuple[float, float], ...], ...] = spec(
        (), "m", "a composite path instead of control_points_m: Bézier segments [[[x, y], ...], "
        "...] of any degree, each starting where the previous one ends (C0) in the direction "
        "it ends (G1); a curvature jump at a join needs the speed profile (docs/paths.md)")
    waypoints: tuple[tuple[float, ...], ...] = spec(
        (), "m", "a path through points instead of control_points_m: [[x, y], ...] fitted by a "
        "C2 cubic spline; a row [x, y, wait_s] is a stop: the robot comes to rest there and "
        "waits wait_s (0 = none), or with [x, y, \"host\"] until the host sends Resume; "
        "first = last point closes the loop (docs/paths.md)")
    waypoints_file: str = spec("", "", "a CSV file of waypoints (columns x_m, y_m and "
                               "optionally stop, wait_s: seconds or host), relative to the "
                               "configuration file; read when the configuration loads")
    waypoint_headings_deg: tuple[tuple[float, float], ...] = spec(
        (), "", "[[waypoint number, heading deg], ...]: the robot's heading at these waypoints "
        "(numbered from 1, increasing), blended between them as heading_schedule is; needs "
        "heading_mode = \"scheduled\" in place of heading_schedule (a CSV file's heading_deg "
        "column fills it)")
    speed_limit_m_s: float = spec(0.6, "m/s", "Vdmax: largest path speed", gt=0.0)
    heading_mode: str = spec("tangent", "", "tangent: face along the path (the paper's eq. 15); "
                             "constant: keep trajectory.heading_deg while driving the path "
                             "(Vyd != 0); scheduled: follow trajectory.heading_schedule",
                             choices=HEADING_MODES)
    heading_deg: float | None = spec(None, "deg", "the heading of heading_mode = constant, "
                                     "counter-clockwise from +x; automatic = the path's tangent "
                                     "at its start")
    heading_schedule: tuple[tuple[float, float], ...] = spec(
        (), "", "heading_mode = scheduled: [[path fraction, heading deg], ...], the fraction of "
        "the path's length from 0 to 1, increasing; blended by smoothstep between knots (the "
        "yaw rate is continuous and zero at each knot), held before the first and after the "
        "last; headings are not wrapped (0 then 350 turns 350° counter-clockwise)")
    time_scaling: str | None = spec(None, "", "uniform: u = t/T, the paper's (starts and ends "
                                    "at speed); profile: from rest to rest within the speed, "
                                    "acceleration and wheel limits; automatic = the design's",
                                    choices=TIME_SCALINGS)
    accel_limit_m_s2: float = spec(0.5, "m/s^2", "profile: largest tangential acceleration",
                                   gt=0.0)
    decel_limit_m_s2: float = spec(0.5, "m/s^2", "profile: largest tangential deceleration",
                                   gt=0.0)
    lateral_accel_limit_m_s2: float = spec(0.5, "m/s^2", "profile: largest lateral "
                                           "(centripetal) acceleration V²κ", gt=0.0)

    def __post_init__(self) -> None:
        if len(self.control_points_m) < 2:
            raise ConfigError(
                f"need at least two control points, got {len(self.control_points_m)}")
        if len(self.control_points_m) > MAX_CONTROL_POINTS:
            raise ConfigError(
                f"at most {MAX_CONTROL_POINTS} control points (a Bézier curve of degree "
                f"{MAX_CONTROL_POINTS - 1}), got {len(self.control_points_m)}")
        self._check_path_source()
        if len(self.heading_schedule) > MAX_HEADING_KNOTS:
            raise ConfigError(f"heading_schedule: at most {MAX_HEADING_KNOTS} knots, got "
                              f"{len(self.heading_schedule)}")
        previous = -math.inf
        for i, (fraction, _) in enumerate(self.heading_schedule):
            if not 0.0 <= fraction <= 1.0:
                raise ConfigError(f"heading_schedule knot {i}: the path fraction must be in "
                                  f"[0, 1], got {fraction:g}")
            if not fraction > previous:
                raise ConfigError(f"heading_schedule knot {i}: path fractions must increase, "
                                  f"got {fraction:g} after {previous:g}")
            previous = fraction
        file_unread = bool(self.waypoints_file) and not self.waypoints  # its headings may come
        if self.heading_mode == "scheduled" and not self.heading_schedule and \
                not self.waypoint_headings_deg and not file_unread:
            raise ConfigError("heading_mode = \"scheduled\" needs at least one [fraction, "
                              "deg] knot in heading_schedule")

    def _check_path_source(self) -> None:
        """One way of giving the path, and its sizes (the geometry is checked by the bake)."""
        given = [name for name, on in (
            ("control_points_m", self.control_points_m != PAPER_CONTROL_POINTS_M),
            ("segments_m", bool(self.segments_m)),
            ("waypoints", bool(self.waypoints) and not self.waypoints_file),
            ("waypoints_file", bool(self.waypoints_file))) if on]
        if len(given) > 1:
            raise ConfigError(f"give the path one way, got {' and '.join(given)}")
        if len(self.segments_m) > MAX_SEGMENTS:
            raise ConfigError(f"segments_m: at most {MAX_SEGMENTS} segments, got "
                              f"{len(self.segments_m)}")
        for i, seg in enumerate(self.segments_m):
            if not 2 <= len(seg) <= MAX_CONTROL_POINTS:
                raise ConfigError(f"segments_m segment {i + 1}: 2 to {MAX_CONTROL_POINTS} "
                                  f"control points, got {len(seg)}")
        if self.waypoints and len(self.waypoints) < 2:
            raise ConfigError(f"waypoints: need at least two, got {len(self.waypoints)}")
        if len(self.waypoints) > MAX_WAYPOINTS:
            raise ConfigError(f"waypoints: at most {MAX_WAYPOINTS}, got {len(self.waypoints)}")
        for i, row in enumerate(self.waypoints):
            if len(row) not in (2, 3):
                raise ConfigError(f"waypoint {i + 1}: expected [x, y] or [x, y, wait_s], got "
                                  f"{len(row)} numbers")
            if len(row) == 3 and not (row[2] >= 0.0 or row[2] == HOST_WAIT):
                raise ConfigError(f"waypoint {i + 1}: the wait must be at least 0 s or "
                                  f"\"{HOST_WAIT_WORD}\", got {row[2]:g}")
        self._check_waypoint_headings()

    def _check_waypoint_headings(self) -> None:
        if not self.waypoint_headings_deg:
            return
        if not self.waypoints and not self.waypoints_file:
            raise ConfigError("waypoint_headings_deg needs waypoints or a waypoints_file")
        if self.heading_mode != "scheduled" or self.heading_schedule:
            raise ConfigError("waypoint_headings_deg needs heading_mode = \"scheduled\" and "
                              "no heading_schedule (the waypoints' headings are the schedule)")
        previous = 0.0
        for number, _ in self.waypoint_headings_deg:
            if number != int(number) or not number > previous or (
                    self.waypoints and number > len(self.waypoints)):
                raise ConfigError(f"waypoint_headings_deg: waypoint numbers must be whole, "
                                  f"increasing and from 1 to {len(self.waypoints) or 'the last'}"
                                  f", got {number:g}")
            previous = number


#: Slowest loop rate [Hz]: below it a tick is longer than the safety bound of every watchdog.
MIN_RATE_HZ = 1.0
#: Fastest loop rate [Hz].
MAX_RATE_HZ = 10000.0


@dataclass(frozen=True)
class ControllerConfig:
    """The LTV state-feedback controller (eqs. 9, 18-20) and its loop.

    ``design`` is a preset: the keys left automatic (None) follow it (:func:`effective`), and
    ``zeta``, which everything reads as a number, takes the design's value when the file and
    the overrides leave it out (:func:`config_from_dict`; :func:`with_design` in code).
    """

    rate_hz: float = spec(100.0, "Hz", "control loop rate (1 Hz up to 10 kHz)", ge=MIN_RATE_HZ,
                          le=MAX_RATE_HZ)
    design: str = spec("paper", "", "paper: the paper's design, reproduced; improved: a speed "
                       "profile from rest, lag and pose-delay compensation, gains that "
                       "correct at any speed; the keys left automatic follow it",
                       choices=DESIGNS)
    zeta: float = spec(0.19, "", "damping ratio ζ of the closed-loop error poles (when left "
                       "out: 0.19 in the paper design, 1.0 in the improved one)", gt=0.0)
    g: float = spec(3e-5, "1/m^2", "gain scale g in ωn = sqrt(Ωd² + g V²)",
                    gt=0.0)
    gain_fallback: str = spec("none", "", "where eq. 19's radicand is negative: none = refuse "
                              "to bake; critical = K1 = K2 = ζωn", choices=("none", "critical"))
    feedforward: str = spec("rotated", "", "rotated: the paper's input u = Q(e_φ) q̇_d − q̇ "
                            "(eqs. 6, 8), feedforward turned by the heading error; linear: "
                            "its first-order form Vxd + K1 e_xr", choices=("rotated", "linear"))
    omega_n_floor_1_s: float | None = spec(
        None, "1/s", "lower bound on ωn, so the gains correct at standstill and on straight "
        "segments (eq. 19 in its general form, K1 K2 = ωn² − Ωd²); automatic: 0 in the paper "
        "design, 4 in the improved one (chosen with omr-fw tune on the default plant)",
        ge=0.0)
    lag_compensation_s: float | None = spec(
        None, "s", "time constant τ of the motors' speed loops that the feedforward "
        "compensates (w + τ dw/dt, baked); automatic: 0 in the paper design, 0.05 in the "
        "improved one (an assumption: measure your motors)", ge=0.0, le=1.0)
    pose_delay_s: float | None = spec(
        None, "s", "known delay of the pose estimate: the error is taken against the "
        "reference that long ago (baked); automatic: 0 in the paper design; in the improved "
        "one 0.01 with pose.source = pose_frame (an assumption: measure your pose source), 0 "
        "with odometry or both (their estimate is already current)", ge=0.0, le=1.0)
    hold_compensation: bool | None = spec(
        None, "", "take the feedforward half a period ahead, the zero-order hold's mean delay "
        "(baked); automatic: off in the paper design, on in the improved one")


@dataclass(frozen=True)
class PoseConfig:
    """Where the firmware's pose estimate comes from, and how much it trusts it."""

    source: str = spec("pose_frame", "", "pose_frame, odometry (from wheel feedback) or both",
                       choices=("pose_frame", "odometry", "both"))
    jump_margin_m: float = spec(0.01, "m", "margin for pose noise above the largest physically "
                                "possible motion in one tick", ge=0.0, safe_le=1.0)
    jump_margin_deg: float = spec(2.0, "deg", "the same margin for the heading", ge=0.0,
                                  safe_le=45.0)
    max_age_s: float = spec(0.05, "s", "largest sample age (Pose_Age) the pose source may "
                            "report; older samples are rejected and counted, so a source that "
                            "only sends those times out (PoseTimeout)", gt=0.0, safe_le=0.5)


#: Safety bound of every watchdog [s]: freshness and command timeouts, the time a monitor
#: waits before its fault, set or automatic. Beyond it the robot drives blind for longer than
#: a stop takes to matter (at the default 0.6 m/s, 1.2 m); ``[unsafe] allow`` lifts it by key.
MAX_WATCHDOG_S = 2.0


@dataclass(frozen=True)
class TimeoutsConfig:
    """Freshness and command timeouts; unset = automatic (see :func:`resolve_timeouts`)."""

    loop_periods: int = spec(5, "ticks", "automatic freshness timeouts are at least this many "
                             "loop periods", ge=1, le=1000)
    pose_timeout_s: float | None = spec(None, "s", "pose older than this is stale", gt=0.0,
                                        safe_le=MAX_WATCHDOG_S)
    feedback_timeout_s: float | None = spec(None, "s", "wheel feedback older than this is "
                                            "stale", gt=0.0, safe_le=MAX_WATCHDOG_S)
    motor_cmd_timeout_s: float | None = spec(None, "s", "motor controllers stop by themselves "
                                             "when no valid set arrives for this long", gt=0.0,
                                             safe_le=MAX_WATCHDOG_S)


#: The motors' command timeout is never automatically set below this [s].
MOTOR_CMD_TIMEOUT_FLOOR_S = 0.1
#: Automatic motor command timeout in loop periods (when longer than the floor).
MOTOR_CMD_TIMEOUT_PERIODS = 10




def motor_cmd_timeout_s(set_s: float | None, rate_hz: float) -> float:
    """The motors' command timeout [s]: ``set_s`` when set, else automatic.

    Automatic is the larger of :data:`MOTOR_CMD_TIMEOUT_PERIODS` loop periods and
    :data:`MOTOR_CMD_TIMEOUT_FLOOR_S`: one late setpoint set must not stop the motors at a fast
    loop, and at a slow one the motors must still stop within a few periods.
    """
    if set_s is not None:
        return set_s
    return max(MOTOR_CMD_TIMEOUT_PERIODS / rate_hz, MOTOR_CMD_TIMEOUT_FLOOR_S)


@dataclass(frozen=True)
class StartConfig:
    """How close to the trajectory's start pose the robot must be for Start to be accepted."""

    position_tolerance_m: float = spec(0.2, "m", "largest distance from the start point", gt=0.0,
                                       safe_le=1.0)
    heading_tolerance_deg: float = spec(10.0, "deg", "largest heading error at start", gt=0.0,
                                        safe_le=45.0)


@dataclass(frozen=True)
class BusConfig:
    """The CAN bus, python-can style; empty interface = python-can's config, else socketcan."""

    interface: str = spec("", "", "python-can interface (socketcan, slcan, virtual, ...)")
    channel: str = spec("vcan0", "", "python-can channel (vcan0, can0, /dev/ttyACM0, ...)")
    bitrate: int = spec(500000, "bit/s", "CAN bitrate (classic CAN)", gt=0, le=1000000)
    dbc: str = spec("", "", "a DBC file other than the shipped dbc/omr.dbc (path); needs "
                    "dbc_sha256; empty = the shipped one")
    dbc_sha256: str = spec("", "", "SHA-256 (hex) the DBC in use must have; required with dbc")


@dataclass(frozen=True)
class MotorsConfig:
    """The motor controllers' protocol on the bus (a backend of ``omr_fw.protocol.motor_link``)."""

    protocol: str = spec(MOTOR_PROTOCOLS[0], "", "how the firmware talks to the motor "
                         "controllers: setpoint, enable and feedback frames",
                         choices=MOTOR_PROTOCOLS)
    node_ids: tuple[int, int, int, int] = spec(
        (1, 2, 3, 4), "", "odrive: CAN Simple node ID of wheel 1..4's axis (0..63); node 0 "
        "would share IDs with HostCommand, so the default numbers the wheels", ge=0, le=63)
    odrive_firmware: str = spec(ODRIVE_FIRMWARES[0], "", "odrive: the drives' firmware line "
                                "(0.6: ODrive Pro, S1, Micro; 0.5: ODrive v3.x), which selects "
                                "the CAN Simple DBC", choices=ODRIVE_FIRMWARES)
    odrive_input_mode: str = spec("passthrough", "", "odrive: input mode set when arming "
                                  "(vel_ramp ramps at the drive's vel_ramp_rate)",
                                  choices=("passthrough", "vel_ramp"))
    cia402_node_ids: tuple[int, int, int, int] = spec(
        (1, 2, 3, 4), "", "cia402: CANopen node ID of wheel 1..4's drive (1..127); a "
        "zlac8015d node drives two wheels, the first listed on its left axis", ge=1, le=127)
    cia402_profiles: tuple[str, str, str, str] = spec(
        ("generic",) * 4, "", "cia402: drive profile of wheel 1..4 (generic: one axis per "
        "node; zlac8015d: two axes per node)")
    cia402_velocity_unit: str = spec("rpm", "", "cia402 generic drives: unit of 0x60FF and "
                                     "0x606C (motor r/min, 0.1 r/min, or user units)",
                                     choices=CIA402_VELOCITY_UNITS)
    cia402_units_per_rpm: float = spec(1.0, "units/rpm", "cia402 generic drives with the user "
                                       "unit: velocity units per motor r/min (the drive's "
                                       "factor group)", gt=0.0, le=1e9)
    cia402_profile_accel: int = spec(0, "", "cia402: 0x6083/0x6084 as written, in the drive's "
                                     "units (generic: velocity units/s; zlac8015d: ms); 0 = "
                                     "the drive's own (generic) or 100 ms (zlac8015d)",
                                     ge=0, le=0xFFFFFFFF)
    cia402_master_node_id: int = spec(127, "", "cia402: this firmware's node ID (its "
                                      "heartbeat is 0x700 + it)", ge=1, le=127)
    cia402_heartbeat_ms: int = spec(100, "ms", "cia402: heartbeat period of the firmware "
                                    "and of every drive (0x1017)", gt=0, le=10000)
    cia402_heartbeat_timeout_ms: int = spec(300, "ms", "cia402: a drive stops after this "
                                            "long without the firmware's heartbeat (0x1016), "
                                            "and a drive heartbeat this old is lost",
                                            gt=0, le=65535)
    cia402_sdo_timeout_ms: int = spec(300, "ms", "cia402: how long the start-up waits for "
                                      "each SDO answer of a drive", gt=0, le=10000)

    def __post_init__(self) -> None:
        if len(set(self.node_ids)) != len(self.node_ids):
            raise ConfigError(f"each wheel needs its own node ID, got {list(self.node_ids)}",
                              "motors.node_ids")
        check_cia402_drives(self.cia402_node_ids, self.cia402_profiles,
                            self.cia402_master_node_id)
        if self.cia402_heartbeat_timeout_ms <= self.cia402_heartbeat_ms:
            raise ConfigError(f"must be longer than cia402_heartbeat_ms "
                              f"({self.cia402_heartbeat_ms} ms), got "
                              f"{self.cia402_heartbeat_timeout_ms}",
                              "motors.cia402_heartbeat_timeout_ms")


def check_cia402_drives(node_ids: tuple[int, ...], profiles: tuple[str, ...],
                        master_node_id: int) -> None:
    """ConfigError unless every wheel's drive is consistent.

    A known profile per wheel; a generic node drives one wheel, a zlac8015d node exactly two
    (both listed as zlac8015d); the firmware's node ID is none of the drives'.
    """
    for i, p in enumerate(profiles):
        if p not in CIA402_PROFILES:
            raise ConfigError(f"wheel {i + 1}: unknown profile {p!r} (known: "
                              f"{', '.join(CIA402_PROFILES)})", "motors.cia402_profiles")
    for n in dict.fromkeys(node_ids):
        wheels = [i for i, m in enumerate(node_ids) if m == n]
        kinds = {profiles[i] for i in wheels}
        names = ", ".join(str(i + 1) for i in wheels)
        if len(kinds) > 1:
            raise ConfigError(f"node {n} drives wheels {names} with different profiles",
                              "motors.cia402_profiles")
        need = 2 if kinds == {ZLAC8015D} else 1
        if len(wheels) != need:
            raise ConfigError(f"node {n} ({kinds.pop()}) drives {need} wheel(s), got wheels "
                              f"{names}", "motors.cia402_node_ids")
    if master_node_id in node_ids:
        raise ConfigError(f"the firmware's node ID {master_node_id} is a drive's too",
                          "motors.cia402_master_node_id")


@dataclass(frozen=True)
class MonitorConfig:
    """Fault monitors of the running firmware and the host link's protection.

    Speeds are wheel speeds as on the bus, whatever the gear; the prediction a wheel is compared
    with is its command through ``limits.wheel_accel_limit_rad_s2`` (see
    ``omr_fw.runtime.monitors``).
    """

    runaway_tolerance_rad_s: float = spec(5.0, "rad/s", "a wheel measured this much faster "
                                          "than commanded (or turning while disabled) runs "
                                          "away; this much slower is stuck (MotorFault)",
                                          gt=0.0, safe_le=30.0)
    runaway_time_s: float = spec(0.2, "s", "for this long before it is a MotorRunaway (or "
                                 "MotorFault) fault", gt=0.0, safe_le=MAX_WATCHDOG_S)
    slip_tolerance_m_s: float = spec(0.05, "m/s", "wheel odometry and pose velocities "
                                     "disagreeing by more than this is slip", gt=0.0,
                                     safe_le=1.0)
    slip_time_s: float = spec(0.5, "s", "for this long before it is a WheelSlip fault",
                              gt=0.0, safe_le=MAX_WATCHDOG_S)
    send_error_ticks: int = spec(3, "ticks", "consecutive ticks with a failed send before a "
                                 "SendError fault (and at most 2 s of them at the loop rate)",
                                 gt=0, le=1_000_000, safe_le=100)
    host_command_interval_s: float = spec(0.1, "s", "a Start, StartAtStartPose, Resume, "
                                          "GoToStart or Reset closer than this to the previous "
                                          "one is dropped (Stop, EmergencyStop, Pause and "
                                          "Heartbeat never are)", ge=0.0, le=60.0)
    host_heartbeat_timeout_s: float = spec(0.0, "s", "while arming, running or stopping, no "
                                           "valid host frame for this long is a HostTimeout "
                                           "fault; 0 = not required", ge=0.0,
                                           safe_le=MAX_WATCHDOG_S)
    path_tolerance_m: float = spec(0.3, "m", "a tracking error (estimate against the "
                                   "reference) larger than this while running, for "
                                   "path_tolerance_time_s, is a PathTolerance fault; above the "
                                   "start tolerance, about 3x the paper design's largest error "
                                   "on the default plant (0.107 m)", gt=0.0, le=100.0,
                                   safe_le=1.0)
    path_tolerance_deg: float = spec(15.0, "deg", "the same for the heading error (the paper "
                                     "design's largest on the default plant: 1.4°)", gt=0.0,
                                     le=180.0, safe_le=45.0)
    path_tolerance_time_s: float = spec(0.5, "s", "how long the error may stay beyond a path "
                                        "tolerance before the fault", gt=0.0, le=60.0,
                                        safe_le=MAX_WATCHDOG_S)
    fault_hold_s: float = spec(2.0, "s", "after a fault or an emergency stop, a Reset sooner "
                               "than this is ignored (and counted): the robot stays latched "
                               "long enough for a person to see it", ge=0.0, le=600.0)
    start_after_reset_s: float = spec(1.0, "s", "after a Reset that cleared a fault or an "
                                      "emergency stop, a Start sooner than this is refused "
                                      "TooSoonAfterReset; the Start must be sent after the "
                                      "Reset", ge=0.0, le=600.0)


#: Most ticks the black box keeps: 21 doubles a tick, so about 34 MB (20 s at 10 kHz).
BLACKBOX_MAX_ROWS = 200_000


@dataclass(frozen=True)
class RuntimeConfig:
    """How the loop runs on the target: deployment options, black box, arming."""

    realtime_priority: int = spec(0, "", "SCHED_FIFO priority 1..49 (from 50, the priority "
                                  "of PREEMPT_RT's interrupt threads, the loop can starve "
                                  "them); 0 = normal scheduling", ge=0, le=99, safe_le=49)
    cpu_affinity: tuple[int, ...] = spec((), "", "CPUs the loop may run on; [] = any", ge=0,
                                         le=4095)
    gc_freeze: bool = spec(default=True, unit="",
                           doc="gc.freeze() after start-up (fewer collector pauses)")
    mlockall: bool = spec(default=False, unit="",
                          doc="lock all memory (no page faults in the loop)")
    blackbox_s: float = spec(10.0, "s", "seconds of ticks the black box keeps (preallocated: "
                             f"at most {BLACKBOX_MAX_ROWS} ticks at the loop rate)", gt=0.0,
                             le=3600.0)
    blackbox_dir: str = spec("blackbox", "", "where black-box files are written on fault and "
                             "exit")
    arming_timeout_s: float = spec(1.0, "s", "how long Start waits for all motors to report "
                                   "Enabled", gt=0.0, safe_le=10.0)
    max_frames_per_tick: int = spec(256, "frames", "receive calls per tick at most: frames, and a "
                                    "serial adapter's answer lines "
                                    "(a flood cannot starve the loop)", gt=0, le=65536)
    max_backlog_s: float = spec(0.0, "s", "longest time the drain may end with frames still "
                                "queued (max_frames_per_tick reached) before pose and feedback "
                                "count as stale (frames that waited in the queue look fresh by "
                                "their receive tick); 0 = the shorter freshness timeout, the "
                                "silence the loop tolerates too", ge=0.0, le=10.0,
                                safe_le=MAX_WATCHDOG_S)


#: Safety bound of ``drive.velocity_timeout_s`` [s]: a teleop host that went silent may keep
#: the robot moving for this long at most before the controlled stop begins.
MAX_VELOCITY_TIMEOUT_S = 0.5


@dataclass(frozen=True)
class DriveConfig:
    """Velocity mode: a host drives the robot with HostVelocity frames (teleop, a planner).

    Off by default: a firmware that runs missions only takes no motion from a host but its
    command codes. The limits apply to what the host asks for; the wheels are then saturated
    jointly at ``limits.wheel_speed_limit_rad_s`` and ramped at
    ``limits.wheel_accel_limit_rad_s2`` like a mission's setpoints.
    """

    velocity_mode: bool = spec(default=False, unit="",
                               doc="accept HostVelocity frames (a host may move the robot)")
    velocity_timeout_s: float = spec(0.2, "s", "deadman: no HostVelocity frame for this long "
                                     "is a controlled stop (not a fault)", gt=0.0,
                                     safe_le=MAX_VELOCITY_TIMEOUT_S)
    max_speed_m_s: float = spec(0.3, "m/s", "largest translational speed |(vx, vy)| a host "
                                "may command; faster requests are scaled down", gt=0.0, le=3.0)
    max_omega_rad_s: float = spec(1.0, "rad/s", "largest yaw rate a host may command", gt=0.0,
                                  le=6.5)
    accel_m_s2: float = spec(0.5, "m/s^2", "translational acceleration toward the commanded "
                             "velocity", gt=0.0, le=10.0)
    alpha_rad_s2: float = spec(2.0, "rad/s^2", "yaw acceleration toward the commanded yaw rate",
                               gt=0.0, le=50.0)


@dataclass(frozen=True)
class GoToStartConfig:
    """Go to start: a GoToStart host command drives the robot to the mission's start pose.

    Off by default, like velocity mode: with it a host frame moves the robot. It moves only
    from IDLE or FINISHED, with a pose source (not odometry: that cannot know where the start
    is from where it stands), at most ``max_distance_m`` from the start, at these low limits
    and through the mission's joint wheel saturation (:mod:`omr_fw.runtime.go_to_start`).
    """

    enabled: bool = spec(default=False, unit="",
                         doc="accept GoToStart (a host may move the robot to the start)")
    max_distance_m: float = spec(2.0, "m", "refuse GoToStart (StartTooFar) when the start is "
                                 "farther than this", gt=0.0, le=20.0)
    speed_m_s: float = spec(0.1, "m/s", "largest translational speed on the way", gt=0.0,
                            le=1.0)
    omega_rad_s: float = spec(0.3, "rad/s", "largest yaw rate on the way", gt=0.0, le=3.0)
    accel_m_s2: float = spec(0.2, "m/s^2", "translational acceleration and deceleration",
                             gt=0.0, le=5.0)
    alpha_rad_s2: float = spec(0.5, "rad/s^2", "yaw acceleration and deceleration", gt=0.0,
                               le=20.0)
    gain_1_s: float = spec(1.0, "1/s", "proportional gain on the position and heading errors",
                           gt=0.0, le=10.0)
    arrive_tolerance_m: float = spec(0.002, "m", "arrived: this close to the start point "
                                     "(at most start.position_tolerance_m)", gt=0.0, le=1.0)
    arrive_tolerance_deg: float = spec(0.1, "deg", "arrived: this close to the start heading "
                                       "(at most start.heading_tolerance_deg)", gt=0.0, le=45.0)


@dataclass(frozen=True)
class UnsafeConfig:
    """Safety bounds lifted by name: the one place a configuration goes beyond them.

    A monitor's timeout, count or tolerance beyond its safety bound (``safe_le`` in
    :mod:`omr_fw.schema`) switches it off in effect; such a value is refused unless its dotted
    key is listed here, and ``omr-fw run`` names every lifted bound in its start-up report.
    """

    allow: tuple[str, ...] = spec((), "", "dotted keys whose safety bound is lifted, e.g. "
                                  "[\"timeouts.pose_timeout_s\"]; automatic timeouts resolved "
                                  "from the DBC's cycle times fall under their key")


@dataclass(frozen=True)
class Config:
    """A robot and a mission. ``Config()`` is exactly the paper at a 100 Hz loop."""

    robot: RobotConfig = RobotConfig()
    wheels: WheelsConfig = WheelsConfig()
    limits: LimitsConfig = LimitsConfig()
    trajectory: TrajectoryConfig = TrajectoryConfig()
    controller: ControllerConfig = ControllerConfig()
    pose: PoseConfig = PoseConfig()
    timeouts: TimeoutsConfig = TimeoutsConfig()
    start: StartConfig = StartConfig()
    bus: BusConfig = BusConfig()
    motors: MotorsConfig = MotorsConfig()
    monitor: MonitorConfig = MonitorConfig()
    runtime: RuntimeConfig = RuntimeConfig()
    drive: DriveConfig = DriveConfig()
    go_to_start: GoToStartConfig = GoToStartConfig()
    unsafe: UnsafeConfig = UnsafeConfig()

    @property
    def period_s(self) -> float:
        """Loop period Ts [s]."""
        return 1.0 / self.controller.rate_hz


@dataclass(frozen=True)
class SourceCycles:
    """Cycle times of what the firmware watches [s]; they come from the DBC."""

    pose_s: float
    feedback_s: float


@dataclass(frozen=True)
class Timeouts:
    """Timeouts in force, in seconds and in loop ticks (the loop counts ticks, not seconds)."""

    pose_s: float
    feedback_s: float
    motor_cmd_s: float
    pose_ticks: int
    feedback_ticks: int


def resolve_timeouts(cfg: Config, cycles: SourceCycles) -> Timeouts:
    """Fill automatic timeouts so they make sense at any loop rate.

    A freshness timeout defaults to the larger of ``loop_periods`` loop periods and three cycles
    of its source plus the source's age allowance: pose and feedback arrive on their own cycle,
    not the loop's, so at 1 kHz five loop periods would be shorter than one feedback cycle.
    The motors' command timeout is :func:`motor_cmd_timeout_s`.
    """
    ts = cfg.period_s
    t = cfg.timeouts
    pose_s = t.pose_timeout_s if t.pose_timeout_s is not None else max(
        t.loop_periods * ts, 3 * cycles.pose_s + cfg.pose.max_age_s)
    fb_s = t.feedback_timeout_s if t.feedback_timeout_s is not None else max(
        t.loop_periods * ts, 3 * cycles.feedback_s)
    motor_s = motor_cmd_timeout_s(t.motor_cmd_timeout_s, cfg.controller.rate_hz)
    return Timeouts(pose_s=pose_s, feedback_s=fb_s, motor_cmd_s=motor_s,
                    pose_ticks=max(1, math.ceil(pose_s / ts - 1e-9)),
                    feedback_ticks=max(1, math.ceil(fb_s / ts - 1e-9)))


#: Keys whose value, when the file and the overrides leave them out, is the design's. They
#: stay plain numbers (everything reads them as such); the keys that are None when automatic
#: are resolved by :func:`effective` instead.
DESIGN_PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "paper": {"controller": {"zeta": 0.19}},
    "improved": {"controller": {"zeta": 1.0}},
}

#: The improved design's automatic values. The motor lag and the pose delay are assumptions
#: about the robot (they are the emulator's default plant, which the firmware cannot know):
#: set ``controller.lag_compensation_s`` and ``controller.pose_delay_s`` to what yours measure.
IMPROVED_OMEGA_N_FLOOR_1_S = 4.0
IMPROVED_LAG_COMPENSATION_S = 0.05
IMPROVED_POSE_DELAY_S = 0.01


@dataclass(frozen=True)
class Effective:
    """The design in force: every automatic key resolved (what the bake uses and records)."""

    design: str
    time_scaling: str
    omega_n_floor_1_s: float
    lag_compensation_s: float
    pose_delay_s: float
    hold_compensation: bool


def effective(cfg: Config) -> Effective:
    """Resolve the keys left automatic from ``controller.design``.

    The improved design's pose delay applies to the pose frame only: with ``odometry`` or
    ``both`` the estimator's pose is already current (``both`` carries the delayed sample
    forward by odometry), so compensating it again would be wrong.
    """
    ctl = cfg.controller
    improved = ctl.design == "improved"
    auto_delay = IMPROVED_POSE_DELAY_S if improved and cfg.pose.source == "pose_frame" else 0.0
    return Effective(
        design=ctl.design,
        time_scaling=_pick(cfg.trajectory.time_scaling, "profile" if improved else "uniform"),
        omega_n_floor_1_s=_pick(ctl.omega_n_floor_1_s,
                                IMPROVED_OMEGA_N_FLOOR_1_S if improved else 0.0),
        lag_compensation_s=_pick(ctl.lag_compensation_s,
                                 IMPROVED_LAG_COMPENSATION_S if improved else 0.0),
        pose_delay_s=_pick(ctl.pose_delay_s, auto_delay),
        hold_compensation=_pick(ctl.hold_compensation, improved),
    )


_T = TypeVar("_T")


def _pick(value: _T | None, automatic: _T) -> _T:
    return automatic if value is None else value


def with_design(cfg: Config, design: str) -> Config:
    """``cfg`` with ``controller.design`` switched to ``design``, for code (the CLI reloads).

    Preset keys (:data:`DESIGN_PRESETS`) still at the old design's value follow the new
    design; a value set to anything else is kept. Automatic keys follow by themselves.
    """
    if design not in DESIGN_PRESETS:
        raise ConfigError(f"must be one of {', '.join(DESIGNS)}, got {design!r}",
                          "controller.design")
    old = DESIGN_PRESETS[cfg.controller.design]
    new = DESIGN_PRESETS[design]
    out = replace(cfg, "controller", design=design)
    for section, keys in new.items():
        changes = {k: v for k, v in keys.items()
                   if getattr(getattr(cfg, section), k) == old.get(section, {}).get(k)}
        if changes:
            out = replace(out, section, **changes)
    return out


def config_from_dict(raw: dict[str, Any], source: str) -> Config:
    """Build and validate a :class:`Config` from parsed TOML; ``source`` names its origin.

    The design's preset values (:data:`DESIGN_PRESETS`) fill the keys the table leaves out;
    the ``[unsafe] allow`` list is read first, since it decides which values the other keys may
    take (:func:`unsafe_keys`).
    """
    controller = raw.get("controller", {})
    design = controller.get("design", "paper") if isinstance(controller, dict) else None
    # A bad design or a section that is not a table: build_section names the key and why.
    preset = DESIGN_PRESETS.get(design) if isinstance(design, str) else None
    if preset is not None:
        raw = dict(raw)
        for section, keys in preset.items():
            table = raw.get(section, {})
            if isinstance(table, dict):
                raw[section] = {**keys, **table}
    raw = _host_waits(raw, source)
    return build_section(Config, raw, source, unsafe=unsafe_keys(raw, source))


def _host_waits(raw: dict[str, Any], source: str) -> dict[str, Any]:
    """``trajectory.waypoints`` rows ``[x, y, "host"]`` with :data:`HOST_WAIT` in place.

    A negative wait written as a number is refused here: only the word says "wait for the
    host".
    """
    table = raw.get("trajectory")
    if not isinstance(table, dict) or not isinstance(table.get("waypoints"), list):
        return raw      # absent, or not a list: build_section names the key and the type
    out: list[Any] = []
    for i, row in enumerate(table["waypoints"]):
        wait = row[2] if isinstance(row, list) and len(row) == 3 else None
        if isinstance(wait, str):
            if wait != HOST_WAIT_WORD:
                raise ConfigError(f"the wait must be a number of seconds or "
                                  f"\"{HOST_WAIT_WORD}\", got {wait!r}",
                                  f"{source}: trajectory.waypoints[{i}]")
            out.append([row[0], row[1], HOST_WAIT])
            continue
        if isinstance(wait, (int, float)) and not isinstance(wait, bool) and wait < 0:
            raise ConfigError(f"the wait must be at least 0 s or \"{HOST_WAIT_WORD}\", got "
                              f"{wait:g}", f"{source}: trajectory.waypoints[{i}]")
        out.append(row)
    return {**raw, "trajectory": {**table, "waypoints": out}}


def unsafe_keys(raw: dict[str, Any], source: str) -> frozenset[str]:
    """The keys ``[unsafe] allow`` names, each checked to be a key with a safety bound."""
    table = raw.get("unsafe", {})
    allow = table.get("allow", ()) if isinstance(table, dict) else ()
    if not isinstance(allow, (list, tuple)):
        return frozenset()          # build_section names the key and the type it needs
    bounded = safety_bounds(Config)
    for i, key in enumerate(allow):
        if isinstance(key, str) and key not in bounded:
            raise ConfigError(f"{key!r} has no safety bound to lift (keys with one: "
                              f"{', '.join(sorted(bounded))})", f"{source}: unsafe.allow[{i}]")
    return frozenset(k for k in allow if isinstance(k, str))


def load_config(path: str | Path | None = None, overrides: list[str] | None = None,
                design: str | None = None) -> Config:
    """Load ``path`` (None = the paper's defaults) with ``SECTION.KEY=VALUE`` overrides.

    ``design`` (the ``--design`` flag) sets ``controller.design`` after the file and before
    the overrides. Overrides of the ``plant`` section are ignored here: the emulator's schema
    owns them.
    """
    raw: dict[str, Any] = load_toml(str(path)) if path is not None else {}
    where = str(path) if path is not None else "defaults"
    if design is not None:
        if design not in DESIGNS:
            raise ConfigError(f"must be one of {', '.join(DESIGNS)}, got {design!r}",
                              "--design")
        raw = apply_overrides(raw, [f"controller.design={design}"])
        where = f"{where} with --design"
    if overrides:
        raw = apply_overrides(raw, overrides, skip_first="plant")
        where = f"{where} with --set"
    cfg = config_from_dict(raw, where)
    if cfg.trajectory.waypoints_file:
        from omr_fw.waypoints_csv import read_waypoints  # noqa: PLC0415 (rarely needed)
        base = Path(path).parent if path is not None else Path.cwd()
        rows, headings = read_waypoints(base / cfg.trajectory.waypoints_file)
        if cfg.trajectory.waypoints and cfg.trajectory.waypoints != rows:
            raise ConfigError("give the path one way, got waypoints and waypoints_file (with "
                              "other points)", f"{where}: trajectory.waypoints")
        if headings and cfg.trajectory.waypoint_headings_deg not in ((), headings):
            raise ConfigError("the waypoints_file has a heading_deg column: give the headings "
                              "there or here, not both",
                              f"{where}: trajectory.waypoint_headings_deg")
        try:
            cfg = replace(cfg, "trajectory", waypoints=rows,
                          waypoint_headings_deg=headings or cfg.trajectory.waypoint_headings_deg)
        except ConfigError as exc:
            raise ConfigError(exc.what, exc.where or f"{where}: trajectory") from None
    return cfg


def render(cfg: Config, cycles: SourceCycles | None = None) -> str:
    """The effective configuration as commented TOML, automatic values shown resolved."""
    resolved: dict[str, str] = {}
    if cycles is not None:
        tmo = resolve_timeouts(cfg, cycles)
        resolved = {
            "timeouts.pose_timeout_s": f"{tmo.pose_s:g} s = {tmo.pose_ticks} ticks",
            "timeouts.feedback_timeout_s": f"{tmo.feedback_s:g} s = {tmo.feedback_ticks} ticks",
            "timeouts.motor_cmd_timeout_s": f"{tmo.motor_cmd_s:g} s",
        }
    eff = effective(cfg)
    by = f"{eff.design} design"
    resolved.update({
        "trajectory.time_scaling": f"{eff.time_scaling}, {by}",
        "trajectory.heading_deg": "the path's tangent at its start",
        "controller.omega_n_floor_1_s": f"{eff.omega_n_floor_1_s:g} 1/s, {by}",
        "controller.lag_compensation_s": f"{eff.lag_compensation_s:g} s, {by}",
        "controller.pose_delay_s": f"{eff.pose_delay_s:g} s, {by} with pose.source = "
                                   f"{cfg.pose.source}",
        "controller.hold_compensation": f"{'on' if eff.hold_compensation else 'off'}, {by}",
    })
    return to_toml(cfg, resolved, {"trajectory.waypoints": _waypoints_toml})


def _waypoints_toml(rows: tuple[tuple[float, ...], ...]) -> str:
    """``trajectory.waypoints`` as the file says it: a wait for the host as ``"host"``."""
    return "[" + ", ".join(
        "[" + ", ".join(f'"{HOST_WAIT_WORD}"' if i == 2 and v == HOST_WAIT else repr(v)
                        for i, v in enumerate(row)) + "]" for row in rows) + "]"


def replace(cfg: Config, section: str, **changes: Any) -> Config:
    """A copy of ``cfg`` with fields of one section changed (used by CLI flags like --rate)."""
    return dataclasses.replace(cfg, **{section: dataclasses.replace(getattr(cfg, section),
                                                                    **changes)})
