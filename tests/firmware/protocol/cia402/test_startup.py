"""The start-up SDO plan of CiA 402 drives, checked without a bus."""

from __future__ import annotations

import pytest

from omr_fw.protocol.cia402.startup import DriveSetup, SdoWrite, configuration_plan


def _setup(profile: str = "generic", node_id: int = 3, accel: int = 5000) -> DriveSetup:
    return DriveSetup(node_id=node_id, profile=profile, profile_accel=accel, master_node_id=127,
                      heartbeat_ms=100, heartbeat_timeout_ms=300)


def _final(plan: tuple[SdoWrite, ...]) -> dict[tuple[int, int], int]:
    """The value each object holds after the plan (later writes win)."""
    return {(w.index, w.sub): w.value for w in plan}


def test_generic_plan_sets_mode_ramps_pdos_and_heartbeats() -> None:
    v = _final(configuration_plan(_setup()))
    assert v[(0x6060, 0)] == 3
    assert v[(0x6083, 0)] == v[(0x6084, 0)] == 5000
    # RPDO1: 0x203, event-driven, controlword + target velocity.
    assert v[(0x1400, 1)] == 0x203
    assert v[(0x1400, 2)] == 255
    assert (v[(0x1600, 0)], v[(0x1600, 1)], v[(0x1600, 2)]) == (2, 0x60400010, 0x60FF0020)
    # TPDO1 on SYNC: statusword + velocity actual; TPDO2 on SYNC: position actual.
    assert (v[(0x1800, 1)], v[(0x1800, 2)]) == (0x183, 1)
    assert (v[(0x1A00, 0)], v[(0x1A00, 1)], v[(0x1A00, 2)]) == (2, 0x60410010, 0x606C0020)
    assert (v[(0x1801, 1)], v[(0x1801, 2)]) == (0x283, 1)
    assert (v[(0x1A01, 0)], v[(0x1A01, 1)]) == (1, 0x60640020)
    # Unused PDOs stay off (bit 31), on their default COB-IDs.
    assert [v[(0x1400 + i, 1)] for i in (1, 2, 3)] == [0x80000303, 0x80000403, 0x80000503]
    assert [v[(0x1800 + i, 1)] for i in (2, 3)] == [0x80000383, 0x80000483]
    # Consumer of node 127's heartbeat, 300 ms; the reaction a fault; own heartbeat 100 ms.
    assert v[(0x1016, 1)] == 127 << 16 | 300
    assert v[(0x6007, 0)] == 1
    assert v[(0x1017, 0)] == 100


def test_a_mapping_changes_only_while_its_pdo_is_off() -> None:
    plan = configuration_plan(_setup())
    for comm, mapping in ((0x1400, 0x1600), (0x1800, 0x1A00), (0x1801, 0x1A01)):
        order = [(w.index, w.sub, w.value) for w in plan if w.index in (comm, mapping)]
        assert order[0][:2] == (comm, 1)
        assert order[0][2] & 1 << 31
        assert order[-1][:2] == (comm, 1)
        assert not order[-1][2] & 1 << 31
        assert (mapping, 0, 0) in order


def test_the_drive_heartbeat_is_the_last_write() -> None:
    assert configuration_plan(_setup())[-1].index == 0x1017


def test_zlac8015d_plan_maps_both_axes() -> None:
    plan = configuration_plan(_setup("zlac8015d", node_id=1, accel=0))
    v = _final(plan)
    assert v[(0x6083, 1)] == v[(0x6083, 2)] == v[(0x6084, 1)] == v[(0x6084, 2)] == 100
    assert (v[(0x1600, 0)], v[(0x1600, 1)], v[(0x1600, 2)]) == (2, 0x60FF0120, 0x60FF0220)
    assert (v[(0x1601, 0)], v[(0x1601, 1)], v[(0x1401, 1)]) == (1, 0x60400010, 0x301)
    assert (v[(0x1A00, 0)], v[(0x1A00, 1)]) == (1, 0x60410020)
    assert (v[(0x1A01, 1)], v[(0x1A01, 2)]) == (0x606C0120, 0x606C0220)
    assert (v[(0x1A02, 1)], v[(0x1A02, 2)], v[(0x1802, 1)]) == (0x60640120, 0x60640220, 0x381)
    assert v[(0x2000, 0)] == 300
    assert next(w for w in plan if w.index == 0x6007).optional


def test_generic_without_a_ramp_leaves_the_drives_own() -> None:
    indices = {w.index for w in configuration_plan(_setup(accel=0))}
    assert 0x6083 not in indices
    assert 0x6084 not in indices


@pytest.mark.parametrize(("w", "data"), [
    (SdoWrite(0x6060, 0, 3, 1, "", signed=True), b"\x03"),
    (SdoWrite(0x1400, 1, 0x80000203, 4, ""), b"\x03\x02\x00\x80"),
    (SdoWrite(0x1017, 0, 100, 2, ""), b"\x64\x00"),
])
def test_sdo_data_is_little_endian_of_its_size(w: SdoWrite, data: bytes) -> None:
    assert w.data == data
