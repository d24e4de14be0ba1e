"""A full firmware tick on python-can's virtual bus, on the SIL's own frames.

Why a replay: the tick must read real feedback and pose frames (E2E-valid, counters in
sequence), step on the row the SIL would use, pack, protect and send. The 100 Hz SIL capture
gives exactly those frames per tick. Before each tick the frames the emulator sent in that tick
are put on the bus from a second virtual bus (untimed); then only ``Firmware.tick(k)`` is timed
(drain the bus into the receivers, estimator, state machine, step, pack + E2E, send, black box);
afterwards the frames it sent are drained (untimed) and checked **bit-exact** against the frames
the firmware sent in the SIL. The firmware is deterministic, so replaying its inputs reproduces
its outputs: a mismatch means the replay is not measuring the SIL's tick, and the bench fails.

The headline figures are over the ticks in the ``running`` state (the ones that step the
controller); all ticks are reported too. Two more figures separate the firmware from python-can:
the cost of the firmware side's bus calls alone on the same frames (no work done), and the same
replay on :class:`~bench.common.LockstepBus`, a deque bus without python-can's per-frame
``deepcopy`` and locked queues.

Run as a script (``python -P bench/tick.py --capture FILE ...``, with ``PYTHONPATH`` naming a
tree) this module is the worker of :mod:`bench.tick_against`: this replay, on the firmware, SIL
and capture of whichever tree ``PYTHONPATH`` names, so that two commits are measured by the same
benchmark code.
"""

from __future__ import annotations

import argparse
import gc
import json
import pickle
import sys
import time
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from bench.common import (
    Capture,
    LockstepBus,
    capture_sil,
    fresh_channel,
    messages_of,
    paper,
    us_stats,
)
from omr_fw.runtime.firmware import Firmware
from omr_fw.runtime.states import State


@dataclass
class Replay:
    """Per-tick outcome of one replay: time, state, row, setpoints and estimated pose."""

    tick_ns: list[int] = field(default_factory=list)
    running: list[bool] = field(default_factory=list)
    row: list[int] = field(default_factory=list)
    cmd_rad_s: list[tuple[float, float, float, float]] = field(default_factory=list)
    pose: list[tuple[float, float, float]] = field(default_factory=list)


def _buses(kind: str, channel: str) -> tuple[can.BusABC, can.BusABC]:
    """Two buses on one channel: python-can's ``virtual`` or the bench's deque bus."""
    if kind == "lockstep":
        return LockstepBus(channel=channel), LockstepBus(channel=channel)
    return (can.Bus(interface="virtual", channel=channel),
            can.Bus(interface="virtual", channel=channel))


def _observe(fw: Any) -> tuple[bool, int, tuple[float, float, float, float],
                              tuple[float, float, float]]:
    """Running or not, row, setpoints and estimated pose after a tick.

    Read through ``Firmware.status()``; a commit measured side by side may predate that read
    port, and is read through the parts it exposed instead.
    """
    if hasattr(fw, "status"):
        st = fw.status()
        return (st.state == State.RUNNING, st.row, st.cmd_rad_s, (st.x_m, st.y_m, st.phi_rad))
    c, est = fw.cmd_rad_s, fw.est
    return (fw.sm.state == State.RUNNING, fw.row, (c[0], c[1], c[2], c[3]),
            (est.x_m, est.y_m, est.phi_rad))


def replay(cap: Capture, *, check: bool = True, trace_alloc: bool = False,
           max_ticks: int | None = None, bus: str = "virtual",
           count_window: tuple[int, int] | None = None,
           setup: tuple[Any, Any] | None = None, fw_ids: frozenset[int] | None = None) -> Replay:
    """Feed the captured rx frames to a fresh Firmware tick by tick, timing each tick.

    With ``trace_alloc`` the ticks run under tracemalloc and ``tick_ns`` holds each tick's
    transient allocation peak in bytes instead of its time. ``max_ticks`` stops early.
    ``bus="lockstep"`` runs on :class:`~bench.common.LockstepBus` instead of python-can's
    virtual bus (same frames, checked bit-exact the same way).

    ``count_window=(first, end)``: the ticks ``first <= k < end`` are called through
    ``breakpoint()`` with ``sys.breakpointhook`` set to the tick, untimed. ``breakpoint`` is a
    builtin nothing else calls, so callgrind with ``--toggle-collect=builtin_breakpoint``
    counts exactly those ticks' instructions (and the hook's call), none of the feeding.

    ``setup``: the (configuration, tables) the capture was made with (default: the paper's at
    the capture's rate); ``fw_ids``: the IDs the firmware sends, for another motor backend.
    """
    cfg, tables = paper(cap.rate_hz) if setup is None else setup
    bus_fw, feeder = _buses(bus, fresh_channel("bench-tick"))
    out = Replay()
    ticks = cap.ticks if max_ticks is None else cap.ticks[:max_ticks]
    try:
        fw = Firmware(cfg, tables, bus_fw)
        fw.request_autostart()
        if count_window is not None:
            sys.breakpointhook = fw.tick
        # One argument unless asked: the worker also runs against an older tree's bench.common.
        rx_msgs = [messages_of(t.rx) if fw_ids is None else messages_of(t.rx, fw_ids)
                   for t in ticks]
        pc = time.perf_counter_ns
        gc.collect()
        if trace_alloc:
            tracemalloc.start()
        for k, frames in enumerate(ticks):
            for msg in rx_msgs[k]:
                feeder.send(msg)
            if count_window is not None and count_window[0] <= k < count_window[1]:
                breakpoint(k)
                dt = 0
            elif trace_alloc:
                base = tracemalloc.get_traced_memory()[0]
                tracemalloc.reset_peak()
                fw.tick(k)
                dt = tracemalloc.get_traced_memory()[1] - base
            else:
                t0 = pc()
                fw.tick(k)
                dt = pc() - t0
            sent = []
            while (m := feeder.recv(0.0)) is not None:
                sent.append((m.arbitration_id, bytes(m.data)))
            if check:
                assert sent == frames.tx, (f"tick {k}: the firmware sent other frames than "
                                           f"in the SIL ({sent} vs {frames.tx})")
            out.tick_ns.append(dt)
            running, row, cmd, pose = _observe(fw)
            out.running.append(running)
            out.row.append(row)
            out.cmd_rad_s.append(cmd)
            out.pose.append(pose)
    finally:
        if trace_alloc:
            tracemalloc.stop()
        sys.breakpointhook = sys.__breakpointhook__
        bus_fw.shutdown()
        feeder.shutdown()
    return out


def python_can_share(cap: Capture) -> dict[str, float]:
    """What the firmware's side of python-can's virtual bus costs per tick, with no work [µs].

    Per tick, the tick's rx frames are queued (untimed); then the firmware side's drain with
    ``recv(0.0)`` until empty and its sends of the tick's tx frames are timed: the part of
    :func:`replay`'s tick that is python-can's, not the firmware's.
    """
    channel = fresh_channel("bench-tick-floor")
    fw_side = can.Bus(interface="virtual", channel=channel)
    feeder = can.Bus(interface="virtual", channel=channel)
    plan = [(messages_of(t.rx), messages_of(t.tx)) for t in cap.ticks]
    ns: list[int] = []
    pc = time.perf_counter_ns
    try:
        gc.collect()
        for rx, tx in plan:
            for m in rx:
                feeder.send(m)
            t0 = pc()
            while fw_side.recv(0.0) is not None:
                pass
            for m in tx:
                fw_side.send(m)
            ns.append(pc() - t0)
            while feeder.recv(0.0) is not None:
                pass
    finally:
        fw_side.shutdown()
        feeder.shutdown()
    return us_stats(ns)


def bench_tick(cap: Capture, passes: int) -> tuple[dict[str, Any], Replay]:
    """Tick times over ``passes`` replays (each bit-exact against the SIL), and the first replay.

    Also the largest transient allocation of one running tick (tracemalloc, informative: the
    tick builds ``can.Message`` copies inside python-can and a small ``TickInputs``).
    """
    first: Replay | None = None
    run_ns: list[int] = []
    all_ns: list[int] = []
    for _ in range(passes):
        r = replay(cap)
        if first is None:
            first = r
        run_ns += [t for t, on in zip(r.tick_ns, r.running, strict=True) if on]
        all_ns += r.tick_ns
    assert first is not None
    lock = replay(cap, bus="lockstep")
    lock_ns = [t for t, on in zip(lock.tick_ns, lock.running, strict=True) if on]
    alloc = replay(cap, trace_alloc=True, max_ticks=2000)
    alloc_peaks = [b for b, on in zip(alloc.tick_ns, alloc.running, strict=True) if on]
    frames_in = sum(len(t.rx) for t in cap.ticks) / len(cap.ticks)
    frames_out = sum(len(t.tx) for t in cap.ticks) / len(cap.ticks)
    return {
        "running": us_stats(run_ns),
        "all": us_stats(all_ns),
        "running_lockstep_bus": us_stats(lock_ns),
        "python_can_per_tick": python_can_share(cap),
        "passes": passes,
        "ticks_per_pass": len(cap.ticks),
        "frames_in_per_tick": frames_in,
        "frames_out_per_tick": frames_out,
        "tick_alloc_peak_bytes": max(alloc_peaks[10:]) if len(alloc_peaks) > 10 else None,
        "bit_exact": True,
    }, first


def _load_capture(path: Path) -> Capture:
    """The 100 Hz SIL capture of this tree: read from ``path``, made (and saved) the first time."""
    if path.exists():
        with path.open("rb") as f:
            cap: Capture = pickle.load(f)  # noqa: S301  (the worker's own file)
        return cap
    cap = capture_sil(100.0)
    with path.open("wb") as f:
        pickle.dump(cap, f)
    return cap


def main(argv: list[str] | None = None) -> int:
    """The worker: one timed or counted replay of this tree's capture; one JSON line out."""
    import omr_fw  # noqa: PLC0415

    p = argparse.ArgumentParser(prog="python -P bench/tick.py",
                                description="One tick replay of the tree PYTHONPATH names "
                                            "(the worker of bench/run.py --tick-against).")
    p.add_argument("--capture", type=Path, required=True,
                   help="the tree's capture (pickle): read, or made and written if absent")
    p.add_argument("--passes", type=int, default=1, help="timed replays (default 1)")
    p.add_argument("--max-ticks", type=int, default=None, help="replay only the first N ticks")
    p.add_argument("--count", type=int, nargs=2, metavar=("FIRST", "END"),
                   help="no timing: ticks FIRST..END-1 through breakpoint() for callgrind")
    args = p.parse_args(argv)
    cap = _load_capture(args.capture)
    out: dict[str, Any] = {"omr_fw": str(Path(omr_fw.__file__).resolve().parent),
                           "frames_sha256": cap.sha256()}
    if args.count is not None:
        first, end = args.count
        r = replay(cap, max_ticks=end, count_window=(first, end))
        out["counted_ticks"] = end - first
        out["counted_running"] = sum(r.running[first:end])
    else:
        ns: list[int] = []
        for _ in range(args.passes):
            r = replay(cap, max_ticks=args.max_ticks)
            ns += [t for t, on in zip(r.tick_ns, r.running, strict=True) if on]
        out["running"] = us_stats(ns)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
