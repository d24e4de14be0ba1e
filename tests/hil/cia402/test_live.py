"""The real-time cia402 drives (``omr-hil emulate``): every frame answered on arrival.

Nobody calls :meth:`receive` here while the listener runs: the firmware's blocking SDO start-up
and the SYNCs are answered by it alone, as drives on a bus answer. The waits are bounds against
a hang, not timings.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence

import can
import pytest

pytest.importorskip("canopen")

from bench.common import paper
from hil.cia402.live import LiveCia402Emulator
from hil.plant_config import load_plant
from omr_fw.config import replace
from omr_fw.protocol.cia402.motors import Cia402MotorLink

_channels = itertools.count()
BOUND_S = 5.0
PERIOD_NS = 10_000_000


@pytest.fixture
def rig() -> Iterator[tuple[Cia402MotorLink, LiveCia402Emulator, can.BusABC]]:
    cfg = replace(paper(100.0)[0], "motors", protocol="cia402")
    channel = f"cia402-live-{next(_channels)}"
    bus_fw = can.Bus(interface="virtual", channel=channel)
    bus_emu = can.Bus(interface="virtual", channel=channel)
    try:
        emu = LiveCia402Emulator(cfg, load_plant("default"), bus_emu, initial_pose=(0, 0, 0))
        yield Cia402MotorLink.from_config(cfg), emu, bus_fw
    finally:
        bus_fw.shutdown()
        bus_emu.shutdown()


def send(bus: can.BusABC, frames: Sequence[tuple[int, bytes | bytearray]]) -> None:
    for fid, data in frames:
        bus.send(can.Message(arbitration_id=fid, is_extended_id=False, data=bytes(data)))


def tick(link: Cia402MotorLink, emu: LiveCia402Emulator, bus: can.BusABC, k: int) -> None:
    """One tick of the firmware's side: the drives step, then RPDOs and SYNC; the TPDOs back."""
    emu.run_until(k * PERIOD_NS)
    send(bus, link.setpoint_frames([0.0] * 4))
    for _ in range(8):          # two TPDOs per drive answer the SYNC
        msg = bus.recv(timeout=BOUND_S)
        assert msg is not None, "no TPDO answered the SYNC"
        while 0x700 <= msg.arbitration_id < 0x780:     # a drive's heartbeat: not a TPDO
            link.accept(msg.arbitration_id, msg.data, k)
            msg = bus.recv(timeout=BOUND_S)
            assert msg is not None, "no TPDO answered the SYNC"
        link.accept(msg.arbitration_id, msg.data, k)


def test_the_sdo_start_up_and_the_syncs_are_answered_without_receive(
        rig: tuple[Cia402MotorLink, LiveCia402Emulator, can.BusABC]) -> None:
    link, emu, bus = rig
    with emu:
        link.start_up(bus)          # SDO, 0.3 s per answer: only the listener answers
        assert [d.nmt_state for d in emu.drives.drives] == ["OPERATIONAL"] * 4
        send(bus, link.arm_frames())
        k = 0
        while not emu.enabled and k < 10:   # shutdown, switch on, enable operation
            tick(link, emu, bus, k)
            k += 1
        assert emu.enabled
        tick(link, emu, bus, k)     # the TPDOs of a SYNC after the last enable
        assert all(link.status[w] & 0x6F == 0x27 for w in range(4)), link.status


def test_after_the_listener_stops_receive_takes_the_frames(
        rig: tuple[Cia402MotorLink, LiveCia402Emulator, can.BusABC]) -> None:
    link, emu, bus = rig
    with emu:
        link.start_up(bus)
        send(bus, link.arm_frames())
        for k in range(10):
            tick(link, emu, bus, k)
    send(bus, link.disarm_frames())
    assert emu.enabled              # nobody has taken the disable yet
    emu.receive()
    assert not emu.enabled


def test_a_malformed_frame_does_not_stop_the_listener(
        rig: tuple[Cia402MotorLink, LiveCia402Emulator, can.BusABC]) -> None:
    """A one-byte NMT command and a short SDO request are dropped, as a CiA 301 stack drops
    them: canopen's handlers would raise on them on the listener thread and end it."""
    link, emu, bus = rig
    with emu:
        send(bus, [(0x000, b"\x01"), (0x601, b"\x40\x00")])
        link.start_up(bus)          # answered only while the listener still runs
        assert [d.nmt_state for d in emu.drives.drives] == ["OPERATIONAL"] * 4
