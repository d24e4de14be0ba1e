"""SIL real-time factor on the default plant, and the python-can floor under it.

Why a floor: in lockstep every frame crosses python-can's ``virtual`` bus, which deep-copies a
``can.Message`` per receiver and goes through a locked ``queue.Queue`` each way. That cost is
paid whatever the firmware and the emulator do, so ``sil_floor_ratio`` = (time per lockstep
tick of ``run_sil``) / (time per tick to push *exactly the SIL's frames* through two bare
virtual buses with no work) says how much of the SIL is our own code. The frames are the
capture of the same run (:func:`bench.common.capture_sil`, proven identical by SHA-256): per
tick, the emulator side sends what it sent in that tick and the firmware side drains its queue
with ``recv(0)`` until empty, as ``Firmware._receive`` does; then the firmware side sends its
frames and the emulator side drains, as ``Emulator.receive`` does. Payloads have the type each
side sends (:func:`bench.common.messages_of`: the firmware's deep-copy cheaply, the emulator's are
plain bytearrays), so the floor pays for each frame what the SIL pays.

The SIL's wall time is its report's ``wall_s`` (the lockstep loop; building firmware and
emulator is outside it), the median of ``runs`` runs; the call's total is reported too. Each
SIL run is followed by a floor run and the ratio is the median of the pairs, so a machine that
slows down for a minute slows both sides of a ratio alike.
"""

from __future__ import annotations

import gc
import statistics
import time
from typing import Any

import can

from bench.common import Capture, fresh_channel, messages_of, paper


def _sil_once(rate_hz: float, plant_name: str) -> tuple[float, float, dict[str, Any]]:
    """One timed SIL run: (report wall_s, call time, report)."""
    from hil.plant_config import load_plant  # noqa: PLC0415
    from hil.sil import run_sil  # noqa: PLC0415

    cfg, tables = paper(rate_hz)
    gc.collect()
    t0 = time.perf_counter()
    report = run_sil(cfg, load_plant(plant_name), tables, plant_name=plant_name).report
    return float(report["wall_s"]), time.perf_counter() - t0, report


def floor_s(cap: Capture, fw_ids: frozenset[int] | None = None) -> float:
    """Wall time [s] to pass every captured frame through two bare virtual buses, no work.

    ``fw_ids``: the IDs the firmware sends (:func:`~bench.common.messages_of`).
    """
    channel = fresh_channel("bench-floor")
    fw_side = can.Bus(interface="virtual", channel=channel)
    emu_side = can.Bus(interface="virtual", channel=channel)
    plan = [(messages_of(t.rx, fw_ids), messages_of(t.tx, fw_ids)) for t in cap.ticks]
    try:
        gc.collect()
        fw_send, fw_recv = fw_side.send, fw_side.recv
        emu_send, emu_recv = emu_side.send, emu_side.recv
        t0 = time.perf_counter()
        for rx, tx in plan:
            for m in rx:
                emu_send(m)
            while fw_recv(0.0) is not None:
                pass
            for m in tx:
                fw_send(m)
            while emu_recv(timeout=0) is not None:
                pass
        return time.perf_counter() - t0
    finally:
        fw_side.shutdown()
        emu_side.shutdown()


def bench_sil(rate_hz: float, runs: int, cap: Capture | None = None,
              plant_name: str = "default") -> dict[str, Any]:
    """``runs`` timed SIL runs of the whole paper trajectory, each followed by a floor run.

    SIL and floor alternate, so both see the same machine (a shared VM drifts by tens of per
    cent over a minute); ``sil_floor_ratio`` is the median of the per-pair ratios. Without
    ``cap`` only the SIL is timed.
    """
    walls: list[float] = []
    calls: list[float] = []
    floors: list[float] = []
    report: dict[str, Any] = {}
    for _ in range(runs):
        wall, call, report = _sil_once(rate_hz, plant_name)
        walls.append(wall)
        calls.append(call)
        if cap is not None:
            assert cap.report["frames_sha256"] == report["frames_sha256"], \
                "the timed SIL run put other frames on the bus than the captured one"
            floors.append(floor_s(cap))
    wall = statistics.median(walls)
    ticks = int(report["ticks"])
    out: dict[str, Any] = {
        "rate_hz": rate_hz,
        "runs": runs,
        "wall_s": wall,
        "wall_s_all": walls,
        "call_s": statistics.median(calls),
        "sim_time_s": report["sim_time_s"],
        "ticks": ticks,
        "rtf": report["sim_time_s"] / wall,
        "us_per_tick": 1e6 * wall / ticks,
        "frames_tx": report.get("frames_tx"),
        "final_state": report["final_state"],
        "max_pos_err_m": report["max_pos_err_m"],
        "frames_sha256": report["frames_sha256"],
        "floor": None,
    }
    if cap is not None:
        floor = statistics.median(floors)
        out["floor"] = {
            "floor_s": floor,
            "floor_s_all": floors,
            "floor_us_per_tick": 1e6 * floor / ticks,
            "frames": cap.n_frames,
            "frames_per_tick": cap.n_frames / ticks,
            "sil_floor_ratio": statistics.median(
                w / f for w, f in zip(walls, floors, strict=True)),
        }
    return out
