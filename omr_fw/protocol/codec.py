"""Fast per-message packers/unpackers derived from cantools' own signal definitions.

The DBC is the one description of every frame (rule 4). :func:`message_layout` reads each
cantools ``Message`` — start bit, length, byte order, signedness, factor, offset, minimum,
maximum, value table — into shifts, masks and limits, and :mod:`omr_fw.protocol.codegen` writes
straight-line code from them, so the per-tick path pays neither cantools' per-call overhead
(dicts, range checks, bitstruct) nor crccheck's. For the shipped DBC that code is the checked-in
:mod:`omr_fw.protocol.generated.omr_codec`; any other DBC gets the same code compiled at start-up
(:func:`build_codecs`). Hypothesis tests prove encode and decode bit-exact against
``Message.encode``/``Message.decode`` over the full signal ranges, for both.

Encoding matches cantools exactly: a physical value ``v`` is clamped to the signal's
``[minimum, maximum]`` and then ``raw = round((v - offset) / factor)``, Python's ``round``, i.e.
round-half-to-even, as cantools' ``numeric_scaled_to_raw`` does. NaN encodes as the in-range value
nearest 0 (the loop shell replaces non-finite outputs anyway; a codec on the tick path must not
raise) and is counted in :attr:`MessageCodec.nonfinite_count`. Unused bits are 0 (cantools'
``padding=False``). The E2E counter and CRC are set last (:mod:`omr_fw.protocol.e2e`).

Decoding never raises on a frame: length, CRC and value checks return an :class:`RxStatus`. A
value is in range when its raw value lies between the raw values of the signal's minimum and
maximum (the frames this encoder can produce; the DBC's limits must be multiples of the factor,
checked at start-up); a value-table signal must carry one of its listed values.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from omr_fw.errors import ProtocolError
from omr_fw.protocol.codegen import (
    Bytes,
    CheckedUnpacker,
    DecField,
    EncField,
    MessageFunctions,
    MessageLayout,
    Packer,
    SignalDoc,
    Unpacker,
    compile_message,
)
from omr_fw.protocol.dbc import dbc_sha256_of
from omr_fw.protocol.e2e import CounterCheck, RxStatus, crc8_profile2, data_ids_of
from omr_fw.protocol.frame_buffer import FrameBuffer

__all__ = ["MessageCodec", "RxStatus", "build_codecs", "message_layout"]

#: Profile 2 layout every message must have: (start bit, length) of the CRC and the counter.
CRC_LAYOUT = (0, 8)
COUNTER_LAYOUT = (8, 4)

# Members the per-frame methods return, as module globals (one global lookup instead of an
# attribute lookup on the enum class; each alias is the member itself).
_RX_BAD_LENGTH = RxStatus.BAD_LENGTH
_RX_BAD_CRC = RxStatus.BAD_CRC


def _sequential_start(signal: Any) -> int:
    """The sequential bit number cantools gives of a signal's first bit (MSB for Motorola)."""
    if signal.byte_order == "big_endian":
        return int(8 * (signal.start // 8) + (7 - (signal.start % 8)))
    return int(signal.start)


def _raw_bounds(signal: Any, where: str) -> tuple[int, int, float, float]:
    """(raw_lo, raw_hi, phys_lo, phys_hi) of a signal: its DBC range, else its bit range."""
    length = int(signal.length)
    bit_lo, bit_hi = ((-(1 << (length - 1)), (1 << (length - 1)) - 1) if signal.is_signed
                      else (0, (1 << length) - 1))
    scale, offset = signal.scale, signal.offset
    phys_a, phys_b = bit_lo * scale + offset, bit_hi * scale + offset
    phys_lo = signal.minimum if signal.minimum is not None else min(phys_a, phys_b)
    phys_hi = signal.maximum if signal.maximum is not None else max(phys_a, phys_b)
    if phys_lo > phys_hi:
        raise ProtocolError(f"signal {signal.name}: minimum {phys_lo} > maximum {phys_hi}", where)
    raws = []
    for phys in (phys_lo, phys_hi):
        exact = (phys - offset) / scale
        raw = round(exact)
        if abs(exact - raw) > 1e-6:
            raise ProtocolError(f"signal {signal.name}: limit {phys} is not a multiple of the "
                                f"factor {scale} (offset {offset})", where)
        raws.append(raw)
    raw_lo, raw_hi = min(raws), max(raws)
    if raw_lo < bit_lo or raw_hi > bit_hi:
        raise ProtocolError(f"signal {signal.name}: range [{phys_lo}, {phys_hi}] does not fit "
                            f"{length} {'signed' if signal.is_signed else 'unsigned'} bits",
                            where)
    return raw_lo, raw_hi, float(phys_lo), float(phys_hi)


def _check_e2e_layout(message: Any, where: str) -> None:
    """ProtocolError unless ``message`` carries profile 2's CRC and counter where it puts them."""
    for suffix, (start, length) in (("CRC", CRC_LAYOUT), ("Counter", COUNTER_LAYOUT)):
        name = f"{message.name}_{suffix}"
        try:
            sig = message.get_signal_by_name(name)
        except KeyError:
            raise ProtocolError(f"no signal {name}: E2E profile 2 needs a CRC in byte 0 "
                                f"and a counter in the low nibble of byte 1", where) from None
        if (sig.byte_order != "little_endian" or sig.start != start or sig.length != length
                or sig.is_signed or sig.scale != 1 or sig.offset != 0):
            raise ProtocolError(f"signal {name} must be unsigned Intel {start}|{length} "
                                f"(1,0) for E2E profile 2", where)
    if int(message.length) < 2:
        raise ProtocolError("E2E profile 2 needs at least 2 bytes", where)


def _payload(message: Any) -> list[Any]:
    """The signals of ``message`` without its E2E CRC and counter, in DBC order."""
    e2e_names = {f"{message.name}_CRC", f"{message.name}_Counter"}
    return [s for s in message.signals if s.name not in e2e_names]


def message_layout(message: Any) -> MessageLayout:
    """The layout the generated code of ``message`` (a cantools ``Message``) is written from.

    ProtocolError naming the message when it is unfit: multiplexed, extended, FD or longer than
    8 bytes, without profile 2's CRC and counter, with a float signal or a range that is not a
    multiple of its factor or does not fit its bits.
    """
    where = f"DBC message {message.name}"
    if message.is_container or message.is_multiplexed():
        raise ProtocolError("multiplexed and container messages are not supported", where)
    if message.is_extended_frame or message.is_fd or message.length > 8:
        raise ProtocolError("this bus is classic CAN with 11-bit IDs and <= 8 bytes", where)
    data_ids = data_ids_of(message)
    _check_e2e_layout(message, where)
    enc: list[EncField] = []
    dec: list[DecField] = []
    docs: list[SignalDoc] = []
    total_bits = 8 * int(message.length)
    for idx, sig in enumerate(_payload(message)):
        if sig.is_float:
            raise ProtocolError(f"signal {sig.name}: float signals are not supported", where)
        length = int(sig.length)
        mask = (1 << length) - 1
        big = sig.byte_order == "big_endian"
        # Little endian: bit i of the payload's little-endian integer is DBC bit i. Big
        # endian: cantools counts bits MSB-first over the big-endian integer.
        shift = total_bits - _sequential_start(sig) - length if big else int(sig.start)
        raw_lo, raw_hi, phys_lo, phys_hi = _raw_bounds(sig, where)
        zero = min(max(0.0, phys_lo), phys_hi)
        enc.append((idx, big, shift, mask, phys_lo, phys_hi, zero, sig.offset, sig.scale))
        sign_bit = (1 << (length - 1)) if sig.is_signed else 0
        allowed = frozenset(int(k) for k in sig.choices) if sig.choices else None
        dec.append((idx, big, shift, mask, sign_bit, raw_lo, raw_hi, sig.scale, sig.offset,
                    allowed))
        docs.append(SignalDoc(str(sig.name), str(sig.unit or ""), int(sig.start), length, big,
                              bool(sig.is_signed)))
    return MessageLayout(str(message.name), int(message.frame_id), int(message.length),
                         data_ids, tuple(enc), tuple(dec), tuple(docs))


class MessageCodec:
    """Packer/unpacker of one E2E-protected message, built from its cantools definition.

    ``signals`` are the payload signals in DBC order, without ``<Msg>_CRC`` and
    ``<Msg>_Counter``; value sequences are in that order. The per-call methods build no
    containers (only the ints/floats of the arithmetic and encoding's one ``int.to_bytes``).
    Their bodies are straight-line code written from the layout (:mod:`omr_fw.protocol.codegen`):
    ``functions`` when given (the checked-in module's, for the DBC it was generated from),
    else compiled at construction.
    """

    __slots__ = ("_nan_count", "_unpack", "choices", "data_ids", "decode_checked", "frame_id",
                 "layout", "length", "maxima", "message", "minima", "name", "pack", "signals",
                 "units")

    def __init__(self, message: Any, functions: MessageFunctions | None = None) -> None:
        """Derive the layout from ``message`` (a cantools ``Message``); ProtocolError if unfit.

        ``functions`` must have been generated from this very layout (the checked-in module is
        matched to its DBC by SHA-256 in :func:`build_codecs`).
        """
        self.layout = layout = message_layout(message)
        self.message = message
        self.name: str = layout.name
        self.frame_id: int = layout.frame_id
        self.length: int = layout.length
        self.data_ids: tuple[int, ...] = layout.data_ids
        payload = _payload(message)
        self.signals: tuple[str, ...] = tuple(s.name for s in payload)
        self.units: tuple[str, ...] = tuple(s.unit or "" for s in payload)
        self.choices: tuple[dict[int, str] | None, ...] = tuple(
            ({int(k): str(v) for k, v in s.choices.items()} if s.choices else None)
            for s in payload)
        self.minima: tuple[float, ...] = tuple(f[4] for f in layout.enc)
        self.maxima: tuple[float, ...] = tuple(f[5] for f in layout.enc)
        make_packer, unpack, decode_checked = functions or compile_message(layout)
        self._nan_count = [0]
        #: :meth:`encode_into` as a plain function ``(values, counter, out)``: the generated
        #: code itself, for transmitters on the tick path (one call less per frame).
        self.pack: Packer = make_packer(self._nan_count)
        self._unpack: Unpacker = unpack
        #: :meth:`decode_checked_into` as a plain function ``(data, check, out) -> status``:
        #: the generated code itself, for receivers on the tick path (one call less per frame).
        self.decode_checked: CheckedUnpacker = decode_checked

    @property
    def nonfinite_count(self) -> int:
        """NaN values encoded (as the in-range value nearest 0) since construction."""
        return self._nan_count[0]

    def index(self, signal: str) -> int:
        """Position of a payload signal in :attr:`signals` (ProtocolError when absent)."""
        try:
            return self.signals.index(signal)
        except ValueError:
            raise ProtocolError(f"no payload signal {signal!r}", f"DBC message {self.name}") \
                from None

    # -- encode -----------------------------------------------------------------------------

    def encode_into(self, values: Sequence[float], counter: int, out: bytearray) -> None:
        """Pack physical ``values`` (in :attr:`signals` order) with ``counter`` into ``out``.

        Values are clamped to [min, max] and rounded half-to-even like cantools; ``out`` must
        be a bytearray of exactly :attr:`length` bytes; it is overwritten, counter nibble and CRC
        included.
        """
        self.pack(values, counter, out)

    def encode(self, values: Sequence[float], counter: int) -> bytearray:
        """A new frame payload; see :meth:`encode_into` (allocates: not for the tick path)."""
        out = FrameBuffer(self.length)
        self.encode_into(values, counter, out)
        return out

    # -- decode -----------------------------------------------------------------------------

    @staticmethod
    def counter_of(data: Bytes) -> int:
        """The E2E alive counter of a payload (low nibble of byte 1); -1 when too short."""
        return data[1] & 0x0F if len(data) >= 2 else -1

    def crc_ok(self, data: Bytes) -> bool:
        """True when the payload's length and profile 2 CRC are right."""
        return (len(data) == self.length
                and crc8_profile2(data, self.data_ids[data[1] & 0x0F]) == data[0])

    def decode_into(self, data: Bytes, out: list[float]) -> int:
        """Check length and CRC, unpack into ``out``, check ranges; returns an RxStatus.

        ``out`` needs room for :attr:`signals`; after BAD_LENGTH/BAD_CRC it is untouched, after
        OUT_OF_RANGE it holds the frame's values (for diagnostics, not for use). The counter is
        the caller's to check (:class:`~omr_fw.protocol.e2e.CounterCheck`, or
        :meth:`decode_checked_into`).
        """
        if len(data) != self.length:
            return _RX_BAD_LENGTH
        if crc8_profile2(data, self.data_ids[data[1] & 0x0F]) != data[0]:
            return _RX_BAD_CRC
        return self.unpack_into(data, out)

    def decode_checked_into(self, data: Bytes, check: CounterCheck, out: list[float]) -> int:
        """:meth:`decode_into` plus the counter check, in AUTOSAR's order.

        Length and CRC first (a corrupt frame must not move the counter), then the counter
        (``check.check``, a :class:`~omr_fw.protocol.e2e.CounterCheck`), then the values: an
        E2E-valid frame with an implausible value still advances the sequence.
        """
        return self.decode_checked(data, check, out)

    def unpack_into(self, data: Bytes, out: list[float]) -> int:
        """Unpack physical values without length or CRC checks; OK or OUT_OF_RANGE.

        ``data`` must have :attr:`length` bytes. Values are ``raw * factor + offset`` as
        cantools' ``decode(..., decode_choices=False)`` gives them (ints for factor-1 signals).
        """
        return self._unpack(data, out)

    def new_values(self) -> list[float]:
        """A value list of the right size (all zeros), for callers to preallocate."""
        return [0.0] * len(self.signals)

    def __repr__(self) -> str:
        return f"MessageCodec({self.name}, 0x{self.frame_id:03X}, {', '.join(self.signals)})"


def build_codecs(db: Any) -> dict[str, MessageCodec]:
    """A :class:`MessageCodec` per DBC message, by name; ProtocolError if any is unfit.

    Each message must be E2E profile 2 protected: CRC and counter signals where profile 2 puts
    them and an ``E2E_DataIDs`` attribute of 16 integers 0..255. A database loaded by
    :func:`~omr_fw.protocol.dbc.load_dbc` or :func:`~omr_fw.protocol.dbc.load_dbc_for` whose
    SHA-256 is the one :mod:`omr_fw.protocol.generated.omr_codec` was generated from (the
    shipped DBC) gets that module's functions; any other database gets functions compiled from
    the same generator at run time.
    """
    # Imported here, not at the top: `python -m omr_fw.protocol.codegen --write` imports this
    # module and must run when the generated file is missing or broken.
    from omr_fw.protocol.generated import omr_codec  # noqa: PLC0415

    generated = omr_codec.MESSAGES if dbc_sha256_of(db) == omr_codec.DBC_SHA256 else {}
    return {m.name: MessageCodec(m, generated.get(m.name)) for m in db.messages}


def choice_code(codec: MessageCodec, signal: str, name: str) -> int:
    """Raw value of value-table entry ``name`` of ``signal`` (ProtocolError when absent).

    Lets code say ``choice_code(c, "W1_Status", "Enabled")`` instead of restating the number.
    """
    choices = codec.choices[codec.index(signal)] or {}
    for code, label in choices.items():
        if label == name:
            return code
    raise ProtocolError(f"signal {signal} has no value {name!r}", f"DBC message {codec.name}")

