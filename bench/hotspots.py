"""Where the time of the firmware tick and of the lockstep SIL goes: measured shares.

``python bench/hotspots.py [--rate HZ] [--top N]`` prints:

1. **cProfile** of the firmware tick (the replay of :mod:`bench.tick`) and of one SIL run, top
   functions by own time. cProfile inflates small Python calls several times, so its shares
   point at hot spots but do not add up to the real wall time; the next two parts do.
2. **Sectioned timing** of a replica of ``hil.sil.run_sil``'s loop (same objects, same order;
   its frame hash is checked equal to ``run_sil``'s): ``emu.run_until`` / ``fw.tick`` /
   ``emu.receive`` / the SIL's measurement, each timed per tick, and the python-can floor of
   the same frames split by direction (emulator send, firmware recv, firmware send, emulator
   recv), so each side's own work = its phase − its part of the floor.
3. **What-if runs** of the real ``run_sil``, each changing one thing *in this process only*
   (monkeypatching, no file is edited): python-can's per-receiver ``deepcopy`` replaced by a
   plain ``can.Message`` copy; the SIL's hashing wrapper without its digest; the plant's
   integration sub-step at 1 and 10 ms instead of the default 5 ms (its accuracy:
   ``bench/plant_step.py``); a deque-backed lockstep bus instead
   of python-can's virtual bus. Each gives the wall time it would save, measured.

Why a separate script: a profiler run is not a benchmark (run.py's numbers are unprofiled).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import cProfile
import dataclasses
import hashlib
import importlib
import io
import pstats
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

_HERE = Path(__file__).resolve().parent
if sys.path and Path(sys.path[0]).resolve() == _HERE:
    sys.path[0] = str(_HERE.parent)   # import bench.* as a package, never shadow a top module
elif str(_HERE.parent) not in sys.path:
    sys.path.insert(0, str(_HERE.parent))

import can  # noqa: E402

from bench.common import (  # noqa: E402
    Capture,
    LockstepBus,
    capture_sil,
    fresh_channel,
    messages_of,
    paper,
    progress,
)
from bench.tick import replay  # noqa: E402


# ----------------------------------------------------------------------------- cProfile
def profile_text(fn: Any, top: int) -> tuple[str, float]:
    """Top ``top`` functions by own time of one call of ``fn``; and the profiled wall time."""
    pr = cProfile.Profile()
    t0 = time.perf_counter()
    pr.enable()
    fn()
    pr.disable()
    wall = time.perf_counter() - t0
    buf = io.StringIO()
    st = pstats.Stats(pr, stream=buf)
    st.strip_dirs().sort_stats("tottime").print_stats(top)
    lines = buf.getvalue().splitlines()
    start = next(i for i, line in enumerate(lines) if "ncalls" in line)
    return "\n".join(lines[start:]), wall


# ----------------------------------------------------------------------------- sectioned
class _TimedBus:
    """A proxy of the firmware's bus that adds up the time spent inside python-can."""

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.recv_ns = 0
        self.send_ns = 0

    def recv(self, timeout: float | None = None) -> can.Message | None:
        t0 = time.perf_counter_ns()
        msg = self.inner.recv(timeout)
        self.recv_ns += time.perf_counter_ns() - t0
        return msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        t0 = time.perf_counter_ns()
        self.inner.send(msg, timeout)
        self.send_ns += time.perf_counter_ns() - t0


def sectioned_tick(cap: Capture) -> dict[str, float]:
    """The running ticks of the replay split into the firmware's parts [µs per tick].

    Each part is wrapped on the instance (this process only); python-can's share is timed by a
    bus proxy, so ``_receive`` and ``_publish`` are reported with and without it.
    """
    from omr_fw.runtime.firmware import Firmware  # noqa: PLC0415
    from omr_fw.runtime.states import State  # noqa: PLC0415

    cfg, tables = paper(cap.rate_hz)
    channel = fresh_channel("hot-tick")
    inner = can.Bus(interface="virtual", channel=channel)
    feeder = can.Bus(interface="virtual", channel=channel)
    bus = _TimedBus(inner)
    acc: dict[str, int] = collections.defaultdict(int)
    pc = time.perf_counter_ns

    def wrap(obj: Any, name: str, key: str) -> None:
        fn = getattr(obj, name)

        def timed(*a: Any, **kw: Any) -> Any:
            t0 = pc()
            out = fn(*a, **kw)
            acc[key] += pc() - t0
            return out

        setattr(obj, name, timed)

    try:
        fw = Firmware(cfg, tables, bus)  # type: ignore[arg-type]
        fw.request_autostart()
        for obj, name in ((fw, "_receive"), (fw.est, "on_tick"), (fw.est, "on_pose_sample"),
                          (fw, "_feedback_fresh"), (fw, "_near_start"), (fw, "_take_command"),
                          (fw.sm, "step"), (fw, "_act"), (fw, "_publish"),
                          (fw, "_record")):
            wrap(obj, name, name)
        rx_msgs = [messages_of(t.rx) for t in cap.ticks]
        total = 0
        n = 0
        for k in range(len(cap.ticks)):
            for msg in rx_msgs[k]:
                feeder.send(msg)
            running = fw.sm.state == State.RUNNING
            snap = dict(acc)
            r0, s0 = bus.recv_ns, bus.send_ns
            t0 = pc()
            fw.tick(k)
            dt = pc() - t0
            while feeder.recv(0.0) is not None:
                pass
            if not running:   # keep the running ticks only
                for key in list(acc):
                    acc[key] = snap.get(key, 0)
                bus.recv_ns, bus.send_ns = r0, s0
                continue
            total += dt
            n += 1
    finally:
        inner.shutdown()
        feeder.shutdown()
    out = {key: v / n / 1000.0 for key, v in acc.items()}
    out["bus_recv"] = bus.recv_ns / n / 1000.0
    out["bus_send"] = bus.send_ns / n / 1000.0
    out["tick_total"] = total / n / 1000.0
    out["ticks"] = n
    return out


def floor_parts(cap: Capture) -> dict[str, float]:
    """The python-can floor of the captured frames, split by direction [s]."""
    channel = fresh_channel("hot-floor")
    fw_side = can.Bus(interface="virtual", channel=channel)
    emu_side = can.Bus(interface="virtual", channel=channel)
    plan = [(messages_of(t.rx), messages_of(t.tx)) for t in cap.ticks]
    pc = time.perf_counter_ns
    acc = [0, 0, 0, 0]
    try:
        for rx, tx in plan:
            t0 = pc()
            for m in rx:
                emu_side.send(m)
            t1 = pc()
            while fw_side.recv(0.0) is not None:
                pass
            t2 = pc()
            for m in tx:
                fw_side.send(m)
            t3 = pc()
            while emu_side.recv(timeout=0) is not None:
                pass
            t4 = pc()
            acc[0] += t1 - t0
            acc[1] += t2 - t1
            acc[2] += t3 - t2
            acc[3] += t4 - t3
    finally:
        fw_side.shutdown()
        emu_side.shutdown()
    return dict(zip(("emu_send", "fw_recv", "fw_send", "emu_recv"),
                    (a / 1e9 for a in acc), strict=True))


def sectioned_sil(rate_hz: float, plant_name: str = "default") -> dict[str, Any]:
    """A replica of ``run_sil``'s loop with each phase timed per tick [s totals]."""
    from hil.emulator import Emulator  # noqa: PLC0415
    from hil.plant_config import load_plant  # noqa: PLC0415
    from hil.sil import TAIL_S, _HashingBus, _measure, _Stats, reference_columns  # noqa: PLC0415
    from omr_fw.protocol.dbc import load_dbc  # noqa: PLC0415
    from omr_fw.runtime.firmware import Firmware  # noqa: PLC0415
    from omr_fw.runtime.states import State  # noqa: PLC0415

    cfg, tables = paper(rate_hz)
    plant = load_plant(plant_name)
    db = load_dbc()
    period_ns = round(1e9 / rate_hz)
    channel = fresh_channel("hot-sil")
    digest = hashlib.sha256()
    bus_fw = _HashingBus(can.Bus(interface="virtual", channel=channel), digest)
    bus_emu = _HashingBus(can.Bus(interface="virtual", channel=channel), digest)
    cols = reference_columns(tables)
    start_pose = (cols["x_m"][0], cols["y_m"][0], cols["phi_rad"][0])
    acc = {"emu_run_until": 0, "fw_tick": 0, "emu_receive": 0, "measure": 0, "plant": 0}
    try:
        fw = Firmware(cfg, tables, bus_fw, db=db)
        fw.request_autostart()
        emu = Emulator(cfg, plant, bus_emu, rate_hz=rate_hz, initial_pose=start_pose, db=db)
        body = emu._plant
        real_advance = body.advance_to

        def advance_to(t_ns: int) -> None:
            t0 = time.perf_counter_ns()
            real_advance(t_ns)
            acc["plant"] += time.perf_counter_ns() - t0

        body.advance_to = advance_to  # type: ignore[method-assign]
        stats = _Stats()
        arming_ticks = round((cfg.runtime.arming_timeout_s + 1.0) / cfg.period_s)
        max_ticks = arming_ticks + tables.n_rows + round(TAIL_S / cfg.period_s)
        tail_left = round(TAIL_S / cfg.period_s)
        was_running = False
        pc = time.perf_counter_ns
        k = 0
        wall0 = time.perf_counter()
        for k in range(max_ticks):
            t0 = pc()
            emu.run_until(k * period_ns)
            t1 = pc()
            fw.tick(k)
            t2 = pc()
            emu.receive()
            t3 = pc()
            state = fw.sm.state
            if state == State.RUNNING:
                was_running = True
                _measure(stats, None, fw.status(), emu, cols, period_s=cfg.period_s)
            elif was_running:
                tail_left -= 1
                stats.measure_stop(emu)
                if tail_left <= 0:
                    break
            elif k > arming_ticks:
                break
            t4 = pc()
            acc["emu_run_until"] += t1 - t0
            acc["fw_tick"] += t2 - t1
            acc["emu_receive"] += t3 - t2
            acc["measure"] += t4 - t3
        wall = time.perf_counter() - wall0
        ticks = k + 1
    finally:
        bus_fw.shutdown()
        bus_emu.shutdown()
    return {"wall_s": wall, "ticks": ticks, "frames_sha256": digest.hexdigest(),
            "frames": bus_fw.sent + bus_emu.sent,
            **{key: v / 1e9 for key, v in acc.items()}}


def count_substeps(rate_hz: float, plant_name: str = "default") -> dict[str, float]:
    """Plant integration sub-steps per lockstep tick, counted on an untimed SIL run."""
    from hil import motors  # noqa: PLC0415
    from hil.plant_config import load_plant  # noqa: PLC0415
    from hil.sil import run_sil  # noqa: PLC0415

    cfg, tables = paper(rate_hz)
    calls = [0]
    real = motors.WheelDrive.advance_steps

    def counted(self: Any, h: float, n: int, turned: list[float], *,
                stop_when_settled: bool = False) -> None:
        before = len(turned)
        real(self, h, n, turned, stop_when_settled=stop_when_settled)
        calls[0] += len(turned) - before          # the steps actually taken

    motors.WheelDrive.advance_steps = counted  # type: ignore[method-assign]
    try:
        rep = run_sil(cfg, load_plant(plant_name), tables).report
    finally:
        motors.WheelDrive.advance_steps = real  # type: ignore[method-assign]
    return {"substeps_per_tick": calls[0] / 4 / rep["ticks"], "ticks": rep["ticks"]}


# ----------------------------------------------------------------------------- micro
def _ns(fn: Any, n: int = 20_000, repeat: int = 5) -> float:
    """Best-of-``repeat`` cost of one ``fn()`` call [ns], the loop's own cost included."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter_ns()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter_ns() - t0) / n)
    return best


def micro(cap: Capture) -> list[tuple[str, float]]:
    """Per-call costs behind the hot spots, and the replacement each proposal would use [ns]."""
    import copy  # noqa: PLC0415
    from array import array  # noqa: PLC0415

    from omr_fw.runtime.blackbox import FIELDS, BlackBox  # noqa: PLC0415
    from omr_fw.runtime.firmware import Firmware  # noqa: PLC0415
    from omr_fw.runtime.states import TickInputs  # noqa: PLC0415

    cfg, tables = paper(cap.rate_hz)
    msg = messages_of(cap.ticks[200].rx)[0]
    channel = fresh_channel("hot-micro")
    a = can.Bus(interface="virtual", channel=channel)
    b = can.Bus(interface="virtual", channel=channel)
    out: list[tuple[str, float]] = []
    try:
        out.append(("python-can: virtual send, one receiver", _ns(lambda: a.send(msg))))
        out.append(("python-can: virtual recv of a queued frame", _ns(lambda: b.recv(0.0))))
        out.append(("python-can: virtual recv, queue empty", _ns(lambda: b.recv(0.0))))
        out.append(("  of which copy.deepcopy(can.Message)", _ns(lambda: copy.deepcopy(msg))))
        out.append(("  a direct can.Message copy instead", _ns(lambda: can.Message(
            arbitration_id=msg.arbitration_id, is_extended_id=False, data=bytes(msg.data),
            check=False))))
        digest = hashlib.sha256()
        ids = {msg.arbitration_id: msg.arbitration_id.to_bytes(4, "little")}

        def two_updates() -> None:
            digest.update(msg.arbitration_id.to_bytes(4, "little"))
            digest.update(bytes(msg.data))

        def one_update() -> None:
            digest.update(ids[msg.arbitration_id] + msg.data)

        out.append(("hil.sil _HashingBus: one update of cached id bytes + data",
                    _ns(one_update)))
        out.append(("  two updates + bytes() per frame instead", _ns(two_updates)))
        fw = Firmware(cfg, tables, a)
        row = [float(i) for i in range(len(FIELDS))]
        bb = BlackBox(1000)
        flat = array("d", bytes(8 * len(FIELDS) * 1000))
        row_arr = array("d", row)
        width = len(FIELDS)
        out.append(("BlackBox.record of an array row (one ring)",
                    _ns(lambda: bb.record(row_arr))))
        out.append(("  of which the slice assignment itself",
                    _ns(lambda: flat.__setitem__(slice(7 * width, 8 * width), row_arr))))
        out.append(("TickInputs(...) construction (the tick reuses one)", _ns(lambda: TickInputs(
            command=0, fault=0, pose_fresh=True, feedback_fresh=True,  # type: ignore[arg-type]
            near_start=True, motors_enabled=True, trajectory_done=False, stopped=False))))
        out.append(("Firmware._feedback_fresh (unrolled)",
                    _ns(lambda: fw._feedback_fresh(10))))
        rx = fw.motors.rx_tick

        def unrolled() -> bool:
            lim = 5
            k = 10
            return (rx[0] >= 0 and k - rx[0] <= lim and rx[1] >= 0 and k - rx[1] <= lim
                    and rx[2] >= 0 and k - rx[2] <= lim and rx[3] >= 0 and k - rx[3] <= lim)

        out.append(("  the bare comparisons, for scale", _ns(unrolled)))
        out.append(("MotorLink.motors_enabled (omr backend, unrolled)",
                    _ns(fw.motors.motors_enabled)))
        codec = fw.motors._fb_codecs[0]  # type: ignore[attr-defined]  # the omr backend's
        vals = codec.new_values()
        data = cap.ticks[200].rx[0][1]
        out.append(("MessageCodec.unpack_into, WheelFb (3 signals)",
                    _ns(lambda: codec.unpack_into(data, vals))))
        from omr_fw.protocol.e2e import crc8_profile2  # noqa: PLC0415
        out.append(("crc8_profile2 over 7 bytes", _ns(lambda: crc8_profile2(data, 64))))
    finally:
        a.shutdown()
        b.shutdown()
    return out


# ----------------------------------------------------------------------------- what-if
def _cheap_copy(msg: can.Message, _memo: Any = None) -> can.Message:
    """What python-can's ``deepcopy(msg)`` produces, built directly (no copy-module machinery)."""
    return can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                       is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                       is_error_frame=msg.is_error_frame, channel=msg.channel, dlc=msg.dlc,
                       data=bytearray(msg.data), is_fd=msg.is_fd, is_rx=msg.is_rx,
                       bitrate_switch=msg.bitrate_switch,
                       error_state_indicator=msg.error_state_indicator, check=False)


@contextlib.contextmanager
def no_deepcopy() -> Iterator[None]:
    """python-can's virtual bus copies each frame with ``deepcopy``: use a direct copy."""
    virtual: Any = importlib.import_module("can.interfaces.virtual")
    real = virtual.deepcopy
    virtual.deepcopy = _cheap_copy
    try:
        yield
    finally:
        virtual.deepcopy = real


@contextlib.contextmanager
def no_hash() -> Iterator[None]:
    """The SIL's hashing wrapper, passing frames through without the SHA-256 update."""
    from hil import sil  # noqa: PLC0415

    real = sil._HashingBus.send

    def send(self: Any, msg: can.Message, timeout: float | None = None) -> None:
        self.sent += 1
        self._inner.send(msg, timeout)

    sil._HashingBus.send = send  # type: ignore[method-assign]
    try:
        yield
    finally:
        sil._HashingBus.send = real  # type: ignore[method-assign]


@contextlib.contextmanager
def lockstep_bus() -> Iterator[None]:
    """``run_sil``'s ``can.Bus(interface="virtual", ...)`` gives a :class:`LockstepBus`."""
    sil: Any = importlib.import_module("hil.sil")
    real = sil.can.Bus

    def make(*_args: Any, channel: str = "lockstep", **_kwargs: Any) -> LockstepBus:
        return LockstepBus(channel=channel)

    sil.can.Bus = make
    try:
        yield
    finally:
        sil.can.Bus = real


def sil_wall(rate_hz: float, runs: int, *, step_s: float | None = None,
             ctx: Any = None) -> tuple[float, dict[str, Any]]:
    """Best-of-``runs`` wall time [s] of ``run_sil`` and its report, under ``ctx``."""
    from hil.plant_config import load_plant  # noqa: PLC0415
    from hil.sil import run_sil  # noqa: PLC0415

    cfg, tables = paper(rate_hz)
    plant = load_plant("default")
    if step_s is not None:
        plant = dataclasses.replace(plant, integration_step_s=step_s)
    best = float("inf")
    rep: dict[str, Any] = {}
    for _ in range(runs):
        with ctx() if ctx is not None else contextlib.nullcontext():
            rep = run_sil(cfg, plant, tables).report
        best = min(best, rep["wall_s"])
    return best, rep


def main(argv: list[str] | None = None) -> int:
    """Print the three parts (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rate", type=float, default=100.0, help="loop rate [Hz] (default 100)")
    p.add_argument("--top", type=int, default=25, help="profile lines (default 25)")
    p.add_argument("--runs", type=int, default=2, help="what-if runs each, best taken")
    args = p.parse_args(argv)
    rate = args.rate

    progress("capture")
    cap = capture_sil(rate)
    print(f"# Hot spots at {rate:g} Hz on the default plant")

    progress("cProfile: firmware tick replay")
    text, wall = profile_text(lambda: replay(cap, check=False), args.top)
    print(f"\n## cProfile of the firmware tick replay ({len(cap.ticks)} ticks, {wall:.2f} s "
          f"profiled)\n{text}")

    progress("sectioned tick")
    st = min((sectioned_tick(cap) for _ in range(args.runs)), key=lambda d: d["tick_total"])
    tot = st["tick_total"]
    print(f"\n## Sectioned firmware tick (mean over {st['ticks']:.0f} running ticks, "
          f"{tot:.1f} µs, wrappers included)")
    own = tot
    for key, label in (("_receive", "_receive (drain + inbox.feed)"),
                       ("bus_recv", "  of which python-can recv"),
                       ("on_tick", "estimator.on_tick (odometry)"),
                       ("on_pose_sample", "estimator.on_pose_sample"),
                       ("_feedback_fresh", "_feedback_fresh"),
                       ("_near_start", "_near_start"),
                       ("_take_command", "_take_command"),
                       ("step", "state machine step"),
                       ("_act", "_act (controller step or ramp)"),
                       ("_publish", "_publish (pack + E2E + send)"),
                       ("bus_send", "  of which python-can send"),
                       ("_record", "_record (black box)")):
        v = st.get(key, 0.0)
        if not key.startswith("bus_"):
            own -= v
        print(f"  {label:<40} {v:6.1f} µs  {100 * v / tot:5.1f} %")
    print(f"  {'rest of tick (TickInputs, checks, glue)':<40} {own:6.1f} µs  "
          f"{100 * own / tot:5.1f} %")

    progress("micro")
    print("\n## Per-call costs behind the hot spots (best of 5 x 20k calls)")
    for name, v in micro(cap):
        print(f"  {name:<52} {v:7.0f} ns")

    progress("cProfile: SIL")
    text, wall = profile_text(lambda: sil_wall(rate, 1), args.top)
    print(f"\n## cProfile of run_sil ({wall:.2f} s profiled)\n{text}")

    progress("sectioned SIL")
    sec = min((sectioned_sil(rate) for _ in range(args.runs)), key=lambda s: s["wall_s"])
    assert sec["frames_sha256"] == cap.report["frames_sha256"], "replica differs from run_sil"
    fl = min((floor_parts(cap) for _ in range(args.runs)), key=lambda f: sum(f.values()))
    sub = count_substeps(rate)
    w = sec["wall_s"]
    n = sec["ticks"]

    def line(name: str, s: float) -> str:
        return f"  {name:<44} {s:7.3f} s  {100 * s / w:5.1f} %  {1e6 * s / n:7.1f} µs/tick"

    print(f"\n## Sectioned lockstep loop ({n} ticks, {sec['frames']} frames, {w:.3f} s)")
    print(line("emu.run_until (plant, publish)", sec["emu_run_until"]))
    print(line("  of which python-can: emulator sends", fl["emu_send"]))
    print(line("  of which plant integration (advance_to)", sec["plant"]))
    print(line("  rest: publishing (+ SIL hash wrapper)",
               sec["emu_run_until"] - fl["emu_send"] - sec["plant"]))
    print(line("fw.tick", sec["fw_tick"]))
    print(line("  of which python-can: firmware recv + send", fl["fw_recv"] + fl["fw_send"]))
    print(line("  firmware's own work (+ SIL hash wrapper)",
               sec["fw_tick"] - fl["fw_recv"] - fl["fw_send"]))
    print(line("emu.receive", sec["emu_receive"]))
    print(line("  of which python-can: emulator recv", fl["emu_recv"]))
    print(line("  emulator's own work (+ wrapper)", sec["emu_receive"] - fl["emu_recv"]))
    print(line("SIL error measurement (_measure)", sec["measure"]))
    print(line("python-can floor, all four parts", sum(fl.values())))
    print(f"  plant integration sub-steps (4 wheel advances + 1 arc each): "
          f"{sub['substeps_per_tick']:.2f} per tick")

    progress("what-if runs")
    print(f"\n## What-if run_sil wall times (cases interleaved, best of {args.runs} each)")

    cases: list[tuple[str, dict[str, Any]]] = [
        ("baseline (as committed)", {}),
        ("python-can deepcopy -> direct can.Message copy", {"ctx": no_deepcopy}),
        ("no SHA-256 in the SIL's hashing wrapper", {"ctx": no_hash}),
        ("deque lockstep bus instead of python-can virtual", {"ctx": lockstep_bus}),
        ("plant integration_step_s = 1 ms (the previous default)", {"step_s": 0.001}),
        ("plant integration_step_s = 10 ms", {"step_s": 0.010}),
    ]
    best = [float("inf")] * len(cases)
    reps: list[dict[str, Any]] = [{} for _ in cases]
    for _ in range(args.runs):
        for i, (_name, kw) in enumerate(cases):
            t, reps[i] = sil_wall(rate, 1, **kw)
            best[i] = min(best[i], t)
    base, base_rep = best[0], reps[0]
    for i, (name, kw) in enumerate(cases):
        rep = reps[i]
        same = ("not hashed" if kw.get("ctx") is no_hash else
                "identical" if rep["frames_sha256"] == base_rep["frames_sha256"] else "differ")
        print(f"  {name:<50} {best[i]:6.3f} s  saves {base - best[i]:6.3f} s "
              f"({100 * (base - best[i]) / base:5.1f} %)  frames {same}, max_pos_err "
              f"{rep['max_pos_err_m']:.9f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
