"""The ODrive benchmark measures the SIL's own traffic: its capture and its replay are exact.

Only the method is checked here (the same frames, in the same ticks, the firmware's output
bit-exact); the timings themselves are reported by ``bench/run.py``, never asserted.
"""

from __future__ import annotations

from bench import odrive
from omr_fw.protocol.odrive.layout import load_odrive_dbc


def test_the_capture_is_the_sils_traffic_and_the_replay_is_bit_exact() -> None:
    cap = odrive.capture(100.0)     # asserts frame count and SHA-256 against the SIL's report
    assert cap.report["final_state"] == "finished"
    vel_ids = {m.frame_id for m in load_odrive_dbc("0.6").messages
               if m.name.endswith("Set_Input_Vel") and m.frame_id >> 5 in (1, 2, 3, 4)}
    assert len(vel_ids) == 4
    # Every tick carries the four setpoints the firmware sends each tick.
    assert all(vel_ids <= {fid for fid, _ in t.tx} for t in cap.ticks)
    # The replay asserts, tick by tick, that the firmware sends what it sent in the SIL.
    running = odrive.replay_running_ns(cap, max_ticks=600)
    assert running
    msgs = odrive.messages(cap.ticks[300].tx, 100.0)
    assert {type(m).__name__ for m in msgs} == {"TxMessage"}
