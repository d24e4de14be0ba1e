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

import argparse
import functools
import hashlib
import math
from collections.abc import Sequence
from typing import Any

from bench import backend, sil
from bench.common import Capture, Frame, firmware_tx_ids
from bench.odrive import _Recorder
from omr_fw.config import Config, load_config
from omr_fw.config_check import BUS_LOAD_MAX_FRACTION, BUS_LOAD_WARN_FRACTION
from omr_fw.protocol.busload import bus_load, max_rate_hz, motor_traffic
from omr_fw.protocol.cia402.motors import Cia402MotorLink
from omr_fw.protocol.dbc import load_dbc
from omr_fw.tables import Tables

PLANT = backend.PLANT
#: The configuration of each drive profile: four generic drives on nodes 1..4, or two
#: ZLAC8015D on nodes 4 and 5 (nodes 1..3's RPDO2, 0x301..0x303, are the firmware's own IDs).
PROFILES: dict[str, tuple[str, ...]] = {
    "generic": (),
    "zlac8015d": ("motors.cia402_node_ids=[4, 4, 5, 5]",
                  'motors.cia402_profiles=["zlac8015d", "zlac8015d", "zlac8015d", "zlac8015d"]'),
}
#: The bus-load table's loop rates [Hz] and bitrates [bit/s].
TABLE_RATES_HZ = (100.0, 200.0, 500.0, 1000.0)
TABLE_BITRATES = (500_000, 1_000_000)


def config(rate_hz: float, profile: str = "generic") -> Config:
    """The paper's configuration at ``rate_hz`` on the cia402 backend with ``profile``'s drives."""
    return load_config(None, [f"controller.rate_hz={rate_hz}", "motors.protocol=cia402",
                              *PROFILES[profile]])


@functools.cache
def setup(rate_hz: float, profile: str = "generic") -> tuple[Config, Tables]:
    """:func:`config` and its tables."""
    from omr_fw.bake import bake  # noqa: PLC0415  (offline maths: only where tables are needed)

    cfg = config(rate_hz, profile)
    return cfg, bake(cfg)


@functools.cache
def _fw_ids(rate_hz: float, profile: str = "generic") -> frozenset[int]:
    """Every ID the firmware sends in the loop on cia402 (its own frames, RPDOs, SYNC, beat)."""
    cfg, _ = setup(rate_hz, profile)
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


def capture(rate_hz: float = 100.0, profile: str = "generic") -> Capture:
    """One SIL run on the cia402 backend with every frame recorded, proven equal by SHA-256."""
    from hil.plant_config import load_plant  # noqa: PLC0415
    from hil.sil import Rig, run_sil  # noqa: PLC0415

    cfg, tables = setup(rate_hz, profile)
    rec = _Recorder(rate_hz, _fw_ids(rate_hz, profile))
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


def bus_load_rows(profile: str) -> list[dict[str, Any]]:
    """The bus load of ``profile``'s configuration at each table rate and bitrate.

    The figures ``omr-fw config check`` and ``omr-fw run`` judge: the firmware's own cyclic
    frames plus the link's ``bus_traffic()`` (SYNC, RPDOs and TPDOs every tick, the firmware's
    and the drives' heartbeats at their period), worst-case bit stuffing; per bitrate the
    highest whole rate at or below ``config check``'s warning and refusal fractions.
    """
    db = load_dbc()
    traffic = motor_traffic(config(100.0, profile), db)
    per_tick = sum(t.count for t in traffic if t.cycle_s is None)
    rows = []
    for bitrate in TABLE_BITRATES:
        loads = {rate: bus_load(db, rate, bitrate, traffic) for rate in TABLE_RATES_HZ}
        rows.append({
            "profile": profile, "bitrate": bitrate, "motor_frames_per_tick": per_tick,
            "fraction": {rate: load.fraction for rate, load in loads.items()},
            "frames_per_s": {rate: load.frames_per_s for rate, load in loads.items()},
            "max_rate_hz_warn": math.floor(max_rate_hz(db, bitrate, BUS_LOAD_WARN_FRACTION,
                                                       traffic)),
            "max_rate_hz": math.floor(max_rate_hz(db, bitrate, BUS_LOAD_MAX_FRACTION, traffic)),
        })
    return rows


def bus_load_table() -> str:
    """:func:`bus_load_rows` of both profiles as a Markdown table."""
    rates = " | ".join(f"{r:g} Hz" for r in TABLE_RATES_HZ)
    lines = [(f"| profile | bit/s | motor frames per tick | {rates} | highest rate "
              f"≤ {BUS_LOAD_WARN_FRACTION:.0%} | highest rate ≤ {BUS_LOAD_MAX_FRACTION:.0%} |"),
             "|---|---|---|" + "---|" * len(TABLE_RATES_HZ) + "---|---|"]
    for profile in PROFILES:
        for row in bus_load_rows(profile):
            cells = " | ".join(f"{row['fraction'][r]:.1%}" for r in TABLE_RATES_HZ)
            lines.append(f"| {profile} | {row['bitrate']:,} | {row['motor_frames_per_tick']} | "
                         f"{cells} | {row['max_rate_hz_warn']} Hz | {row['max_rate_hz']} Hz |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m bench.cia402``: print the bus-load table of both drive profiles."""
    argparse.ArgumentParser(prog="python -m bench.cia402",
                            description="Bus load of the cia402 backend, both drive profiles, "
                                        "at 500 kbit/s and 1 Mbit/s.").parse_args(argv)
    print(bus_load_table())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
