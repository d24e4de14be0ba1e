"""``omr-fw tune``: sweep the gains through the lockstep SIL, the paper's figs. 6 and 7 redone.

By default (paper design) it sweeps ζ over [0.01, 0.99] with g at the eq. 20 bound for the
smallest ζ, and g over [1e-5, 3e-5] at ζ = 0.19, as the paper does; the improved design sweeps
its floor on ωn instead. Any plant (``--plant``, ``--set plant.KEY=VALUE``) and any criterion.
Each point is one ``omr-fw sim`` run on the campaign executors (``--workers``, ``--scheduler``
as ``omr-fw campaign``): two local Dask worker processes by default, in this process with
``--workers 0``; the table does not depend on where the points ran.
Like ``sim`` it reaches ``omr-fw`` through the ``omr_fw.commands`` entry points; the SIL
harness and matplotlib load only when the command runs (:mod:`hil.tuning`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from hil.campaign.flags import add_executor_args, make_executor, resolve_workers
from hil.outcome import EXIT_CODES
from omr_fw.cli_options import add_config_args, check_seed, config_with_design_and_rate
from omr_fw.config import DESIGNS
from omr_fw.errors import UsageError

#: Exit code when a sweep has no point whose mission finished (as omr-fw sim's "faulted").
NO_FINISHED_POINT = EXIT_CODES["faulted"]

def add_subparser(subparsers: Any) -> None:
    """Register ``tune``."""
    parser = subparsers.add_parser(
        "tune", help="sweep ζ, g (or the ωn floor) through the SIL and tabulate the errors",
        description="Reproduce the paper's tuning: run the whole mission through firmware and "
                    "emulator for every point of each sweep and report the tracking errors. "
                    "Sweeps: zeta (g at the eq. 20 bound for the smallest ζ), g (at "
                    "--zeta-at, default 0.19), floor (controller.omega_n_floor_1_s). Only a "
                    "point whose mission finished can be a sweep's best.",
        epilog="exit codes: 0 every sweep has a best point; 6 a sweep has no point whose "
               "mission finished (each point's outcome is in the table and the JSON); 1-5 "
               "errors in the input, as every omr-fw command; 130 interrupted")
    add_config_args(parser)
    parser.add_argument("--design", choices=DESIGNS,
                        help="controller design (sets controller.design; default: the config's)")
    parser.add_argument("--plant", default="ideal", metavar="ideal|default|FILE",
                        help="plant: a named one or a TOML file with a [plant] table "
                             "(default: ideal, the paper's); knobs also as --set plant.KEY=VALUE")
    parser.add_argument("--rate", type=float, metavar="HZ",
                        help="loop rate (overrides controller.rate_hz)")
    parser.add_argument("--sweep", metavar="LIST",
                        help="comma-separated sweeps among zeta, g, floor (default: zeta,g for "
                             "the paper design, floor for the improved one)")
    parser.add_argument("--zetas", metavar="LIST", help="ζ values of the zeta sweep "
                        "(default 0.01,0.05,0.1,0.19,0.3,0.5,0.7,0.9,0.99)")
    parser.add_argument("--gs", metavar="LIST",
                        help="g values [1/m²] of the g sweep (default 1e-5,1.5e-5,...,3e-5)")
    parser.add_argument("--floors", metavar="LIST",
                        help="ωn floors [1/s] of the floor sweep (default 0.5,1,1.5,2,3,4,6)")
    parser.add_argument("--g-at", metavar="G",
                        help="g of the zeta sweep (default: the eq. 20 bound for its "
                             "smallest ζ)")
    parser.add_argument("--zeta-at", metavar="Z", help="ζ of the g sweep (default 0.19)")
    parser.add_argument("--criterion", default="max_pos",
                        choices=("max_pos", "rms_pos", "max_heading", "rms_heading"),
                        help="what 'best' minimises (default max_pos: the max position error)")
    add_executor_args(parser, "point")
    parser.add_argument("--seed", type=int, default=0, metavar="N",
                        help="seed of the plant's noise (default 0)")
    parser.add_argument("--json", action="store_true",
                        help="print the result as one JSON object on one line of stdout")
    parser.add_argument("--plot", metavar="FILE.png",
                        help="write a PNG of the criterion against each swept parameter")
    parser.set_defaults(func=_tune)


def _numbers(text: str | None, flag: str, *, low: float = 0.0,
             high: float = math.inf) -> tuple[float, ...] | None:
    """A comma-separated list of finite numbers in (low, high], or None when not given."""
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise UsageError(f"expected comma-separated numbers, got {text!r}", flag) from None
    if not values:
        raise UsageError("expected at least one number", flag)
    bad = [v for v in values if not (math.isfinite(v) and low < v <= high)]
    if bad:
        raise UsageError(f"{bad[0]:g} is outside ({low:g}, {high:g}]", flag)
    return values


def _one(text: str | None, flag: str) -> float | None:
    values = _numbers(text, flag)
    if values is not None and len(values) != 1:
        raise UsageError(f"expected one number, got {text!r}", flag)
    return None if values is None else values[0]


def _tune(args: argparse.Namespace) -> int:
    from hil import tuning
    from hil.plant_config import load_plant, validate_plant

    args.workers = resolve_workers(args.workers, args.scheduler, "point")
    check_seed(args.seed)
    cfg = config_with_design_and_rate(args)
    plant = load_plant(args.plant, list(args.overrides))
    validate_plant(plant, cfg.controller.rate_hz, cfg=cfg)
    names = (tuple(n.strip() for n in args.sweep.split(",") if n.strip()) if args.sweep
             else tuning.default_sweeps(cfg))
    if args.plot:
        try:
            import matplotlib as mpl  # noqa: F401
        except ImportError:
            raise UsageError("plots need matplotlib: pip install 'omr-fw[plot]'", "--plot") \
                from None
    sweeps = tuning.plan(
        cfg, names,
        zetas=_numbers(args.zetas, "--zetas") or tuning.DEFAULT_ZETAS,
        gs=_numbers(args.gs, "--gs") or tuning.DEFAULT_GS,
        floors=_numbers(args.floors, "--floors", low=-1e-300) or tuning.DEFAULT_FLOORS,
        g_at=_one(args.g_at, "--g-at"),
        zeta_at=_one(args.zeta_at, "--zeta-at") or tuning.PAPER_ZETA)
    progress = _progress_bar() if sys.stderr.isatty() and not args.json else None
    executor = make_executor(args.workers, args.scheduler)
    try:
        result = tuning.run(cfg, sweeps, _sim_argv(args), executor, criterion=args.criterion,
                            seed=args.seed, plant_name=str(args.plant), where=_where(args),
                            progress=progress)
    finally:
        executor.close()
    if args.plot:
        written = tuning.write_plot(result, args.plot)
        print(f"wrote {written}", file=sys.stderr)
    if args.json:
        print(json.dumps(result, sort_keys=True, allow_nan=False))
    else:
        print(tuning.format_result(result))
    empty = [s["name"] for s in result["sweeps"] if s["best"] is None]
    if empty:
        sys.stdout.flush()
        print(f"error: no point of the {', '.join(empty)} sweep finished the mission, omr-fw "
              "tune", file=sys.stderr)
        return NO_FINISHED_POINT
    return 0


def _sim_argv(args: argparse.Namespace) -> list[str]:
    """The ``omr-fw sim`` flags every point shares: what built the tune's configuration and plant.

    Files by absolute path (a worker need not share this directory); the configuration file
    the tune resolved (``--config``, ``$OMR_FW_CONFIG``, /etc; building the configuration put it
    in ``args.config``) by name, so a worker cannot pick another.
    """
    from hil.plant_config import NAMED_PLANTS

    out = ["--json"]
    if args.config is not None:
        out += ["--config", str(Path(args.config).resolve())]
    plant = str(args.plant)
    out += ["--plant", plant if plant in NAMED_PLANTS else str(Path(plant).resolve())]
    if args.design is not None:
        out += ["--design", args.design]
    if args.rate is not None:
        out += ["--rate", repr(float(args.rate))]
    out += ["--seed", str(args.seed)]
    for text in args.overrides:
        out += ["--set", text]
    return out


def _where(args: argparse.Namespace) -> str:
    if args.scheduler is not None:
        return f"on the Dask cluster at {args.scheduler}"
    return "in this process" if args.workers == 0 else f"on {args.workers} local Dask workers"


def _progress_bar() -> Any:
    def show(done: int, total: int) -> None:
        width = 40
        filled = round(width * done / max(1, total))
        sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} points")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return show
