"""Frame packing for the emulator, precompiled from the cantools signal definitions.

Why not ``cantools`` ``Message.encode`` per frame: it costs tens of microseconds and the whole
141 s trajectory has to run in seconds. The layout (start bit, length, sign, scale, offset,
limits) is read from the DBC once, so the DBC stays the one source of truth; a property test
checks this packing against cantools. Little-endian (Intel) integer signals only, which is what
the DBC uses; anything else is refused at load rather than packed wrong.

Encoding rounds like cantools (``round((value - offset) / scale)``) and saturates at the
signal's DBC range instead of raising: the plant may legitimately exceed a range (a wheel faster
than the signal can carry) and a real sensor saturates too.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from hil.e2e import COUNTER_MODULO, CRC8_INIT, CRC8_TABLE, CRC8_XOR_OUT, crc8_profile2, data_ids
from omr_fw.errors import ProtocolError


@dataclass(frozen=True)
class SignalField:
    """Where one signal sits in the 64-bit little-endian word, and its scaling."""

    name: str
    shift: int
    length: int
    signed: bool
    scale: float
    offset: float
    raw_min: int
    raw_max: int

    @property
    def mask(self) -> int:
        """All-ones over the signal's bits."""
        return (1 << self.length) - 1

    @classmethod
    def from_signal(cls, signal: Any, where: str) -> SignalField:
        """Compile a cantools signal; refuse layouts this codec does not pack."""
        if signal.byte_order != "little_endian":
            raise ProtocolError("big-endian signals are not supported by the emulator",
                                f"{where}.{signal.name}")
        if signal.is_float:
            raise ProtocolError("float signals are not supported by the emulator",
                                f"{where}.{signal.name}")
        n = int(signal.length)
        lo, hi = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if signal.is_signed else (0, (1 << n) - 1)
        scale, offset = float(signal.scale), float(signal.offset)
        if signal.minimum is not None:
            lo = max(lo, math.ceil((signal.minimum - offset) / scale - 1e-9))
        if signal.maximum is not None:
            hi = min(hi, math.floor((signal.maximum - offset) / scale + 1e-9))
        return cls(name=signal.name, shift=int(signal.start), length=n,
                   signed=bool(signal.is_signed), scale=scale, offset=offset, raw_min=lo,
                   raw_max=hi)


# Eight positional integers on purpose: the callers hold the bytes as integers, and no tuple is
# built per frame.
def crc8_frame8(b1: int, b2: int, b3: int, b4: int, b5: int, b6: int, b7: int,  # noqa: PLR0917
                data_id: int) -> int:
    """Profile 2 CRC (byte 0) of an 8-byte frame whose bytes 1..7 are ``b1`` .. ``b7``.

    For the emulator's straight-line encoders and decoders, which hold a frame's bytes as
    integers anyway: eight lookups in the 256-entry :data:`~hil.e2e.CRC8_TABLE`, written out,
    with no bytes read back from a buffer. Every index and value is a small integer below 256,
    which CPython never allocates; a two-byte table (``(crc ^ a) << 8 | b``, 64 KiB) would halve
    the lookups but build a new integer for each index (those above 256 are not cached), besides
    its cache footprint.
    """
    t = CRC8_TABLE
    crc = t[CRC8_INIT ^ b1]
    crc = t[crc ^ b2]
    crc = t[crc ^ b3]
    crc = t[crc ^ b4]
    crc = t[crc ^ b5]
    crc = t[crc ^ b6]
    crc = t[crc ^ b7]
    return t[crc ^ data_id] ^ CRC8_XOR_OUT


class FrameCodec:
    """Pack and unpack one E2E-protected DBC message whose payload signals are ``signals``.

    The CRC (``<Message>_CRC``, byte 0) and the alive counter (``<Message>_Counter``) are
    handled here; ``values`` are the physical values of ``signals`` in that order.
    """

    def __init__(self, message: Any, signals: Sequence[str]) -> None:
        where = f"DBC: {message.name}"
        by_name = {s.name: s for s in message.signals}
        crc = by_name.get(f"{message.name}_CRC")
        counter = by_name.get(f"{message.name}_Counter")
        if crc is None or counter is None:
            raise ProtocolError(f"needs signals {message.name}_CRC and {message.name}_Counter",
                                where)
        if (crc.start, crc.length) != (0, 8) or counter.length != 4:
            raise ProtocolError("CRC must be byte 0 and the counter 4 bits", where)
        missing = [n for n in signals if n not in by_name]
        if missing:
            raise ProtocolError(f"has no signal {missing[0]!r}", where)
        self.name: str = message.name
        self.frame_id: int = int(message.frame_id)
        self.length: int = int(message.length)
        self.data_ids = data_ids(message)
        self.counter_shift: int = int(counter.start)
        self._counter_bits = tuple(c << self.counter_shift for c in range(COUNTER_MODULO))
        self.fields = tuple(SignalField.from_signal(by_name[n], where) for n in signals)
        self._packed = tuple((f.shift, f.scale, f.offset, f.raw_min, f.raw_max, f.mask)
                             for f in self.fields)
        self._unpacked = tuple((f.shift, f.mask, (1 << (f.length - 1)) if f.signed else 0,
                                1 << f.length, f.scale, f.offset) for f in self.fields)

    def encode(self, counter: int, values: Sequence[float]) -> bytearray:
        """The frame's payload with counter and CRC applied (``seal`` of every ``bits``)."""
        if len(values) != len(self._packed):
            raise ValueError(f"{self.name}: {len(self._packed)} values expected, got "
                             f"{len(values)}")
        word = 0
        for index, value in enumerate(values):
            word |= self.bits(index, value)
        return self.seal(counter, word)

    def byte_span(self, index: int) -> tuple[int, int] | None:
        """``(first, end)``: the bytes signal ``index`` fills exactly, or None if not aligned.

        A byte-wise encoder (:mod:`hil.wheel_feedback`, :mod:`hil.pose_source`) checks the
        layout it was written for with this when it is built, so a DBC that moved a signal is
        refused there instead of being packed wrong.
        """
        field = self.fields[index]
        if field.shift % 8 or field.length % 8:
            return None
        return field.shift // 8, (field.shift + field.length) // 8

    def bits(self, index: int, value: float) -> int:
        """Signal ``index`` (of ``signals``) at ``value``, in place in the payload word.

        Rounded like cantools and saturated at the DBC range. With :meth:`seal` this lets a
        frame that is sent every cycle keep the bits of a signal that seldom changes.
        """
        shift, scale, offset, lo, hi, mask = self._packed[index]
        raw = round((value - offset) / scale)
        if raw < lo:
            raw = lo
        elif raw > hi:
            raw = hi
        return (raw & mask) << shift

    def seal(self, counter: int, word: int) -> bytearray:
        """The payload of ``word`` (the OR of :meth:`bits`), with counter and CRC applied."""
        counter &= COUNTER_MODULO - 1
        data = bytearray((word | self._counter_bits[counter]).to_bytes(self.length, "little"))
        data[0] = crc8_profile2(data, self.data_ids[counter])
        return data

    def counter_of(self, data: bytes | bytearray) -> int:
        """The alive counter of a payload."""
        return (int.from_bytes(data, "little") >> self.counter_shift) & (COUNTER_MODULO - 1)

    def checked_counter(self, data: bytes | bytearray) -> int | None:
        """The payload's alive counter if its length and CRC are right, else None.

        One call for both, since every command frame the motors receive needs both.
        """
        if len(data) != self.length:
            return None
        counter = (int.from_bytes(data, "little") >> self.counter_shift) & (COUNTER_MODULO - 1)
        if data[0] != crc8_profile2(data, self.data_ids[counter]):
            return None
        return counter

    def unpack(self, data: bytes | bytearray) -> tuple[int, tuple[float, ...]] | None:
        """The alive counter and the values of ``signals`` if length and CRC are right, else None.

        :meth:`checked_counter` and :meth:`decode` in one: a receiver needs both for every
        frame, and this converts the payload to an integer once and makes one call, not three
        (the emulator's command side runs it twice per SIL tick).
        """
        if len(data) != self.length:
            return None
        word = int.from_bytes(data, "little")
        counter = (word >> self.counter_shift) & (COUNTER_MODULO - 1)
        if data[0] != crc8_profile2(data, self.data_ids[counter]):
            return None
        return counter, self._values_of(word)

    def crc_ok(self, data: bytes | bytearray) -> bool:
        """Whether byte 0 is the profile 2 CRC of the rest for the payload's own counter."""
        return self.checked_counter(data) is not None

    def decode(self, data: bytes | bytearray) -> tuple[float, ...]:
        """Physical values of ``signals`` (no E2E check: see :meth:`crc_ok`)."""
        return self._values_of(int.from_bytes(data, "little"))

    def _values_of(self, word: int) -> tuple[float, ...]:
        """Physical values of ``signals`` from the payload as a little-endian integer."""
        out = []
        for shift, mask, sign, span, scale, offset in self._unpacked:
            raw = (word >> shift) & mask
            if sign and raw & sign:
                raw -= span
            out.append(raw * scale + offset)
        return tuple(out)


def choice_value(message: Any, signal: str, choice: str) -> int:
    """The number of a named value (``VAL_``) of a signal, from the DBC."""
    sig = next((s for s in message.signals if s.name == signal), None)
    choices = getattr(sig, "choices", None) or {}
    for number, name in choices.items():
        if str(name) == choice:
            return int(number)
    raise ProtocolError(f"signal {signal} has no value named {choice!r}",
                        f"DBC: {message.name}")
