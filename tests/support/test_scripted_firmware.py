"""The scripted firmware of the emulator tests (tests/support/scripted_firmware.py) speaks the
DBC correctly.

It builds frames with cantools (not with the emulator's codec) and the emulator's CRC, which
tests/hil/test_e2e.py proves equal to cantools'; the tests below check the frames against
cantools' own CRC, so the emulator is never tested only against itself.
"""

from __future__ import annotations

import can
from cantools.autosar.end_to_end import compute_profile2_crc

from hil.e2e import data_ids
from omr_fw.protocol.dbc import load_dbc
from tests.support.scripted_firmware import ScriptedFirmware


def test_scripted_frames_carry_cantools_crc_and_counters() -> None:
    db = load_dbc()
    fw = ScriptedFirmware(None, db)
    for name in ("MotorEnable", "MotorCmdA", "MotorCmdB"):
        msg = db.get_message_by_name(name)
        for expected_counter in range(20):
            m = fw.frame(name)
            data = bytes(m.data)
            assert data[1] & 0x0F == expected_counter % 16
            assert data[0] == compute_profile2_crc(data, data_ids(msg)[expected_counter % 16])


def test_corrupted_frame_fails_cantools_crc() -> None:
    db = load_dbc()
    fw = ScriptedFirmware(None, db)
    m = fw.frame("MotorCmdA", counter=3, corrupt_crc=True, W1_SpeedCmd=1.0)
    data = bytes(m.data)
    assert data[0] != compute_profile2_crc(data, data_ids(db.get_message_by_name("MotorCmdA"))[3])


class _ListBus:
    def __init__(self) -> None:
        self.sent: list[can.Message] = []

    def send(self, msg: can.Message) -> None:
        self.sent.append(msg)


def test_set_halves_share_one_counter_and_advance_by_one() -> None:
    bus = _ListBus()
    fw = ScriptedFirmware(bus, load_dbc())
    for _ in range(17):
        fw.send_set((1.0, 2.0, 3.0, 4.0))
    counters = [(fw.name_of(m), fw.decode(m)) for m in bus.sent]
    a = [d["MotorCmdA_Counter"] for n, d in counters if n == "MotorCmdA"]
    b = [d["MotorCmdB_Counter"] for n, d in counters if n == "MotorCmdB"]
    assert a == b == [k % 16 for k in range(17)]
    assert counters[0][1]["W1_SpeedCmd"] == 1.0
    assert counters[1][1]["W4_SpeedCmd"] == 4.0
