"""The campaign file: what varies between the runs of a campaign, and how many runs there are.

A campaign file holds one ``[campaign]`` table (runs, seed, base config, plant, designs, rates,
config overrides), one ``[knobs.NAME]`` table per varied plant knob (NAME from
:class:`~hil.plant_config.PlantConfig`, start offsets included) and ``[[faults]]`` entries,
each a fault of :mod:`hil.faults` injected with a probability at a random time with random
parameters. A distribution is a number (fixed), or a table ``{dist = "uniform", low, high}``,
``{dist = "normal", mean, sigma[, low, high]}`` (clipped to the bounds) or
``{dist = "choice", values = [...]}``. Every mistake is a :class:`ConfigError` naming the file
and the key.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.faults import REGISTRY
from hil.plant_config import NAMED_PLANTS, PER_WHEEL_KEYS, PlantConfig
from omr_fw.config import DESIGNS
from omr_fw.errors import ConfigError
from omr_fw.schema import load_toml

#: Most runs one campaign file may ask for (a results table of this many rows stays readable).
MAX_RUNS = 1_000_000
#: Largest campaign seed (a 64-bit integer, as ``--seed``).
MAX_SEED = 2**64 - 1
#: The distribution names a knob table's ``dist`` takes.
DISTRIBUTIONS = ("uniform", "normal", "choice")

_CAMPAIGN_KEYS = {"runs", "seed", "config", "plant", "designs", "rates_hz", "set"}


@dataclass(frozen=True)
class Dist:
    """One distribution: ``kind`` of :data:`DISTRIBUTIONS` or ``"fixed"`` (``values[0]``)."""

    kind: str
    low: float = -math.inf
    high: float = math.inf
    mean: float = 0.0
    sigma: float = 0.0
    values: tuple[Any, ...] = ()


@dataclass(frozen=True)
class Knob:
    """A varied plant knob; ``per_wheel``: four independent draws (wheels 1..4)."""

    key: str
    dist: Dist
    per_wheel: bool


@dataclass(frozen=True)
class FaultDraw:
    """A fault injected with ``probability`` at ``at_s`` for ``for_s`` with ``params``."""

    name: str
    probability: float
    at_s: Dist
    for_s: Dist | None
    params: tuple[tuple[str, Dist], ...]


@dataclass(frozen=True)
class Campaign:
    """A parsed campaign file; ``sha256`` identifies its content (results tables carry it)."""

    path: str
    sha256: str
    runs: int
    seed: int
    config: str | None
    plant: str
    designs: tuple[str, ...]
    rates_hz: tuple[float | None, ...]
    overrides: tuple[str, ...]
    knobs: tuple[Knob, ...]
    faults: tuple[FaultDraw, ...]


def load_campaign(path: str | Path) -> Campaign:
    """Read and check a campaign file; paths in it are relative to its directory."""
    where = str(path)
    raw = load_toml(where)
    sha = hashlib.sha256(Path(where).read_bytes()).hexdigest()
    unknown = sorted(set(raw) - {"campaign", "knobs", "faults"})
    if unknown:
        raise ConfigError(f"unknown table {unknown[0]!r} (expected [campaign], [knobs.NAME], "
                          f"[[faults]])", f"{where}: {unknown[0]}")
    top = _table(raw.get("campaign"), where, "campaign")
    bad = sorted(set(top) - _CAMPAIGN_KEYS)
    if bad:
        raise ConfigError(f"unknown key (known: {', '.join(sorted(_CAMPAIGN_KEYS))})",
                          f"{where}: campaign.{bad[0]}")
    runs = _int(top.get("runs"), where, "campaign.runs", 1, MAX_RUNS)
    seed = _int(top.get("seed", 0), where, "campaign.seed", 0, MAX_SEED)
    base = Path(where).parent
    config = top.get("config")
    if config is not None:
        if not isinstance(config, str) or not config:
            raise ConfigError("expected a file name", f"{where}: campaign.config")
        config = str((base / config).resolve())
    plant = top.get("plant", "default")
    if not isinstance(plant, str) or not plant:
        raise ConfigError("expected a plant name or file", f"{where}: campaign.plant")
    if plant not in NAMED_PLANTS:
        plant = str((base / plant).resolve())
    designs = _strings(top.get("designs", ["paper"]), where, "campaign.designs")
    for d in designs:
        if d not in DESIGNS:
            raise ConfigError(f"unknown design {d!r} (known: {', '.join(DESIGNS)})",
                              f"{where}: campaign.designs")
    rates = top.get("rates_hz")
    rates_hz: tuple[float | None, ...] = (None,)
    if rates is not None:
        if not isinstance(rates, list) or not rates or not all(_is_number(r) and r > 0
                                                               for r in rates):
            raise ConfigError("expected a non-empty list of positive rates [Hz]",
                              f"{where}: campaign.rates_hz")
        rates_hz = tuple(float(r) for r in rates)
    overrides = _strings(top.get("set", []), where, "campaign.set", empty_ok=True)
    knobs = _knobs(raw.get("knobs", {}), where)
    faults = _faults(raw.get("faults", []), where)
    return Campaign(where, sha, runs, seed, config, plant, designs, rates_hz, overrides,
                    knobs, faults)


def _knobs(table: Any, where: str) -> tuple[Knob, ...]:
    fields = {f.name for f in dataclasses.fields(PlantConfig)}
    out = []
    for key, given in _table(table, where, "knobs").items():
        at = f"knobs.{key}"
        value = given
        if key not in fields:
            raise ConfigError("not a plant knob (omr-fw sim --list-plant lists them)",
                              f"{where}: {at}")
        per_wheel = False
        if isinstance(value, dict) and "per_wheel" in value:
            value = dict(value)
            per_wheel = value.pop("per_wheel")
            if not isinstance(per_wheel, bool):
                raise ConfigError("expected true or false", f"{where}: {at}.per_wheel")
            if per_wheel and key not in PER_WHEEL_KEYS:
                raise ConfigError(f"not a per-wheel knob (those are {', '.join(PER_WHEEL_KEYS)})",
                                  f"{where}: {at}.per_wheel")
        out.append(Knob(key, parse_dist(value, where, at), per_wheel))
    return tuple(out)


def _faults(entries: Any, where: str) -> tuple[FaultDraw, ...]:
    if not isinstance(entries, list):
        raise ConfigError("expected [[faults]] entries", f"{where}: faults")
    out = []
    for i, given in enumerate(entries):
        at = f"faults[{i}]"
        entry = _table(given, where, at)
        bad = sorted(set(entry) - {"name", "probability", "at_s", "for_s", "params"})
        if bad:
            raise ConfigError("unknown key (known: name, probability, at_s, for_s, params)",
                              f"{where}: {at}.{bad[0]}")
        name = entry.get("name")
        if name not in REGISTRY:
            raise ConfigError(f"unknown fault {name!r} (omr-fw sim --list-faults lists them)",
                              f"{where}: {at}.name")
        prob = entry.get("probability", 1.0)
        if not _is_number(prob) or not 0.0 <= prob <= 1.0:
            raise ConfigError("expected a probability from 0 to 1", f"{where}: {at}.probability")
        if "at_s" not in entry:
            raise ConfigError("missing: when the fault starts [s]", f"{where}: {at}.at_s")
        at_s = parse_dist(entry["at_s"], where, f"{at}.at_s")
        for_s = parse_dist(entry["for_s"], where, f"{at}.for_s") if "for_s" in entry else None
        known = {p.name for p in REGISTRY[name].params}
        params = []
        for key, value in _table(entry.get("params", {}), where, f"{at}.params").items():
            if key not in known:
                raise ConfigError(f"{name} has no parameter {key!r} (known: "
                                  f"{', '.join(sorted(known)) or 'none'})",
                                  f"{where}: {at}.params.{key}")
            params.append((key, parse_dist(value, where, f"{at}.params.{key}")))
        out.append(FaultDraw(name, float(prob), at_s, for_s, tuple(params)))
    return tuple(out)


def parse_dist(value: Any, where: str, at: str) -> Dist:
    """A number, a list (a fixed per-wheel value) or a distribution table, checked."""
    if _is_number(value) or isinstance(value, (str, list)):
        return Dist("fixed", values=(value,))
    if not isinstance(value, dict):
        raise ConfigError("expected a number or a table {dist = ...}", f"{where}: {at}")
    kind = value.get("dist")
    allowed = {"uniform": {"low", "high"}, "normal": {"mean", "sigma", "low", "high"},
               "choice": {"values"}}
    if kind not in allowed:
        raise ConfigError(f"expected dist = one of {', '.join(DISTRIBUTIONS)}, got {kind!r}",
                          f"{where}: {at}.dist")
    bad = sorted(set(value) - allowed[kind] - {"dist"})
    if bad:
        raise ConfigError(f"{kind} takes {', '.join(sorted(allowed[kind]))}",
                          f"{where}: {at}.{bad[0]}")
    if kind == "choice":
        values = value.get("values")
        if not isinstance(values, list) or not values:
            raise ConfigError("expected a non-empty list", f"{where}: {at}.values")
        return Dist("choice", values=tuple(values))
    nums = {}
    for key in allowed[kind]:
        if key in value:
            if not _is_number(value[key]) or not math.isfinite(value[key]):
                raise ConfigError("expected a finite number", f"{where}: {at}.{key}")
            nums[key] = float(value[key])
    if kind == "uniform":
        for key in ("low", "high"):
            if key not in nums:
                raise ConfigError("missing (uniform takes low and high)", f"{where}: {at}.{key}")
        if nums["low"] > nums["high"]:
            raise ConfigError("low is above high", f"{where}: {at}.low")
        return Dist("uniform", low=nums["low"], high=nums["high"])
    for key in ("mean", "sigma"):
        if key not in nums:
            raise ConfigError("missing (normal takes mean and sigma)", f"{where}: {at}.{key}")
    if nums["sigma"] < 0:
        raise ConfigError("expected sigma >= 0", f"{where}: {at}.sigma")
    low, high = nums.get("low", -math.inf), nums.get("high", math.inf)
    if low > high:
        raise ConfigError("low is above high", f"{where}: {at}.low")
    return Dist("normal", low=low, high=high, mean=nums["mean"], sigma=nums["sigma"])


def _table(value: Any, where: str, at: str) -> dict[str, Any]:
    if value is None:
        raise ConfigError("missing table", f"{where}: {at}")
    if not isinstance(value, dict):
        raise ConfigError("expected a table", f"{where}: {at}")
    return value


def _int(value: Any, where: str, at: str, low: int, high: int) -> int:
    if value is None:
        raise ConfigError("missing", f"{where}: {at}")
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise ConfigError(f"expected an integer from {low} to {high}", f"{where}: {at}")
    return value


def _strings(value: Any, where: str, at: str, *, empty_ok: bool = False) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value) or (
            not value and not empty_ok):
        raise ConfigError("expected a list of strings", f"{where}: {at}")
    return tuple(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
