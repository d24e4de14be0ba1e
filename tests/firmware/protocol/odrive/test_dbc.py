"""dbc/odrive-cansimple-{0.6,0.5}.dbc: generated, strict, ODrive's documented byte layout.

The layout each message must have is restated here with ``struct`` (from ODrive's CAN protocol
documentation), not read from the DBC, so a DBC mistake cannot hide behind the code derived from
it; and the packers the firmware derives (:mod:`omr_fw.protocol.odrive.layout`) are compared
with cantools' encoder and decoder on the same file.
"""

from __future__ import annotations

import random
import struct
from pathlib import Path
from typing import Any

import cantools
import pytest

from omr_fw.errors import ProtocolError
from omr_fw.protocol.odrive.dbc_source import FIRMWARES, dbc_path, dbc_text
from omr_fw.protocol.odrive.layout import derive_layout, load_odrive_dbc, odrive_dbc_file

CMDS = {"Heartbeat": 0x01, "Estop": 0x02, "Set_Axis_State": 0x07,
        "Get_Encoder_Estimates": 0x09, "Set_Controller_Mode": 0x0B, "Set_Input_Vel": 0x0D,
        "Clear_Errors": 0x18}


@pytest.mark.parametrize("fw", FIRMWARES)
def test_the_shipped_files_are_the_generator_output(fw: str) -> None:
    assert dbc_path(fw).read_text(encoding="utf-8") == dbc_text(fw), (
        "regenerate: python -m omr_fw.protocol.odrive.dbc_source")
    assert Path(odrive_dbc_file(fw)).read_text(encoding="utf-8") == dbc_text(fw)


@pytest.mark.parametrize("fw", FIRMWARES)
def test_every_node_has_the_commands_at_node_id_shifted_by_five(fw: str) -> None:
    db: Any = cantools.database.load_file(str(dbc_path(fw)), strict=True)
    assert db.dbc.attributes["CanSimpleFirmware"].value == fw
    assert len(db.messages) == 64 * len(CMDS)
    for node in range(64):
        for name, cmd in CMDS.items():
            msg = db.get_message_by_name(f"Node{node}_{name}")
            assert msg.frame_id == node << 5 | cmd
            assert not msg.is_extended_frame


@pytest.mark.parametrize("fw", FIRMWARES)
def test_the_bytes_are_odrives_documented_layout(fw: str) -> None:
    db = load_odrive_dbc(fw)
    node = 37
    m = db.get_message_by_name
    vel = m(f"Node{node}_Set_Input_Vel")
    assert vel.frame_id == 0x4AD
    assert vel.encode({"Input_Vel": -2.5, "Input_Torque_FF": 0.25}) == struct.pack("<ff", -2.5,
                                                                                     0.25)
    state = m(f"Node{node}_Set_Axis_State")
    assert state.encode({"Axis_Requested_State": 8}) == struct.pack("<I4x", 8)
    mode = m(f"Node{node}_Set_Controller_Mode")
    assert mode.encode({"Control_Mode": 2, "Input_Mode": 2}) == struct.pack("<II", 2, 2)
    enc = m(f"Node{node}_Get_Encoder_Estimates")
    got = enc.decode(struct.pack("<ff", 12.5, -3.25))
    assert got == {"Pos_Estimate": 12.5, "Vel_Estimate": -3.25}
    assert enc.cycle_time == 10
    beat = m(f"Node{node}_Heartbeat")
    assert beat.cycle_time == 100
    assert m(f"Node{node}_Estop").length == 0
    raw = struct.pack("<IB3B", 0x01000800, 8, 1, 1, 0x81)
    got = beat.decode(raw, decode_choices=False)
    assert got["Axis_Error"] == 0x01000800
    assert got["Axis_State"] == 8
    clear = m(f"Node{node}_Clear_Errors")
    if fw == "0.6":
        assert got["Procedure_Result"] == 1
        assert got["Trajectory_Done_Flag"] == 1
        assert clear.length == 1
        assert clear.encode({"Identify": 0}) == b"\x00"
    else:
        assert (got["Motor_Error_Flag"], got["Encoder_Error_Flag"]) == (1, 1)
        assert (got["Controller_Error_Flag"], got["Trajectory_Done_Flag"]) == (1, 1)
        assert clear.length == 0


@pytest.mark.parametrize("fw", FIRMWARES)
def test_the_derived_packers_equal_cantools(fw: str) -> None:
    db = load_odrive_dbc(fw)
    rng = random.Random(19)
    for node in (0, 5, 63):
        for name in ("Set_Input_Vel", "Set_Axis_State", "Set_Controller_Mode", "Clear_Errors"):
            msg = db.get_message_by_name(f"Node{node}_{name}")
            lay = derive_layout(msg, pack=True)
            assert lay.frame_id == msg.frame_id
            for _ in range(50):
                values = {s.name: (struct.unpack("<f", struct.pack("<f", rng.uniform(-50, 50)))[0]
                                   if s.is_float else rng.randrange(0, 9))
                          for s in msg.signals}
                buf = bytearray(lay.length)
                lay.fmt.pack_into(buf, 0, *(values[f] for f in lay.fields))
                assert bytes(buf) == msg.encode(values), (name, values)
        for name in ("Heartbeat", "Get_Encoder_Estimates"):
            msg = db.get_message_by_name(f"Node{node}_{name}")
            lay = derive_layout(msg)
            for _ in range(50):
                data = bytes(rng.randrange(256) for _ in range(8))
                if name == "Get_Encoder_Estimates":
                    data = struct.pack("<ff", rng.uniform(-1e3, 1e3), rng.uniform(-99, 99))
                want = msg.decode(data, decode_choices=False)
                got = dict(zip(lay.fields, lay.fmt.unpack_from(data), strict=True))
                assert got == {k: want[k] for k in lay.fields}


def test_a_layout_struct_cannot_express_is_refused() -> None:
    db: Any = cantools.database.load_string(
        'VERSION ""\nNS_ :\nBS_:\nBU_: A\n'
        'BO_ 1 Flags: 8 A\n SG_ Bit : 3|1@1+ (1,0) [0|1] "" A\n'
        'BO_ 2 Scaled: 8 A\n SG_ S : 0|16@1+ (0.5,0) [0|100] "" A\n'
        'BO_ 3 Big: 8 A\n SG_ B : 7|16@0+ (1,0) [0|100] "" A\n', strict=True)
    derive_layout(db.get_message_by_name("Flags"))     # a flag is skipped when unpacking
    with pytest.raises(ProtocolError, match="Bit is not byte-aligned"):
        derive_layout(db.get_message_by_name("Flags"), pack=True)
    with pytest.raises(ProtocolError, match="S is not a little-endian raw value"):
        derive_layout(db.get_message_by_name("Scaled"))
    with pytest.raises(ProtocolError, match="B is not a little-endian raw value"):
        derive_layout(db.get_message_by_name("Big"))


def test_an_unknown_firmware_line_is_a_named_error() -> None:
    with pytest.raises(ProtocolError, match=r"no CAN Simple DBC for ODrive firmware '0\.4'"):
        load_odrive_dbc("0.4")
