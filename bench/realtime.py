"""The real-time loop on this machine: lateness and overruns, with and without deploy options.

Why this shape: ``omr-fw run`` ticks a :class:`~omr_fw.runtime.clock.RealTimeClock` on absolute
deadlines, so what the machine adds is the lateness of each wake-up (and whole periods lost,
counted as overruns). Here the same clock drives the real ``Firmware`` against the emulator
(default plant) on python-can's virtual bus: each tick integrates the emulator to the tick's
time, runs ``Firmware.tick`` and lets the emulator take the setpoints, so the work per tick is
the firmware's plus the emulator's (more than on target, where the emulator is elsewhere). The
work per tick is reported next to the lateness.

Each variant runs in its own process, so that SCHED_FIFO, ``mlockall`` and ``gc.freeze`` never
leak into the rest of the bench: ``plain`` applies nothing, ``deploy`` applies
``apply_deploy_options(realtime_priority=10, gc_freeze=True, mlockall=True)`` after start-up as
``omr-fw run`` does, and reports each option's result (as root they usually apply; in a
container or without limits they fail, and the loop still runs). A noisy VM: these are
reported, never asserted.

Child mode: ``python bench/realtime.py --child --rate HZ --duration S [--deploy]`` prints one
JSON line.
"""

from __future__ import annotations

import argparse
import json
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

import can  # noqa: E402

from bench.common import fresh_channel, paper, us_stats  # noqa: E402

DEPLOY = {"realtime_priority": 10, "cpu_affinity": (), "gc_freeze": True, "mlockall": True}


def run_child(rate_hz: float, duration_s: float, deploy: bool) -> dict[str, Any]:
    """The loop itself (in the child process)."""
    from hil.emulator import Emulator  # noqa: PLC0415
    from hil.plant_config import load_plant  # noqa: PLC0415
    from omr_fw.protocol.dbc import load_dbc  # noqa: PLC0415
    from omr_fw.runtime.clock import RealTimeClock  # noqa: PLC0415
    from omr_fw.runtime.deploy_opts import apply_deploy_options  # noqa: PLC0415
    from omr_fw.runtime.firmware import Firmware  # noqa: PLC0415

    cfg, tables = paper(rate_hz)
    db = load_dbc()
    channel = fresh_channel("bench-rt")
    bus_fw = can.Bus(interface="virtual", channel=channel)
    bus_emu = can.Bus(interface="virtual", channel=channel)
    start = (float(tables.column("x_m")[0]), float(tables.column("y_m")[0]),
             float(tables.column("phi_rad")[0]))
    period_ns = round(1e9 / rate_hz)
    n_ticks = round(duration_s * rate_hz)
    work = [0] * n_ticks
    try:
        fw = Firmware(cfg, tables, bus_fw, db=db)
        fw.request_autostart()
        emu = Emulator(cfg, load_plant("default"), bus_emu, rate_hz=rate_hz,
                       initial_pose=start, db=db)
        options = apply_deploy_options(**DEPLOY) if deploy else []  # type: ignore[arg-type]
        clock = RealTimeClock(cfg.period_s)
        pc = time.perf_counter_ns
        i = 0
        wall0 = time.perf_counter()
        clock.start()
        while True:
            k = clock.wait_next()
            if k >= n_ticks:
                break
            t0 = pc()
            emu.run_until(k * period_ns)
            fw.tick(k)
            emu.receive()
            work[i] = pc() - t0
            i += 1
        wall = time.perf_counter() - wall0
        fw.shutdown()
        status = fw.status()
    finally:
        bus_fw.shutdown()
        bus_emu.shutdown()
    late = us_stats(clock.stats.samples_ns)
    return {
        "rate_hz": rate_hz,
        "duration_s": duration_s,
        "wall_s": wall,
        "deploy": deploy,
        "options": [{"name": o.name, "applied": o.applied, "message": o.message}
                    for o in options],
        "ticks_run": i,
        "overruns": clock.stats.overruns,
        "late_us": late,
        "work_us": us_stats(work[:i]),
        "final_state": status.state.name.lower(),
        "rejected_frames": status.frames_rejected,
    }


def run_variant(rate_hz: float, duration_s: float, deploy: bool) -> dict[str, Any]:
    """One variant in a fresh interpreter; its JSON line, or the error it died with."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--rate", str(rate_hz),
           "--duration", str(duration_s)] + (["--deploy"] if deploy else [])
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=duration_s + 120,
                         check=False)
    if res.returncode != 0 or not res.stdout.strip():
        return {"rate_hz": rate_hz, "deploy": deploy,
                "error": (res.stderr.strip().splitlines() or ["no output"])[-1]}
    result: dict[str, Any] = json.loads(res.stdout.strip().splitlines()[-1])
    return result


def bench_realtime(duration_s: float, rates: tuple[float, ...] = (100.0, 1000.0)
                   ) -> dict[str, dict[str, Any]]:
    """Both variants at each rate: ``{"100hz": {"plain": ..., "deploy": ...}, ...}``."""
    out: dict[str, dict[str, Any]] = {}
    for rate in rates:
        key = f"{rate / 1000:g}khz" if rate >= 1000 else f"{rate:g}hz"
        out[key] = {"plain": run_variant(rate, duration_s, deploy=False),
                    "deploy": run_variant(rate, duration_s, deploy=True)}
    return out


def main(argv: list[str] | None = None) -> int:
    """Child mode, or both variants at 100 Hz and 1 kHz printed as JSON."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--child", action="store_true", help="run one variant in this process")
    p.add_argument("--rate", type=float, default=100.0, help="loop rate [Hz]")
    p.add_argument("--duration", type=float, default=10.0, help="seconds of loop")
    p.add_argument("--deploy", action="store_true", help="apply the deployment options")
    args = p.parse_args(argv)
    if args.child:
        print(json.dumps(run_child(args.rate, args.duration, args.deploy)))
    else:
        print(json.dumps(bench_realtime(args.duration), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
