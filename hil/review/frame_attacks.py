"""Frame attacks: crafted frames from a third node into the firmware running in the SIL.

Each attack sends frames of one kind (wrong lengths, wrong CRCs, wrong counters, the firmware's
own IDs, CAN FD, 29-bit, remote and error frames, floods, replays) for a stretch of the
mission, every tick, on the :class:`~hil.sil.Rig`'s third node; the mission runs on past it.
Judged, every tick and at the end:

* nothing raises (the firmware's tick, the emulator, the bus);
* every crafted frame the firmware must reject is counted, under its reason
  (``Inbox.counters``), and every frame on the bus is accounted for (``Rig.frames``);
* the per-tick invariants of :class:`hil.review.safety.TickWatch`, and the end state of
  :func:`hil.review.safety.end_state_problem` (zero setpoints, disabled, at rest once faulted);
* the fault each attack must cause, where there is one (E2E-valid frames on the firmware's own
  IDs: BadFrames), or that it causes none (frames every receiver drops without a trace).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

import can
import numpy as np

from hil.codec import FrameCodec
from hil.faults import Effect
from hil.plant_config import PlantConfig, load_plant
from hil.review.core import Case, Verdict
from hil.review.safety import TickWatch, end_state_problem
from hil.sil import Rig, honest_at_start
from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.runtime.states import State
from omr_fw.tables import Tables

KLASS = "frame-attacks"
#: Simulated time before the attack (the robot is running by then) and after it [s].
LEAD_S = 3.0
TAIL_S = 2.0
#: Ticks of the firmware's receive bound a flood exceeds per tick.
FLOOD_EXTRA = 60
RATE_HZ = 100.0

FEEDBACK = ("WheelFb1", "WheelFb2", "WheelFb3", "WheelFb4")
POSE = ("PoseA", "PoseB")
OWN = ("MotorEnable", "MotorCmdA", "MotorCmdB", "FwStatus", "FwTelemetry")
TARGETS = {"feedback": FEEDBACK, "pose": POSE, "host": ("HostCommand",), "own": OWN}
#: Standard IDs the DBC does not define (the highest priority one included).
UNKNOWN_IDS = (0x000, 0x7FF, 0x123, 0x555)


@cache
def sil_setup() -> tuple[Config, PlantConfig, Tables]:
    """The SIL setup of the in-process cases: defaults at 100 Hz, the default plant."""
    cfg = load_config(None, [f"controller.rate_hz={RATE_HZ:g}"])
    return cfg, load_plant("default"), bake(cfg)


class _Ear(Effect):
    """Records the newest genuine frame of every ID the third node hears (for replays)."""

    node = True

    def __init__(self) -> None:  # an effect of no injection: nothing of Effect's state is used
        self.last: dict[int, bytes] = {}
        self.history: dict[int, list[bytes]] = {}

    def on_heard(self, msg: can.Message) -> None:
        data = bytes(msg.data)
        self.last[msg.arbitration_id] = data
        self.history.setdefault(msg.arbitration_id, []).append(data)

    def on_node_tick(self) -> None:
        return None


@dataclass
class Attack:
    """One attack: what it sends each tick, what the firmware must count and must do.

    ``craft(ctx, tick)`` returns the frames of one tick; ``reason``: the rejection counter
    every crafted frame must land in (None: rejected, the reason left open); ``fault``: the
    fault it must cause ("none": none; None: any, judged only safe).
    """

    name: str
    craft: Callable[[AttackContext, int], list[can.Message]]
    reason: str | None
    fault: str | None
    ticks: int = 200


@dataclass
class AttackContext:
    """What crafting needs: the DBC's codecs by name, the node's ear, a random stream."""

    codecs: dict[str, FrameCodec]
    ear: _Ear
    rng: np.random.Generator

    def frame_id(self, name: str) -> int:
        return self.codecs[name].frame_id

    def valid(self, name: str, counter: int, word: int = 0) -> bytearray:
        """An E2E-valid payload of ``name`` (CRC and counter of ``counter``)."""
        return self.codecs[name].seal(counter, word)

    def genuine(self, name: str) -> bytes | None:
        """The newest genuine payload of ``name`` heard on the bus."""
        return self.ear.last.get(self.frame_id(name))

    def word_of(self, name: str, data: bytes) -> int:
        """A payload without its CRC byte and counter bits, ready for :meth:`valid`."""
        codec = self.codecs[name]
        return int.from_bytes(data, "little") & ~0xFF & ~(0xF << codec.counter_shift)


def _msg(fid: int, data: bytes | bytearray, **kw: Any) -> can.Message:
    return can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=False, **kw)


def _each(names: tuple[str, ...], fn: Callable[[AttackContext, str, int], can.Message | None]
          ) -> Callable[[AttackContext, int], list[can.Message]]:
    def craft(ctx: AttackContext, k: int) -> list[can.Message]:
        return [m for n in names if (m := fn(ctx, n, k)) is not None]
    return craft


def _short(ctx: AttackContext, name: str, k: int) -> can.Message:
    n = k % 8            # 0..7 bytes: every DBC frame here is 8
    return _msg(ctx.frame_id(name), ctx.rng.bytes(n))


def _long_fd(ctx: AttackContext, name: str, _k: int) -> can.Message:
    return _msg(ctx.frame_id(name), ctx.rng.bytes(12), is_fd=True)


def _bad_crc(ctx: AttackContext, name: str, k: int) -> can.Message:
    data = ctx.valid(name, k)
    data[0] ^= 1 << (k % 8)
    return _msg(ctx.frame_id(name), data)


def _wrong_counter(ctx: AttackContext, name: str, _k: int) -> can.Message | None:
    data = ctx.genuine(name)
    if data is None:
        return None
    codec = ctx.codecs[name]
    counter = (codec.counter_of(data) + 8) % 16
    return _msg(codec.frame_id, ctx.valid(name, counter, ctx.word_of(name, data)))


def _duplicate(ctx: AttackContext, name: str, _k: int) -> can.Message | None:
    data = ctx.genuine(name)
    return None if data is None else _msg(ctx.frame_id(name), data)


def _old_replay(ctx: AttackContext, name: str, k: int) -> can.Message | None:
    history = ctx.ear.history.get(ctx.frame_id(name), [])
    if len(history) < 120:
        return None
    return _msg(ctx.frame_id(name), history[-100 - k % 7])     # not aligned with 16


def _own_valid(ctx: AttackContext, name: str, k: int) -> can.Message:
    return _msg(ctx.frame_id(name), ctx.valid(name, k))


def _own_valid_fd(ctx: AttackContext, name: str, k: int) -> can.Message:
    return _msg(ctx.frame_id(name), ctx.valid(name, k), is_fd=True)


def _fd_valid(ctx: AttackContext, name: str, _k: int) -> can.Message | None:
    data = ctx.genuine(name)
    return None if data is None else _msg(ctx.frame_id(name), data, is_fd=True)


def _extended(ctx: AttackContext, name: str, k: int) -> can.Message:
    return can.Message(arbitration_id=ctx.frame_id(name), data=bytes(ctx.valid(name, k)),
                       is_extended_id=True)


def _remote(ctx: AttackContext, name: str, _k: int) -> can.Message:
    return can.Message(arbitration_id=ctx.frame_id(name), is_remote_frame=True, dlc=8,
                       is_extended_id=False)


def _error(_ctx: AttackContext, _k: int) -> list[can.Message]:
    return [can.Message(is_error_frame=True, arbitration_id=0x20000000 | 0x4, data=bytes(8))]


def _unknown(ctx: AttackContext, k: int) -> list[can.Message]:
    return [_msg(UNKNOWN_IDS[k % len(UNKNOWN_IDS)], ctx.rng.bytes(8))]


def _flood(kind: str, per_tick: int) -> Callable[[AttackContext, int], list[can.Message]]:
    def craft(ctx: AttackContext, k: int) -> list[can.Message]:
        if kind == "unknown":
            return [_msg(UNKNOWN_IDS[(k + i) % len(UNKNOWN_IDS)], ctx.rng.bytes(8))
                    for i in range(per_tick)]
        names = FEEDBACK + POSE
        return [_bad_crc(ctx, names[i % len(names)], k + i) for i in range(per_tick)]
    return craft


def _poseb_off_by_one(ctx: AttackContext, _k: int) -> list[can.Message]:
    """A PoseB whose counter is one past the newest PoseA's (a pair from two samples)."""
    a = ctx.genuine("PoseA")
    b = ctx.genuine("PoseB")
    if a is None or b is None:
        return []
    counter = (ctx.codecs["PoseA"].counter_of(a) + 1) % 16
    return [_msg(ctx.frame_id("PoseB"), ctx.valid("PoseB", counter, ctx.word_of("PoseB", b)))]


def attacks(*, quick: bool = False, max_frames_per_tick: int = 256) -> list[Attack]:
    """Every attack (``quick``: shorter, one of each kind)."""
    out: list[Attack] = []
    for target, names in TARGETS.items():
        # The firmware receives nothing on its own IDs: any frame there is unhandled_id (and
        # an E2E-valid one BadFrames, below), whatever else is wrong with it.
        mine = "unhandled_id" if target == "own" else ""
        out.append(Attack(f"short/{target}", _each(names, _short), mine or "bad_length", "none"))
        out.append(Attack(f"fd-long/{target}", _each(names, _long_fd), "fd_frame",
                          "none" if target != "own" else None))
        out.append(Attack(f"bad-crc/{target}", _each(names, _bad_crc), mine or "bad_crc",
                          "none"))
        out.append(Attack(f"extended/{target}", _each(names, _extended), "extended_id", "none"))
        out.append(Attack(f"remote/{target}", _each(names, _remote), "remote_frame", "none"))
        if target != "own":
            # A counter 8 ahead breaks the stream: the receiver resyncs on the genuine frames,
            # so sources can go stale: any fault, judged safe.
            out.append(Attack(f"wrong-counter/{target}", _each(names, _wrong_counter), None, None))
            out.append(Attack(f"duplicate/{target}", _each(names, _duplicate), None, None))
            out.append(Attack(f"old-replay/{target}", _each(names, _old_replay), None, None))
            out.append(Attack(f"fd-valid/{target}", _each(names, _fd_valid), "fd_frame", "none"))
    out += [Attack(f"own-valid/{name}", _each((name,), _own_valid), "unhandled_id",
                   "bad_frames", ticks=20) for name in OWN]
    out.append(Attack("own-valid-fd/MotorCmdA", _each(("MotorCmdA",), _own_valid_fd),
                      "fd_frame", "bad_frames", ticks=20))
    out.append(Attack("error-frames", _error, "error_frame", "none"))
    out.append(Attack("unknown-ids", _unknown, "unknown_id", "none"))
    out.append(Attack("poseb-off-by-one", _poseb_off_by_one, None, None))
    flood = max_frames_per_tick + FLOOD_EXTRA
    out.append(Attack("flood/unknown-below-bound", _flood("unknown", max_frames_per_tick // 2),
                      "unknown_id", "none", ticks=300))
    out.append(Attack("flood/unknown-beyond-bound", _flood("unknown", flood), "unknown_id", None,
                      ticks=300))
    out.append(Attack("flood/bad-crc-beyond-bound", _flood("bad-crc", flood), "bad_crc", None,
                      ticks=300))
    out.append(Attack("flood/unknown-long", _flood("unknown", flood), "unknown_id", None,
                      ticks=1000))
    if quick:
        keep = ("bad-crc/feedback", "own-valid/MotorCmdA", "fd-valid/pose",
                "flood/unknown-beyond-bound", "duplicate/feedback", "error-frames")
        out = [a for a in out if a.name in keep]
        for a in out:
            a.ticks = min(a.ticks, 60)
    return out


def _codecs(db: Any) -> dict[str, FrameCodec]:
    return {m.name: FrameCodec(m, [s.name for s in m.signals
                                    if not s.name.endswith(("_CRC", "_Counter"))])
            for m in db.messages}


def run_attack(attack: Attack, seed: int = 0) -> Verdict:
    """Fly the mission with ``attack`` from LEAD_S for its ticks; judge it (module docstring)."""
    cfg, plant, tables = sil_setup()
    rig = Rig(cfg, plant, tables, seed=seed, with_node=True)
    try:
        return _fly(rig, attack, seed)
    finally:
        rig.shutdown()


def _fly(rig: Rig, attack: Attack, seed: int) -> Verdict:
    fw, emu = rig.fw, rig.emu
    assert rig.node is not None
    ear = _Ear()
    rig.node.effects.append(ear)
    ctx = AttackContext(_codecs(rig.db), ear, np.random.default_rng([seed, 0xA77]))
    watch = TickWatch(rig.cfg.period_s)
    fw.request_autostart(at_start=honest_at_start(rig.cfg, rig.plant))
    lead = round(LEAD_S * RATE_HZ)
    end = lead + attack.ticks
    last = end + round(TAIL_S * RATE_HZ)
    sent = 0
    counters0: dict[str, int] = {}
    rejected0 = 0
    faults: list[str] = []
    for k in range(last + 1):
        if k == lead:
            if fw.sm.state != State.RUNNING:
                return Verdict(ok=False, reason=f"not running when the attack starts "
                                                f"({fw.sm.state.name})")
            counters0 = dict(fw.inbox.counters)
            rejected0 = fw.inbox.rejected_total
        if lead <= k < end:
            for msg in attack.craft(ctx, k):
                rig.node.send(msg)
                sent += 1
        before = fw.sm.state
        rig.step(k)
        watch(k, fw, emu)
        if fw.sm.state in (State.FAULT, State.EMERGENCY_STOP) and before != fw.sm.state:
            faults.append(fw.sm.fault.name.lower())
    # A flood beyond the receive bound leaves a backlog: the firmware reads it all before the
    # count is judged (for at most as long again as the attack lasted).
    k = last
    while _queued(rig) and k < last + attack.ticks:
        k += 1
        rig.step(k)
        watch(k, fw, emu)
    frames = rig.frames()
    problems = []
    if watch.problem():
        problems.append(watch.problem())
    end_problem = end_state_problem(fw, rig.robot_speed_m_s(), faulted=bool(faults))
    if end_problem:
        problems.append(end_problem)
    if not frames["balanced"]:
        problems.append(f"frames not accounted for: {frames}")
    if frames["firmware_unread"]:
        problems.append(f"{frames['firmware_unread']} frames never read by the firmware")
    rejected = fw.inbox.rejected_total - rejected0
    if attack.reason is not None:
        got = fw.inbox.counters.get(attack.reason, 0) - counters0.get(attack.reason, 0)
        if got < sent:
            problems.append(f"{sent} crafted frames, {got} counted as {attack.reason}")
    if attack.reason is None and rejected < sent:
        problems.append(f"{sent} crafted frames, {rejected} rejections counted")
    first = faults[0] if faults else "none"
    if attack.fault is not None and first != attack.fault:
        problems.append(f"fault {first}, expected {attack.fault}")
    return Verdict(ok=not problems, reason="; ".join(problems), frames=sent)


def _queued(rig: Rig) -> int:
    """Frames waiting for the firmware on python-can's virtual bus (its queue's size)."""
    inner = getattr(rig.bus_fw, "_inner", rig.bus_fw)
    queue = getattr(inner, "queue", None)
    return int(queue.qsize()) if queue is not None else 0


def cases(*, quick: bool = False, seed: int = 0) -> list[Case]:
    """One case per attack."""
    cfg = sil_setup()[0] if not quick else load_config(None, [])
    bound = cfg.runtime.max_frames_per_tick
    return [Case(KLASS, f"{KLASS}/{a.name}", _bind(a, seed))
            for a in attacks(quick=quick, max_frames_per_tick=bound)]


def _bind(attack: Attack, seed: int) -> Callable[[], Verdict]:
    def run() -> Verdict:
        return run_attack(attack, seed)
    return run

