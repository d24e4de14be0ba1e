"""Queueing delay: frames that waited in the receive queue are not fresh data.

Freshness is judged by the tick a frame is read in; a flood that keeps the drain at its bound
(``runtime.max_frames_per_tick``) leaves the wheel feedback and pose arriving tick after tick,
each older than the last. A drain that ends at its bound for longer than
``runtime.max_backlog_s`` (default: the shorter freshness timeout) makes every source stale;
only the newest frame of a source in a tick is used, the older ones counted as superseded.
Simulated clock: the test calls ``tick`` itself.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import can
import cantools

from omr_fw.bake import bake
from omr_fw.config import load_config
from omr_fw.protocol.dbc import default_dbc_path
from omr_fw.protocol.omr_motors import OmrMotorLink
from omr_fw.runtime.firmware import Firmware
from tests.support.fake_nodes import encode

CDB: Any = cantools.database.load_file(str(default_dbc_path()))
FOREIGN = can.Message(arbitration_id=0x300, is_extended_id=False, data=bytes(8))


def _sources(counter: int) -> list[can.Message]:
    """One cycle of the motor controllers and the pose source (cantools-encoded)."""
    out = []
    for n in (1, 2, 3, 4):
        m = CDB.get_message_by_name(f"WheelFb{n}")
        out.append(can.Message(arbitration_id=m.frame_id, is_extended_id=False,
                               data=encode(m, {f"W{n}_Status": 1.0}, counter)))
    pose: tuple[tuple[str, dict[str, float]], ...] = (("PoseA", {"Pose_Valid": 1.0}),
                                                       ("PoseB", {}))
    for name, values in pose:
        m = CDB.get_message_by_name(name)
        out.append(can.Message(arbitration_id=m.frame_id, is_extended_id=False,
                               data=encode(m, values, counter)))
    return out


@contextmanager
def _rig(*overrides: str) -> Iterator[tuple[Firmware, can.BusABC]]:
    cfg = load_config(None, ["controller.rate_hz=100", "runtime.max_frames_per_tick=16",
                             *overrides])
    channel = f"backlog-{uuid.uuid4().hex}"
    sender = can.Bus(interface="virtual", channel=channel)
    bus = can.Bus(interface="virtual", channel=channel, rx_queue_size=0)
    try:
        yield Firmware(cfg, bake(cfg), bus), sender
    finally:
        bus.shutdown()
        sender.shutdown()


def test_a_flood_that_keeps_the_drain_at_its_bound_makes_the_sources_stale() -> None:
    with _rig() as (fw, sender):
        fresh = []
        for k in range(60):
            for msg in _sources(k % 16):
                sender.send(msg)
            for _ in range(20):             # 26 frames a tick in, 16 read
                sender.send(FOREIGN)
            fw.tick(k)
            fresh.append(fw._inputs.feedback_fresh)
        assert fw.backlog_ticks >= 55
        limit = fw._backlog_limit_ticks
        assert limit == fw.overrun_limit_ticks == fw.timeouts.feedback_ticks    # the default
        assert all(fresh[:limit])
        assert not any(fresh[limit:])       # stale once the backlog outlasts the timeout


def test_the_backlog_limit_is_configurable() -> None:
    with _rig("runtime.max_backlog_s=0.2") as (fw, sender):
        assert fw._backlog_limit_ticks == 20
        fresh = []
        for k in range(40):
            for msg in _sources(k % 16):
                sender.send(msg)
            for _ in range(20):
                sender.send(FOREIGN)
            fw.tick(k)
            fresh.append(fw._inputs.feedback_fresh)
        assert all(fresh[:20])             # 20 backlogged ticks tolerated
        assert not any(fresh[20:])


def test_a_short_backlog_is_not_stale_and_clears() -> None:
    with _rig() as (fw, sender):
        for _ in range(25):                 # a burst: two ticks at the bound, then drained
            sender.send(FOREIGN)
        for k in range(5):
            for msg in _sources(k % 16):
                sender.send(msg)
            fw.tick(k)
        assert fw.backlog_ticks == 2
        assert fw._inputs.feedback_fresh


def test_only_the_newest_frame_of_a_source_counts_the_older_are_superseded() -> None:
    with _rig("runtime.max_frames_per_tick=64") as (fw, sender):
        for c in (0, 1, 2):
            for msg in _sources(c):
                sender.send(msg)
        fw.tick(0)
        assert fw.inbox.superseded == 2 * 6
        assert fw.inbox.rejected_total == 0
        assert fw.pose_rx.samples == 3
        link = fw.motors
        assert isinstance(link, OmrMotorLink)
        assert link.checks[0].last_counter == 2


def test_a_drain_that_empties_the_queue_at_its_bound_is_no_backlog() -> None:
    """Where the bus can say whether frames still wait (here python-can's filter is on, so the
    drain asks the virtual bus's queue), reading exactly the bound is not a backlog."""
    from omr_fw.busio import firmware_rx_filters, open_bus
    from omr_fw.protocol.dbc import load_dbc
    cfg = load_config(None, ["controller.rate_hz=100", "runtime.max_frames_per_tick=12"])
    channel = f"backlog-{uuid.uuid4().hex}"
    sender = can.Bus(interface="virtual", channel=channel)
    bus = open_bus("virtual", channel, None, cfg.bus, firmware_rx_filters(load_dbc()))
    try:
        fw = Firmware(cfg, bake(cfg), bus)
        for c in (0, 1):
            for msg in _sources(c):
                sender.send(msg)
        fw.tick(0)
        assert fw.inbox.accepted_total == 12
        assert fw.backlog_ticks == 0
        for msg in [*_sources(2), *_sources(3), FOREIGN]:
            sender.send(msg)
        fw.tick(1)
        assert fw.backlog_ticks == 1          # one frame still queued behind the bound
    finally:
        bus.shutdown()
        sender.shutdown()
