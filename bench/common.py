"""Shared pieces of the benchmarks: the machine, the paper's tables, statistics, a SIL capture.

Why a capture: several measurements must work on *the same frames* the SIL puts on the bus (the
firmware tick, the naive baseline, the codec ratios, the python-can floor). One SIL run with a
recording logger yields every frame in bus order, grouped by firmware tick; its SHA-256 is
checked against the SIL's own ``frames_sha256``, so the capture provably is the SIL's traffic.
"""

from __future__ import annotations

import collections
import functools
import gc
import hashlib
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

REPO_ROOT = Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

import can  # noqa: E402
import cantools  # noqa: E402
import numpy as np  # noqa: E402

from omr_fw.config import Config, load_config  # noqa: E402
from omr_fw.protocol.dbc import load_dbc  # noqa: E402
from omr_fw.protocol.frame_buffer import FrameBuffer, TxMessage  # noqa: E402
from omr_fw.tables import Tables  # noqa: E402

#: The firmware's per-tick setpoint frame: exactly one per tick, the first the tick sends.
TICK_MARKER = "MotorCmdA"
NS_PER_US = 1000.0


def machine() -> dict[str, Any]:
    """What the numbers were measured on (CPU model, cores, versions)."""
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "cores_usable": len(os.sched_getaffinity(0)),
        "kernel": platform.release(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "python_can": can.__version__,
        "cantools": cantools.__version__,
    }


@functools.cache
def paper(rate_hz: float) -> tuple[Config, Tables]:
    """The paper's configuration at ``rate_hz`` and its baked tables (baked once per process)."""
    from omr_fw.bake import bake  # noqa: PLC0415  (offline maths: only where tables are needed)

    cfg = load_config(None, [f"controller.rate_hz={rate_hz}"])
    return cfg, bake(cfg)


def us_stats(samples_ns: Sequence[int] | np.ndarray) -> dict[str, float]:
    """p50 / p99 / max / mean of durations [ns] in µs (the percentiles a loop is judged by)."""
    a = np.asarray(samples_ns, dtype=np.float64) / NS_PER_US
    if a.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan"),
                "mean": float("nan"), "n": 0}
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "mean": float(a.mean()), "n": int(a.size)}


def best_of(fn: Callable[[], float], repeat: int) -> float:
    """The smallest of ``repeat`` timings of ``fn`` (timeit's rule: noise only adds time)."""
    return min(fn() for _ in range(repeat))


def median_of(fn: Callable[[], float], repeat: int) -> float:
    """The median of ``repeat`` timings of ``fn`` (for whole runs, where min is too kind)."""
    return statistics.median(fn() for _ in range(repeat))


def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    """Wall time [s] of one call and its result, with the collector run beforehand."""
    gc.collect()
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


# ----------------------------------------------------------------------------- SIL capture
Frame = tuple[int, bytes]


@dataclass
class TickFrames:
    """The frames of one lockstep tick: what the firmware received, then what it sent."""

    rx: list[Frame] = field(default_factory=list)
    tx: list[Frame] = field(default_factory=list)


@dataclass
class Capture:
    """Every frame of one SIL run, per tick, plus the run's report."""

    rate_hz: float
    ticks: list[TickFrames]
    report: dict[str, Any]

    @property
    def n_frames(self) -> int:
        """Frames on the bus (both directions)."""
        return sum(len(t.rx) + len(t.tx) for t in self.ticks)

    def sha256(self) -> str:
        """SHA-256 over the frames in bus order, exactly as :mod:`hil.sil` hashes them."""
        d = hashlib.sha256()
        for t in self.ticks:
            for fid, data in (*t.rx, *t.tx):
                d.update(fid.to_bytes(4, "little"))
                d.update(data)
        return d.hexdigest()


class _Recorder:
    """A python-can ``Listener``-shaped logger: the firmware calls it for every rx and tx frame."""

    def __init__(self, marker_id: int, fw_ids: frozenset[int]) -> None:
        self.marker_id = marker_id
        self.fw_ids = fw_ids
        self.ticks: list[TickFrames] = []
        self._pending: list[Frame] = []

    def on_message_received(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        frame = (fid, bytes(msg.data))  # the firmware reuses its tx buffers: copy now
        if fid not in self.fw_ids:
            self._pending.append(frame)
        elif fid == self.marker_id:
            self.ticks.append(TickFrames(rx=self._pending, tx=[frame]))
            self._pending = []
        else:
            self.ticks[-1].tx.append(frame)


def firmware_tx_ids(db: Any) -> frozenset[int]:
    """Arbitration IDs the firmware sends (DBC senders)."""
    return frozenset(int(m.frame_id) for m in db.messages if "Firmware" in m.senders)


def capture_sil(rate_hz: float, plant_name: str = "default", seed: int = 0, *,
                stop_after_s: float | None = None) -> Capture:
    """One SIL run of the paper at ``rate_hz`` with every frame recorded (not a timed run).

    Asserts the capture is the SIL's traffic: same frame count and same SHA-256.
    ``stop_after_s``: end the run at that simulated time (``run_sil``'s), for a short look.
    """
    from hil.plant_config import load_plant  # noqa: PLC0415
    from hil.sil import run_sil  # noqa: PLC0415

    cfg, tables = paper(rate_hz)
    db = load_dbc()
    rec = _Recorder(int(db.get_message_by_name(TICK_MARKER).frame_id), firmware_tx_ids(db))
    report = run_sil(cfg, load_plant(plant_name), tables, seed=seed, plant_name=plant_name,
                     logger=rec, stop_after_s=stop_after_s).report
    cap = Capture(rate_hz, rec.ticks, report)
    assert len(cap.ticks) == report["ticks"], (len(cap.ticks), report["ticks"])
    if "frames_tx" in report:
        assert cap.n_frames == report["frames_tx"], (cap.n_frames, report["frames_tx"])
    assert cap.sha256() == report["frames_sha256"], (
        "the capture differs from the SIL's frames (if hil.sil changed how it hashes frames, "
        "update Capture.sha256)")
    return cap


@functools.cache
def _firmware_ids() -> frozenset[int]:
    return firmware_tx_ids(load_dbc())


def messages_of(frames: Sequence[Frame],
                fw_ids: frozenset[int] | None = None) -> list[can.Message]:
    """Prebuilt ``can.Message`` objects of the type, and with the payload type, their sender uses.

    The firmware's frames are a :class:`~omr_fw.protocol.frame_buffer.TxMessage` holding a
    :class:`~omr_fw.protocol.frame_buffer.FrameBuffer` (both cheap to deep-copy), the
    emulator's a ``can.Message`` holding a plain ``bytearray`` (python-can's virtual bus
    deep-copies each sent message per receiver, and the two cost differently): a floor built
    from these messages pays what the SIL's own sends pay. ``fw_ids``: the IDs the firmware
    sends (default: those of the own protocol's DBC; another motor backend adds its own).
    """
    fw = _firmware_ids() if fw_ids is None else fw_ids
    return [TxMessage(arbitration_id=fid, is_extended_id=False, data=FrameBuffer(data))
            if fid in fw else can.Message(arbitration_id=fid, is_extended_id=False,
                                          data=bytearray(data))
            for fid, data in frames]


_channel_no = [0]


def fresh_channel(prefix: str) -> str:
    """A virtual-bus channel name nobody else in this process uses."""
    _channel_no[0] += 1
    return f"{prefix}-{os.getpid()}-{_channel_no[0]}"


class LockstepBus(can.BusABC):
    """A single-threaded in-process bus: a deque per receiver, a fresh ``can.Message`` per copy.

    What the lockstep SIL could use instead of python-can's ``virtual`` bus: no locks, no
    ``queue.Queue``, no ``deepcopy``; every other bus on the channel still gets its own copy of
    each frame (a ``bytes`` payload the sender cannot change afterwards). Used to measure how
    much of the tick and of the SIL is python-can's virtual bus.
    """

    _channels: ClassVar[dict[str, list[LockstepBus]]] = collections.defaultdict(list)

    def __init__(self, channel: str = "lockstep", **kwargs: Any) -> None:
        """Join ``channel`` (any hashable name, like the virtual bus)."""
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"lockstep {channel}"
        self._peers = LockstepBus._channels[channel]
        self._peers.append(self)
        self._queue: collections.deque[can.Message] = collections.deque()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:  # noqa: ARG002
        """Queue a copy for every other bus on the channel."""
        data = bytes(msg.data)
        for peer in self._peers:
            if peer is not self:
                peer._queue.append(can.Message(
                    timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                    is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                    is_error_frame=msg.is_error_frame, is_fd=msg.is_fd, dlc=msg.dlc,
                    data=data, check=False))

    def recv(self, timeout: float | None = None) -> can.Message | None:  # noqa: ARG002
        """The oldest queued frame, or None at once (lockstep never waits)."""
        q = self._queue
        return q.popleft() if q else None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), False

    def shutdown(self) -> None:
        """Leave the channel."""
        if self in self._peers:
            self._peers.remove(self)
        super().shutdown()


def cpu_snapshot() -> tuple[float, float]:
    """(CPU-seconds busy on the whole machine, CPU-seconds of this process and its children).

    Their difference over a run is what *other* processes used: the noise behind the figures.
    """
    import resource  # noqa: PLC0415

    hz = os.sysconf("SC_CLK_TCK")
    busy = 0.0
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
        user, nice, system, _idle, _iowait, irq, softirq, steal = (int(v) for v in fields[:8])
        busy = (user + nice + system + irq + softirq + steal) / hz
    except (OSError, ValueError):
        pass
    own = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        own += r.ru_utime + r.ru_stime
    return busy, own


# ----------------------------------------------------------------------------- output
@dataclass
class Row:
    """One line of the printed table."""

    what: str
    value: str
    goal: str = ""
    verdict: str = ""


def verdict(ok: bool | None) -> str:
    """``met`` / ``MISSED`` / blank (report, don't assert)."""
    if ok is None:
        return ""
    return "met" if ok else "MISSED"


def print_table(title: str, rows: Sequence[Row]) -> None:
    """A plain-text table: measurement, value, goal, verdict."""
    w0 = max([len(r.what) for r in rows] + [11])
    w1 = max([len(r.value) for r in rows] + [5])
    w2 = max([len(r.goal) for r in rows] + [4])
    print(f"\n{title}")
    print(f"  {'measurement':<{w0}}  {'value':<{w1}}  {'goal':<{w2}}  verdict")
    print(f"  {'-' * w0}  {'-' * w1}  {'-' * w2}  -------")
    for r in rows:
        print(f"  {r.what:<{w0}}  {r.value:<{w1}}  {r.goal:<{w2}}  {r.verdict}".rstrip())
    sys.stdout.flush()


def progress(text: str) -> None:
    """Progress goes to stderr so stdout stays the table and the JSON line."""
    print(f"[bench] {text}", file=sys.stderr, flush=True)
