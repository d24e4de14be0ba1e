"""AUTOSAR E2E profile 2: the table CRC equals cantools'; data IDs; the receiver's counter check."""

from __future__ import annotations

import pytest
from cantools.autosar.end_to_end import compute_profile2_crc
from hypothesis import given, settings
from hypothesis import strategies as st

from omr_fw.errors import ProtocolError
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.e2e import CounterCheck, RxStatus, crc8_profile2, data_ids_of, parse_data_ids

OK, REPEATED, WRONG, SYNCING = (RxStatus.OK, RxStatus.REPEATED, RxStatus.WRONG_SEQUENCE,
                                RxStatus.SYNCING)


# -- CRC -----------------------------------------------------------------------------------


@settings(max_examples=400, deadline=None)
@given(payload=st.binary(min_size=2, max_size=64), data_id=st.integers(0, 255))
def test_table_crc_equals_cantools(payload: bytes, data_id: int) -> None:
    assert crc8_profile2(payload, data_id) == compute_profile2_crc(payload, data_id)


@settings(max_examples=200, deadline=None)
@given(rest=st.binary(min_size=7, max_size=7), counter=st.integers(0, 15),
       ids=st.lists(st.integers(0, 255), min_size=16, max_size=16))
def test_crc_with_counter_and_data_id_table_equals_cantools(rest: bytes, counter: int,
                                                            ids: list[int]) -> None:
    """As the codec uses it: counter nibble in byte 1, data ID chosen by the counter."""
    payload = bytearray(8)
    payload[1:] = rest
    payload[1] = (payload[1] & 0xF0) | counter
    expected = compute_profile2_crc(bytes(payload), ids[counter])
    assert crc8_profile2(memoryview(payload), ids[counter]) == expected
    assert crc8_profile2(payload, ids[counter]) == expected


def test_crc_is_crc8_autosar_check_value() -> None:
    """CRC-8/AUTOSAR of "123456789" is 0xDF; byte 0 is skipped, the data ID comes last."""
    assert crc8_profile2(b"\xaa12345678", ord("9")) == 0xDF


def test_crc_ignores_byte_0_and_depends_on_data_id() -> None:
    a = crc8_profile2(b"\x00\x01\x02", 7)
    assert crc8_profile2(b"\xff\x01\x02", 7) == a
    assert crc8_profile2(b"\x00\x01\x02", 8) != a


@pytest.mark.parametrize(("data", "data_id"), [(b"\x00", 0), (b"", 0), (b"\x00\x00", 256),
                                               (b"\x00\x00", -1)])
def test_crc_misuse_is_a_value_error(data: bytes, data_id: int) -> None:
    with pytest.raises(ValueError, match="profile 2"):
        crc8_profile2(data, data_id)


# -- data IDs ------------------------------------------------------------------------------


def test_every_message_has_16_data_ids_and_no_e2e_call_returns_none() -> None:
    db = load_dbc()
    for msg in db.messages:
        ids = data_ids_of(msg)
        assert len(ids) == 16
        assert all(0 <= i <= 255 for i in ids)
        payload = bytearray(msg.length)
        for counter, data_id in enumerate(ids):
            payload[1] = counter
            assert compute_profile2_crc(bytes(payload), data_id) is not None, msg.name
        # Why we pass integers: cantools reads E2E settings from ARXML only.
        assert compute_profile2_crc(bytes(payload), msg) is None


def test_parse_data_ids_accepts_16_ints() -> None:
    assert parse_data_ids(" 0, 1,2,3,4,5,6,7,8,9,10,11,12,13,14, 255", "x") == (
        *range(15), 255)


@pytest.mark.parametrize(("text", "match"), [
    ("", "needs 16"),
    (",".join(str(i) for i in range(15)), "got 15"),
    (",".join(str(i) for i in range(17)), "got 17"),
    (",".join(["1"] * 15 + ["256"]), "0..255"),
    (",".join(["1"] * 15 + ["-1"]), "0..255"),
    (",".join(["1"] * 15 + ["x"]), "integers"),
    (",".join(["1"] * 15 + ["1.5"]), "integers"),
])
def test_parse_data_ids_rejects_bad_lists(text: str, match: str) -> None:
    with pytest.raises(ProtocolError, match=match) as info:
        parse_data_ids(text, "DBC message Foo")
    assert info.value.where == "DBC message Foo"


def test_message_without_data_ids_is_refused() -> None:
    msg = load_dbc().get_message_by_name("PoseA")

    class Bare:
        name = msg.name
        dbc = None

    with pytest.raises(ProtocolError, match="E2E_DataIDs"):
        data_ids_of(Bare())


# -- counter check -------------------------------------------------------------------------


def run(check: CounterCheck, counters: list[int]) -> list[int]:
    return [check.check(c) for c in counters]


def test_first_frame_syncs_then_in_sequence_is_accepted() -> None:
    assert run(CounterCheck(), [9, 10, 11, 12]) == [OK, OK, OK, OK]


def test_repeated_counter_is_rejected_and_keeps_the_anchor() -> None:
    check = CounterCheck()
    assert run(check, [3, 3, 4]) == [OK, REPEATED, OK]
    assert check.last_counter == 4
    assert check.bad_in_row == 0


def test_wrap_15_to_0_is_in_sequence() -> None:
    assert run(CounterCheck(max_delta=1), [14, 15, 0, 1]) == [OK, OK, OK, OK]
    assert run(CounterCheck(max_delta=2), [14, 0, 2]) == [OK, OK, OK]


def test_one_lost_frame_is_tolerated_by_default_but_not_a_jump() -> None:
    assert run(CounterCheck(), [1, 3]) == [OK, OK]  # delta 2 = max_delta default
    assert run(CounterCheck(), [1, 4]) == [OK, WRONG]  # delta 3


def test_max_delta_is_configurable() -> None:
    assert run(CounterCheck(max_delta=1), [1, 3]) == [OK, WRONG]
    assert run(CounterCheck(max_delta=5), [1, 6]) == [OK, OK]
    assert run(CounterCheck(max_delta=5), [1, 7]) == [OK, WRONG]
    assert run(CounterCheck(max_delta=15), [1, 0]) == [OK, OK]  # anything but a repeat


def test_wrong_sequence_resyncs_after_sync_frames() -> None:
    # Jump to 9: rejected and re-anchored; 10 is in sequence but still syncing; 11 accepted.
    assert run(CounterCheck(sync_frames=1), [1, 2, 9, 10, 11]) == [OK, OK, WRONG, SYNCING, OK]
    assert run(CounterCheck(sync_frames=0), [1, 9, 10]) == [OK, WRONG, OK]
    assert run(CounterCheck(sync_frames=3), [1, 9, 10, 11, 12, 13]) == [
        OK, WRONG, SYNCING, SYNCING, SYNCING, OK]


def test_resync_restarts_on_a_second_jump() -> None:
    assert run(CounterCheck(sync_frames=1), [1, 9, 10, 4, 5, 6]) == [
        OK, WRONG, SYNCING, WRONG, SYNCING, OK]


def test_bad_frames_in_a_row_demand_a_resync() -> None:
    check = CounterCheck(max_bad_in_row=3, sync_frames=1)
    assert run(check, [5, 5, 5]) == [OK, REPEATED, REPEATED]
    assert check.check(5) == REPEATED
    assert check.bad_in_row == 3
    # The stream moves again: sync_frames in-sequence frames, then accepted.
    assert run(check, [6, 7, 8]) == [SYNCING, OK, OK]
    assert check.bad_in_row == 0
    check.reset()
    assert check.last_counter == -1
    assert check.check(0) == OK  # first frame after reset syncs


def test_good_frame_clears_the_bad_count_but_syncing_does_not() -> None:
    check = CounterCheck(max_bad_in_row=3, sync_frames=1)
    run(check, [0, 0, 0])  # two repeats
    assert check.bad_in_row == 2
    assert check.check(1) == OK
    assert check.bad_in_row == 0
    # Alternating jump / in-sequence never reaches OK, so it still faults.
    assert run(check, [8, 9, 3, 4, 12]) == [WRONG, SYNCING, WRONG, SYNCING, WRONG]
    assert check.bad_in_row == 3


def test_interleaved_second_sender_faults() -> None:
    check = CounterCheck()
    stream = [v for k in range(6) for v in (k, (k + 8) % 16)]
    results = run(check, stream)
    assert results.count(OK) < len(stream) // 2


@settings(max_examples=100, deadline=None)
@given(start=st.integers(0, 15), n=st.integers(1, 60), max_delta=st.integers(1, 15))
def test_a_clean_sender_is_always_accepted(start: int, n: int, max_delta: int) -> None:
    check = CounterCheck(max_delta=max_delta)
    assert run(check, [(start + k) % 16 for k in range(n)]) == [OK] * n
    assert check.bad_in_row == 0


@settings(max_examples=200, deadline=None)
@given(counters=st.lists(st.integers(-100, 100), max_size=80), max_delta=st.integers(1, 15),
       bad=st.integers(1, 5), sync=st.integers(0, 3))
def test_any_counter_stream_yields_known_statuses(counters: list[int], max_delta: int, bad: int,
                                                  sync: int) -> None:
    check = CounterCheck(max_delta, bad, sync)
    for c in counters:
        assert check.check(c) in (OK, REPEATED, WRONG, SYNCING)
    assert 0 <= check.last_counter <= 15 or not counters


@pytest.mark.parametrize("kwargs", [{"max_delta": 0}, {"max_delta": 16}, {"max_bad_in_row": 0},
                                    {"sync_frames": -1}])
def test_counter_check_parameters_are_validated(kwargs: dict[str, int]) -> None:
    with pytest.raises(ValueError, match="must be"):
        CounterCheck(**kwargs)
