"""Terminal bytes to drive keys on a simulated clock: letters, arrows, Esc, control keys."""

from __future__ import annotations

import pytest

from omr_fw.commands._keys import ESC_TIMEOUT_S, KeyDecoder
from omr_fw.commands._teleop import Key

F, B, L, R = Key.FORWARD, Key.BACK, Key.LEFT, Key.RIGHT


@pytest.mark.parametrize(("data", "keys"), [
    (b"wasd", [F, L, B, R]), (b"WASD", [F, L, B, R]),
    (b",.<>", [Key.TURN_LEFT, Key.TURN_RIGHT] * 2),
    (b" +=-_", [Key.STOP, Key.FASTER, Key.FASTER, Key.SLOWER, Key.SLOWER]),
    (b"\x1b[A\x1b[B\x1b[C\x1b[D", [F, B, R, L]), (b"\x1bOA\x1bOD", [F, L]),
    (b"\x1b[1;5A", [F]), (b"\x1b[2~w", [F]), (b"xyz\r\n", []),
    (b"q", [Key.QUIT]), (b"Q", [Key.QUIT]), (b"\x03", [Key.QUIT]), (b"\x04", [Key.QUIT]),
    (b"\x1a", [Key.QUIT]), (b"\x1c", [Key.QUIT]), (b"\x1bw", [Key.QUIT])])
def test_bytes_decode_to_keys(data: bytes, keys: list[Key]) -> None:
    assert KeyDecoder().feed(data, 0.0) == keys


def test_a_sequence_split_across_reads_is_one_arrow() -> None:
    d = KeyDecoder()
    assert d.feed(b"\x1b", 0.0) == []
    assert d.feed(b"[", ESC_TIMEOUT_S / 2) == []
    assert d.feed(b"A", ESC_TIMEOUT_S) == [F]
    assert d.flush(10.0) == []


def test_a_lone_esc_quits_once_its_timeout_passed() -> None:
    d = KeyDecoder()
    assert d.feed(b"w\x1b", 1.0) == [F]
    assert d.deadline_s() == pytest.approx(1.0 + ESC_TIMEOUT_S)
    assert d.flush(1.0 + ESC_TIMEOUT_S / 2) == []
    assert d.flush(1.0 + ESC_TIMEOUT_S) == [Key.QUIT]
    assert d.flush(5.0) == []
    assert d.deadline_s() == float("inf")


def test_an_overlong_sequence_is_dropped_and_decoding_goes_on() -> None:
    d = KeyDecoder()
    assert d.feed(b"\x1b[" + b"1" * 40 + b"w", 0.0) == [F]
