"""The cia402 benchmark measures the SIL's own traffic: its capture and its replay are exact.

Only the method is checked here (the same frames, in the same ticks, the firmware's output
bit-exact); the timings themselves are reported by ``bench/run.py``, never asserted.
"""

from __future__ import annotations

import pytest

pytest.importorskip("canopen")

from bench import cia402


def test_the_capture_is_the_sils_traffic_and_the_replay_is_bit_exact() -> None:
    cap = cia402.capture(100.0)     # asserts frame count and SHA-256 against the SIL's report
    assert cap.report["final_state"] == "finished"
    rpdo_ids = {0x201, 0x202, 0x203, 0x204}
    # Every running tick carries the four RPDOs and the SYNC the firmware sends each tick.
    assert all(rpdo_ids | {0x080} <= {fid for fid, _ in t.tx} for t in cap.ticks[150:])
    # The replay asserts, tick by tick, that the firmware sends what it sent in the SIL.
    assert cia402.replay_running_ns(cap, max_ticks=600)
    assert cia402.floor_s(cap) > 0.0
