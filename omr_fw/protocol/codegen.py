"""Straight-line Python for one message's pack and unpack, generated from its signal layout.

Why generate code: the per-tick path packs two frames and unpacks six every control period, and a
loop over per-signal tuples pays the tuple unpacking, the branch on byte order and the generic
range test for every signal of every frame (~200 ns a signal on CPython 3.11). The layout is
known when the DBC is read, so :class:`~omr_fw.protocol.codec.MessageCodec` turns it once into a
function whose body has the shifts, masks and limits as constants, the way ``cantools
generate_c_source`` turns a DBC into C and ``dataclasses`` turns fields into an ``__init__``.

The functions compute exactly what the layout tuples describe (the module docstring of
:mod:`omr_fw.protocol.codec` says what that is); the codec's Hypothesis tests compare them with
cantools bit for bit. Only numbers and names produced here go into the source: no DBC text (a
signal name, a comment) is ever pasted into it, so a hostile DBC cannot inject code. Constants
are passed in the function's namespace, not printed, so every float is the DBC's float exactly.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from omr_fw.protocol.e2e import RxStatus, crc8_profile2, crc_table

#: (index, big endian?, shift, mask, physical min, physical max, NaN value, offset, factor)
EncField = tuple[int, bool, int, int, float, float, float, float, float]
#: (index, big endian?, shift, mask, sign bit, raw min, raw max, factor, offset, allowed raws)
DecField = tuple[int, bool, int, int, int, int, int, Any, Any, "frozenset[int] | None"]

Packer = Callable[[Sequence[float], int, bytearray], None]
Unpacker = Callable[[Any, list[float]], int]
CheckedUnpacker = Callable[[Any, Any, list[float]], int]


def _compile(name: str, lines: list[str], namespace: dict[str, Any], label: str) -> Any:
    """Compile one generated function; ``label`` names it in tracebacks."""
    code = compile("\n".join(lines) + "\n", f"<omr-fw codec {label}>", "exec")
    exec(code, namespace)  # noqa: S102 -- source built from integers and fixed text only
    return namespace[name]


def _crc_expr(byte_names: Sequence[str], data_id: str) -> str:
    """The profile 2 CRC of bytes 1..7 (``byte_names``) and the data ID, as one expression.

    Eight nested lookups in the 256-entry table ``T``, one byte per lookup on purpose: every
    index stays below 256, an integer CPython never allocates; a two-byte table (``(crc ^ a)
    << 8 | b``, half the lookups) builds a new integer per index and was slower per frame (303
    against 238 ns here, and about twice the instructions under callgrind).
    """
    expr = "0xFF"
    for name in (*byte_names, data_id):
        expr = f"T[{expr} ^ {name}]"
    return f"{expr} ^ 0xFF"


def _unpack_bytes_line(buf: str) -> str:
    """The line that unpacks an 8-byte ``buf`` into the locals :func:`_unpacked_byte` names."""
    return f"    {', '.join(_unpacked_byte(i) for i in range(8))} = {buf}"


def _crc8_line(data_id: str) -> str:
    """The CRC line of an 8-byte frame whose bytes :func:`_unpack_bytes_line` unpacked."""
    return f"    crc = {_crc_expr([_unpacked_byte(i) for i in range(1, 8)], data_id)}"


def _crc_lines(buf: str, length: int, data_id: str) -> list[str]:
    """Lines that leave the profile 2 CRC of ``buf`` (``length`` bytes) in ``crc``."""
    if length != 8:
        return [f"    crc = crc8_profile2({buf}, {data_id})"]
    return [_unpack_bytes_line(buf), _crc8_line(data_id)]


def build_packer(fields: Sequence[EncField], length: int, data_ids: Sequence[int],
                 label: str, nan_count: list[int]) -> Packer:
    """``pack(values, counter, out)``: clamp, scale, round, place, counter, CRC.

    Counts a NaN replaced by its in-range value in ``nan_count[0]``.
    """
    ns: dict[str, Any] = {"crc8_profile2": crc8_profile2, "T": crc_table(),
                          "IDS": tuple(data_ids), "NAN": nan_count}
    big_any = any(f[1] for f in fields)
    if not big_any and length == 8:
        return _build_bytewise_packer(fields, ns, label)
    lines = ["def pack(values, counter, out):",
             "    counter &= 0x0F",
             "    word = counter << 8"]
    if big_any:
        lines.append("    be_word = 0")
    for n, field in enumerate(fields):
        lines += _raw_lines(n, field, ns)
        target = "be_word" if field[1] else "word"
        lines.append(f"    {target} |= r{n} << {int(field[2])}")
    if big_any:
        lines.append(f"    word |= int.from_bytes(be_word.to_bytes({int(length)}, 'big'), "
                     f"'little')")
    lines.append(f"    out[0:{int(length)}] = word.to_bytes({int(length)}, 'little')")
    lines += _crc_lines("out", length, "IDS[counter]")
    lines.append("    out[0] = crc")
    packer: Packer = _compile("pack", lines, ns, label)
    return packer


def _raw_lines(n: int, field: EncField, ns: dict[str, Any]) -> list[str]:
    """Lines that leave signal ``n``'s raw bits (clamped, scaled, rounded, masked) in ``r{n}``."""
    idx, _big, _shift, mask, lo, hi, zero, offset, scale = field
    ns[f"LO{n}"], ns[f"HI{n}"], ns[f"Z{n}"] = lo, hi, zero
    ns[f"OF{n}"], ns[f"SC{n}"] = offset, scale
    # v - 0 is v for every float (and -0.0, and NaN), so a zero offset is left out.
    shifted = "v" if offset == 0 else f"(v - OF{n})"
    return [
        f"    v = values[{int(idx)}]",
        f"    if v < LO{n}:",
        f"        v = LO{n}",
        f"    elif v > HI{n}:",
        f"        v = HI{n}",
        "    elif v != v:",
        f"        v = Z{n}",
        "        NAN[0] += 1",
        f"    r{n} = round({shifted} / SC{n}) & {int(mask)}",
    ]


def _build_bytewise_packer(fields: Sequence[EncField], ns: dict[str, Any],
                           label: str) -> Packer:
    """The packer of an 8-byte all-Intel message, one byte at a time.

    Each payload byte is the OR of the parts of the signals (and the counter nibble) that fall
    in it, computed from each signal's raw value: small ints throughout, where placing the
    signals in one 64-bit word makes CPython shift and mask multi-digit ones. The CRC is then
    taken over those byte values before they are stored.
    """
    lines = ["def pack(values, counter, out):", "    counter &= 0x0F"]
    spans = [(f"r{n}", int(f[2]), int(f[3]).bit_length()) for n, f in enumerate(fields)]
    for n, field in enumerate(fields):
        lines += _raw_lines(n, field, ns)
    spans.append(("counter", 8, 4))
    for byte in range(1, 8):
        parts = []
        for name, start, bits in spans:
            lo_bit, hi_bit = max(start, 8 * byte), min(start + bits, 8 * byte + 8)
            if lo_bit >= hi_bit:
                continue
            down = 8 * byte - start
            part = (f"({name} >> {down})" if down > 0 else
                    f"({name} << {-down})" if down < 0 else name)
            if start + bits > 8 * byte + 8:     # the signal goes on past this byte
                part = f"({part} & 0xFF)"
            parts.append(part)
        lines.append(f"    b{byte} = {' | '.join(parts) if parts else '0'}")
    lines += [
        f"    out[0] = {_crc_expr([f'b{i}' for i in range(1, 8)], 'IDS[counter]')}",
        *(f"    out[{byte}] = b{byte}" for byte in range(1, 8)),
    ]
    packer: Packer = _compile("pack", lines, ns, label)
    return packer


def _raw_read(big: bool, shift: int, mask: int, byte: Callable[[int], str]) -> str:
    """The expression of one signal's raw bits (unsigned); ``byte(i)`` names byte ``i``.

    An Intel signal inside one byte, or one that starts and ends on byte boundaries, is read
    from the bytes: small ints, where shifting a 64-bit word makes multi-digit ones. Any
    other signal comes out of the payload's little- (Intel) or big-endian (Motorola) word.
    """
    length = mask.bit_length()
    first, last = shift // 8, (shift + length - 1) // 8
    if big:
        return f"(be_word >> {int(shift)}) & {int(mask)}"
    if first == last:
        inner = f"{byte(first)} >> {shift % 8}" if shift % 8 else byte(first)
        return inner if shift % 8 + length == 8 else f"({inner}) & {int(mask)}"
    if shift % 8 == 0 and length % 8 == 0:
        return " | ".join(byte(b) if b == first else f"({byte(b)} << {8 * (b - first)})"
                          for b in range(first, last + 1))
    return f"(word >> {int(shift)}) & {int(mask)}"


def _data_byte(i: int) -> str:
    return f"data[{i}]"


def _unpacked_byte(i: int) -> str:
    """Byte ``i`` as the local the CRC lines of an 8-byte frame unpacked it into."""
    return f"c{i}" if i else "_c0"


def _unpack_body(fields: Sequence[DecField], ns: dict[str, Any],
                 byte: Callable[[int], str] = _data_byte) -> list[str]:
    """Lines that unpack ``data`` into ``out`` and leave OK/OUT_OF_RANGE in ``status``.

    ``byte``: how byte ``i`` is read (``data[i]``, or the locals :func:`_crc_lines` made).
    """
    reads = [_raw_read(big, shift, mask, byte) for _, big, shift, mask, *_ in fields]
    lines = []
    if any(r.startswith("(word") for r in reads):
        lines.append("    word = int.from_bytes(data, 'little')")
    if any(r.startswith("(be_word") for r in reads):
        lines.append("    be_word = int.from_bytes(data, 'big')")
    lines.append("    status = OK")
    for n, (idx, _big, _shift, mask, sign_bit, raw_lo, raw_hi, scale, offset, allowed) \
            in enumerate(fields):
        lines.append(f"    raw = {reads[n]}")
        if sign_bit:
            lines += [f"    if raw & {int(sign_bit)}:",
                      f"        raw -= {int(sign_bit) << 1}"]
        if allowed is not None:
            ns[f"A{n}"] = allowed
            lines += [f"    if raw not in A{n}:",
                      "        status = OUT_OF_RANGE"]
        else:
            bit_lo = -int(sign_bit) if sign_bit else 0
            bit_hi = (int(sign_bit) - 1) if sign_bit else int(mask)
            tests = ([f"raw < {int(raw_lo)}"] if raw_lo > bit_lo else []) + \
                ([f"raw > {int(raw_hi)}"] if raw_hi < bit_hi else [])
            if tests:  # a range that is all the bits can hold cannot be left
                lines += [f"    if {' or '.join(tests)}:",
                          "        status = OUT_OF_RANGE"]
        if type(scale) is int and type(offset) is int and scale == 1 and offset == 0:
            lines.append(f"    out[{int(idx)}] = raw")
        elif offset == 0 and scale > 0:  # raw * scale is never -0.0 here: + 0 changes nothing
            ns[f"SC{n}"] = scale
            lines.append(f"    out[{int(idx)}] = raw * SC{n}")
        else:
            ns[f"SC{n}"], ns[f"OF{n}"] = scale, offset
            lines.append(f"    out[{int(idx)}] = raw * SC{n} + OF{n}")
    return lines


def build_unpacker(fields: Sequence[DecField], label: str) -> Unpacker:
    """``unpack(data, out)``: values into ``out``; OK or OUT_OF_RANGE (no length/CRC check)."""
    ns: dict[str, Any] = {"OK": RxStatus.OK, "OUT_OF_RANGE": RxStatus.OUT_OF_RANGE}
    lines = ["def unpack(data, out):", *_unpack_body(fields, ns), "    return status"]
    unpacker: Unpacker = _compile("unpack", lines, ns, label)
    return unpacker


def build_checked_unpacker(fields: Sequence[DecField], length: int, data_ids: Sequence[int],
                           label: str) -> CheckedUnpacker:
    """``decode(data, check, out)``: length, CRC, values, then ``check.check(counter)``.

    The order of :meth:`MessageCodec.decode_checked_into
    <omr_fw.protocol.codec.MessageCodec.decode_checked_into>`: a corrupt frame returns before
    the counter moves; an E2E-valid frame with an implausible value still advances it.
    """
    ns: dict[str, Any] = {"OK": RxStatus.OK, "OUT_OF_RANGE": RxStatus.OUT_OF_RANGE,
                          "BAD_CRC": RxStatus.BAD_CRC,
                          "BAD_LENGTH": RxStatus.BAD_LENGTH, "crc8_profile2": crc8_profile2,
                          "T": crc_table(), "IDS": tuple(data_ids)}
    if length == 8:     # the bytes once, as locals: counter, CRC and signals read them
        crc_check = [_unpack_bytes_line("data"), "    counter = c1 & 0x0F",
                     _crc8_line("IDS[counter]"), "    if crc != _c0:"]
    else:
        crc_check = ["    counter = data[1] & 0x0F", *_crc_lines("data", length, "IDS[counter]"),
                     "    if crc != data[0]:"]
    lines = ["def decode(data, check, out):",
             f"    if len(data) != {int(length)}:",
             "        return BAD_LENGTH",
             *crc_check,
             "        return BAD_CRC",
             *_unpack_body(fields, ns, _unpacked_byte if length == 8 else _data_byte),
             "    seq = check.check(counter)",
             "    return seq if seq else status"]
    decoder: CheckedUnpacker = _compile("decode", lines, ns, label)
    return decoder
