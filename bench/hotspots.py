"""Where the time of the firmware tick and of the lockstep SIL goes: measured shares.

``python bench/hotspots.py [--rate HZ] [--top N] [--runs N]`` prints:

1. **cProfile** of the firmware tick (the replay of :mod:`bench.tick`) and of one SIL run, top
   functions by own time. cProfile inflates small Python calls several times, so its shares
   point at hot spots but do not add up to the real wall time; the next two parts do.
2. **Sectioned timing.** The tick, by stage: the firmware's parts each stage calls (the
   receivers, estimator, monitors, state machine, controller, packers, black box, python-can's
   recv and send) timed through wrappers on their classes, the rest being the stages' own code.
   The SIL, by phase: the real ``hil.sil.run_sil`` with its ``instrument`` hook timing
   ``emu.run_until`` / ``fw.tick`` / ``emu.receive`` and the plant's integration each tick, the
   rest of the loop being the SIL's own bookkeeping (status, fault trackers, error
   measurement); beside it the python-can floor of the same frames split by direction
   (emulator send, firmware recv, firmware send, emulator recv), so each side's own work = its
   phase − its part of the floor.
3. **What-if runs** of the real ``run_sil``, each changing one thing *in this process only*
   (monkeypatching public names of python-can or a plant setting, no file is edited):
   python-can's per-receiver ``deepcopy`` replaced by a plain ``can.Message`` copy; the plant's
   integration sub-step at 1 and 10 ms instead of the default 5 ms (its accuracy:
   ``bench/plant_step.py``); a deque-backed lockstep bus instead of python-can's virtual bus.
   Each gives the wall time it would save, measured. The SIL's frame hash is costed from its
   per-frame price (part 2's micro figures) times the frames.

Only public names of the firmware and the emulator are used (``tests/repo/test_layering.py``), so a
refactor that keeps their surface keeps this script running (``tests/bench/test_hotspots.py``
runs it briefly). Why a separate script: a profiler run is not a benchmark (run.py's numbers are
unprofiled).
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
class TimedBus(can.BusABC):
    """A pass-through bus that adds up the time spent inside python-can's recv and send."""

    def __init__(self, inner: can.BusABC) -> None:
        """Wrap ``inner``; the firmware sees a bus without filters, as ``inner`` is here."""
        super().__init__(channel=inner.channel_info)
        self.inner = inner
        self.channel_info = inner.channel_info
        self.recv_ns = 0
        self.send_ns = 0

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The inner bus's next frame, timed."""
        t0 = time.perf_counter_ns()
        msg = self.inner.recv(timeout)
        self.recv_ns += time.perf_counter_ns() - t0
        return msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send on the inner bus, timed."""
        t0 = time.perf_counter_ns()
        self.inner.send(msg, timeout)
        self.send_ns += time.perf_counter_ns() - t0

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        """Close the inner bus too."""
        self.inner.shutdown()
        super().shutdown()


Part = tuple[str, str, type, str]


def tick_parts() -> list[Part]:
    """(stage, label, class, method) of every firmware part the sectioned tick times.

    The parts each stage of ``Firmware.tick`` calls (docs/architecture.md, "One tick"); none
    calls another of the list, so their times add up. What a stage does besides (freshness,
    the fault arbiter, the ramp, the tick's bookkeeping) is the stage's own code: the rest.
    """
    from omr_fw.controller import LtvController  # noqa: PLC0415
    from omr_fw.protocol.host_link import StatusTransmitter  # noqa: PLC0415
    from omr_fw.protocol.inbox import Inbox  # noqa: PLC0415
    from omr_fw.protocol.omr_motors import OmrMotorLink  # noqa: PLC0415
    from omr_fw.runtime.blackbox import BlackBox  # noqa: PLC0415
    from omr_fw.runtime.estimator import PoseEstimator  # noqa: PLC0415
    from omr_fw.runtime.monitors import MotorMonitor, SlipMonitor  # noqa: PLC0415
    from omr_fw.runtime.states import StateMachine  # noqa: PLC0415

    return [
        ("sense", "Inbox.feed (route, check, decode)", Inbox, "feed"),
        ("sense", "PoseEstimator.on_tick (odometry)", PoseEstimator, "on_tick"),
        ("sense", "SlipMonitor.on_tick_body", SlipMonitor, "on_tick_body"),
        ("sense", "PoseEstimator.on_pose_sample", PoseEstimator, "on_pose_sample"),
        ("judge", "MotorMonitor.check", MotorMonitor, "check"),
        ("decide", "StateMachine.step", StateMachine, "step"),
        ("act", "LtvController.step", LtvController, "step"),
        ("publish", "OmrMotorLink.setpoint_frames (pack + E2E)", OmrMotorLink,
         "setpoint_frames"),
        ("publish", "StatusTransmitter.status_frame", StatusTransmitter, "status_frame"),
        ("publish", "StatusTransmitter.telemetry_frame", StatusTransmitter, "telemetry_frame"),
        ("record", "BlackBox.record", BlackBox, "record"),
    ]


def _timer(real: Any, key: str, acc: dict[str, int]) -> Any:
    pc = time.perf_counter_ns

    def timed(*a: Any, **kw: Any) -> Any:
        t0 = pc()
        out = real(*a, **kw)
        acc[key] += pc() - t0
        return out

    return timed


@contextlib.contextmanager
def timed_methods(parts: list[Part], acc: dict[str, int]) -> Iterator[None]:
    """Each part's method wrapped on its class to add its time to ``acc[label]``, then restored.

    On the class, not the instance: some parts have ``__slots__``, and a part that caches a
    bound method at construction gets the wrapper when built inside this block.
    """
    saved: list[tuple[type, str, Any]] = []
    try:
        for _stage, label, cls, name in parts:
            real = vars(cls)[name]
            saved.append((cls, name, real))
            setattr(cls, name, _timer(real, label, acc))
        yield
    finally:
        for cls, name, real in reversed(saved):
            setattr(cls, name, real)


def sectioned_tick(cap: Capture) -> dict[str, float]:
    """The running ticks of the replay split by the firmware's parts [µs per tick].

    ``Firmware.tick(k)`` runs on a :class:`TimedBus` over the virtual bus, each part of
    :func:`tick_parts` timed (this process only, wrappers included in the figures).
    """
    from omr_fw.protocol.omr_motors import OmrMotorLink  # noqa: PLC0415
    from omr_fw.runtime.firmware import Firmware  # noqa: PLC0415
    from omr_fw.runtime.states import State  # noqa: PLC0415

    cfg, tables = paper(cap.rate_hz)
    channel = fresh_channel("hot-tick")
    inner = can.Bus(interface="virtual", channel=channel)
    feeder = can.Bus(interface="virtual", channel=channel)
    bus = TimedBus(inner)
    acc: dict[str, int] = collections.defaultdict(int)
    pc = time.perf_counter_ns
    total = 0
    n = 0
    try:
        with timed_methods(tick_parts(), acc):
            fw = Firmware(cfg, tables, bus)
            assert isinstance(fw.motors, OmrMotorLink), "tick_parts names the omr backend"
            fw.request_autostart()
            rx_msgs = [messages_of(t.rx) for t in cap.ticks]
            for k in range(len(cap.ticks)):
                for msg in rx_msgs[k]:
                    feeder.send(msg)
                running = fw.status().state == State.RUNNING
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
        bus.shutdown()
        feeder.shutdown()
    out = {key: v / n / 1000.0 for key, v in acc.items()}
    out["python-can recv"] = bus.recv_ns / n / 1000.0
    out["python-can send"] = bus.send_ns / n / 1000.0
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


def sectioned_sil(rate_hz: float, plant_name: str = "default", *,
                  stop_after_s: float | None = None) -> dict[str, Any]:
    """One ``run_sil`` with each phase of its loop timed per tick [s totals].

    Through ``run_sil``'s ``instrument`` hook: the rig's ``step``, ``emu.run_until``,
    ``fw.tick`` and ``emu.receive`` wrapped on the instances, and the plant's ``advance_to``
    on its class (this process only). ``bookkeeping``: the loop's time outside ``rig.step``.
    """
    from hil.plant import Plant  # noqa: PLC0415
    from hil.plant_config import load_plant  # noqa: PLC0415
    from hil.sil import Rig, run_sil  # noqa: PLC0415

    cfg, tables = paper(rate_hz)
    acc: dict[str, int] = collections.defaultdict(int)

    def instrument(rig: Rig) -> None:
        for obj, name, key in ((rig, "step", "step"), (rig.emu, "run_until", "emu_run_until"),
                               (rig.fw, "tick", "fw_tick"), (rig.emu, "receive", "emu_receive")):
            setattr(obj, name, _timer(getattr(obj, name), key, acc))

    real_advance = vars(Plant)["advance_to"]
    Plant.advance_to = _timer(real_advance, "plant", acc)  # type: ignore[method-assign]
    try:
        rep = run_sil(cfg, load_plant(plant_name), tables, plant_name=plant_name,
                      instrument=instrument, stop_after_s=stop_after_s).report
    finally:
        Plant.advance_to = real_advance  # type: ignore[method-assign]
    wall = rep["wall_s"]
    phases = {key: v / 1e9 for key, v in acc.items()}
    return {"wall_s": wall, "ticks": rep["ticks"], "frames_sha256": rep["frames_sha256"],
            "frames": rep["frames_tx"], "bookkeeping": wall - phases["step"], **phases}


def count_substeps(rate_hz: float, plant_name: str = "default", *,
                   stop_after_s: float | None = None) -> dict[str, float]:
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
        rep = run_sil(cfg, load_plant(plant_name), tables, stop_after_s=stop_after_s).report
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


#: Label of the SIL's per-frame hash cost in :func:`micro` (the what-if part costs the hash by it).
HASH_UPDATE = "SIL frame hash: one update of cached id bytes + data"


def micro(cap: Capture, calls: int = 20_000) -> list[tuple[str, float]]:
    """Per-call costs behind the hot spots, and the replacement each proposal would use [ns]."""
    import copy  # noqa: PLC0415
    from array import array  # noqa: PLC0415

    from omr_fw.protocol.codec import build_codecs  # noqa: PLC0415
    from omr_fw.protocol.dbc import load_dbc  # noqa: PLC0415
    from omr_fw.protocol.e2e import crc8_profile2  # noqa: PLC0415
    from omr_fw.runtime.blackbox import FIELDS, BlackBox  # noqa: PLC0415
    from omr_fw.runtime.firmware import Firmware  # noqa: PLC0415
    from omr_fw.runtime.states import TickInputs  # noqa: PLC0415

    def ns(fn: Any) -> float:
        return _ns(fn, calls)

    cfg, tables = paper(cap.rate_hz)
    mid = cap.ticks[len(cap.ticks) // 2:]       # a running tick, whatever the run's length
    msg = messages_of(next(t.rx for t in mid if t.rx))[0]
    codec = build_codecs(load_dbc())["WheelFb1"]
    data = next(d for t in mid for fid, d in t.rx if fid == codec.frame_id)
    channel = fresh_channel("hot-micro")
    a = can.Bus(interface="virtual", channel=channel)
    b = can.Bus(interface="virtual", channel=channel)
    out: list[tuple[str, float]] = []
    try:
        out.append(("python-can: virtual send, one receiver", ns(lambda: a.send(msg))))
        out.append(("python-can: virtual recv of a queued frame", ns(lambda: b.recv(0.0))))
        out.append(("python-can: virtual recv, queue empty", ns(lambda: b.recv(0.0))))
        out.append(("  of which copy.deepcopy(can.Message)", ns(lambda: copy.deepcopy(msg))))
        out.append(("  a direct can.Message copy instead", ns(lambda: can.Message(
            arbitration_id=msg.arbitration_id, is_extended_id=False, data=bytes(msg.data),
            check=False))))
        digest = hashlib.sha256()
        ids = {msg.arbitration_id: msg.arbitration_id.to_bytes(4, "little")}

        def two_updates() -> None:
            digest.update(msg.arbitration_id.to_bytes(4, "little"))
            digest.update(bytes(msg.data))

        def one_update() -> None:
            digest.update(ids[msg.arbitration_id] + msg.data)

        out.append((HASH_UPDATE, ns(one_update)))
        out.append(("  two updates + bytes() per frame instead", ns(two_updates)))
        fw = Firmware(cfg, tables, a)
        row = [float(i) for i in range(len(FIELDS))]
        bb = BlackBox(1000)
        flat = array("d", bytes(8 * len(FIELDS) * 1000))
        row_arr = array("d", row)
        width = len(FIELDS)
        out.append(("BlackBox.record of an array row (one ring)",
                    ns(lambda: bb.record(row_arr))))
        out.append(("  of which the slice assignment itself",
                    ns(lambda: flat.__setitem__(slice(7 * width, 8 * width), row_arr))))
        out.append(("TickInputs(...) construction (the tick reuses one)", ns(lambda: TickInputs(
            command=0, fault=0, pose_fresh=True, feedback_fresh=True,  # type: ignore[arg-type]
            near_start=True, motors_enabled=True, trajectory_done=False, stopped=False))))
        out.append(("MotorLink.motors_enabled (omr backend, unrolled)",
                    ns(fw.motors.motors_enabled)))
        vals = codec.new_values()
        out.append(("MessageCodec.unpack_into, WheelFb (3 signals)",
                    ns(lambda: codec.unpack_into(data, vals))))
        out.append(("crc8_profile2 over 7 bytes", ns(lambda: crc8_profile2(data, 64))))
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


def sil_wall(rate_hz: float, runs: int, *, step_s: float | None = None, ctx: Any = None,
             stop_after_s: float | None = None) -> tuple[float, dict[str, Any]]:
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
            rep = run_sil(cfg, plant, tables, stop_after_s=stop_after_s).report
        best = min(best, rep["wall_s"])
    return best, rep


def main(argv: list[str] | None = None) -> int:
    """Print the three parts (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rate", type=float, default=100.0, help="loop rate [Hz] (default 100)")
    p.add_argument("--top", type=int, default=25, help="profile lines (default 25)")
    p.add_argument("--runs", type=int, default=2, help="what-if runs each, best taken")
    p.add_argument("--calls", type=int, default=20_000,
                   help="calls per micro timing, best of 5 (default 20000)")
    p.add_argument("--sim-s", type=float, metavar="S",
                   help="end every SIL run at S simulated seconds (default: the whole mission)")
    args = p.parse_args(argv)
    rate = args.rate

    progress("capture")
    sim_s = args.sim_s
    cap = capture_sil(rate, stop_after_s=sim_s)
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
    rows: list[tuple[str, str]] = [("sense", "python-can recv")]
    rows += [(stage, label) for stage, label, _cls, _name in tick_parts()]
    rows.insert(next(i for i, (stage, _) in enumerate(rows) if stage == "record"),
                ("publish", "python-can send"))
    for stage, label in rows:
        v = st.get(label, 0.0)
        own -= v
        print(f"  {stage:<8} {label:<44} {v:6.1f} µs  {100 * v / tot:5.1f} %")
    rest = "stages' own code (freshness, arbiter, glue)"
    print(f"  {'':<8} {rest:<44} {own:6.1f} µs  {100 * own / tot:5.1f} %")

    progress("micro")
    print(f"\n## Per-call costs behind the hot spots (best of 5 x {args.calls} calls)")
    costs = micro(cap, args.calls)
    for name, v in costs:
        print(f"  {name:<52} {v:7.0f} ns")

    progress("cProfile: SIL")
    text, wall = profile_text(lambda: sil_wall(rate, 1, stop_after_s=sim_s), args.top)
    print(f"\n## cProfile of run_sil ({wall:.2f} s profiled)\n{text}")

    progress("sectioned SIL")
    sec = min((sectioned_sil(rate, stop_after_s=sim_s) for _ in range(args.runs)),
              key=lambda s: s["wall_s"])
    assert sec["frames_sha256"] == cap.report["frames_sha256"], "timed run_sil differs"
    fl = min((floor_parts(cap) for _ in range(args.runs)), key=lambda f: sum(f.values()))
    sub = count_substeps(rate, stop_after_s=sim_s)
    w = sec["wall_s"]
    n = sec["ticks"]

    def line(name: str, s: float) -> str:
        return f"  {name:<44} {s:7.3f} s  {100 * s / w:5.1f} %  {1e6 * s / n:7.1f} µs/tick"

    print(f"\n## Sectioned lockstep loop ({n} ticks, {sec['frames']} frames, {w:.3f} s, "
          "wrappers included)")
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
    print(line("fault runner (begin and end of each tick)",
               sec["step"] - sec["emu_run_until"] - sec["fw_tick"] - sec["emu_receive"]))
    print(line("SIL bookkeeping (status, faults, errors)", sec["bookkeeping"]))
    print(line("python-can floor, all four parts", sum(fl.values())))
    print(f"  plant integration sub-steps (4 wheel advances + 1 arc each): "
          f"{sub['substeps_per_tick']:.2f} per tick")

    progress("what-if runs")
    print(f"\n## What-if run_sil wall times (cases interleaved, best of {args.runs} each)")

    cases: list[tuple[str, dict[str, Any]]] = [
        ("baseline (as committed)", {}),
        ("python-can deepcopy -> direct can.Message copy", {"ctx": no_deepcopy}),
        ("deque lockstep bus instead of python-can virtual", {"ctx": lockstep_bus}),
        ("plant integration_step_s = 1 ms (the previous default)", {"step_s": 0.001}),
        ("plant integration_step_s = 10 ms", {"step_s": 0.010}),
    ]
    best = [float("inf")] * len(cases)
    reps: list[dict[str, Any]] = [{} for _ in cases]
    for _ in range(args.runs):
        for i, (_name, kw) in enumerate(cases):
            t, reps[i] = sil_wall(rate, 1, stop_after_s=sim_s, **kw)
            best[i] = min(best[i], t)
    base, base_rep = best[0], reps[0]
    for i, (name, _kw) in enumerate(cases):
        rep = reps[i]
        same = "identical" if rep["frames_sha256"] == base_rep["frames_sha256"] else "differ"
        print(f"  {name:<50} {best[i]:6.3f} s  saves {base - best[i]:6.3f} s "
              f"({100 * (base - best[i]) / base:5.1f} %)  frames {same}, max_pos_err "
              f"{rep['max_pos_err_m']:.9f} m")
    hash_s = dict(costs)[HASH_UPDATE] * 1e-9 * base_rep["frames_tx"]
    print(f"  {'the SIL frame hash, costed: frames x one update':<50} {hash_s:6.3f} s  "
          f"({100 * hash_s / base:5.1f} % of the baseline)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
