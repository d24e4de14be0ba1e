"""AUTOSAR E2E profile 2 for every frame on this bus: the CRC-8 and the receiver's counter check.

Layout (every message of ``dbc/omr.dbc``): byte 0 is the CRC, the low nibble of byte 1 the alive
counter. The CRC is CRC-8/AUTOSAR (poly 0x2F, init 0xFF, xor-out 0xFF, not reflected) over bytes
``1 .. len-1`` followed by one data-ID byte, ``E2E_DataIDs[counter]`` of the message, exactly as
``cantools.autosar.end_to_end.compute_profile2_crc(payload, data_id)`` computes it. cantools'
version costs ~7 µs a call (a crccheck object per call); :func:`crc8_profile2` is a table lookup
per byte, proven identical to cantools' by a Hypothesis test.

cantools has no receiver side, so :class:`CounterCheck` is written here; its rule is AUTOSAR's
E2E_P02Check reduced to what a fixed-step loop needs (see the class docstring).
"""

from __future__ import annotations

from enum import IntEnum
from typing import Any

from omr_fw.errors import ProtocolError

#: CRC-8/AUTOSAR generator polynomial (x^8 + x^5 + x^3 + x^2 + x + 1, normal form).
CRC8_AUTOSAR_POLY = 0x2F
#: Profile 2 counts modulo 16 and so has 16 data IDs per message.
COUNTER_MODULUS = 16
#: Name of the DBC message attribute that holds the 16 comma-separated data IDs.
DATA_IDS_ATTRIBUTE = "E2E_DataIDs"


class RxStatus(IntEnum):
    """Outcome of receiving one frame: 0 accepted, anything else a counted rejection.

    The numbering is stable (counters are indexed by it); new reasons are appended. A half of a
    two-frame set that never found its partner is not a frame rejection (the frame itself was
    fine): receivers count it in ``incomplete_pairs``.
    """

    OK = 0
    #: Arbitration ID not in the DBC.
    UNKNOWN_ID = 1
    #: Data length differs from the DBC message length.
    BAD_LENGTH = 2
    #: E2E CRC does not match (corrupt frame, wrong data ID, foreign sender).
    BAD_CRC = 3
    #: Alive counter did not change: a repeated (stuck or replayed) frame.
    REPEATED = 4
    #: Alive counter jumped by more than ``max_delta``: frames lost or a second sender.
    WRONG_SEQUENCE = 5
    #: In sequence again after a wrong sequence or a fault, but not yet trusted.
    SYNCING = 6
    #: A signal outside its DBC [min, max], or a value-table signal with an unlisted value.
    OUT_OF_RANGE = 7
    #: 29-bit identifier; this bus uses 11-bit identifiers only.
    EXTENDED_ID = 8
    #: Remote transmission request.
    REMOTE_FRAME = 9
    #: Error frame reported by the interface.
    ERROR_FRAME = 10
    #: CAN FD frame on a classic-CAN protocol.
    FD_FRAME = 11
    #: In the DBC, but no receiver in this process consumes it.
    UNHANDLED_ID = 12
    #: A receiver raised (a bug): counted instead of crashing the loop.
    INTERNAL_ERROR = 13


def _crc8_table(poly: int) -> bytes:
    """The 256-entry table of a non-reflected CRC-8 with generator ``poly``."""
    table = bytearray(256)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table[byte] = crc
    return bytes(table)


_TABLE = _crc8_table(CRC8_AUTOSAR_POLY)

# RxStatus members the per-frame code returns, as module globals (one global lookup instead of
# an attribute lookup on the enum class; each alias is the member itself).
_RX_OK = RxStatus.OK
_RX_REPEATED = RxStatus.REPEATED
_RX_WRONG_SEQUENCE = RxStatus.WRONG_SEQUENCE
_RX_SYNCING = RxStatus.SYNCING


def crc8_profile2(data: bytes | bytearray | memoryview, data_id: int) -> int:
    """E2E profile 2 CRC of a payload: CRC-8/AUTOSAR over ``data[1:]`` then ``data_id``.

    Byte 0 (where the CRC goes) is not read, so the CRC can be computed in place. ``data`` must
    hold at least 2 bytes (profile 2 needs the counter byte) and ``data_id`` fit one byte:
    anything else is a programming error (``ValueError``), never a property of a received frame,
    because the codec checks the length first.
    """
    n = len(data)
    if n < 2 or not 0 <= data_id <= 0xFF:
        raise ValueError(f"profile 2 needs >= 2 bytes and a data ID 0..255, got {n} bytes, "
                         f"data ID {data_id}")
    table = _TABLE
    if n == 8:  # every frame of this bus: bytes 1..7 and the data ID, written out
        _, b1, b2, b3, b4, b5, b6, b7 = data
        return table[table[table[table[table[table[table[table[
            0xFF ^ b1] ^ b2] ^ b3] ^ b4] ^ b5] ^ b6] ^ b7] ^ data_id] ^ 0xFF
    crc = 0xFF
    for i in range(1, n):
        crc = table[crc ^ data[i]]
    return table[crc ^ data_id] ^ 0xFF


def crc_table() -> bytes:
    """The 256-entry CRC-8/AUTOSAR table (for code that inlines :func:`crc8_profile2`)."""
    return _TABLE


def parse_data_ids(text: str, where: str) -> tuple[int, ...]:
    """The 16 data IDs of an ``E2E_DataIDs`` attribute value (``"32,33,...,47"``).

    Raises :class:`ProtocolError` naming ``where`` unless there are exactly 16 integers 0..255.
    """
    parts = [p.strip() for p in str(text).split(",")] if str(text).strip() else []
    try:
        ids = tuple(int(p, 10) for p in parts)
    except ValueError:
        raise ProtocolError(f"{DATA_IDS_ATTRIBUTE} must be comma-separated integers, got "
                            f"{text!r}", where) from None
    if len(ids) != COUNTER_MODULUS:
        raise ProtocolError(f"{DATA_IDS_ATTRIBUTE} needs {COUNTER_MODULUS} data IDs (one per "
                            f"counter value), got {len(ids)}", where)
    bad = [i for i in ids if not 0 <= i <= 0xFF]
    if bad:
        raise ProtocolError(f"{DATA_IDS_ATTRIBUTE} must be 0..255, got {bad[0]}", where)
    return ids


def data_ids_of(message: Any) -> tuple[int, ...]:
    """The 16 profile 2 data IDs of a cantools DBC message, from its ``E2E_DataIDs`` attribute.

    cantools reads E2E settings only from ARXML, so for a DBC message its
    ``compute_profile2_crc(payload, message)`` returns None; callers pass these integers instead.
    """
    where = f"DBC message {message.name}"
    attrs = getattr(getattr(message, "dbc", None), "attributes", None) or {}
    attr = attrs.get(DATA_IDS_ATTRIBUTE)
    if attr is None:
        raise ProtocolError(f"no {DATA_IDS_ATTRIBUTE} attribute: every frame needs E2E "
                            f"protection", where)
    return parse_data_ids(attr.value, where)


#: Defaults of :class:`CounterCheck` (see its docstring for why).
DEFAULT_MAX_DELTA = 2
DEFAULT_MAX_BAD_IN_ROW = 3
DEFAULT_SYNC_FRAMES = 1


class CounterCheck:
    """Receiver-side alive-counter check of one message (AUTOSAR E2E_P02Check, simplified).

    With ``delta = (new - last) mod 16``:

    * The **first frame** after construction or :meth:`reset` is accepted and anchors the
      sequence (AUTOSAR's INITIAL): a sender that starts after us, or restarts, is picked up.
    * ``1 <= delta <= max_delta``: accepted (``delta > 1`` = frames lost, AUTOSAR's
      OKSOMELOST). The default ``max_delta = 2`` tolerates one lost frame: the inbox sees every
      frame the bus delivers, so a gap means a receive-queue overrun, and one lost feedback frame
      should not cost more than itself. A receiver that sees only every n-th frame of its sender
      needs ``max_delta >= n + 1``; an event-driven sender with no sequence to keep uses 15.
    * ``delta == 0``: **REPEATED**, rejected; the anchor stays.
    * ``delta > max_delta``: **WRONG_SEQUENCE**, rejected, and the frame re-anchors the sequence
      (AUTOSAR's resync): the next ``sync_frames`` in-sequence frames are **SYNCING** (rejected,
      not yet trusted), then frames are accepted again. One stray frame therefore costs at most
      ``1 + sync_frames`` frames; a second sender on the same ID keeps failing.
    * ``max_bad_in_row`` REPEATED/WRONG_SEQUENCE frames with no accepted frame between them
      demand ``sync_frames`` in-sequence frames again (a repeating sender must prove it moves
      before its data is used). SYNCING frames neither count as bad nor clear the count. There
      is no fault latch here: a stream whose counters keep failing delivers no accepted frame,
      and the loop's freshness timeouts (by receive tick) are the one verdict on a silent source.

    ``check`` returns an :class:`RxStatus` value (0 = accepted); it allocates nothing.
    """

    __slots__ = ("_last", "_sync_left", "bad_in_row", "max_bad_in_row", "max_delta",
                 "sync_frames")

    def __init__(self, max_delta: int = DEFAULT_MAX_DELTA,
                 max_bad_in_row: int = DEFAULT_MAX_BAD_IN_ROW,
                 sync_frames: int = DEFAULT_SYNC_FRAMES) -> None:
        """Validate the rule's parameters (programming errors raise ``ValueError``)."""
        if not 1 <= max_delta <= COUNTER_MODULUS - 1:
            raise ValueError(f"max_delta must be 1..15, got {max_delta}")
        if max_bad_in_row < 1:
            raise ValueError(f"max_bad_in_row must be >= 1, got {max_bad_in_row}")
        if sync_frames < 0:
            raise ValueError(f"sync_frames must be >= 0, got {sync_frames}")
        self.max_delta = max_delta
        self.max_bad_in_row = max_bad_in_row
        self.sync_frames = sync_frames
        self._last = -1
        self._sync_left = 0
        self.bad_in_row = 0

    @property
    def last_counter(self) -> int:
        """Counter of the last frame that anchored the sequence; -1 before the first frame."""
        return self._last

    def reset(self) -> None:
        """Forget the sequence: the next frame is accepted and anchors it."""
        self._last = -1
        self._sync_left = 0
        self.bad_in_row = 0

    def check(self, counter: int) -> int:
        """Check one received counter (0..15); returns RxStatus.OK or the rejection reason."""
        counter &= 0x0F
        last = self._last
        if last < 0:
            self._last = counter
            return _RX_OK
        delta = (counter - last) & 0x0F
        if delta == 0:
            return self._bad(_RX_REPEATED)
        self._last = counter
        if delta > self.max_delta:
            self._sync_left = self.sync_frames
            return self._bad(_RX_WRONG_SEQUENCE)
        if self._sync_left > 0:
            self._sync_left -= 1
            return _RX_SYNCING
        self.bad_in_row = 0
        return _RX_OK

    def _bad(self, status: RxStatus) -> int:
        self.bad_in_row += 1
        if self.bad_in_row >= self.max_bad_in_row:
            self._sync_left = self.sync_frames
        return status
