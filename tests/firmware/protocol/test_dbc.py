"""dbc/omr.dbc: loads strictly, round-trips, documents every signal, matches its golden dump."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import cantools
import pytest

from omr_fw.protocol.dbc import SUPPORTED_DBC_VERSION, dbc_version, default_dbc_path, load_dbc
from omr_fw.protocol.e2e import data_ids_of

ROOT = Path(__file__).resolve().parents[3]
DBC_PATH = ROOT / "dbc" / "omr.dbc"
GOLDEN = Path(__file__).resolve().parents[2] / "golden" / "cantools_dump_omr.txt"
GOLDEN_CANTOOLS = "45.1.0"
EVENT_DRIVEN = {"HostCommand"}

DB: Any = cantools.database.load_file(str(DBC_PATH), database_format="dbc", strict=True)
MESSAGES = [m.name for m in DB.messages]


def test_packaged_dbc_is_the_top_level_file() -> None:
    assert default_dbc_path().read_bytes() == DBC_PATH.read_bytes()
    assert dbc_version(load_dbc()) == SUPPORTED_DBC_VERSION


def test_classic_frames_with_standard_ids() -> None:
    ids = [m.frame_id for m in DB.messages]
    assert len(set(ids)) == len(ids)
    for msg in DB.messages:
        assert not msg.is_extended_frame, msg.name
        assert not msg.is_fd, msg.name
        assert msg.length == 8, msg.name
        assert msg.frame_id < 0x800, msg.name


@pytest.mark.parametrize("name", MESSAGES)
def test_message_round_trips_through_cantools(name: str) -> None:
    msg = DB.get_message_by_name(name)
    for pick in ("minimum", "maximum", "middle"):
        values: dict[str, float] = {}
        for sig in msg.signals:
            lo, hi = sig.minimum, sig.maximum
            if sig.choices:
                codes = sorted(sig.choices)
                values[sig.name] = codes[0] if pick == "minimum" else codes[-1]
            elif pick == "middle":
                raw = round(((lo + hi) / 2 - sig.offset) / sig.scale)
                values[sig.name] = raw * sig.scale + sig.offset
            else:
                values[sig.name] = lo if pick == "minimum" else hi
        decoded = msg.decode(msg.encode(values, strict=True), decode_choices=False)
        assert decoded == pytest.approx(values, abs=1e-12), pick


@pytest.mark.parametrize("name", MESSAGES)
def test_cycle_time_except_event_driven_host_command(name: str) -> None:
    msg = DB.get_message_by_name(name)
    send_type = msg.dbc.attributes["GenMsgSendType"].value
    if name in EVENT_DRIVEN:
        assert not msg.cycle_time
        assert send_type == 1  # "Event"
    else:
        assert msg.cycle_time
        assert msg.cycle_time > 0
        assert send_type == 0  # "Cyclic"


@pytest.mark.parametrize("name", MESSAGES)
def test_every_signal_is_documented(name: str) -> None:
    msg = DB.get_message_by_name(name)
    assert msg.comment, f"{name} has no comment"
    assert msg.senders, f"{name} has no sender"
    for sig in msg.signals:
        where = f"{name}.{sig.name}"
        assert sig.comment, f"{where} has no comment"
        assert sig.minimum is not None, where
        assert sig.maximum is not None, where
        assert sig.minimum < sig.maximum, where
        assert sig.scale not in (None, 0), where
        assert sig.offset is not None, where
        assert sig.receivers, f"{where} has no receiver"
        # Physical = scaled, or measured in a unit: then the unit must be there.
        if sig.scale != 1 or sig.offset != 0:
            assert sig.unit, f"{where} is scaled but has no unit"
        if sig.choices:
            assert not sig.unit, f"{where} is an enumeration with a unit"


@pytest.mark.parametrize("name", MESSAGES)
def test_every_message_has_profile_2_layout_and_data_ids(name: str) -> None:
    msg = DB.get_message_by_name(name)
    crc = msg.get_signal_by_name(f"{name}_CRC")
    counter = msg.get_signal_by_name(f"{name}_Counter")
    assert (crc.start, crc.length, crc.byte_order) == (0, 8, "little_endian")
    assert (counter.start, counter.length, counter.byte_order) == (8, 4, "little_endian")
    assert len(data_ids_of(msg)) == 16


def test_data_ids_are_unique_across_messages() -> None:
    """A frame with another message's ID then fails the CRC: masquerade detection."""
    all_ids = [i for m in DB.messages for i in data_ids_of(m)]
    assert len(set(all_ids)) == len(all_ids)


def test_two_frame_sets_have_matching_definitions() -> None:
    a, b = DB.get_message_by_name("MotorCmdA"), DB.get_message_by_name("MotorCmdB")
    assert a.cycle_time == b.cycle_time
    assert [(s.start, s.length, s.scale, s.minimum, s.maximum) for s in a.signals] == [
        (s.start, s.length, s.scale, s.minimum, s.maximum) for s in b.signals]
    pa, pb = DB.get_message_by_name("PoseA"), DB.get_message_by_name("PoseB")
    assert pa.cycle_time == pb.cycle_time
    assert pa.senders == pb.senders


def test_wheel_status_tables_are_identical() -> None:
    tables = [dict(DB.get_message_by_name(f"WheelFb{n}").get_signal_by_name(f"W{n}_Status")
                   .choices) for n in (1, 2, 3, 4)]
    assert all(t == tables[0] for t in tables)
    assert {str(v) for v in tables[0].values()} == {"Disabled", "Enabled", "CmdTimeout", "Fault"}


def test_host_command_choices() -> None:
    sig = DB.get_message_by_name("HostCommand").get_signal_by_name("Host_Command")
    assert {str(v): k for k, v in sig.choices.items()} == {
        "Start": 1, "Stop": 2, "EmergencyStop": 3, "Reset": 4, "Heartbeat": 5,
        "StartAtStartPose": 6, "Pause": 7, "Resume": 8, "GoToStart": 9}


@pytest.mark.skipif(cantools.__version__ != GOLDEN_CANTOOLS,
                    reason=f"golden dump was made with cantools {GOLDEN_CANTOOLS}, this is "
                           f"{cantools.__version__}; dump layout differs between versions")
def test_cantools_dump_matches_golden_file() -> None:
    proc = subprocess.run([sys.executable, "-m", "cantools", "dump", str(DBC_PATH)],
                          capture_output=True, text=True, check=True, cwd=ROOT)
    assert proc.stdout == GOLDEN.read_text(), (
        "cantools dump changed: if the DBC change is intended, regenerate with\n"
        "  python -m cantools dump dbc/omr.dbc > tests/golden/cantools_dump_omr.txt")
