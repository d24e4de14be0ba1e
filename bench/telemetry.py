"""What telemetry costs the loop: ``telemetry_tick_ratio``, the tick with it on over off.

The loop's share of ``run --record FILE --foxglove`` is ``fw.tick(k)``, ``fw.status()`` and
:meth:`~omr_fw.telemetry.background.TickRecorder.submit`; the writer thread (MCAP file and
WebSocket server, no client connected) runs beside it and competes for the interpreter lock.
Both are measured here on the SIL's 100 Hz frames (fed untimed, as in :mod:`bench.tick`, the
sent frames checked bit-exact), paced to the loop period as ``run`` is: between ticks the loop
sleeps, and that is when the writer does its work. Off and on alternate in blocks of
:data:`BLOCK_TICKS` ticks within one replay, so that what else the machine does falls on both
alike: an off tick times ``fw.tick`` and ``fw.status()`` and submits nothing (the writer,
idle, only polls its empty queue), an on tick submits too. The ratio is the median over the
rounds of p50(on) / p50(off) over the running ticks of a replay.
"""

from __future__ import annotations

import gc
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import can

from bench.common import Capture, fresh_channel, messages_of, paper, us_stats
from omr_fw.runtime.firmware import Firmware
from omr_fw.runtime.states import State

#: Ticks in each block of telemetry off, then on.
BLOCK_TICKS = 50


def _paced_replay(cap: Capture, ticks: int,
                  mcap_dir: Path) -> tuple[list[int], list[int], int]:
    """Running ticks' loop times [ns] off and on, and the ticks the recorder dropped."""
    cfg, tables = paper(cap.rate_hz)
    channel = fresh_channel("bench-telemetry")
    bus_fw = can.Bus(interface="virtual", channel=channel)
    feeder = can.Bus(interface="virtual", channel=channel)
    period_ns = round(1e9 / cap.rate_hz)
    recorder: Any = None
    off: list[int] = []
    on: list[int] = []
    try:
        fw = Firmware(cfg, tables, bus_fw)
        fw.request_autostart()
        from omr_fw.telemetry.background import open_recorder  # noqa: PLC0415

        recorder = open_recorder(str(mcap_dir / "bench.mcap"), fw, period_ns=period_ns,
                                 t0_ns=time.time_ns(), serve=("127.0.0.1", 0))
        plan = [messages_of(t.rx) for t in cap.ticks[:ticks]]
        pc = time.perf_counter_ns
        gc.collect()
        due = pc()
        for k, rx in enumerate(plan):
            for msg in rx:
                feeder.send(msg)
            due += period_ns
            telemetry = (k // BLOCK_TICKS) % 2 == 1
            t0 = pc()
            fw.tick(k)
            st = fw.status()
            if telemetry:
                recorder.submit(k, st)
            dt = pc() - t0
            sent = []
            while (m := feeder.recv(0.0)) is not None:
                sent.append((m.arbitration_id, bytes(m.data)))
            assert sent == cap.ticks[k].tx, f"tick {k}: other frames than in the SIL"
            if st.state == State.RUNNING:
                (on if telemetry else off).append(dt)
            rest = due - pc()
            if rest > 0:
                time.sleep(rest / 1e9)
    finally:
        dropped = 0
        if recorder is not None:
            recorder.close()
            dropped = recorder.dropped
        bus_fw.shutdown()
        feeder.shutdown()
    return off, on, dropped


def bench_telemetry(cap: Capture, rounds: int, ticks: int) -> dict[str, Any]:
    """``rounds`` paced replays of the first ``ticks`` ticks of ``cap``, off and on in blocks."""
    ratios: list[float] = []
    off_all: list[int] = []
    on_all: list[int] = []
    dropped = 0
    with tempfile.TemporaryDirectory(prefix="omr-bench-telemetry-") as tmp:
        for _ in range(rounds):
            off, on, lost = _paced_replay(cap, ticks, Path(tmp))
            dropped += lost
            ratios.append(us_stats(on)["p50"] / us_stats(off)["p50"])
            off_all += off
            on_all += on
    return {"ratio_median": statistics.median(ratios), "ratios": ratios,
            "off": us_stats(off_all), "on": us_stats(on_all), "rounds": rounds,
            "ticks_per_replay": ticks, "block_ticks": BLOCK_TICKS, "dropped": dropped}
