"""The firmware tick and the SIL/floor ratio on the cia402 backend, measured as the own protocol's.

The same paper trajectory at 100 Hz on the default plant with ``[motors] protocol = "cia402"``
(generic drives on nodes 1..4): the firmware sends four RPDOs and a SYNC a tick and its
heartbeat every 100 ms, and hears two TPDOs per drive a tick and the drives' heartbeats (the
SIL's other side is :class:`hil.cia402.plant_side.Cia402Emulator`). The method is
:mod:`bench.odrive`'s (:func:`bench.tick.replay`, :func:`bench.sil.floor_s` with this backend's
configuration and IDs). One difference: the SIL's hash also covers the drives' SDO start-up
before tick 0 and the TPDOs the last SYNC asked for, which no firmware log shows, so the capture
is proven equal to the SIL's frames with those two parts the rig kept
(:attr:`hil.sil.Rig.start_up_log`, :attr:`hil.sil.Rig.tail_log`). Neither is replayed nor in the
floor: they are not per-tick work.
"""

from __future__ import annotations

import functools
import hashlib
from typing import Any

from bench import backend, sil
from bench.common import Capture, Frame, firmware_tx_ids
from bench.odrive import _Recorder
from omr_fw.config import Config, load_config
from omr_fw.protocol.cia402.motors import Cia402MotorLink
from omr_fw.protocol.dbc import load_dbc
from omr_fw.tables import Tables

PLANT = backend.PLANT


@functools.cache
def setup(rate_hz: float) -> tuple[Config, Tables]:
    """The paper's configuration at ``rate_hz`` on the cia402 backend, and its tables."""
    from omr_fw.bake import bake  # noqa: PLC0415  (offline maths: only where tables are needed)

    cfg = load_config(None, [f"controller.rate_hz={rate_hz}", "motors.protocol=cia402"])
    return cfg, bake(cfg)


@functools.cache
def _fw_ids(rate_hz: float) -> frozenset[int]:
    """Every ID the firmware sends in the loop on cia402 (its own frames, RPDOs, SYNC, beat)."""
    cfg, _ = setup(rate_hz)
    db = load_dbc()
    return firmware_tx_ids(db) | frozenset(Cia402MotorLink.from_config(cfg, db).tx_frame_ids)


def _sha256(head: list[Frame], cap: Capture, tail: list[Frame]) -> str:
    """SHA-256 over the start-up, the captured ticks and the tail, as :mod:`hil.sil` hashes."""
    d = hashlib.sha256()
    frames = [*head]
    for t in cap.ticks:
        frames += [*t.rx, *t.tx]
    for fid, data in (*frames, *tail):
        d.update(fid.to_bytes(4, "little"))
        d.update(data)
    return d.hexdigest()


def capture(rate_hz: float = 100.0) -> Capture:
    """One SIL run on the cia402 backend with every frame recorded, proven equal by SHA-256."""
    from hil.plant_config import load_plant  # noqa: PLC0415
    from hil.sil import Rig, run_sil  # noqa: PLC0415

    cfg, tables = setup(rate_hz)
    rec = _Recorder(rate_hz, _fw_ids(rate_hz))
    rigs: list[Rig] = []
    report = run_sil(cfg, load_plant(PLANT), tables, plant_name=PLANT, logger=rec,
                     instrument=rigs.append).report
    cap = Capture(rate_hz, rec.ticks, report)
    rig = rigs[0]
    head, tail = rig.start_up_log, rig.tail_log
    assert len(cap.ticks) == report["ticks"], (len(cap.ticks), report["ticks"])
    assert cap.n_frames + len(head) + len(tail) == report["frames_tx"], \
        (cap.n_frames, len(head), len(tail), report["frames_tx"])
    assert _sha256(head, cap, tail) == report["frames_sha256"], \
        "the capture differs from the SIL's frames"
    return cap


def replay_running_ns(cap: Capture, max_ticks: int | None = None) -> list[int]:
    """:func:`bench.backend.replay_running_ns` on this backend's configuration and IDs."""
    return backend.replay_running_ns(cap, setup(cap.rate_hz), _fw_ids(cap.rate_hz), max_ticks)


def floor_s(cap: Capture) -> float:
    """:func:`bench.sil.floor_s` with this backend's firmware IDs."""
    return sil.floor_s(cap, _fw_ids(cap.rate_hz))


def bench_cia402(*, runs: int, passes: int, rate_hz: float = 100.0) -> dict[str, Any]:
    """Tick over ``passes`` replays, and ``runs`` SIL runs each followed by a floor run."""
    cap = capture(rate_hz)
    out = backend.bench_backend(cap, setup(rate_hz), _fw_ids(rate_hz), runs=runs, passes=passes)
    out["feedback_age_p50_s"] = cap.report["cia402"]["feedback_age_p50_s"]
    return out
