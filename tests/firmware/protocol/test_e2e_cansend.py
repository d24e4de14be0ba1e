"""What a hand-made frame (``cansend``) can do to the firmware's receivers, and what E2E stops.

Frames here are built the way a person at a shell would: the layout, the data IDs and the CRC
from the public DBC with cantools only (``cantools.autosar.end_to_end``), nothing from omr_fw's
codec. They go to the firmware's own receivers, and a Start goes to the whole firmware.

Pinned both ways:
- E2E rejects corruption (every 1- and 2-bit error), stuck and repeated frames, and frames that
  belong to another message (each message has its own data IDs); a random frame passes the
  CRC with probability 1/256.
- E2E does not authenticate: a frame with the right CRC is accepted. A HostCommand Start sent
  with ``cansend`` more than the session gap after the last host frame is accepted on its first
  frame, whatever its counter; forged wheel feedback that continues the sequence is accepted at
  once, and one that jumps is accepted after ``sync_frames`` in-sequence frames.
"""

from __future__ import annotations

import random
from itertools import combinations
from typing import Any

import can
import cantools
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc

from hil.plant_config import load_plant
from hil.sil import Rig
from omr_fw.bake import bake
from omr_fw.config import load_config
from omr_fw.protocol.dbc import default_dbc_path
from omr_fw.protocol.e2e import DEFAULT_SYNC_FRAMES, RxStatus
from omr_fw.protocol.host_link import HostCommandReceiver
from omr_fw.protocol.omr_motors import OmrMotorLink
from omr_fw.runtime.states import State

PUBLIC: Any = cantools.database.load_file(str(default_dbc_path()))


def public_data_ids(name: str) -> list[int]:
    """``E2E_DataIDs`` as the DBC text lists them."""
    msg = PUBLIC.get_message_by_name(name)
    return [int(v) for v in msg.dbc.attributes["E2E_DataIDs"].value.split(",")]


def hand_made(name: str, values: dict[str, float], counter: int) -> bytes:
    """A frame as ``cansend`` would send it: cantools' encoding, cantools' profile 2 CRC."""
    msg = PUBLIC.get_message_by_name(name)
    full: dict[str, float] = {s.name: 0 for s in msg.signals}
    full.update(values)
    full[f"{name}_Counter"] = counter
    data = bytearray(msg.encode(full, strict=False))
    crc = compute_profile2_crc(bytes(data), public_data_ids(name)[counter])
    assert crc is not None
    data[0] = crc
    return bytes(data)


def cansend_text(name: str, data: bytes) -> str:
    """The argument ``cansend can0`` takes for this frame (for the record: it is a string)."""
    return f"{PUBLIC.get_message_by_name(name).frame_id:03X}#{data.hex().upper()}"


def host_rx() -> HostCommandReceiver:
    from omr_fw.protocol.dbc import load_dbc
    return HostCommandReceiver(load_dbc(), period_s=0.01)


START = 1
HEARTBEAT = 5
HOST_ID = PUBLIC.get_message_by_name("HostCommand").frame_id


# ------------------------------------------------------------------ what E2E does not stop


@pytest.mark.parametrize("counter", range(16))
def test_a_cansend_start_after_a_gap_is_accepted_whatever_its_counter(counter: int) -> None:
    rx = host_rx()
    assert rx.accept(HOST_ID, hand_made("HostCommand", {"Host_Command": HEARTBEAT}, 3), 0) == 0
    later = rx.session_gap_ticks + 1  # the gap that starts a new sender session (0.2 s)
    frame = hand_made("HostCommand", {"Host_Command": START}, counter)
    assert rx.accept(HOST_ID, frame, later) == RxStatus.OK
    assert rx.take(later) == rx.codes.start
    assert cansend_text("HostCommand", frame).startswith("010#")


def test_inside_a_host_session_only_the_same_counter_is_refused() -> None:
    """A second sender within 0.2 s of the host's frames: any new counter goes through."""
    for injected in range(16):
        rx = host_rx()
        for k in range(5):  # the host's heartbeats, counters 0..4, 0.1 s apart
            assert rx.accept(HOST_ID, hand_made("HostCommand", {"Host_Command": HEARTBEAT}, k),
                             10 * k) == 0
        status = rx.accept(HOST_ID, hand_made("HostCommand", {"Host_Command": START}, injected),
                           45)
        assert status == (RxStatus.REPEATED if injected == 4 else RxStatus.OK), injected


def test_a_cansend_start_arms_the_real_firmware() -> None:
    cfg = load_config(None, [])
    rig = Rig(cfg, load_plant("default"), bake(cfg), with_node=True)
    try:
        for k in range(30):
            rig.step(k)
        assert rig.fw.sm.state == State.IDLE
        assert rig.bus_node is not None
        rig.bus_node.send(can.Message(arbitration_id=HOST_ID, is_extended_id=False,
                                      data=hand_made("HostCommand", {"Host_Command": START}, 7)))
        for k in range(30, 40):
            rig.step(k)
        assert rig.fw.sm.state in (State.ARMED, State.RUNNING)
    finally:
        rig.shutdown()


def motors() -> OmrMotorLink:
    from omr_fw.protocol.dbc import load_dbc
    return OmrMotorLink(load_dbc())


def feedback(counter: int, speed: float) -> bytes:
    return hand_made("WheelFb1", {"W1_Speed": speed, "W1_Status": 1}, counter)


def test_forged_feedback_that_continues_the_sequence_is_accepted_at_once() -> None:
    link = motors()
    fid = PUBLIC.get_message_by_name("WheelFb1").frame_id
    for c in range(4):  # the motor controller's stream
        assert link.accept(fid, feedback(c, 1.0), c) == 0
    assert link.accept(fid, feedback(4, 40.0), 4) == 0  # the forger, one step ahead
    assert link.speed_rad_s[0] == pytest.approx(40.0)
    assert link.accept(fid, feedback(4, 1.0), 5) == RxStatus.REPEATED  # the real frame loses


def test_forged_feedback_after_a_jump_is_accepted_after_the_syncing_frames() -> None:
    link = motors()
    fid = PUBLIC.get_message_by_name("WheelFb1").frame_id
    for c in range(4):
        assert link.accept(fid, feedback(c, 1.0), c) == 0
    statuses = [link.accept(fid, feedback(c % 16, 40.0), 10 + c) for c in range(12, 16)]
    expected = [RxStatus.WRONG_SEQUENCE, *[RxStatus.SYNCING] * DEFAULT_SYNC_FRAMES]
    assert statuses[:len(expected)] == expected
    assert statuses[len(expected):] == [RxStatus.OK] * (4 - len(expected))
    assert link.speed_rad_s[0] == pytest.approx(40.0)


# ------------------------------------------------------------------------ what E2E stops


def test_random_bytes_pass_the_crc_one_time_in_256() -> None:
    rng = random.Random(16)
    rx = host_rx()
    n, passed = 6000, 0
    for i in range(n):
        data = bytes(rng.randrange(256) for _ in range(8))
        status = rx.accept(HOST_ID, data, i * (rx.session_gap_ticks + 1))
        assert status in (RxStatus.BAD_CRC, RxStatus.OK, RxStatus.OUT_OF_RANGE)
        passed += status != RxStatus.BAD_CRC
    assert 6 <= passed <= 45  # 6000 / 256 = 23.4; a binomial 99.99 % interval
    # Exactly: of the 256 values of byte 0 one is the CRC.
    good = hand_made("HostCommand", {"Host_Command": START}, 0)
    ok = [b for b in range(256)
          if host_rx().accept(HOST_ID, bytes([b]) + good[1:], 0) == RxStatus.OK]
    assert ok == [good[0]]


def firmware_codecs() -> dict[str, Any]:
    from omr_fw.protocol.codec import build_codecs
    from omr_fw.protocol.dbc import load_dbc
    return build_codecs(load_dbc())


def valid_frames() -> list[tuple[str, bytes]]:
    out = []
    for msg in PUBLIC.messages:
        values: dict[str, Any] = {}
        for s in msg.signals:
            if s.name.endswith(("_CRC", "_Counter")):
                continue
            values[s.name] = next(iter(s.choices)) if s.choices else (s.minimum or 0) / 3
        out.append((msg.name, hand_made(msg.name, values, 5)))
    return out


@pytest.mark.parametrize(("name", "frame"), valid_frames(), ids=[n for n, _ in valid_frames()])
def test_every_one_and_two_bit_error_fails_the_crc(name: str, frame: bytes) -> None:
    crc_ok = firmware_codecs()[name].crc_ok  # the check every receiver runs first
    bits = range(8, 8 * len(frame))  # errors in the payload (byte 0 is the CRC itself)
    assert crc_ok(bytearray(frame))
    for flips in (*((b,) for b in bits), *combinations(bits, 2)):
        data = bytearray(frame)
        for b in flips:
            data[b // 8] ^= 1 << (b % 8)
        assert not crc_ok(data), (name, flips)


def test_a_frame_of_another_message_on_an_id_fails_the_crc() -> None:
    """An accidental foreign frame: right length, right CRC for its own message, wrong ID."""
    frames = valid_frames()
    codecs = firmware_codecs()
    for name, own in frames:
        assert codecs[name].crc_ok(own)
        for other, data in frames:
            if other != name:
                assert not codecs[name].crc_ok(data), (other, name)


def test_a_stuck_feedback_frame_is_rejected_until_the_stream_moves_and_resyncs() -> None:
    link = motors()
    fid = PUBLIC.get_message_by_name("WheelFb1").frame_id
    frame = feedback(3, 2.0)
    assert link.accept(fid, frame, 0) == 0
    assert [link.accept(fid, frame, k) for k in range(1, 4)] == [RxStatus.REPEATED] * 3
    assert link.checks[0].bad_in_row == 3
    assert link.accept(fid, feedback(4, 2.0), 4) == RxStatus.SYNCING
