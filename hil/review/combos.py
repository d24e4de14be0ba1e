"""Fault combinations: pairs (and some triples) of ``--inject`` faults at random times.

Each case flies the mission in the SIL (:func:`hil.sil.run_sil`) with two or three faults drawn
at random (name, wheel, start, duration, some parameters), overlapping or not, and judges:

* nothing raises;
* every tick, the invariants of :class:`hil.review.safety.TickWatch` (no wheel commanded in
  FAULT, EMERGENCY_STOP or IDLE, motors disabled there);
* every fault whose expected reaction is a stop (:mod:`hil.faults`) was followed by the
  ground-truth robot at rest (with another fault in the mix the time bound may not hold, so
  only the stop itself is required);
* after a firmware fault the run ends with zero setpoints, disabled motors, the robot at rest;
* every frame is accounted for.

Each case's reproduction outside the harness is the ``omr-fw sim`` command line it prints.
"""

from __future__ import annotations

import math
import shlex
from collections.abc import Callable
from functools import cache
from typing import Any

import numpy as np

from hil.faults import REGISTRY, Injection, parse_injection
from hil.plant_config import PlantConfig, load_plant
from hil.review.core import Case, Verdict
from hil.review.safety import TickWatch, end_state_problem, robot_speed_m_s
from hil.sil import run_sil
from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.runtime.states import State
from omr_fw.tables import Tables

KLASS = "fault-combinations"
#: Cases of a full run and of ``--quick``.
FULL_CASES = 606
QUICK_CASES = 4
#: Every fourth case is a triple.
TRIPLE_EVERY = 4
#: When faults start [s of simulated time] and how long they last (log-uniform) [s].
AT_S = (3.0, 20.0)
FOR_S = (0.02, 3.0)
#: Simulated time after the last fault ends before the run is cut [s].
AFTER_S = 3.0


@cache
def _setup() -> tuple[Config, PlantConfig, Tables]:
    cfg = load_config(None, [])
    return cfg, load_plant("default"), bake(cfg)


def draw(rng: np.random.Generator, n: int) -> list[str]:
    """``n`` ``--inject`` strings drawn at random (parameters mostly at their defaults)."""
    names = sorted(REGISTRY)
    out = []
    for _ in range(n):
        spec = REGISTRY[names[int(rng.integers(0, len(names)))]]
        at_s = float(rng.uniform(*AT_S))
        for_s = float(math.exp(rng.uniform(math.log(FOR_S[0]), math.log(FOR_S[1]))))
        items = [f"at={at_s:.3f}", f"for={for_s:.3f}"]
        params = {p.name for p in spec.params}
        if "wheel" in params:
            items.append(f"wheel={int(rng.integers(1, 5))}")
        if "p" in params and rng.random() < 0.3:
            items.append(f"p={rng.uniform(0.2, 1.0):.2f}")
        if spec.name == "overrun":
            items = [f"at={at_s:.3f}", "for=0", f"late={rng.uniform(0.01, 0.15):.3f}"]
        if spec.name == "cmd-replay":
            items += [f"lag={int(rng.integers(0, 16))}", f"seen={int(rng.integers(0, 2))}"]
        if spec.name == "cmd-delay":
            items.append(f"delay={rng.uniform(0.01, 0.3):.3f}")
        if spec.name == "motor-runaway" and rng.random() < 0.5:
            items.append("obey_disable=0")
        out.append(f"{spec.name}:{','.join(items)}")
    return out


def combination(index: int, seed: int) -> list[str]:
    """The ``--inject`` strings of case ``index`` (deterministic in index and seed)."""
    rng = np.random.default_rng([seed, index, 0xC0B])
    return draw(rng, 3 if index % TRIPLE_EVERY == TRIPLE_EVERY - 1 else 2)


def sim_command(texts: list[str], seed: int) -> str:
    """The ``omr-fw sim`` command line of a combination."""
    args = ["omr-fw", "sim", "--seed", str(seed)]
    for t in texts:
        args += ["--inject", t]
    return shlex.join(args)


def run_combination(texts: list[str], seed: int) -> Verdict:
    """Fly the mission with these faults; judge it (module docstring)."""
    cfg, plant, tables = _setup()
    injections: list[Injection] = [parse_injection(t) for t in texts]
    watch = TickWatch(cfg.period_s)
    half_span_m = 0.5 * (cfg.robot.wheelbase_m + cfg.robot.track_width_m)
    last: dict[str, Any] = {}

    def observe(k: int, fw: Any, emu: Any) -> None:
        watch(k, fw, emu)
        last["fw"] = fw
        last["speed"] = robot_speed_m_s(emu, half_span_m)

    stop_after = max(i.until_s for i in injections) + AFTER_S
    result = run_sil(cfg, plant, tables, seed=seed, inject=injections, observer=observe,
                     stop_after_s=stop_after)
    r = result.report
    problems = []
    if watch.problem():
        problems.append(watch.problem())
    problems += [f"{e['injection']} needed a stop and the robot did not stop (reaction: "
                 f"{e['reaction']})" for e in r["faults"]
                 if e["expected_stop"] and e["injected_at_s"] is not None
                 and e["stop_latency_s"] is None]
    fw = last["fw"]
    faulted = watch.faulted or r["fault_at_s"] is not None
    end = end_state_problem(fw, last["speed"], faulted=faulted and fw.sm.state in (
        State.FAULT, State.EMERGENCY_STOP))
    if end:
        problems.append(end)
    if not r["frames"]["balanced"]:
        problems.append(f"frames not accounted for: {r['frames']}")
    return Verdict(ok=not problems, reason="; ".join(problems),
                   command=sim_command(texts, seed))


def cases(*, quick: bool = False, seed: int = 0, count: int | None = None) -> list[Case]:
    """The combinations of a run (``count`` overrides the full run's number)."""
    n = QUICK_CASES if quick else (count if count is not None else FULL_CASES)
    return [Case(KLASS, f"{KLASS}/{i:03d}", _bind(combination(i, seed), seed)) for i in range(n)]


def _bind(texts: list[str], seed: int) -> Callable[[], Verdict]:
    def run() -> Verdict:
        return run_combination(texts, seed)
    return run
