"""The emulator's own AUTOSAR E2E profile 2: CRC-8 (poly 0x2F) and the alive-counter check.

Written independently of the firmware's E2E code (architecture rule 3) and proven equal to
``cantools.autosar.end_to_end.compute_profile2_crc`` by a property test, so a bug on one side of
the bus cannot hide itself on the other.

Profile 2: the CRC in byte 0 covers bytes 1..n-1 followed by one data-ID byte; the data ID is
picked by the 4-bit alive counter from the message's 16 IDs (DBC attribute ``E2E_DataIDs``).
CRC-8/AUTOSAR: poly 0x2F, init 0xFF, final XOR 0xFF, no reflection.
"""

from __future__ import annotations

import enum
from typing import Any

from omr_fw.errors import ProtocolError

CRC8_POLY = 0x2F
CRC8_INIT = 0xFF
CRC8_XOR_OUT = 0xFF

#: The counter is a 4-bit field: it and the data-ID list have 16 entries.
COUNTER_MODULO = 16


def _make_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


#: CRC of every byte value, so the CRC costs one lookup per byte.
CRC8_TABLE = _make_table(CRC8_POLY)


def crc8_profile2(payload: bytes | bytearray, data_id: int) -> int:
    """Profile 2 CRC of ``payload`` (its byte 0 is the CRC slot and is not covered)."""
    table = CRC8_TABLE
    crc = CRC8_INIT
    rest = iter(payload)
    next(rest, None)        # skip byte 0 without copying the rest (a slice would)
    for byte in rest:
        crc = table[crc ^ byte]
    return table[crc ^ (data_id & 0xFF)] ^ CRC8_XOR_OUT


def data_ids(message: Any) -> tuple[int, ...]:
    """The 16 E2E data IDs of a cantools message, from its ``E2E_DataIDs`` DBC attribute."""
    attrs = getattr(message.dbc, "attributes", None) or {}
    attr = attrs.get("E2E_DataIDs")
    where = f"DBC: {message.name} E2E_DataIDs"
    if attr is None or not str(attr.value).strip():
        raise ProtocolError("missing: the message is not E2E protected", where)
    try:
        ids = tuple(int(part) for part in str(attr.value).split(","))
    except ValueError:
        raise ProtocolError(f"expected 16 comma-separated integers, got {attr.value!r}",
                            where) from None
    if len(ids) != COUNTER_MODULO or not all(0 <= i <= 255 for i in ids):
        raise ProtocolError(f"expected 16 integers 0..255, got {attr.value!r}", where)
    return ids


class CounterVerdict(enum.Enum):
    """What the alive-counter check says about one frame."""

    OK = "ok"  # first frame (synchronises) or delta 1..max_delta
    REPEATED = "repeated"  # delta 0: the same frame again
    WRONG_SEQUENCE = "wrong_sequence"  # delta above max_delta: too many lost, or a jump


# Returned for every command frame: module constants, not enum class attribute lookups.
_OK = CounterVerdict.OK
_REPEATED = CounterVerdict.REPEATED
_WRONG_SEQUENCE = CounterVerdict.WRONG_SEQUENCE


class AliveCounterCheck:
    """Profile 2 alive-counter check of one message stream.

    ``(new - last) mod 16`` in ``1..max_delta`` is accepted, ``0`` is a repetition, anything
    larger a wrong sequence; both are rejected. The first frame synchronises. A wrong sequence
    also re-synchronises on the received counter (the frame itself stays rejected), so a sender
    that restarted is followed from its next frame instead of being locked out for up to 16
    frames. Only frames whose CRC is valid may be given to :meth:`check`.
    """

    __slots__ = ("_last", "max_delta")

    def __init__(self, max_delta: int) -> None:
        if not 1 <= max_delta < COUNTER_MODULO:
            raise ValueError(f"max_delta must be 1..15, got {max_delta}")
        self.max_delta = max_delta
        self._last: int | None = None

    def check(self, counter: int) -> CounterVerdict:
        """Judge ``counter`` and update the state."""
        last = self._last
        self._last = counter
        if last is None:
            return _OK
        delta = (counter - last) % COUNTER_MODULO
        if delta == 0:
            return _REPEATED
        if delta <= self.max_delta:
            return _OK
        return _WRONG_SEQUENCE
