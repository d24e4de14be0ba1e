"""After a fault a person stays in the loop: a hold before Reset, a delay before the next Start.

The review's case: a host script looping Reset/Start (spaced past the Start/Reset rate limit)
re-armed the robot 0.16 s after a fault.
"""

from __future__ import annotations

from functools import cache

import can
import pytest

from hil.plant_config import load_plant
from hil.sil import Rig
from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.protocol.codec import build_codecs
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.host_link import HostCommandTransmitter
from omr_fw.runtime.states import MOTION_STATES, Fault, State
from omr_fw.tables import Tables

DB = load_dbc()
CODECS = build_codecs(DB)
#: Faults at once after arming, with the robot at the start: no heartbeat for 50 ms.
FAULTING = "monitor.host_heartbeat_timeout_s=0.05"


@cache
def setup(*overrides: str) -> tuple[Config, Tables]:
    cfg = load_config(None, [FAULTING, *overrides])
    return cfg, bake(cfg)


def rearm_delay_s(*overrides: str) -> float:
    """Seconds from the first fault to the next arming under a Reset/Start loop."""
    cfg, tables = setup(*overrides)
    rig = Rig(cfg, load_plant("default"), tables, with_node=True)
    tx = HostCommandTransmitter(DB, CODECS)
    try:
        fw = rig.fw
        fw.request_autostart()
        fault_tick = -1
        for k in range(1200):
            if fault_tick >= 0 and k % 12 == 0:
                code = tx.codes.reset if k % 24 == 0 else tx.codes.start
                fid, data = tx.command_frame(code)
                assert rig.bus_node is not None
                rig.bus_node.send(can.Message(arbitration_id=fid, data=bytes(data),
                                              is_extended_id=False))
            rig.step(k)
            state = fw.sm.state
            if fault_tick < 0 and state == State.FAULT:
                assert fw.sm.fault == Fault.HOST_TIMEOUT
                fault_tick = k
            elif fault_tick >= 0 and state in MOTION_STATES:
                return (k - fault_tick) * cfg.period_s
        raise AssertionError("never re-armed")
    finally:
        rig.shutdown()


def test_a_reset_start_loop_rearms_only_after_the_hold_and_the_start_delay() -> None:
    cfg = Config()
    delay_s = rearm_delay_s()
    assert delay_s >= cfg.monitor.fault_hold_s + cfg.monitor.start_after_reset_s
    assert delay_s < cfg.monitor.fault_hold_s + cfg.monitor.start_after_reset_s + 0.5


def test_the_hold_and_the_start_delay_are_configurable() -> None:
    delay_s = rearm_delay_s("monitor.fault_hold_s=0.5", "monitor.start_after_reset_s=0.3")
    assert delay_s == pytest.approx(0.8, abs=0.25)
    assert delay_s >= 0.8
