"""The plant's knobs: one typed ``[plant]`` TOML section, two named plants, validation.

Why a schema: a plant file is a test fixture other people write by hand, so every key is checked
once, at load, with the file and the key in the message (unknown keys, wrong types, non-finite
numbers, out-of-range values), and the same metadata prints the documented knob list
(:func:`describe_knobs`, for ``omr-hil plant --list`` and ``omr-fw sim --list-plant``).

The two named plants are defined here in code, not in files, so they ship with the package without
package data: ``default`` is the dataclass defaults (pinned, so results stay comparable), ``ideal``
turns every imperfection off (the paper's kinematic plant).

Conventions of the knobs: ``0`` switches a limit off; one value or four (wheels 1..4 in the
paper's numbering) for per-wheel knobs; ``motor_timeout_s`` left out (or ``"auto"``) is resolved
with the loop rate by :func:`resolve_motor_timeout_s`. Facts of the robot are not plant knobs: the
gear ratios and directions come from the config's ``[wheels.wN]``, and the encoder's counts per
revolution from ``robot.encoder_counts_per_rev`` (:func:`resolve_encoder`), so a plant runs any
robot the config describes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omr_fw.config import Config, motor_cmd_timeout_s
from omr_fw.config_check import Problem, refuse
from omr_fw.errors import ConfigError
from omr_fw.protocol.dbc import load_dbc, message
from omr_fw.schema import build_section, load_toml, parse_override, spec, to_toml

#: The TOML table a plant file holds its knobs in (and the prefix of ``--set plant.KEY=VALUE``).
SECTION = "plant"

#: Knobs that take one value (all wheels) or four (wheels 1..4).
PER_WHEEL_KEYS = ("wheel_radius_scale", "wheel_slip")

#: The command frames' cycle the timeout must cover twice (the DBC's GenMsgCycleTime of these).
COMMAND_MESSAGES = ("MotorCmdA", "MotorCmdB")

#: Largest start offset [m]: the pose frame's signals carry ±838.86 m.
MAX_OFFSET_M = 800.0
#: Shortest integration sub-step [s]: the paper's 141 s mission at 0.1 ms is 1.4 million
#: sub-steps (65 s of `omr-fw sim` on a shared 2-core machine); 1e-12 s would never finish.
MIN_INTEGRATION_STEP_S = 1e-4


@dataclass(frozen=True)
class PlantConfig:
    """Everything the emulated plant does differently from the paper's ideal kinematic robot.

    ``PlantConfig()`` is the ``default`` plant; :data:`IDEAL` is the ``ideal`` one.
    """

    motor_lag_s: float = spec(0.05, "s", "first-order time constant of each wheel's speed "
                              "response to its setpoint; 0 = none", ge=0.0, le=10.0)
    wheel_accel_limit_rad_s2: float = spec(60.0, "rad/s^2", "largest wheel acceleration (at the "
                                           "wheel); also the braking ramp when disabled; "
                                           "0 = unlimited", ge=0.0, le=1e5)
    wheel_speed_limit_rad_s: float = spec(30.0, "rad/s", "setpoints are clamped to +-this at the "
                                          "wheel; 0 = unlimited (the bus signal's +-83.9 rad/s "
                                          "remains)", ge=0.0, le=1000.0)
    encoder_counts_per_rev: int | None = spec(None, "counts/rev", "motor-shaft encoder; auto = "
                                              "the robot's robot.encoder_counts_per_rev, the "
                                              "angle truncated to whole counts like an "
                                              "incremental encoder (a number must equal it); "
                                              "0 = exact: that resolution rounded to the "
                                              "nearest count (the finest the integer signal "
                                              "carries)", ge=0, le=1 << 24)
    speed_noise_rad_s: float = spec(0.02, "rad/s", "sigma of Gaussian noise on the measured "
                                    "wheel speed W*_Speed", ge=0.0, le=100.0)
    pose_noise_m: float = spec(0.001, "m", "sigma of Gaussian noise on Pose_X and on Pose_Y",
                               ge=0.0, le=100.0)
    pose_noise_deg: float = spec(0.05, "deg", "sigma of Gaussian noise on Pose_Phi", ge=0.0,
                                 le=360.0)
    pose_delay_s: float = spec(0.01, "s", "the pose frame sent at t carries the truth of "
                               "t - delay, and Pose_Age = delay", ge=0.0, le=6.5)
    cmd_latency_s: float = spec(0.0, "s", "command frames take effect this long after they "
                                "are received", ge=0.0, le=1.0)
    wheel_radius_scale: tuple[float, ...] = spec((1.0,), "", "actual / configured wheel "
                                                 "radius; one value or four (wheels 1..4)",
                                                 gt=0.0, le=2.0)
    wheel_slip: tuple[float, ...] = spec((0.0,), "", "fraction of each wheel's surface speed "
                                         "lost to the floor; one value or four (wheels 1..4)",
                                         ge=0.0, le=0.95)
    start_offset_x_m: float = spec(0.0, "m", "initial pose offset, forward in the robot frame "
                                   "of the nominal start pose", ge=-MAX_OFFSET_M,
                                   le=MAX_OFFSET_M)
    start_offset_y_m: float = spec(0.0, "m", "initial pose offset, left in the robot frame of "
                                   "the nominal start pose", ge=-MAX_OFFSET_M, le=MAX_OFFSET_M)
    start_offset_deg: float = spec(0.0, "deg", "initial heading offset from the nominal start "
                                   "heading (counter-clockwise)", ge=-360.0, le=360.0)
    motor_timeout_s: float | None = spec(None, "s", "no valid complete setpoint set for longer "
                                         "than this while enabled: ramp to zero, disable, "
                                         "latch CmdTimeout; auto = timeouts.motor_cmd_timeout_s "
                                         "of the config if set, else max(10 loop periods, "
                                         "100 ms)", gt=0.0, le=10.0)
    max_delta: int = spec(3, "", "alive-counter window: (new - last) mod 16 in 1..max_delta is "
                          "accepted (frames lost in between tolerated)", ge=1, le=15)
    integration_step_s: float = spec(0.005, "s", "longest integration sub-step while wheel "
                                     "speeds vary (constant speeds are integrated as one exact "
                                     "arc); at least 0.1 ms, since a mission costs its "
                                     "simulated time over this many sub-steps",
                                     ge=MIN_INTEGRATION_STEP_S, le=0.01)

    def __post_init__(self) -> None:
        for key in PER_WHEEL_KEYS:
            value = getattr(self, key)
            if len(value) not in (1, 4):
                raise ConfigError(f"expected one value or four (wheels 1..4), got {len(value)}",
                                  f"{SECTION}.{key}")

    def problems(self, cfg: Config, db: Any) -> list[Problem]:
        """:func:`plant_problems` at the config's loop rate (the firmware's ``PlantChecks``)."""
        return plant_problems(self, cfg.controller.rate_hz, cfg=cfg, db=db)

    def per_wheel(self, key: str) -> tuple[float, float, float, float]:
        """A one-or-four knob as four values, wheels 1..4."""
        value: tuple[float, ...] = getattr(self, key)
        if len(value) == 1:
            return (value[0],) * 4
        return (value[0], value[1], value[2], value[3])


#: The paper's plant: no lag, limits, quantisation, noise, delay or latency.
IDEAL = PlantConfig(motor_lag_s=0.0, wheel_accel_limit_rad_s2=0.0, wheel_speed_limit_rad_s=0.0,
                    encoder_counts_per_rev=0, speed_noise_rad_s=0.0, pose_noise_m=0.0,
                    pose_noise_deg=0.0, pose_delay_s=0.0, cmd_latency_s=0.0)

#: The named plants ``--plant NAME`` accepts.
NAMED_PLANTS: dict[str, PlantConfig] = {"ideal": IDEAL, "default": PlantConfig()}


@dataclass(frozen=True)
class Knob:
    """One documented knob: its key, unit, value in the named plants and meaning."""

    key: str
    unit: str
    default: str
    ideal: str
    meaning: str


def _fmt(value: Any) -> str:
    if value is None:
        return "auto"
    if isinstance(value, tuple):
        return ", ".join(_fmt(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def knobs() -> list[Knob]:
    """Every knob of ``[plant]`` with its unit, its value in both named plants and its meaning."""
    return [Knob(f.name, f.metadata["unit"], _fmt(getattr(NAMED_PLANTS["default"], f.name)),
                 _fmt(getattr(IDEAL, f.name)), f.metadata["doc"])
            for f in dataclasses.fields(PlantConfig)]


def describe_knobs() -> str:
    """The knob list as text: ``key [unit] default=.. ideal=..: meaning``, one knob a line."""
    rows = knobs()
    width = max(len(k.key) for k in rows)
    lines = [f"[{SECTION}] knobs (set with --set {SECTION}.KEY=VALUE or in a plant file):"]
    for k in rows:
        unit = f"[{k.unit}]" if k.unit else ""
        lines.append(f"  {k.key:<{width}}  {unit:<12} default={k.default:<6} ideal={k.ideal:<6} "
                     f"{k.meaning}")
    return "\n".join(lines) + "\n"


#: Knobs that may be ``"auto"`` (None in :class:`PlantConfig`).
AUTO_KEYS = ("motor_timeout_s", "encoder_counts_per_rev")


def _normalise(table: Any) -> tuple[Any, tuple[str, ...]]:
    """Accept the TOML spellings the schema does not know.

    A bare number for a per-wheel knob, and ``"auto"`` for the :data:`AUTO_KEYS` (returned as
    the keys to set to None, removed from the table).
    """
    if not isinstance(table, dict):
        return table, ()
    out = dict(table)
    for key in PER_WHEEL_KEYS:
        value = out.get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            out[key] = [value]
    auto = tuple(k for k in AUTO_KEYS if out.get(k) == "auto")
    for key in auto:
        del out[key]
    return out, auto


def plant_from_dict(table: Any, source: str, base: PlantConfig | None = None) -> PlantConfig:
    """Build a :class:`PlantConfig` from the ``[plant]`` table.

    Missing keys come from ``base`` (the ``default`` plant when None). Errors name
    ``source: plant.KEY``.
    """
    data, auto = _normalise(table)
    try:
        plant = build_section(PlantConfig, data, source, SECTION,
                              base if base is not None else PlantConfig())
    except ConfigError as exc:
        if exc.where is not None and exc.where.startswith(f"{SECTION}."):
            raise ConfigError(exc.what, f"{source}: {exc.where}") from None
        raise
    if "motor_timeout_s" in auto:
        plant = dataclasses.replace(plant, motor_timeout_s=None)
    if "encoder_counts_per_rev" in auto:
        plant = dataclasses.replace(plant, encoder_counts_per_rev=None)
    return plant


def load_plant(name_or_path: str | Path = "default", overrides: list[str] | None = None
               ) -> PlantConfig:
    """A named plant (``ideal``, ``default``) or a plant file, with overrides.

    A file holds one ``[plant]`` table; its missing keys take the ``default`` plant's values.
    Then the ``plant.KEY=VALUE`` overrides apply (others are skipped: the config's schema owns
    them).
    """
    text = str(name_or_path)
    if text in NAMED_PLANTS:
        plant, source = NAMED_PLANTS[text], f"plant {text}"
    else:
        raw = load_toml(text)
        unknown = sorted(set(raw) - {SECTION})
        if unknown:
            raise ConfigError(f"unknown table or key {unknown[0]!r} (a plant file holds only "
                              f"a [{SECTION}] table)", f"{text}: {unknown[0]}")
        plant, source = plant_from_dict(raw.get(SECTION, {}), text), text
    changes: dict[str, Any] = {}
    for item in overrides or []:
        path, value = parse_override(item)
        if path[0] != SECTION:
            continue
        if len(path) != 2:
            raise ConfigError(f"expected {SECTION}.KEY=VALUE, got {item!r}", "--set")
        changes[path[1]] = value
    if changes:
        plant = plant_from_dict(changes, f"{source} with --set", plant)
    return plant


def resolve_motor_timeout_s(plant: PlantConfig, rate_hz: float, cfg: Config | None = None
                            ) -> float:
    """The motor command timeout in force [s].

    Set explicitly, it is the plant's; automatic, it is what the firmware assumes of the real
    motor controllers (:func:`~omr_fw.config.motor_cmd_timeout_s` of the config's
    ``timeouts.motor_cmd_timeout_s``).
    """
    if plant.motor_timeout_s is not None:
        return plant.motor_timeout_s
    return motor_cmd_timeout_s(cfg.timeouts.motor_cmd_timeout_s if cfg is not None else None,
                               rate_hz)


def plant_problems(plant: PlantConfig, rate_hz: float, *, cfg: Config | None = None,
                   db: Any = None) -> list[Problem]:
    """Every contradiction between the plant, the loop rate, the DBC's cycles and the config.

    The motor timeout must cover two loop periods and two command cycles (one late or lost set
    must not trip it), and the encoder must count what the firmware thinks it counts.
    """
    found: list[Problem] = []
    timeout_s = resolve_motor_timeout_s(plant, rate_hz, cfg)
    key = f"{SECTION}.motor_timeout_s"
    if timeout_s < 2.0 / rate_hz - 1e-12:
        found.append(Problem(key, f"{timeout_s:g} s is shorter than two loop periods "
                                  f"({2 / rate_hz:g} s at {rate_hz:g} Hz): one late setpoint "
                                  f"set would trip it"))
    if db is None:
        db = load_dbc()
    cycles_ms = [(message(db, name).cycle_time or 0, name) for name in COMMAND_MESSAGES]
    cycle_ms, name = max(cycles_ms, key=lambda c: c[0])
    if cycle_ms and timeout_s < 2 * cycle_ms / 1000.0 - 1e-12:
        found.append(Problem(key, f"{timeout_s:g} s is shorter than two {name} cycles "
                                  f"({2 * cycle_ms / 1000.0:g} s): one late frame would trip "
                                  f"it"))
    if cfg is not None and plant.encoder_counts_per_rev not in (
            None, 0, cfg.robot.encoder_counts_per_rev):
        found.append(Problem(f"{SECTION}.encoder_counts_per_rev",
                             f"{plant.encoder_counts_per_rev} counts/rev differs from the "
                             f"config's robot.encoder_counts_per_rev = "
                             f"{cfg.robot.encoder_counts_per_rev}: the firmware's odometry "
                             f"would be mis-scaled (leave it auto)"))
    return found


def validate_plant(plant: PlantConfig, rate_hz: float, *, cfg: Config | None = None,
                   db: Any = None, source: str | None = None) -> None:
    """Refuse a plant with any of :func:`plant_problems`, the first raised, all of them named.

    The :class:`ConfigError` names ``source: plant.KEY`` (``plant.KEY`` without a source); the
    other problems are its notes, which the CLI prints before it
    (:func:`~omr_fw.config_check.refuse`).
    """
    refuse(plant_problems(plant, rate_hz, cfg=cfg, db=db),
           lambda key: f"{source}: {key}" if source else key)


def resolve_encoder(plant: PlantConfig, cfg: Config) -> tuple[int, bool]:
    """(counts per motor-shaft revolution, exact) of the emulated encoders.

    The counts are the robot's (``robot.encoder_counts_per_rev``, a fact of the robot); the
    plant only chooses whether the angle is truncated like an incremental encoder or rounded
    (``0``, exact).
    """
    return cfg.robot.encoder_counts_per_rev, plant.encoder_counts_per_rev == 0


def render_plant(plant: PlantConfig, resolved_timeout_s: float | None = None,
                 cfg: Config | None = None) -> str:
    """The plant as a commented ``[plant]`` TOML table that :func:`load_plant` reads back.

    Automatic knobs show what they resolve to: the timeout given, the encoder of ``cfg``.
    """
    resolved = ({"motor_timeout_s": f"{resolved_timeout_s:g} s"}
                if resolved_timeout_s is not None else {})
    if cfg is not None:
        resolved["encoder_counts_per_rev"] = (f"{cfg.robot.encoder_counts_per_rev} counts/rev, "
                                              f"robot.encoder_counts_per_rev")
    return f"[{SECTION}]\n" + to_toml(plant, resolved)
