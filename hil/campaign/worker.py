"""One campaign run, in whichever process executes it: a Dask worker or the campaign's own.

The run's command line is parsed by ``omr-fw sim``'s own parser and built into a configuration,
plant and injections by the same functions ``sim`` uses, so a row of the results table and its
replay command cannot disagree. The tables are baked by a task of their own, once per distinct
configuration (:func:`bake_key`), and reach the runs as bytes (the tables file format); a worker
decodes each distinct one once.

On a cluster of other machines, each worker needs this project installed at the same version
(``pip install 'omr-fw[campaign]'``, then ``dask worker tcp://HOST:PORT``): the tasks name these
functions by module, they do not ship code.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

from hil.faults import check_within, parse_injection
from hil.fw_commands import sim
from hil.outcome import EXIT_CODES
from hil.plant_config import PlantConfig, load_plant
from hil.sil import TAIL_S, run_sil
from omr_fw.bake import bake
from omr_fw.cli_options import check_seed, config_with_design_and_rate
from omr_fw.config import Config
from omr_fw.tables import Tables, bake_hash, tables_from_bytes, tables_to_bytes

#: Report keys that are wall-clock measurements: they differ between two runs of the same
#: command, every other column must not.
WALL_KEYS = ("wall_s", "realtime_factor", "run_wall_s")

#: ``omr-fw sim`` flags whose value never reaches the configuration (the plant, its noise, the
#: faults): the runs of a campaign differ in these, and the bake key need not parse them.
NOT_CONFIG_FLAGS = ("--plant", "--seed", "--inject")

_decoded: dict[str, Tables] = {}


def parse_sim_args(argv: tuple[str, ...]) -> argparse.Namespace:
    """``argv`` read by ``omr-fw sim``'s parser."""
    parser = argparse.ArgumentParser(prog="omr-fw", exit_on_error=False)
    sub = parser.add_subparsers()
    sim.add_subparser(sub)
    return parser.parse_args(["sim", *argv])


def build(argv: tuple[str, ...]) -> tuple[argparse.Namespace, Config, PlantConfig]:
    """The parsed arguments, configuration and plant of one run's command line."""
    args = parse_sim_args(argv)
    check_seed(args.seed)
    return args, config_with_design_and_rate(args), load_plant(args.plant, list(args.overrides))


def config_argv(argv: tuple[str, ...]) -> tuple[str, ...]:
    """``argv`` without what cannot change the configuration.

    That is :data:`NOT_CONFIG_FLAGS` and the ``--set plant.*`` overrides, each flag and its
    value as two items, as the campaign and the tune write them; any other spelling is kept,
    which costs a parse, never a wrong key.
    """
    out: list[str] = []
    items = iter(argv)
    for item in items:
        if item in NOT_CONFIG_FLAGS:
            next(items, None)
        elif item == "--set":
            value = next(items, "")
            if not value.startswith("plant."):
                out += [item, value]
        else:
            out.append(item)
    return tuple(out)


def bake_key(argv: tuple[str, ...], memo: dict[tuple[str, ...], str] | None = None) -> str:
    """What the tables of this run depend on (:func:`~omr_fw.tables.bake_hash`).

    With ``memo``, remembered by :func:`config_argv`: the runs of a campaign share a few
    configurations, and an executor asks for the key of every run in the process that submits
    them. Each executor keeps its own ``memo`` for its life (one campaign, one tune): a
    configuration file or ``$OMR_FW_CONFIG`` changed between two campaigns is read again.
    """
    if memo is None:
        return bake_hash(build(argv)[1])
    given = config_argv(argv)
    if given not in memo:
        memo[given] = bake_hash(build(argv)[1])
    return memo[given]


def bake_bytes(argv: tuple[str, ...]) -> bytes:
    """The tables of this run's configuration, baked, as the bytes of a tables file."""
    return tables_to_bytes(bake(build(argv)[1]))


def run_one(index: int, argv: tuple[str, ...], tables: bytes) -> dict[str, Any]:
    """Run one command line; returns the row's measured part (report metrics, outcome...)."""
    wall0 = time.perf_counter()
    args, cfg, plant = build(argv)
    inject = [parse_injection(text) for text in args.inject]
    key = bake_hash(cfg)
    if key not in _decoded:
        _decoded[key] = tables_from_bytes(tables, f"campaign tables {key[:12]}")
    tab = _decoded[key]
    arming_s = cfg.runtime.arming_timeout_s + 1.0
    check_within(inject, arming_s + tab.duration_s + 2 * TAIL_S,
                 f"{arming_s:g} s of arming, the mission's {tab.duration_s:g} s and "
                 f"{2 * TAIL_S:g} s after it")
    report = run_sil(cfg, plant, tab, seed=args.seed, plant_name=str(args.plant),
                     inject=inject).report
    row = flatten(report)
    faults = report.get("faults", [])
    row["failed"] = EXIT_CODES[report["outcome"]] != 0
    row["fault"] = faults[0]["name"] if faults else ""
    row["stop_latency_s"] = faults[0]["stop_latency_s"] if faults else None
    row["run_wall_s"] = time.perf_counter() - wall0
    row["index"] = index
    return row


def flatten(report: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts as ``a.b`` columns; lists as JSON text (the faults list)."""
    out: dict[str, Any] = {}
    for key, value in report.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, f"{name}."))
        elif isinstance(value, list):
            out[name] = json.dumps(value, sort_keys=True)
        else:
            out[name] = value
    return out
