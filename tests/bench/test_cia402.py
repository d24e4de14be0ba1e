"""The cia402 benchmark measures the SIL's own traffic: its capture and its replay are exact.

Only the method is checked here (the same frames, in the same ticks, the firmware's output
bit-exact); the timings themselves are reported by ``bench/run.py``, never asserted.
"""

from __future__ import annotations

import pytest

pytest.importorskip("canopen")

from bench import cia402
from omr_fw.protocol.busload import frame_bits_worst_case, motor_traffic
from omr_fw.protocol.cia402.motors import Cia402MotorLink
from omr_fw.protocol.dbc import load_dbc


def test_the_capture_is_the_sils_traffic_and_the_replay_is_bit_exact() -> None:
    cap = cia402.capture(100.0)     # asserts frame count and SHA-256 against the SIL's report
    assert cap.report["final_state"] == "finished"
    rpdo_ids = {0x201, 0x202, 0x203, 0x204}
    # Every running tick carries the four RPDOs and the SYNC the firmware sends each tick.
    assert all(rpdo_ids | {0x080} <= {fid for fid, _ in t.tx} for t in cap.ticks[150:])
    # The replay asserts, tick by tick, that the firmware sends what it sent in the SIL.
    assert cia402.replay_running_ns(cap, max_ticks=600)
    assert cia402.floor_s(cap) > 0.0


@pytest.mark.parametrize("profile", sorted(cia402.PROFILES))
def test_the_bus_load_counts_every_frame_the_sil_puts_on_the_bus(profile: str) -> None:
    """What ``config check`` counts for the motor link (``bus_traffic()``) is what the SIL's
    firmware and emulated drives send over 10 s of running: SYNC, RPDOs, TPDOs (position
    included), the firmware's and the drives' heartbeats, in frames and in worst-case bits."""
    cfg, _ = cia402.setup(100.0, profile)
    db = load_dbc()
    link = Cia402MotorLink.from_config(cfg, db)
    ids = set(link.frame_ids) | set(link.tx_frame_ids)
    cap = cia402.capture(100.0, profile)
    window = cap.ticks[200:1200]                # running, a whole number of heartbeat periods
    frames = [data for t in window for fid, data in (*t.rx, *t.tx) if fid in ids]
    seconds = len(window) / cap.rate_hz
    traffic = motor_traffic(cfg, db)
    model_frames = sum(t.count * (cap.rate_hz if t.cycle_s is None else 1 / t.cycle_s)
                       for t in traffic) * seconds
    model_bits = sum(t.count * (cap.rate_hz if t.cycle_s is None else 1 / t.cycle_s)
                     * frame_bits_worst_case(t.data_bytes) for t in traffic) * seconds
    beats = len({fid for t in window for fid, _ in (*t.rx, *t.tx) if 0x700 < fid < 0x780})
    assert beats == len(set(cfg.motors.cia402_node_ids)) + 1
    # A heartbeat of each node may fall either side of the window's edges.
    assert abs(len(frames) - model_frames) <= beats, (len(frames), model_frames)
    bits = sum(frame_bits_worst_case(len(d)) for d in frames)
    assert abs(bits - model_bits) <= beats * frame_bits_worst_case(1), (bits, model_bits)
