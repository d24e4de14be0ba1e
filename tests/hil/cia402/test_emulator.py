"""The cia402 link against the emulated drives: canopen start-up, arming, faults, heartbeats.

The start-up runs ``canopen`` on both sides (the firmware's SDO client against the emulator's
LocalNodes) on python-can's in-process virtual bus; the loop then runs in lockstep on the
simulated clock, the firmware's side of a tick being what the loop does with its MotorLink.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import can
import pytest

pytest.importorskip("canopen")

from hil.cia402.axis import READY
from hil.cia402.drive import DriveSpec
from hil.cia402.emulator import Cia402Drives
from omr_fw.protocol.cia402.motors import Cia402MotorLink
from omr_fw.protocol.cia402.startup import DriveSetupError, configure_drives

PERIOD_NS = 10_000_000
_channels = itertools.count()


@dataclass
class Rig:
    link: Cia402MotorLink
    drives: Cia402Drives
    bus_fw: can.BusABC
    k: int = 0
    heartbeat: bool = True
    want: bool = True
    sent_want: bool | None = None
    clear: bool = False
    rejected: list[int] = field(default_factory=list)

    def tick(self, w_rad_s: list[float]) -> None:
        """One loop tick: drives to t_k, feedback in, setpoints (and arm/disarm) out."""
        k = self.k
        self.drives.run_until(k * PERIOD_NS)
        ids = set(self.link.frame_ids)
        while (msg := self.bus_fw.recv(0.0)) is not None:
            if msg.arbitration_id in ids and self.link.accept(msg.arbitration_id, msg.data, k):
                self.rejected.append(msg.arbitration_id)
        frames = list(self.link.setpoint_frames(w_rad_s))
        if self.want != self.sent_want or k % 10 == 0 or self.clear:
            extra = (self.link.arm_frames(clear_fault=self.clear) if self.want
                     else self.link.disarm_frames(clear_fault=self.clear))
            self.sent_want = self.want
            self.clear = False
            frames += [f for f in extra if self.heartbeat or f[0] != 0x77F]
        for fid, data in frames:
            self.bus_fw.send(can.Message(arbitration_id=fid, data=bytes(data),
                                         is_extended_id=False))
        self.drives.receive()
        self.k += 1

    def run(self, ticks: int, w_rad_s: list[float]) -> None:
        for _ in range(ticks):
            self.tick(w_rad_s)


def _rig(profiles: tuple[str, ...], node_ids: tuple[int, ...], specs: list[DriveSpec]
         ) -> Iterator[Rig]:
    channel = f"cia402-test-{next(_channels)}"
    bus_fw = can.Bus(interface="virtual", channel=channel)
    bus_emu = can.Bus(interface="virtual", channel=channel)
    try:
        link = Cia402MotorLink(node_ids=node_ids, profiles=profiles, gear_ratios=[1.0] * 4,
                               directions=[1, -1, 1, -1], period_s=PERIOD_NS * 1e-9)
        drives = Cia402Drives(bus_emu, specs)
        drives.boot()
        with drives.serving():
            link.start_up(bus_fw)
        yield Rig(link, drives, bus_fw)
    finally:
        bus_fw.shutdown()
        bus_emu.shutdown()


@pytest.fixture
def generic() -> Iterator[Rig]:
    yield from _rig(("generic",) * 4, (1, 2, 3, 4), [DriveSpec(n) for n in (1, 2, 3, 4)])


@pytest.fixture
def zlac() -> Iterator[Rig]:
    yield from _rig(("zlac8015d",) * 4, (1, 1, 2, 2),
                    [DriveSpec(n, axes=2, actual_per_target=10.0) for n in (1, 2)])


def test_the_start_up_configures_every_drive_through_canopen(generic: Rig) -> None:
    for d in generic.drives.drives:
        n = d.spec.node_id
        assert d.nmt_state == "OPERATIONAL"
        assert d.get(0x6061) == 3
        assert (d.get(0x1400, 1), d.get(0x1400, 2)) == (0x200 + n, 255)
        assert (d.get(0x1800, 1), d.get(0x1800, 2)) == (0x180 + n, 1)
        assert [d.get(0x1A00, s) for s in range(3)] == [2, 0x60410010, 0x606C0020]
        assert d.get(0x1401, 1) >> 31 == 1
        assert d.get(0x1016, 1) == 127 << 16 | 300
        assert d.get(0x1017) == 100


def test_a_drive_that_refuses_profile_velocity_is_a_named_error() -> None:
    channel = f"cia402-test-{next(_channels)}"
    bus_fw = can.Bus(interface="virtual", channel=channel)
    bus_emu = can.Bus(interface="virtual", channel=channel)
    try:
        drives = Cia402Drives(bus_emu, [DriveSpec(5)])
        drives.boot()
        drive = drives.by_node[5]
        drive.node.add_write_callback(_refuse_mode)  # type: ignore[no-untyped-call]
        link = Cia402MotorLink(node_ids=(5, 6, 7, 8), profiles=("generic",) * 4,
                               gear_ratios=[1.0] * 4, directions=[1] * 4, period_s=0.01)
        with drives.serving(), pytest.raises(DriveSetupError) as err:
            configure_drives(bus_fw, link.setups[:1])
        assert "node 5 aborted the write of 0x6060.0 (profile velocity mode)" in str(err.value)
        with drives.serving(), pytest.raises(DriveSetupError) as err:
            configure_drives(bus_fw, link.setups[1:2], response_timeout_s=0.05)
        assert "node 6 did not answer the write of 0x6060.0" in str(err.value)
    finally:
        bus_fw.shutdown()
        bus_emu.shutdown()


def _refuse_mode(index: int, subindex: int, od: object, data: bytes) -> None:
    import canopen

    if index == 0x6060:
        raise canopen.SdoAbortedError(0x06090030)      # value range exceeded


def test_arming_reaches_operation_enabled_and_the_speeds_follow(generic: Rig) -> None:
    """Four controlword steps; enabled at the drives' first heartbeat (one period, 100 ms)."""
    generic.run(4, [0.0] * 4)
    assert not generic.link.motors_enabled()
    assert generic.link.describe_not_enabled().count("no heartbeat") == 4
    generic.run(7, [0.0] * 4)
    assert generic.link.motors_enabled()
    generic.run(50, [10.0, 10.0, -5.0, 2.0])
    assert generic.link.speed_rad_s == pytest.approx([10.0, 10.0, -5.0, 2.0], abs=0.06)
    assert generic.rejected == []


def test_zlac_arms_both_axes_and_reports_tenths(zlac: Rig) -> None:
    zlac.run(11, [0.0] * 4)
    assert zlac.link.motors_enabled()
    zlac.run(50, [10.0, 10.0, -5.0, 2.0])
    # Target in whole r/min: 95 or 96 rpm for 10 rad/s (95.49: the firmware carries the
    # rounding error), read back in 0.1 r/min.
    assert zlac.link.speed_rad_s == pytest.approx([10.0, 10.0, -5.0, 2.0], abs=0.06)
    assert zlac.drives.by_node[1].axes[1].target in (-95, -96)


def test_a_lost_firmware_heartbeat_stops_the_drives_by_themselves(generic: Rig) -> None:
    generic.run(60, [10.0] * 4)
    assert generic.link.motors_enabled()
    generic.heartbeat = False
    generic.run(40, [10.0] * 4)
    for d in generic.drives.drives:
        assert d.heartbeat_losses == 1
        assert d.axes[0].velocity == 0.0
        assert d.nmt_state == "PRE-OPERATIONAL"
    assert not generic.link.motors_enabled()
    assert "EMCY error code 0x8130" in generic.link.describe_fault()


def test_a_fault_with_emcy_is_named_and_reset_by_the_edge(generic: Rig) -> None:
    generic.run(10, [0.0] * 4)
    generic.drives.by_node[2].inject_fault(0, 0x2310)
    generic.run(3, [0.0] * 4)
    assert not generic.link.motors_enabled()
    assert "node 2 (wheel 2): EMCY error code 0x2310 (register 0x01), wheel 2 fault" in (
        generic.link.describe_fault())
    generic.clear = True
    generic.run(8, [0.0] * 4)
    assert generic.link.motors_enabled()
    assert generic.drives.by_node[2].get(0x603F) == 0


def test_a_drive_that_resets_while_running_is_a_fault(generic: Rig) -> None:
    generic.run(20, [5.0] * 4)
    assert generic.link.motors_enabled()
    generic.drives.by_node[3].boot()
    generic.run(2, [5.0] * 4)
    assert not generic.link.motors_enabled()
    assert "node 3 (wheel 3): reset (boot-up) while running" in generic.link.describe_fault()


def test_the_emulated_axis_resets_a_fault_on_the_edge_only() -> None:
    from hil.cia402.axis import FAULT, SWITCH_ON_DISABLED, Axis

    a = Axis(1000.0)
    a.boot()
    a.fault(0x2310)
    a.step(0.01)
    assert a.state == FAULT
    assert a.controlword(0x80)
    assert a.state == SWITCH_ON_DISABLED
    a.fault(0x2310)
    a.step(0.01)
    assert not a.controlword(0x80)         # bit 7 held: no edge
    assert a.state == FAULT
    a.controlword(0x00)
    assert a.controlword(0x80)
    assert a.state == SWITCH_ON_DISABLED


def test_disarm_drops_torque_at_once(generic: Rig) -> None:
    generic.run(40, [8.0] * 4)
    generic.want = False
    generic.tick([8.0] * 4)
    assert all(d.axes[0].velocity == 0.0 for d in generic.drives.drives)
    generic.run(2, [8.0] * 4)            # the TPDO of the next SYNC, read a tick later
    assert all(math.isclose(s, 0.0) for s in generic.link.speed_rad_s)


@pytest.mark.parametrize("profile", ["generic", "zlac"])
def test_the_rpdos_leave_their_values_in_the_dictionary(profile: str,
                                                        request: pytest.FixtureRequest) -> None:
    """Every mapped controlword and target velocity reads back as the axes took it (an SDO
    read of a drive answers from the dictionary, whichever way its RPDOs were written)."""
    rig: Rig = request.getfixturevalue(profile)
    rig.run(11, [0.0] * 4)
    rig.run(5, [10.0, 10.0, -5.0, 2.0])
    checked = 0
    for d in rig.drives.drives:
        for i in range(4):
            if d.get(0x1400 + i, 1) >> 31:
                continue
            for s in range(1, d.get(0x1600 + i, 0) + 1):
                index, sub = d.get(0x1600 + i, s) >> 16, d.get(0x1600 + i, s) >> 8 & 0xFF
                if index == 0x60FF:
                    assert d.get(index, sub) == d.axes[max(0, sub - 1)].target != 0
                    checked += 1
                elif index == 0x6040:
                    assert d.get(index, sub) & 0x0F == 0x0F     # enable operation
                    checked += 1
    assert checked == (8 if profile == "generic" else 6)


def test_an_rpdo_mapped_target_first_applies_both_fields(generic: Rig) -> None:
    """A mapping other than the masters' (target velocity, then the controlword) is applied
    field by field, as ``set_data`` writes it."""
    generic.run(11, [0.0] * 4)
    assert generic.link.motors_enabled()
    d = generic.drives.by_node[1]
    cob = d.get(0x1400, 1) & 0x7FF
    for sub, value in ((0, 0), (1, 0x60FF0020), (2, 0x60400010), (0, 2)):
        d.node.set_data(0x1600, sub, value.to_bytes(1 if sub == 0 else 4, "little"),
                        check_writable=False)
    generic.bus_fw.send(can.Message(arbitration_id=cob, is_extended_id=False,
                                    data=(-123).to_bytes(4, "little", signed=True)
                                    + (0x06).to_bytes(2, "little")))
    generic.drives.receive()
    assert d.axes[0].target == -123 == d.get(0x60FF)
    assert d.get(0x6040) == 0x06
    assert d.axes[0].state == READY                     # shutdown: out of operation enabled
