"""The soak: hours of simulated time in lockstep, the mission repeated, faults on and off.

    python -m hil.soak --hours 1 --rate 1000 [--seed N] [--json]
    omr-hil soak --hours 1 --rate 1000 [--seed N] [--json]

What it checks, on the same :class:`~hil.sil.Rig` as ``omr-fw sim``:

* **the robot stops whenever it must**: faults are drawn at random (name, wheel, duration from
  20 ms to 3 s, so some outlast their timeout and some do not) while the mission runs; every one
  whose expected reaction (:mod:`hil.faults`) is a stop must stop the ground-truth robot within
  its bound, and every judged one must end in the expected fault code (or none);
* **every frame is accounted for**: what each node sent is what the others received plus what
  the faults dropped or hold (:meth:`hil.sil.Rig.frames`), over the whole run;
* **no memory growth**: the resident set size, sampled every simulated minute from
  ``/proc/self/statm`` (``resource`` where there is no procfs), does not grow between the first
  and the last quarter of the run beyond :data:`RSS_GROWTH_LIMIT_MB`.

An operator is simulated too: after a fault, once the fault is over and the robot has stopped,
it carries the robot back to the start (``Emulator.place``), sends Reset, then Start, through
HostCommand frames on the bus (so the host link's rate limit is in the loop); after a finished
mission (the paper's curve is closed) it sends Start again. The figures are printed, then one
JSON line; the exit status is 1 when a check failed.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from hil.angles import wrap_angle_rad
from hil.codec import FrameCodec, choice_value
from hil.faults import REGISTRY, Injection
from hil.plant_config import load_plant
from hil.sil import STOP_SPEED_M_S, FaultTracker, Rig
from omr_fw.cli_options import check_seed, flag_number
from omr_fw.config import Config, load_config, replace
from omr_fw.errors import UsageError
from omr_fw.runtime.states import State
from omr_fw.tables import Tables

#: The resident set may grow this much between the first and the last quarter [MB] (allocator
#: noise; a leak of one object per frame would be hundreds of MB per simulated hour).
RSS_GROWTH_LIMIT_MB = 8.0
#: Simulated seconds between RSS samples.
RSS_EVERY_S = 60.0
#: Shortest and longest fault [s] (log-uniform between).
FAULT_MIN_S = 0.02
FAULT_MAX_S = 3.0
#: The pause between faults [s]: mostly short, sometimes longer than a mission (141 s on the
#: paper's path), so that some missions run to their end and start again.
GAP_SHORT_S = (5.0, 60.0)
GAP_LONG_S = (150.0, 300.0)
GAP_LONG_SHARE = 0.3
#: A fault is injected only if the mission has this much more to run after it [s].
MISSION_LEFT_S = 3.0
#: Violations kept in the report (the count is always complete).
KEEP_VIOLATIONS = 20
#: The operator waits this long between its actions [s] (longer than the host rate limit).
OPERATOR_PAUSE_S = 0.5
#: Longest soak [simulated hours]: a week, far beyond any soak worth its wall time (the
#: simulation runs at a few times real time), so that a slip such as ``--hours 1e9`` is refused
#: instead of running for ever.
MAX_SOAK_HOURS = 168.0


def rss_mb() -> float:
    """Resident set size of this process now [MB]."""
    try:
        resident_pages = int(Path("/proc/self/statm").read_text(encoding="ascii").split()[1])
        return resident_pages * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        # No procfs: the peak, which still shows a leak (it only grows), in kB on Linux.
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


@dataclass
class _PerFault:
    injected: int = 0
    judged: int = 0
    as_expected: int = 0
    stops_required: int = 0
    stopped_in_time: int = 0
    detected: int = 0
    max_stop_latency_s: float = 0.0
    max_detection_latency_s: float = 0.0


@dataclass
class SoakResult:
    """The soak's figures (``report``, JSON-ready) and whether every check passed."""

    report: dict[str, Any]
    failures: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when every check passed."""
        return not self.failures


class _Host:
    """The operator's HostCommand frames, from the rig's third node (hil's own codec)."""

    def __init__(self, rig: Rig) -> None:
        msg = rig.db.get_message_by_name("HostCommand")
        self.codec = FrameCodec(msg, ("Host_Command",))
        self.codes = {name: choice_value(msg, "Host_Command", name)
                      for name in ("Start", "Reset")}
        self.counter = 0
        assert rig.bus_node is not None
        self.bus = rig.bus_node
        self.sent = 0

    def send(self, name: str) -> None:
        data = self.codec.encode(self.counter, (self.codes[name],))
        self.counter = (self.counter + 1) & 0xF
        self.bus.send(can.Message(arbitration_id=self.codec.frame_id, is_extended_id=False,
                                  data=data))
        self.sent += 1


def _random_injection(rng: np.random.Generator, at_s: float) -> Injection:
    """A fault drawn at random: name, wheel, duration; other parameters at their defaults."""
    names = list(REGISTRY)
    spec = REGISTRY[names[int(rng.integers(0, len(names)))]]
    params: dict[str, Any] = {p.name: p.default for p in spec.params}
    if "wheel" in params:
        params["wheel"] = int(rng.integers(1, 5))
    for_s = float(math.exp(rng.uniform(math.log(FAULT_MIN_S), math.log(FAULT_MAX_S))))
    if spec.name == "overrun":
        params["late"] = round(float(rng.uniform(0.01, 0.15)), 3)
        for_s = 0.0
    if spec.name == "cmd-replay":
        params["lag"] = int(rng.integers(0, 16))
        params["seen"] = int(rng.integers(0, 2))
    text = f"{spec.name}:at={at_s:.3f},for={for_s:.3f}"
    return Injection(spec=spec, at_s=round(at_s, 6), for_s=round(for_s, 6), params=params,
                     text=text)


def _gap_s(rng: np.random.Generator, long_share: float) -> float:
    lo, hi = GAP_LONG_S if float(rng.random()) < long_share else GAP_SHORT_S
    return float(rng.uniform(lo, hi))


def run_soak(cfg: Config, tables: Tables, *, duration_s: float, seed: int = 0,
             plant_name: str = "default", rss_every_s: float = RSS_EVERY_S,
             long_gap_share: float = GAP_LONG_SHARE,
             progress: Callable[[float], None] | None = None) -> SoakResult:
    """Soak the firmware for ``duration_s`` of simulated time (see the module docstring).

    ``long_gap_share``: how often the pause before the next fault is longer than a mission (a
    short soak sets 0 to see more faults).
    """
    plant = load_plant(plant_name)
    rng = np.random.default_rng([seed, 0x50A4])
    rig = Rig(cfg, plant, tables, seed=seed, with_node=True)
    try:
        return _soak(rig, duration_s, rng, seed=seed, plant_name=plant_name, progress=progress,
                     rss_every_s=rss_every_s, long_gap_share=long_gap_share)
    finally:
        rig.shutdown()


def _soak(rig: Rig, duration_s: float, rng: np.random.Generator, *, seed: int,
          plant_name: str, progress: Callable[[float], None] | None, rss_every_s: float,
          long_gap_share: float) -> SoakResult:
    cfg = rig.cfg
    fw, emu = rig.fw, rig.emu
    period_s = cfg.period_s
    ticks = round(duration_s / period_s)
    ctx = rig.context()
    host = _Host(rig)
    per_fault: dict[str, _PerFault] = {name: _PerFault() for name in REGISTRY}
    violations: list[dict[str, Any]] = []
    n_violations = 0
    unexpected: list[dict[str, Any]] = []
    n_unexpected = 0
    trackers: dict[int, FaultTracker] = {}
    rss: list[tuple[float, float]] = []
    rss_every = max(1, round(rss_every_s / period_s))
    pause = round(OPERATOR_PAUSE_S / period_s)
    next_fault = round(_gap_s(rng, long_gap_share) / period_s)
    next_action = round(1.0 / period_s)
    fault_busy_until = -1
    starts = start_commands = finished = resets = placements = 0
    was_state = fw.status().state
    x0, y0, phi0 = rig.start_pose
    wall0 = time.perf_counter()
    k = 0
    for k in range(ticks):
        for i in rig.step(k):
            trackers[i] = FaultTracker(rig, rig.runner.injection(i), k, ctx)
        st = fw.status()
        for i in list(trackers):
            tracker = trackers[i]
            tracker.update(k, st)
            if tracker.done:
                n_violations += _account(per_fault, tracker.entry(), violations)
                del trackers[i]
                rig.runner.forget(i)
        state = st.state
        if state != was_state:
            if state == State.FINISHED:
                finished += 1
            elif state == State.RUNNING:
                starts += 1
            elif state == State.FAULT and not trackers and k > fault_busy_until:
                n_unexpected += 1
                if len(unexpected) < KEEP_VIOLATIONS:
                    unexpected.append({"t_s": round(k * period_s, 3),
                                       "fault": st.fault.name.lower()})
            was_state = state
        # Faults: one at a time, while the mission runs.
        if state == State.RUNNING and not trackers and k >= next_fault and k > fault_busy_until:
            inj = _random_injection(rng, (k + 1) * period_s)
            left = st.n_rows - st.row
            if left * period_s < inj.for_s + MISSION_LEFT_S:
                # The mission's own end would stop the robot during the fault: next mission.
                next_fault = k + left + round(_gap_s(rng, long_gap_share) / period_s)
            else:
                rig.runner.add(inj)
                per_fault[inj.name].injected += 1
                end = k + 1 + max(1, round(inj.for_s / period_s))
                fault_busy_until = end + round(1.0 / period_s)
                next_fault = end + round(_gap_s(rng, long_gap_share) / period_s)
        # The operator.
        if k >= next_action and not trackers and k > fault_busy_until \
                and state not in (State.RUNNING, State.ARMED, State.STOPPING) \
                and rig.robot_speed_m_s() < STOP_SPEED_M_S:
            tr = emu.truth
            far = (math.hypot(tr.x_m - x0, tr.y_m - y0) > 0.05
                   or abs(wrap_angle_rad(tr.phi_rad - phi0)) > 0.05)
            if far:
                emu.place(rig.start_pose)
                placements += 1
                next_action = k + 2 * pause       # the pose re-acquires before Start
            elif state in (State.FAULT, State.EMERGENCY_STOP):
                host.send("Reset")
                resets += 1
                next_action = k + pause
            else:
                host.send("Start")
                start_commands += 1
                next_action = k + round(cfg.runtime.arming_timeout_s / period_s) + pause
        if k % rss_every == 0:
            rss.append((k * period_s, rss_mb()))
        if progress is not None and k % 10000 == 0:
            progress(k / ticks)
    wall_s = time.perf_counter() - wall0
    for tracker in trackers.values():
        n_violations += _account(per_fault, tracker.entry(), violations)
    rss.append((ticks * period_s, rss_mb()))
    frames = rig.frames()
    frames["host_frames_sent"] = host.sent
    growth, rss_summary = _rss_growth(rss, rss_every_s)
    sim_s = ticks * period_s
    failures: list[str] = []
    if n_violations:
        failures.append(f"{n_violations} fault(s) without the expected reaction")
    if not frames["balanced"]:
        failures.append("frames do not balance")
    if growth > RSS_GROWTH_LIMIT_MB:
        failures.append(f"resident memory grew by {growth:.1f} MB (limit "
                        f"{RSS_GROWTH_LIMIT_MB:g} MB)")
    report: dict[str, Any] = {
        "plant": plant_name, "seed": seed, "rate_hz": cfg.controller.rate_hz,
        "sim_time_s": sim_s, "ticks": ticks, "firmware_ticks": rig.fw_ticks, "wall_s": wall_s,
        "realtime_factor": sim_s / wall_s if wall_s > 0 else math.inf,
        "missions_started": starts, "missions_finished": finished,
        "start_commands": start_commands, "resets": resets,
        "placements": placements,
        "faults_injected": sum(p.injected for p in per_fault.values()),
        "faults_judged": sum(p.judged for p in per_fault.values()),
        "faults_as_expected": sum(p.as_expected for p in per_fault.values()),
        "stops_required": sum(p.stops_required for p in per_fault.values()),
        "stops_in_time": sum(p.stopped_in_time for p in per_fault.values()),
        "violations": n_violations, "violation_examples": violations,
        "unexpected_faults": n_unexpected, "unexpected_fault_examples": unexpected,
        "per_fault": {name: vars(p) for name, p in per_fault.items() if p.injected},
        "frames": frames, "rss": rss_summary, "rss_growth_mb": growth,
        "ok": not failures, "failures": failures,
    }
    return SoakResult(report=report, failures=failures)


def _account(per_fault: dict[str, _PerFault], entry: dict[str, Any],
             violations: list[dict[str, Any]]) -> int:
    """Add one fault's entry to the figures; returns 1 when it is a violation."""
    p = per_fault[entry["name"]]
    if entry["detected_at_s"] is not None:
        p.detected += 1
        p.max_detection_latency_s = max(p.max_detection_latency_s,
                                        entry["detection_latency_s"] or 0.0)
    if entry["expected_stop"] and entry["as_expected"] is not None:
        p.stops_required += 1
        latency = entry["stop_latency_s"]
        if latency is not None and latency <= entry["expected_stop_within_s"]:
            p.stopped_in_time += 1
    if entry["stop_latency_s"] is not None:
        p.max_stop_latency_s = max(p.max_stop_latency_s, entry["stop_latency_s"])
    if entry["as_expected"] is None:
        return 0
    p.judged += 1
    if entry["as_expected"]:
        p.as_expected += 1
        return 0
    if len(violations) < KEEP_VIOLATIONS:
        violations.append({k: entry[k] for k in (
            "injection", "injected_at_s", "fault", "expected_fault", "stop_latency_s",
            "expected_stop_within_s", "reaction")})
    return 1


def _rss_growth(samples: Sequence[tuple[float, float]], every_s: float
                ) -> tuple[float, dict[str, Any]]:
    """Growth [MB] from the first to the last quarter of the samples (medians), and a summary.

    The first sample is start-up (imports, tables, buses): the quarters are taken after it.
    """
    values = [mb for _, mb in samples]
    body = values[1:] if len(values) > 2 else values
    quarter = max(1, len(body) // 4)
    first = float(np.median(body[:quarter]))
    last = float(np.median(body[-quarter:]))
    summary = {"samples": len(values), "start_mb": round(values[0], 2),
               "first_quarter_mb": round(first, 2), "last_quarter_mb": round(last, 2),
               "max_mb": round(max(values), 2), "every_s": every_s}
    return round(last - first, 3), summary


def format_report(r: dict[str, Any]) -> str:
    """The soak's figures as text."""
    f = r["frames"]
    lines = [
        (f"soak: {r['sim_time_s'] / 3600:.3g} h of simulated time at {r['rate_hz']:g} Hz "
        f"({r['ticks']} ticks, {r['firmware_ticks']} firmware ticks), plant {r['plant']}, "
        f"seed {r['seed']}: {r['wall_s']:.0f} s of wall time (real-time factor "
        f"{r['realtime_factor']:.2f})"),
        (f"missions: {r['missions_started']} started, {r['missions_finished']} finished; "
        f"{r['resets']} resets, {r['placements']} times carried back to the start"),
        (f"faults: {r['faults_injected']} injected, {r['faults_judged']} judged, "
        f"{r['faults_as_expected']} as expected; stops required {r['stops_required']}, in "
        f"time {r['stops_in_time']}; violations {r['violations']}; faults with no injection "
        f"{r['unexpected_faults']}"),
    ]
    for name, p in r["per_fault"].items():
        lines.append(f"  {name:20} {p['injected']:4} injected, {p['as_expected']:4}/"
                     f"{p['judged']:<4} as expected, stops {p['stopped_in_time']}/"
                     f"{p['stops_required']}, worst stop {p['max_stop_latency_s']:.3f} s")
    lines += [
        (f"frames: firmware sent {f['firmware_sent']} (on the bus {f['on_bus_from_firmware']}, "
        f"dropped {f['fault_dropped_tx']}, added {f['fault_added_tx']}, held "
        f"{f['fault_held_tx']}), emulator sent {f['emulator_sent']}, third node sent "
        f"{f['node_sent']}; firmware received {f['firmware_received']} + dropped "
        f"{f['fault_dropped_rx']} + unread {f['firmware_unread']}, emulator received "
        f"{f['emulator_received']} + unread {f['emulator_unread']}: "
        f"{'balanced' if f['balanced'] else 'NOT BALANCED'}"),
        (f"resident memory: {r['rss']['first_quarter_mb']:.1f} MB in the first quarter, "
        f"{r['rss']['last_quarter_mb']:.1f} MB in the last (growth {r['rss_growth_mb']:+.2f} "
        f"MB, max {r['rss']['max_mb']:.1f} MB, {r['rss']['samples']} samples)"),
        "result: " + ("ok" if r["ok"] else "FAILED: " + "; ".join(r["failures"])),
    ]
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The soak's options (shared by ``python -m hil.soak`` and ``omr-hil soak``)."""
    parser.add_argument("--hours", type=float, default=None, metavar="H",
                        help="simulated hours (default 1)")
    parser.add_argument("--minutes", type=float, default=None, metavar="M",
                        help="simulated minutes (instead of --hours)")
    parser.add_argument("--rate", type=float, default=1000.0, metavar="HZ",
                        help="loop rate (default 1000)")
    parser.add_argument("--seed", type=int, default=0, metavar="N",
                        help="seed of the noise and of the fault draw (default 0)")
    parser.add_argument("--plant", default="default", metavar="ideal|default",
                        help="named plant (default: default)")
    parser.add_argument("--json", action="store_true",
                        help="print only the JSON line")


def run_from_args(args: argparse.Namespace) -> int:
    """Run the soak the options describe; prints the figures and the JSON line."""
    if args.hours is not None and args.minutes is not None:
        raise UsageError("give --hours or --minutes, not both", "--minutes")
    duration_s = 3600.0 * (args.hours if args.hours is not None else 1.0)
    if args.minutes is not None:
        duration_s = 60.0 * args.minutes
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise UsageError(f"must be a positive duration, got {duration_s:g} s",
                         "--hours/--minutes")
    if duration_s > 3600.0 * MAX_SOAK_HOURS:
        raise UsageError(f"must be at most {MAX_SOAK_HOURS:g} h of simulated time, got "
                         f"{duration_s / 3600.0:g} h", "--hours/--minutes")
    base = load_config()
    # --rate stands for controller.rate_hz: the key's bounds (1 Hz to 10 kHz) are the flag's.
    rate_hz = flag_number(str(args.rate), "--rate", base, "controller", "rate_hz")
    check_seed(args.seed)
    from omr_fw.bake import bake  # noqa: PLC0415 (offline maths: only when soaking)

    cfg = replace(base, "controller", rate_hz=rate_hz)
    tables = bake(cfg)
    result = run_soak(cfg, tables, duration_s=duration_s, seed=args.seed,
                      plant_name=str(args.plant))
    if not args.json:
        sys.stdout.write(format_report(result.report) + "\n")
    sys.stdout.write(json.dumps(result.report, sort_keys=True) + "\n")
    return 0 if result.ok else 1


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hil.soak``."""
    parser = argparse.ArgumentParser(prog="python -m hil.soak", description=__doc__.split(
        "\n\n")[0] if __doc__ else None)
    add_arguments(parser)
    args = parser.parse_args(argv)
    from omr_fw.errors import OmrError  # noqa: PLC0415

    try:
        return run_from_args(args)
    except OmrError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return exc.exit_code


if __name__ == "__main__":
    sys.exit(main())
