"""The emulator's own E2E profile 2: CRC equal to cantools', data IDs from the DBC, counters."""

from __future__ import annotations

from pathlib import Path

import cantools
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc
from hypothesis import given
from hypothesis import strategies as st

from hil.e2e import AliveCounterCheck, CounterVerdict, crc8_profile2, data_ids
from omr_fw.errors import ProtocolError
from omr_fw.protocol.dbc import default_dbc_path, load_dbc


@given(payload=st.binary(min_size=2, max_size=8), data_id=st.integers(0, 255))
def test_crc_equals_cantools(payload: bytes, data_id: int) -> None:
    assert crc8_profile2(payload, data_id) == compute_profile2_crc(payload, data_id)


def test_crc_is_crc8_autosar_check_value() -> None:
    # CRC-8/AUTOSAR of "123456789" is 0xDF; byte 0 is the CRC slot, the data ID the last byte.
    assert crc8_profile2(b"\x00" + b"12345678", ord("9")) == 0xDF


def test_crc_ignores_byte_zero_and_depends_on_data_id() -> None:
    payload = bytes([0, 1, 2, 3, 4, 5, 6, 7])
    assert crc8_profile2(payload, 5) == crc8_profile2(b"\xff" + payload[1:], 5)
    assert crc8_profile2(payload, 5) != crc8_profile2(payload, 6)


def test_data_ids_come_from_the_dbc() -> None:
    db = load_dbc()
    assert data_ids(db.get_message_by_name("MotorCmdA")) == tuple(range(32, 48))
    assert data_ids(db.get_message_by_name("PoseB")) == tuple(range(144, 160))


def _db_with_ids(text: str) -> object:
    dbc = Path(default_dbc_path()).read_text()
    line = 'BA_ "E2E_DataIDs" BO_ 16 "0,1,2,3,4,5,6,7,8,9,10,11,12,13,14,15";'
    assert line in dbc
    return cantools.database.load_string(
        dbc.replace(line, f'BA_ "E2E_DataIDs" BO_ 16 "{text}";'), database_format="dbc")


@pytest.mark.parametrize("text", ["", "1,2,3", "a,b", ",".join(["300"] * 16)])
def test_bad_data_ids_are_refused_naming_the_message(text: str) -> None:
    db: object = _db_with_ids(text)
    with pytest.raises(ProtocolError) as exc:
        data_ids(db.get_message_by_name("HostCommand"))  # type: ignore[attr-defined]
    assert exc.value.where == "DBC: HostCommand E2E_DataIDs"


def test_counter_first_frame_syncs_then_window() -> None:
    check = AliveCounterCheck(max_delta=3)
    assert check.check(9) is CounterVerdict.OK  # first frame synchronises, whatever it is
    assert check.check(10) is CounterVerdict.OK
    assert check.check(10) is CounterVerdict.REPEATED
    assert check.check(13) is CounterVerdict.OK  # delta 3: two lost, still in the window
    assert check.check(0) is CounterVerdict.OK  # wraps: (0 - 13) % 16 = 3
    assert check.check(4) is CounterVerdict.WRONG_SEQUENCE  # delta 4 > max_delta


@pytest.mark.parametrize(("last", "new", "max_delta", "verdict"), [
    (0, 1, 1, CounterVerdict.OK),
    (15, 0, 1, CounterVerdict.OK),  # wraps modulo 16
    (14, 1, 3, CounterVerdict.OK),
    (14, 2, 3, CounterVerdict.WRONG_SEQUENCE),
    (5, 5, 3, CounterVerdict.REPEATED),
    (5, 4, 3, CounterVerdict.WRONG_SEQUENCE),  # going back is delta 15
    (5, 4, 15, CounterVerdict.OK),
    (5, 7, 1, CounterVerdict.WRONG_SEQUENCE),
])
def test_counter_delta_table(last: int, new: int, max_delta: int,
                             verdict: CounterVerdict) -> None:
    check = AliveCounterCheck(max_delta)
    check.check(last)
    assert check.check(new) is verdict


def test_wrong_sequence_resynchronises_on_the_received_counter() -> None:
    check = AliveCounterCheck(max_delta=1)
    check.check(0)
    assert check.check(8) is CounterVerdict.WRONG_SEQUENCE
    assert check.check(9) is CounterVerdict.OK


@pytest.mark.parametrize("bad", [0, 16])
def test_counter_window_bounds(bad: int) -> None:
    with pytest.raises(ValueError, match="max_delta"):
        AliveCounterCheck(bad)
