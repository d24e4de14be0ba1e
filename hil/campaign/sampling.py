"""One run of a campaign: its draws and its exact ``omr-fw sim`` command line.

Run ``index`` draws from its own generator, ``numpy.random.default_rng(SeedSequence([seed,
index]))``: it depends on the campaign file and its index only, never on which runs went
before, on which worker it lands or on how many there are. The draws, in this order: design,
rate, each knob in file order (four values for a per-wheel one), each fault in file order
(whether it is injected, then its time, duration and parameters, drawn even when it is not
injected so that one fault's probability does not shift the others' draws), the noise seed.
Values go into the command line as Python's shortest round-trip ``repr``, read back as TOML: the
replay gets the same float64 numbers.
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.campaign.spec import Campaign, Dist

#: Noise seeds are drawn below this (``omr-fw sim --seed`` takes up to 2**64 - 1).
NOISE_SEED_LIMIT = 2**63


@dataclass(frozen=True)
class RunSpec:
    """Run ``index``: its parameters (column name → value) and its ``omr-fw sim`` arguments."""

    index: int
    params: dict[str, Any]
    argv: tuple[str, ...]

    def command(self) -> str:
        """The shell command that replays this run."""
        return shlex.join(("omr-fw", "sim", *self.argv))


def run_spec(c: Campaign, index: int) -> RunSpec:
    """The run ``index`` (0-based) of campaign ``c``."""
    rng = np.random.default_rng(np.random.SeedSequence([c.seed, index]))
    design = c.designs[int(rng.integers(len(c.designs)))]
    rate = c.rates_hz[int(rng.integers(len(c.rates_hz)))]
    params: dict[str, Any] = {"design": design, "rate_hz": rate}
    sets = list(c.overrides)
    for knob in c.knobs:
        if knob.per_wheel:
            value: Any = [draw(knob.dist, rng) for _ in range(4)]
        else:
            value = draw(knob.dist, rng)
        params[f"plant.{knob.key}"] = value
        sets.append(f"plant.{knob.key}={_toml(value)}")
    injections = []
    for f in c.faults:
        chosen = bool(rng.random() < f.probability)
        items = [f"at={_toml(draw(f.at_s, rng))}"]
        if f.for_s is not None:
            items.append(f"for={_toml(draw(f.for_s, rng))}")
        items += [f"{key}={_toml(draw(d, rng))}" for key, d in f.params]
        if chosen:
            injections.append(f"{f.name}:{','.join(items)}")
    seed = int(rng.integers(NOISE_SEED_LIMIT))
    params["inject"] = " ".join(injections)
    params["noise_seed"] = seed
    argv = ["--json"]
    if c.config is not None:
        argv += ["--config", c.config]
    argv += ["--plant", c.plant, "--design", design]
    if rate is not None:
        argv += ["--rate", repr(rate)]
    argv += ["--seed", str(seed)]
    for item in sets:
        argv += ["--set", item]
    for text in injections:
        argv += ["--inject", text]
    return RunSpec(index, params, tuple(argv))


def draw(d: Dist, rng: np.random.Generator) -> Any:
    """One value of ``d`` (a Python number or the choice's value)."""
    if d.kind == "fixed":
        return d.values[0]
    if d.kind == "choice":
        return d.values[int(rng.integers(len(d.values)))]
    if d.kind == "uniform":
        return float(rng.uniform(d.low, d.high))
    return float(min(max(rng.normal(d.mean, d.sigma), d.low), d.high))


def _toml(value: Any) -> str:
    """A value as TOML text that reads back as the same value (floats by ``repr``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, str):
        return value
    return str(value)
