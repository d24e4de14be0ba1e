"""``python bench/run.py [--quick]``: what the loop costs on this machine, as a table and JSON.

A firmware prototype is judged by what its loop costs on the target, so every figure here is a
measurement printed with its goal (``met`` / ``MISSED``: reported, never asserted; a noisy VM
moves them). Bit-exactness and "same result" checks *are* asserted: a mismatch exits non-zero.
The last line of stdout is one JSON object with every figure, the machine and ``quick``;
progress goes to stderr.

Measurements (each in its own module under ``bench/``): the controller step alone and its
largest allocation (:mod:`bench.step`); a full firmware tick on the SIL's own frames
(:mod:`bench.tick`); packer, unpacker and CRC against cantools (:mod:`bench.codec`); the SIL's
real-time factor at 100 Hz and 1 kHz and its python-can floor (:mod:`bench.sil`); the tick and
the SIL/floor ratio on the ODrive backend, beside the own protocol's (:mod:`bench.odrive`); bake
time and bus load (:mod:`bench.offline`); the naive baseline (:mod:`bench.naive`); campaign
throughput on Dask (:mod:`bench.campaign`); the real-time loop with and without the deployment
options (:mod:`bench.realtime`).

``--quick`` runs every measurement, shorter (about a minute); the full run takes a few minutes
(see the README). ``python bench/hotspots.py`` profiles the tick and the SIL.

``--tick-against REV`` (repeatable) measures only the firmware tick, of commit REV beside the
working tree's, interleaved in one run (:mod:`bench.tick_against`): the JSON line then holds
``tick_ratio_vs_<REV>`` (working tree / REV, median over the rounds) and, with valgrind,
``tick_ir_ratio_vs_<REV>`` (callgrind instructions per tick).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

_HERE = Path(__file__).resolve().parent
if sys.path and Path(sys.path[0]).resolve() == _HERE:
    sys.path[0] = str(_HERE.parent)   # import bench.* as a package, never shadow a top module
elif str(_HERE.parent) not in sys.path:
    sys.path.insert(0, str(_HERE.parent))

from bench import (  # noqa: E402
    campaign,
    codec,
    naive,
    odrive,
    offline,
    realtime,
    sil,
    step,
    tick,
    tick_against,
)
from bench.common import (  # noqa: E402
    REPO_ROOT,
    Row,
    capture_sil,
    cpu_snapshot,
    machine,
    print_table,
    progress,
    verdict,
)

GOAL_STEP_US = 10.0
GOAL_TICK_US = 60.0
GOAL_PACK_X = 5.0
GOAL_SIL_S = 3.0
GOAL_FLOOR = 3.0
GOAL_BAKE_S = 0.5
GOAL_NAIVE_X = 2.0
#: The issue's bound on 2 workers over 1 on a 2-core machine.
GOAL_CAMPAIGN_SCALING = 1.7
#: The issue's bound on a slower tick: the working tree / the commit compared with.
GOAL_TICK_RATIO = 1.05
#: Issue 22: telemetry (``--record`` and ``--foxglove``) may cost the loop's tick at most 10 %.
GOAL_TELEMETRY_RATIO = 1.10
TICK_ROUNDS = 7
TICK_ROUNDS_QUICK = 3
MAX_TICK_ROUNDS = 100


def _commit() -> dict[str, Any]:
    """The commit measured and whether the tree had local changes (others edit it)."""
    def git(*args: str) -> str:
        try:
            return subprocess.run(["git", "-C", str(REPO_ROOT), *args], capture_output=True,
                                  text=True, timeout=10, check=False).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""
    head = git("rev-parse", "--short", "HEAD")
    dirty = git("status", "--porcelain", "--untracked-files=no", "--", "omr_fw", "hil")
    return {"commit": head or None, "dirty": bool(dirty) if head else None}


def _campaign(runs: int) -> dict[str, Any]:
    """:func:`bench.campaign.bench_campaign`, or why not (Dask is an optional extra)."""
    try:
        return campaign.bench_campaign(runs)
    except ImportError as exc:
        return {"error": f"Dask not installed ({exc}): pip install 'omr-fw[campaign]'"}


def _f(v: float, fmt: str = ".1f") -> str:
    return format(v, fmt)


def _tick_against(revs: list[str], rounds: int, max_ticks: int | None,
                  callgrind: bool) -> int:
    """``--tick-against``: each REV's tick beside the working tree's; tables, then the JSON line."""
    wall0 = time.perf_counter()
    load_start = os.getloadavg()
    mach = machine()
    summary: dict[str, Any] = {}
    details: dict[str, Any] = {}
    for rev in revs:
        r = tick_against.compare(rev, rounds, max_ticks=max_ticks, callgrind=callgrind,
                                 progress=progress)
        details[rev] = r
        summary[f"tick_ratio_vs_{rev}"] = r["ratio_median"]
        rows = [Row(f"round {i + 1}: {rev} / working tree p50 [µs], ratio",
                    f"{a:.1f} / {b:.1f}, {b / a:.3f}")
                for i, (a, b) in enumerate(zip(r["p50_us_rev"], r["p50_us_work"], strict=True))]
        rows.append(Row(f"tick_ratio_vs_{rev} (median of {rounds})", f"{r['ratio_median']:.3f}",
                        f"<= {GOAL_TICK_RATIO:g}", verdict(r["ratio_median"] <= GOAL_TICK_RATIO)))
        cg = r["callgrind"]
        if isinstance(cg, dict):
            summary[f"tick_ir_ratio_vs_{rev}"] = cg["ratio"]
            rows.append(Row(f"callgrind instructions per tick ({cg['window'][0]}.."
                            f"{cg['window'][1] - 1}): {rev} / working tree",
                            f"{cg['ir_per_tick_rev']:.0f} / {cg['ir_per_tick_work']:.0f}"))
            rows.append(Row(f"tick_ir_ratio_vs_{rev}", f"{cg['ratio']:.4f}",
                            f"<= {GOAL_TICK_RATIO:g}", verdict(cg["ratio"] <= GOAL_TICK_RATIO)))
        elif cg is not None:
            rows.append(Row("callgrind instructions per tick", f"not measured ({cg})"))
        rows.append(Row("the two SIL captures hold the same frames",
                        "yes" if r["same_frames"] else "no (the behaviour differs)"))
        print_table(f"Firmware tick of {rev} ({r['commit'][:12]}) beside the working tree, "
                    f"running ticks{'' if max_ticks is None else f' of the first {max_ticks}'}",
                    rows)
    wall = time.perf_counter() - wall0
    print(f"\nbench wall time {wall:.0f} s; load average {load_start[0]:.2f} at start, "
          f"{os.getloadavg()[0]:.2f} at end")
    summary.update({"rounds": rounds, "bench_wall_s": wall, "loadavg_start": load_start,
                    "loadavg_end": os.getloadavg(), "machine": mach, **_commit(),
                    "details": {"tick_against": details}})
    print(json.dumps(summary, separators=(",", ":"), default=float))
    return 0


def _odrive_table(od: dict[str, Any], own_tick_us: float, own_ratio: float) -> None:
    """The ODrive backend's tick and SIL/floor ratio beside the own protocol's (same run)."""
    tk = od["tick_running"]
    print_table("ODrive backend (motors.protocol = odrive, same trajectory, plant and method)", [
        Row(f"tick p50 running, odrive / own [µs] ({tk['n']} ticks)",
            f"{tk['p50']:.1f} / {own_tick_us:.1f}", f"p50 <= {GOAL_TICK_US:g}",
            verdict(tk["p50"] <= GOAL_TICK_US)),
        Row("frames read / sent per tick", f"{od['frames_in_per_tick']:.2f} / "
                                           f"{od['frames_out_per_tick']:.2f}"),
        Row(f"SIL 100 Hz µs per tick / python-can floor ({od['runs']} pairs)",
            f"{od['sil_us_per_tick']:.0f} / {od['floor_us_per_tick']:.0f}"),
        Row("sil_floor_ratio 100 Hz, odrive / own", f"{od['sil_floor_ratio']:.2f} / "
                                                    f"{own_ratio:.2f}",
            f"<= {GOAL_FLOOR:g}", verdict(od["sil_floor_ratio"] <= GOAL_FLOOR)),
    ])


def _backend_table(title: str, name: str, b: dict[str, Any], own_tick_us: float,
                   own_ratio: float) -> None:
    """Another backend's tick and SIL/floor ratio beside the own protocol's (same run)."""
    tk = b["tick_running"]
    print_table(title, [
        Row(f"tick p50 running, {name} / own [µs] ({tk['n']} ticks)",
            f"{tk['p50']:.1f} / {own_tick_us:.1f}", f"p50 <= {GOAL_TICK_US:g}",
            verdict(tk["p50"] <= GOAL_TICK_US)),
        Row("frames read / sent per tick", f"{b['frames_in_per_tick']:.2f} / "
                                           f"{b['frames_out_per_tick']:.2f}"),
        Row(f"SIL 100 Hz µs per tick / python-can floor ({b['runs']} pairs)",
            f"{b['sil_us_per_tick']:.0f} / {b['floor_us_per_tick']:.0f}"),
        Row(f"sil_floor_ratio 100 Hz, {name} / own", f"{b['sil_floor_ratio']:.2f} / "
                                                    f"{own_ratio:.2f}",
            f"<= {GOAL_FLOOR:g}", verdict(b["sil_floor_ratio"] <= GOAL_FLOOR)),
    ])


def main(argv: list[str] | None = None) -> int:
    """Run every measurement, print the tables, then the JSON line."""
    p = argparse.ArgumentParser(
        prog="python bench/run.py",
        description="What the loop costs on this machine: tables, then one JSON line (the "
                    "last line of stdout). Progress goes to stderr.")
    p.add_argument("--quick", action="store_true",
                   help="every measurement, shorter (about a minute)")
    p.add_argument("--tick-against", action="append", metavar="REV", default=[],
                   help="measure only the tick: commit REV's beside the working tree's, "
                        "interleaved in one run (repeatable)")
    p.add_argument("--tick-rounds", type=int, metavar="N",
                   help=f"rounds of --tick-against (default {TICK_ROUNDS}, "
                        f"{TICK_ROUNDS_QUICK} with --quick)")
    p.add_argument("--tick-max-ticks", type=int, metavar="N",
                   help="--tick-against times only the first N ticks of each replay")
    p.add_argument("--no-callgrind", action="store_true",
                   help="--tick-against without callgrind's instruction counts")
    args = p.parse_args(argv)
    if not __debug__:
        p.error("run without -O: the bit-exactness and same-result checks are asserts")
    q = args.quick
    if args.tick_against:
        rounds = args.tick_rounds or (TICK_ROUNDS_QUICK if q else TICK_ROUNDS)
        if not 1 <= rounds <= MAX_TICK_ROUNDS:
            p.error(f"--tick-rounds must be 1..{MAX_TICK_ROUNDS}, got {rounds}")
        if args.tick_max_ticks is not None and args.tick_max_ticks < 1:
            p.error(f"--tick-max-ticks must be at least 1, got {args.tick_max_ticks}")
        try:
            return _tick_against(args.tick_against, rounds, args.tick_max_ticks,
                                 not args.no_callgrind)
        except tick_against.TickAgainstError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    try:    # the backends and the telemetry measured need the dev extras; --tick-against not
        from bench import cia402, telemetry  # noqa: PLC0415
    except ImportError as exc:
        print(f"error: the full benchmark needs the dev install ({exc}): pip install -e "
              "'.[dev]'; --tick-against REV needs only the core", file=sys.stderr)
        return 2
    wall0 = time.perf_counter()
    load_start = os.getloadavg()
    cpu_start = cpu_snapshot()
    mach = machine()
    res: dict[str, Any] = {}

    progress("bake")
    res["bake"] = offline.bench_bake(repeat=2 if q else 5)
    res["busload"] = offline.bench_busload()

    progress("controller step")
    res["step"] = step.bench_step(100_000 if q else 300_000)
    res["alloc"] = step.bench_alloc(5_000 if q else 10_000)

    progress("SIL 100 Hz capture")
    cap100 = capture_sil(100.0)
    progress("SIL 100 Hz timed, alternating with its python-can floor")
    sil100 = sil.bench_sil(100.0, 1 if q else 3, cap100)
    if q:
        progress("SIL 1 kHz timed")
        sil1k = sil.bench_sil(1000.0, 1)
    else:
        progress("SIL 1 kHz capture")
        cap1k = capture_sil(1000.0)
        progress("SIL 1 kHz timed, alternating with its python-can floor")
        sil1k = sil.bench_sil(1000.0, 2, cap1k)
        del cap1k
    floor100, floor1k = sil100["floor"], sil1k["floor"]
    res["sil"] = {"100hz": sil100, "1khz": sil1k}

    progress("ODrive backend: tick (replay), SIL timed alternating with its floor")
    res["odrive"] = odrive.bench_odrive(runs=1 if q else 3, passes=1 if q else 3)

    progress("CiA 402 backend: tick (replay), SIL timed alternating with its floor")
    res["cia402"] = cia402.bench_cia402(runs=1 if q else 3, passes=1 if q else 3)

    progress("firmware tick (replay)")
    res["tick"], rep = tick.bench_tick(cap100, passes=1 if q else 3)
    progress("tick with telemetry off / on (paced replays, alternating blocks)")
    res["telemetry"] = telemetry.bench_telemetry(cap100, rounds=1 if q else 3,
                                                 ticks=400 if q else 2000)

    progress("codec vs cantools")
    res["codec_checked_frames"] = codec.check_all_messages(200 if q else 1000)
    res["codec"] = codec.bench_codec(cap100, repeat=3 if q else 5,
                                     max_frames=2000 if q else 10_000)

    progress("naive baseline")
    res["naive"] = naive.bench_naive(cap100, rep, 1500 if q else None)
    del cap100, rep

    progress("campaign throughput (plain loop, Dask 1 and 2 workers)")
    res["campaign"] = _campaign(8 if q else 24)

    progress("real-time loop (subprocesses)")
    res["realtime"] = realtime.bench_realtime(2.0 if q else 10.0)

    # ------------------------------------------------------------------------ the tables
    st, tk, cd, nv = res["step"], res["tick"], res["codec"], res["naive"]
    bk = res["bake"]
    print(f"omr-fw benchmarks ({'quick' if q else 'full'} run) on {mach['cpu']}, "
          f"{mach['cores']} cores, Python {mach['python']}, numpy {mach['numpy']}, "
          f"python-can {mach['python_can']}, cantools {mach['cantools']}")
    print_table("Controller step (LtvController.step, paper tables at 100 Hz)", [
        Row(f"step p50 / p99 / max over {st['n']} steps [µs]",
            f"{st['p50']:.2f} / {st['p99']:.2f} / {st['max']:.1f}",
            f"p50 <= {GOAL_STEP_US:g}", verdict(st["p50"] <= GOAL_STEP_US)),
        Row("step mean without per-call timers [µs]", f"{st['batch_mean_us']:.2f}"),
        Row("timer pair overhead in each sample [ns]", f"{st['timer_overhead_ns']:.0f}"),
        Row("largest transient allocation of a step [B]", f"{res['alloc']['alloc_peak_bytes']}",
            "<= 64 (tests)", verdict(res["alloc"]["alloc_peak_bytes"] <= 64)),
        Row("net growth in omr_fw/ over the steps [B]", f"{res['alloc']['alloc_growth_bytes']}"),
    ])
    run = tk["running"]
    print_table("Firmware tick (Firmware.tick on the virtual bus, SIL frames, bit-exact)", [
        Row(f"tick p50 / p99 / max, running ({run['n']} ticks) [µs]",
            f"{run['p50']:.1f} / {run['p99']:.1f} / {run['max']:.0f}",
            f"p50 <= {GOAL_TICK_US:g}", verdict(run["p50"] <= GOAL_TICK_US)),
        Row("tick p50 / p99, all ticks [µs]", f"{tk['all']['p50']:.1f} / {tk['all']['p99']:.1f}"),
        Row("  of which python-can's virtual bus, p50 [µs]",
            f"{tk['python_can_per_tick']['p50']:.1f}"),
        Row("tick p50 / p99 on a deque bus (no python-can copies) [µs]",
            f"{tk['running_lockstep_bus']['p50']:.1f} / {tk['running_lockstep_bus']['p99']:.1f}",
            f"p50 <= {GOAL_TICK_US:g}", verdict(tk["running_lockstep_bus"]["p50"] <= GOAL_TICK_US)),
        Row("frames read / sent per tick", f"{tk['frames_in_per_tick']:.2f} / "
                                           f"{tk['frames_out_per_tick']:.2f}"),
        Row("largest transient allocation of a tick [B]", f"{tk['tick_alloc_peak_bytes']}"),
        Row("telemetry_tick_ratio: loop tick with --record + --foxglove / without (median of "
            f"{res['telemetry']['rounds']})", f"{res['telemetry']['ratio_median']:.3f}",
            f"<= {GOAL_TELEMETRY_RATIO:g}",
            verdict(res["telemetry"]["ratio_median"] <= GOAL_TELEMETRY_RATIO)),
        Row("  loop tick p50 off / on [µs], ticks dropped",
            f"{res['telemetry']['off']['p50']:.1f} / {res['telemetry']['on']['p50']:.1f}, "
            f"{res['telemetry']['dropped']}"),
    ])
    ns = cd["ns_per_frame"]
    print_table(f"Codec vs cantools (SIL frames; bit-exact on them and on "
                f"{res['codec_checked_frames']} random frames)", [
        Row("pack + E2E: ours / cantools encode + CRC [µs]",
            f"{ns['pack_ours'] / 1e3:.2f} / {ns['pack_cantools'] / 1e3:.2f}"),
        Row("pack speed-up", f"{cd['pack_speedup']:.1f}x", f">= {GOAL_PACK_X:g}x",
            verdict(cd["pack_speedup"] >= GOAL_PACK_X)),
        Row("pack speed-up vs cantools encode without CRC",
            f"{cd['pack_speedup_vs_encode_only']:.1f}x"),
        Row("unpack: ours / cantools decode [µs]",
            f"{ns['unpack_ours'] / 1e3:.2f} / {ns['unpack_cantools'] / 1e3:.2f}"),
        Row("unpack speed-up", f"{cd['unpack_speedup']:.1f}x"),
        Row("rx (CRC + unpack) speed-up", f"{cd['rx_speedup']:.1f}x"),
        Row("CRC: ours / cantools [µs]",
            f"{ns['crc_ours'] / 1e3:.2f} / {ns['crc_cantools'] / 1e3:.2f}"),
        Row("CRC speed-up", f"{cd['crc_speedup']:.1f}x"),
    ])
    rows = []
    for key, s in (("100 Hz", sil100), ("1 kHz", sil1k)):
        rows.append(Row(f"SIL {key}: wall for {s['sim_time_s']:.1f} s robot time, median of "
                        f"{s['runs']} (min-max) [s]",
                        f"{s['wall_s']:.2f} ({min(s['wall_s_all']):.2f}-"
                        f"{max(s['wall_s_all']):.2f})",
                        f"<= {GOAL_SIL_S:g}" if key == "100 Hz" else "",
                        verdict(s["wall_s"] <= GOAL_SIL_S) if key == "100 Hz" else ""))
        rows.append(Row(f"SIL {key}: real-time factor, µs per tick",
                        f"{s['rtf']:.1f}x, {s['us_per_tick']:.0f}"))
    for key, fl in (("100 Hz", floor100), ("1 kHz", floor1k)):
        if fl is None:
            rows.append(Row(f"sil_floor_ratio {key}", "not measured (--quick)"))
            continue
        rows.append(Row(f"python-can floor {key}: {fl['frames_per_tick']:.2f} frames/tick "
                        f"[µs/tick]", f"{fl['floor_us_per_tick']:.0f}"))
        rows.append(Row(f"sil_floor_ratio {key}", f"{fl['sil_floor_ratio']:.2f}",
                        f"<= {GOAL_FLOOR:g}" if key == "100 Hz" else "",
                        verdict(fl["sil_floor_ratio"] <= GOAL_FLOOR) if key == "100 Hz"
                        else ""))
    print_table("SIL (run_sil, paper trajectory, default plant)", rows)
    _odrive_table(res["odrive"], res["tick"]["running"]["p50"], floor100["sil_floor_ratio"])
    _backend_table("CiA 402 backend (motors.protocol = cia402, generic drives, same trajectory, "
                   "plant and method)", "cia402", res["cia402"], res["tick"]["running"]["p50"],
                   floor100["sil_floor_ratio"])
    print_table("Bake (omr_fw.bake.bake, paper tables)", [
        Row(f"bake 100 Hz ({bk['100']['rows']} rows): median / first [s]",
            f"{bk['100']['median_s']:.3f} / {bk['100']['first_s']:.3f}"),
        Row(f"bake 1 kHz ({bk['1000']['rows']} rows): median / first [s]",
            f"{bk['1000']['median_s']:.3f} / {bk['1000']['first_s']:.3f}",
            f"< {GOAL_BAKE_S:g}", verdict(bk["1000"]["median_s"] < GOAL_BAKE_S)),
    ])
    print_table(f"Naive baseline (online Bézier + gains, numpy, cantools; {nv['ticks']} "
                f"running ticks)", [
        Row("naive tick p50 / p99 [µs]",
            f"{nv['naive']['p50']:.0f} / {nv['naive']['p99']:.0f}"),
        Row("firmware tick p50 / p99, same ticks [µs]",
            f"{nv['firmware_same_ticks']['p50']:.0f} / {nv['firmware_same_ticks']['p99']:.0f}"),
        Row("naive / firmware (p50)", f"{nv['naive_ratio']:.2f}x", f">= {GOAL_NAIVE_X:g}x",
            verdict(nv["naive_ratio"] >= GOAL_NAIVE_X)),
        Row("naive / firmware (mean)", f"{nv['naive_ratio_mean']:.2f}x"),
        Row("largest setpoint difference [rad/s]", f"{nv['max_setpoint_diff_rad_s']:.1e}",
            f"<= {naive.AGREE_RAD_S:g}", "checked"),
        Row("setpoint frames bit-identical", f"{100 * nv['setpoint_frames_identical']:.1f} %"),
    ])
    rows = []
    for key, variants in res["realtime"].items():
        for name, r in variants.items():
            label = f"{key} {name}"
            if "error" in r:
                rows.append(Row(label, f"failed: {r['error']}"))
                continue
            lt, wk = r["late_us"], r["work_us"]
            rows.append(Row(f"{label}: lateness p50 / p99 / max [µs], overruns",
                            f"{lt['p50']:.0f} / {lt['p99']:.0f} / {lt['max']:.0f}, "
                            f"{r['overruns']}"))
            rows.append(Row(f"{label}: work per tick p50 / p99 [µs]",
                            f"{wk['p50']:.0f} / {wk['p99']:.0f}"))
            for o in r["options"]:
                rows.append(Row(f"  {o['name']}", "applied" if o["applied"] else "NOT applied",
                                o["message"]))
    print_table(f"Real-time loop (RealTimeClock, firmware + emulator, "
                f"{'2' if q else '10'} s each; reported, not asserted)", rows)
    cp = res["campaign"]
    if "error" in cp:
        print_table("Campaign throughput", [Row("campaign", f"not measured: {cp['error']}")])
    else:
        print_table(f"Campaign throughput ({cp['runs']} runs of a short mission, runs/min)", [
            Row("plain loop of run_sil / Dask 1 worker / 2 workers",
                f"{cp['campaign_runs_per_min_loop']:.0f} / {cp['campaign_runs_per_min_1']:.0f} "
                f"/ {cp['campaign_runs_per_min_2']:.0f}"),
            Row("campaign_scaling (2 workers / 1)", f"{cp['campaign_scaling']:.2f}x",
                f">= {GOAL_CAMPAIGN_SCALING:g}x",
                verdict(cp["campaign_scaling"] >= GOAL_CAMPAIGN_SCALING)),
            Row("executor overhead per run vs the loop [s]",
                f"{cp['executor_overhead_s_per_run']:.3f}"),
        ])
    bl = res["busload"]
    rows = [Row(f"{c['rate_hz']:g} Hz at {c['bitrate'] // 1000} kbit/s",
                f"{100 * c['fraction']:.1f} % ({c['frames_per_s']:.0f} frames/s)")
            for c in bl["cases"]]
    for b in offline.BITRATES:
        k = b // 1000
        rows.append(Row(f"highest rate at {k} kbit/s: 100 % / 70 %",
                        f"{bl[f'max_rate_hz_{k}k']:.0f} / {bl[f'max_rate_hz_{k}k_70pct']:.0f} Hz"))
    print_table(f"Bus load (omr_fw.protocol.busload, worst-case stuffing, "
                f"{bl['frame_bits_8_bytes']} bits per 8-byte frame)", rows)

    wall = time.perf_counter() - wall0
    cpu_end = cpu_snapshot()
    others_cpu_s = (cpu_end[0] - cpu_start[0]) - (cpu_end[1] - cpu_start[1])
    summary = {
        "step_us_p50": st["p50"], "step_us_p99": st["p99"], "step_us_max": st["max"],
        "tick_us_p50": run["p50"], "tick_us_p99": run["p99"], "tick_us_max": run["max"],
        "alloc_peak_bytes": res["alloc"]["alloc_peak_bytes"],
        "pack_speedup": cd["pack_speedup"], "unpack_speedup": cd["unpack_speedup"],
        "crc_speedup": cd["crc_speedup"],
        "sil_rtf_100hz": sil100["rtf"], "sil_rtf_1khz": sil1k["rtf"],
        "sil_wall_s_100hz": sil100["wall_s"], "sil_wall_s_1khz": sil1k["wall_s"],
        "sil_floor_ratio": floor100["sil_floor_ratio"],
        "sil_floor_ratio_1khz": floor1k["sil_floor_ratio"] if floor1k else None,
        "tick_us_p50_odrive": res["odrive"]["tick_running"]["p50"],
        "sil_floor_ratio_odrive": res["odrive"]["sil_floor_ratio"],
        "tick_us_p50_cia402": res["cia402"]["tick_running"]["p50"],
        "sil_floor_ratio_cia402": res["cia402"]["sil_floor_ratio"],
        "bake_s_100hz": bk["100"]["median_s"], "bake_s_1khz": bk["1000"]["median_s"],
        "naive_ratio": nv["naive_ratio"],
        "campaign_runs_per_min_1": res["campaign"].get("campaign_runs_per_min_1"),
        "campaign_runs_per_min_2": res["campaign"].get("campaign_runs_per_min_2"),
        "campaign_scaling": res["campaign"].get("campaign_scaling"),
        "telemetry_tick_ratio": res["telemetry"]["ratio_median"],
        "busload": {f"{c['rate_hz']:g}hz_{c['bitrate'] // 1000}k": c["fraction"]
                    for c in bl["cases"]},
        "quick": q,
        "bench_wall_s": wall,
        "loadavg_start": load_start,
        "loadavg_end": os.getloadavg(),
        "other_processes_cores": others_cpu_s / wall,
        "machine": mach,
        **_commit(),
        "details": res,
    }
    print(f"\nbench wall time {wall:.0f} s; load average {load_start[0]:.2f} at start, "
          f"{os.getloadavg()[0]:.2f} at end; other processes kept {others_cpu_s / wall:.2f} of "
          f"{mach['cores']} cores busy on average")
    print(json.dumps(summary, separators=(",", ":"), default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
