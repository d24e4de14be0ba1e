"""Straight-line Python source for each message's pack and unpack, written from its layout.

Why generate code: the per-tick path packs two frames and unpacks six every control period, and a
loop over per-signal tuples pays the tuple unpacking, the branch on byte order and the generic
range test for every signal of every frame (~200 ns a signal on CPython 3.11). The layout is
known when the DBC is read, so this module turns it into functions whose bodies have the
shifts, masks and limits as literals, the way ``cantools generate_c_source`` turns a DBC into C.

**Two uses of one text.** For the shipped DBC the source is checked in as
:mod:`omr_fw.protocol.generated.omr_codec` (readable, typed, linted, with a line for every
traceback), and :func:`~omr_fw.protocol.codec.build_codecs` uses it when the loaded DBC's SHA-256
is the one that module was generated from. For any other DBC (one named in ``[bus] dbc``, the
synthetic DBCs of the tests) :func:`compile_message` compiles the same text at run time and
registers it with :mod:`linecache`, so its tracebacks show their lines too. Regenerate the
checked-in module after changing the DBC or this generator::

    python -m omr_fw.protocol.codegen --write     # rewrite omr_fw/protocol/generated/omr_codec.py
    python -m omr_fw.protocol.codegen --check     # exit 1 when the checked-in module is stale

``tests/firmware/protocol/test_codegen.py`` regenerates the module in memory and fails on any
difference.

The functions compute exactly what the layout tuples describe (the module docstring of
:mod:`omr_fw.protocol.codec` says what that is); the codec's Hypothesis tests compare them with
cantools bit for bit. Numbers are printed with ``repr``, which reads back as the same float, so
every limit and factor is the DBC's float exactly. DBC text reaches the source only through
:func:`_identifier` (letters, digits, ``_``) and :func:`_doc_text` (a fixed set of harmless
characters inside docstrings), so a hostile DBC cannot inject code.
"""

from __future__ import annotations

import argparse
import hashlib
import keyword
import linecache
import math
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from omr_fw.protocol.e2e import CounterCheck

Bytes = bytes | bytearray | memoryview
#: (index, big endian?, shift, mask, physical min, physical max, NaN value, offset, factor)
EncField = tuple[int, bool, int, int, float, float, float, float, float]
#: (index, big endian?, shift, mask, sign bit, raw min, raw max, factor, offset, allowed raws)
DecField = tuple[int, bool, int, int, int, int, int, Any, Any, "frozenset[int] | None"]

Packer = Callable[[Sequence[float], int, bytearray], None]
#: Makes a message's packer around the list whose item 0 counts the NaNs it replaced.
PackerFactory = Callable[[list[int]], Packer]
Unpacker = Callable[[Bytes, list[float]], int]
CheckedUnpacker = Callable[[Bytes, CounterCheck, list[float]], int]
#: What the source of one message defines: packer factory, unpacker, checked decoder.
MessageFunctions = tuple[PackerFactory, Unpacker, CheckedUnpacker]

#: The checked-in module for the shipped DBC, and the command that rewrites it.
GENERATED_PATH = Path(__file__).resolve().parent / "generated" / "omr_codec.py"
GENERATED_MODULE = "omr_fw.protocol.generated.omr_codec"
WRITE_COMMAND = "python -m omr_fw.protocol.codegen --write"
_LINE_LIMIT = 100
_DOC_CHARS = re.compile(r"[^A-Za-z0-9 _%/.,:;+\-()\[\]<>=*°µ]")


class SignalDoc(NamedTuple):
    """What a docstring says about one payload signal (DBC start bit, as the DBC numbers it)."""

    name: str
    unit: str
    start: int
    length: int
    big: bool
    signed: bool


@dataclass(frozen=True)
class MessageLayout:
    """Everything the source of one message is written from (see :mod:`omr_fw.protocol.codec`)."""

    name: str
    frame_id: int
    length: int
    data_ids: tuple[int, ...]
    enc: tuple[EncField, ...]
    dec: tuple[DecField, ...]
    docs: tuple[SignalDoc, ...]


# -- text helpers -----------------------------------------------------------------------------


def _identifier(name: str) -> str:
    """A lower-case Python identifier for a message name (``MotorCmdA`` -> ``motor_cmd_a``)."""
    snake = re.sub(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", "_", name).lower()
    snake = re.sub(r"[^a-z0-9_]+", "_", snake).strip("_") or "message"
    return f"m_{snake}" if snake[0].isdigit() or keyword.iskeyword(snake) else snake


def _doc_text(text: str) -> str:
    """DBC text as it may appear in a docstring: any other character becomes ``?``."""
    return _DOC_CHARS.sub("?", text)


def _num(x: float) -> str:
    """A literal that reads back as ``x`` exactly (ints stay ints, floats stay floats)."""
    if type(x) is int:
        return str(x)
    value = float(x)
    if not math.isfinite(value):
        raise ValueError(f"cannot write the non-finite constant {value}")
    return repr(value)


def _minus(x: float) -> str:
    """``- x`` as the right side of a subtraction: ``a - x`` is ``a + (-x)`` bit for bit."""
    text = _num(x)
    return f"+ {text[1:]}" if text.startswith("-") else f"- {text}"


def _plus(x: float) -> str:
    """``+ x`` as the right side of an addition, a negative ``x`` written as a subtraction."""
    text = _num(x)
    return f"- {text[1:]}" if text.startswith("-") else f"+ {text}"


def _fit(line: str, indent: str, split_at: str) -> list[str]:
    """``line``, broken before its last ``split_at`` when it is longer than the line limit."""
    if len(line) <= _LINE_LIMIT or split_at not in line:
        return [line]
    head, tail = line.rsplit(split_at, 1)
    return [head, f"{indent}{split_at.lstrip()}{tail}"]   # an operator leads the new line


def _tuple_lines(target: str, items: str) -> list[str]:
    """``target = (items)``, the items on a line of their own when one line is too long."""
    line = f"{target} = ({items})"
    return [line] if len(line) <= _LINE_LIMIT else [f"{target} = (", f"    {items},", ")"]


def _data_ids_name(layout: MessageLayout) -> str:
    return f"{_identifier(layout.name).upper()}_DATA_IDS"


# -- the CRC ----------------------------------------------------------------------------------


def _crc_expr(byte_names: Sequence[str], data_id: str) -> str:
    """The profile 2 CRC of bytes 1..7 (``byte_names``) and the data ID, as one expression.

    Eight nested lookups in the 256-entry table ``_T``, one byte per lookup on purpose: every
    index stays below 256, an integer CPython never allocates; a two-byte table (``(crc ^ a)
    << 8 | b``, half the lookups) builds a new integer per index and costs more per frame.
    """
    expr = "0xFF"
    for name in (*byte_names, data_id):
        expr = f"_T[{expr} ^ {name}]"
    return f"{expr} ^ 0xFF"


def _unpacked_byte(i: int) -> str:
    """Byte ``i`` as the local the lines of an 8-byte frame unpacked it into."""
    return f"c{i}"


def _data_byte(i: int) -> str:
    return f"data[{i}]"


def _unpack_bytes_line(buf: str, ind: str) -> str:
    """The line that unpacks an 8-byte ``buf`` into the locals :func:`_unpacked_byte` names."""
    return f"{ind}{', '.join(_unpacked_byte(i) for i in range(8))} = {buf}"


def _crc_lines(buf: str, length: int, data_id: str, ind: str, target: str = "crc") -> list[str]:
    """Lines that leave the profile 2 CRC of ``buf`` (``length`` bytes) in ``target``."""
    if length != 8:
        return [f"{ind}{target} = crc8_profile2({buf}, {data_id})"]
    expr = _crc_expr([_unpacked_byte(i) for i in range(1, 8)], data_id)
    return [_unpack_bytes_line(buf, ind), *_fit(f"{ind}{target} = {expr}", ind + "    ",
                                                f" ^ {data_id}]")]


# -- pack -------------------------------------------------------------------------------------


def _raw_lines(n: int, field: EncField, ind: str) -> list[str]:
    """Lines that leave signal ``n``'s raw bits (clamped, scaled, rounded, masked) in ``r{n}``."""
    idx, _big, _shift, mask, lo, hi, zero, offset, scale = field
    # v - 0 is v for every float (and -0.0, and NaN), so a zero offset is left out.
    shifted = "v" if offset == 0 else f"(v {_minus(offset)})"
    return [
        f"{ind}v = values[{int(idx)}]",
        f"{ind}if v < {_num(lo)}:",
        f"{ind}    v = {_num(lo)}",
        f"{ind}elif v > {_num(hi)}:",
        f"{ind}    v = {_num(hi)}",
        f"{ind}elif v != v:",
        f"{ind}    v = {_num(zero)}",
        f"{ind}    nan_count[0] += 1",
        f"{ind}r{n} = round({shifted} / {_num(scale)}) & {int(mask)}",
    ]


def _pack_lines(layout: MessageLayout, ind: str) -> list[str]:
    """The body of ``pack(values, counter, out)``: clamp, scale, round, place, counter, CRC."""
    fields, length = layout.enc, layout.length
    data_id = f"{_data_ids_name(layout)}[counter]"
    if not any(f[1] for f in fields) and length == 8:
        return _bytewise_pack_lines(layout, data_id, ind)
    big_any = any(f[1] for f in fields)
    lines = [f"{ind}counter &= 0x0F", f"{ind}word = counter << 8"]
    if big_any:
        lines.append(f"{ind}be_word = 0")
    for n, field in enumerate(fields):
        lines += _raw_lines(n, field, ind)
        target = "be_word" if field[1] else "word"
        lines.append(f"{ind}{target} |= r{n} << {int(field[2])}")
    if big_any:
        lines.append(f"{ind}word |= int.from_bytes(be_word.to_bytes({int(length)}, 'big'), "
                     f"'little')")
    lines.append(f"{ind}out[0:{int(length)}] = word.to_bytes({int(length)}, 'little')")
    lines += _crc_lines("out", length, data_id, ind)
    lines.append(f"{ind}out[0] = crc")
    return lines


def _bytewise_pack_lines(layout: MessageLayout, data_id: str, ind: str) -> list[str]:
    """The packer body of an 8-byte all-Intel message, one byte at a time.

    Each payload byte is the OR of the parts of the signals (and the counter nibble) that fall
    in it, computed from each signal's raw value: small ints throughout, where placing the
    signals in one 64-bit word makes CPython shift and mask multi-digit ones. The CRC is then
    taken over those byte values before they are stored.
    """
    fields = layout.enc
    lines = [f"{ind}counter &= 0x0F"]
    spans = [(f"r{n}", int(f[2]), int(f[3]).bit_length()) for n, f in enumerate(fields)]
    for n, field in enumerate(fields):
        lines += _raw_lines(n, field, ind)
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
        lines.append(f"{ind}b{byte} = {' | '.join(parts) if parts else '0'}")
    crc = _crc_expr([f"b{i}" for i in range(1, 8)], data_id)
    lines += _fit(f"{ind}out[0] = {crc}", ind + "    ", f" ^ {data_id}]")
    lines += [f"{ind}out[{byte}] = b{byte}" for byte in range(1, 8)]
    return lines


# -- unpack -----------------------------------------------------------------------------------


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


def _unpack_lines(fields: Sequence[DecField], ind: str,
                  byte: Callable[[int], str] = _data_byte) -> list[str]:
    """Lines that unpack ``data`` into ``out`` and leave OK/OUT_OF_RANGE in ``status``.

    ``byte``: how byte ``i`` is read (``data[i]``, or the locals :func:`_crc_lines` made).
    """
    reads = [_raw_read(big, shift, mask, byte) for _, big, shift, mask, *_ in fields]
    lines = []
    if any(r.startswith("(word") for r in reads):
        lines.append(f"{ind}word = int.from_bytes(data, 'little')")
    if any(r.startswith("(be_word") for r in reads):
        lines.append(f"{ind}be_word = int.from_bytes(data, 'big')")
    lines.append(f"{ind}status = _OK")
    for n, (idx, _big, _shift, mask, sign_bit, raw_lo, raw_hi, scale, offset, allowed) \
            in enumerate(fields):
        lines.append(f"{ind}raw = {reads[n]}")
        if sign_bit:
            lines += [f"{ind}if raw & {int(sign_bit)}:",
                      f"{ind}    raw -= {int(sign_bit) << 1}"]
        if allowed is not None:
            # A set display of constants after ``in`` compiles to one frozenset constant.
            members = ", ".join(str(int(a)) for a in sorted(allowed))
            lines += [f"{ind}if raw not in {{{members}}}:",
                      f"{ind}    status = _OUT_OF_RANGE"]
        else:
            bit_lo = -int(sign_bit) if sign_bit else 0
            bit_hi = (int(sign_bit) - 1) if sign_bit else int(mask)
            tests = ([f"raw < {int(raw_lo)}"] if raw_lo > bit_lo else []) + \
                ([f"raw > {int(raw_hi)}"] if raw_hi < bit_hi else [])
            if tests:  # a range that is all the bits can hold cannot be left
                lines += [f"{ind}if {' or '.join(tests)}:",
                          f"{ind}    status = _OUT_OF_RANGE"]
        if type(scale) is int and type(offset) is int and scale == 1 and offset == 0:
            lines.append(f"{ind}out[{int(idx)}] = raw")
        elif offset == 0 and scale > 0:  # raw * scale is never -0.0 here: + 0 changes nothing
            lines.append(f"{ind}out[{int(idx)}] = raw * {_num(scale)}")
        else:
            lines.append(f"{ind}out[{int(idx)}] = raw * {_num(scale)} {_plus(offset)}")
    return lines


def _checked_lines(layout: MessageLayout, ind: str) -> list[str]:
    """The body of ``decode(data, check, out)``: length, CRC, values, then the counter.

    The order of :meth:`MessageCodec.decode_checked_into
    <omr_fw.protocol.codec.MessageCodec.decode_checked_into>`: a corrupt frame returns before
    the counter moves; an E2E-valid frame with an implausible value still advances it.
    """
    length = layout.length
    data_id = f"{_data_ids_name(layout)}[counter]"
    if length == 8:     # the bytes once, as locals: counter, CRC and signals read them
        crc_check = [_unpack_bytes_line("data", ind), f"{ind}counter = c1 & 0x0F",
                     *_crc_lines("data", length, data_id, ind)[1:], f"{ind}if crc != c0:"]
    else:
        crc_check = [f"{ind}counter = data[1] & 0x0F",
                     *_crc_lines("data", length, data_id, ind), f"{ind}if crc != data[0]:"]
    return [f"{ind}if len(data) != {int(length)}:",
            f"{ind}    return _BAD_LENGTH",
            *crc_check,
            f"{ind}    return _BAD_CRC",
            *_unpack_lines(layout.dec, ind, _unpacked_byte if length == 8 else _data_byte),
            f"{ind}seq = check.check(counter)",
            f"{ind}return seq if seq else status"]


# -- docstrings -------------------------------------------------------------------------------


def _signal_lines(layout: MessageLayout, ind: str, what: str) -> list[str]:
    """One docstring line per payload signal: slot, name, unit, bits, scale, offset, range."""
    lines = []
    for doc, enc, dec in zip(layout.docs, layout.enc, layout.dec, strict=True):
        unit = f" [{_doc_text(doc.unit)}]" if doc.unit else ""
        order = "Motorola" if doc.big else "Intel"
        sign = "signed" if doc.signed else "unsigned"
        allowed = dec[9]
        span = f"[{_num(enc[4])}, {_num(enc[5])}]"
        table = ("" if allowed is None else
                 f"value table {{{', '.join(str(a) for a in sorted(allowed))}}}")
        bits = f"{doc.start}|{doc.length} {order} {sign}"
        head = f"{ind}- ``{what}[{enc[0]}]`` {_doc_text(doc.name)}{unit}: {bits},"
        tail = f"scale {_num(enc[8])}, offset {_num(enc[7])}, {span}"
        if table:
            tail += f", {table}"
        one = f"{head} {tail}"
        if len(one) <= _LINE_LIMIT:
            lines.append(one)
        elif len(f"{ind}  {tail}") <= _LINE_LIMIT or not table:
            lines += [head, f"{ind}  {tail}"]
        else:   # a long value table gets a line of its own
            lines += [head, f"{ind}  {tail[:-len(table) - 2]},", f"{ind}  {table}"]
    return lines


def _title(layout: MessageLayout) -> str:
    return (f"{_doc_text(layout.name)} (0x{layout.frame_id:03X}, {layout.length} bytes, "
            f"E2E profile 2)")


def message_source(layout: MessageLayout) -> str:
    """The source of one message: its data IDs, packer factory, unpacker and checked decoder.

    It runs after :func:`prelude_source` (imports and the shared constants).
    """
    ident = _identifier(layout.name)
    ids = _data_ids_name(layout)
    n_bytes = f"{layout.length} bytes"
    id_list = ", ".join(str(int(i)) for i in layout.data_ids)
    lines = [
        "",
        "",
        f"#: E2E data ID of each counter value of {_doc_text(layout.name)}.",
        *_tuple_lines(f"{ids}: Final", id_list),
        "",
        "",
        f"def {ident}_packer(nan_count: list[int]) -> Packer:",
        f'    """The packer of {_title(layout)}: ``pack(values, counter, out)``.',
        "",
        "    ``values`` (physical, in this order) are clamped to their ranges, scaled, rounded",
        "    half to even and placed; then the counter nibble and the CRC. A NaN is sent as the",
        "    in-range value nearest 0 and counted in ``nan_count[0]``.",
        "",
        *_signal_lines(layout, "    ", "values"),
        '    """',
        "",
        "    def pack(values: Sequence[float], counter: int, out: bytearray) -> None:",
        *_pack_lines(layout, "        "),
        "",
        "    return pack",
        "",
        "",
        f"def unpack_{ident}(data: Bytes, out: list[float]) -> int:",
        f'    """The values of a {_title(layout)} payload, into ``out``.',
        "",
        "    Returns OK, or OUT_OF_RANGE when a value lies outside its range or value table. No",
        f"    length or CRC check (:func:`decode_{ident}` has them): ``data`` has the {n_bytes}.",
        "",
        *_signal_lines(layout, "    ", "out"),
        '    """',
        *_unpack_lines(layout.dec, "    "),
        "    return status",
        "",
        "",
        f"def decode_{ident}(data: Bytes, check: CounterCheck, out: list[float]) -> int:",
        f'    """A received {_title(layout)} frame: length, CRC, values, counter.',
        "",
        "    BAD_LENGTH and BAD_CRC return before ``check`` sees the counter; otherwise the values",
        f"    are those of :func:`unpack_{ident}` and the result is the counter check's rejection,",
        "    else OK or OUT_OF_RANGE.",
        '    """',
        *_checked_lines(layout, "    "),
    ]
    return "\n".join(lines) + "\n"


def prelude_source() -> str:
    """Imports and the constants every message's functions read."""
    return '''from __future__ import annotations

from collections.abc import Sequence
from typing import Final

from omr_fw.protocol.codegen import Bytes, MessageFunctions, Packer
from omr_fw.protocol.e2e import CounterCheck, RxStatus, crc8_profile2, crc_table

#: CRC-8 (polynomial 0x2F) of every byte value, indexed by byte.
_T: Final = crc_table()
# RxStatus members as module globals: a class-attribute read per frame costs more.
_OK: Final = RxStatus.OK
_OUT_OF_RANGE: Final = RxStatus.OUT_OF_RANGE
_BAD_LENGTH: Final = RxStatus.BAD_LENGTH
_BAD_CRC: Final = RxStatus.BAD_CRC
'''


def module_source(layouts: Sequence[MessageLayout], dbc_name: str, dbc_sha256: str) -> str:
    """The whole checked-in module: header, prelude, every message, the table by name."""
    names = [layout.name for layout in layouts]
    if not all(name.isascii() and name.isidentifier() for name in names):
        raise ValueError("a message name is not an identifier: " + ", ".join(names))
    if not re.fullmatch(r"[0-9a-f]{64}", dbc_sha256):
        raise ValueError(f"not a SHA-256: {dbc_sha256!r}")
    idents = [_identifier(name) for name in names]
    if len(set(idents)) != len(idents):
        raise ValueError("two messages map to the same function names: " + ", ".join(idents))
    crc_unused = all(layout.length == 8 for layout in layouts)
    prelude = prelude_source()
    if crc_unused:   # every CRC is the inline table form: the general function is not called
        prelude = prelude.replace("CounterCheck, RxStatus, crc8_profile2, crc_table",
                                  "CounterCheck, RxStatus, crc_table")
    header = f'''"""Pack, unpack and checked decode of every message of {dbc_name}, straight-line.

Generated by ``{WRITE_COMMAND}`` from {dbc_name}, sha256
{dbc_sha256}; do not edit: change the DBC or
:mod:`omr_fw.protocol.codegen` and regenerate. ``tests/firmware/protocol/test_codegen.py`` fails
when this file is not what the generator writes. :func:`omr_fw.protocol.codec.build_codecs` uses it
for a DBC with this SHA-256; :data:`MESSAGES` holds each message's functions by name.
"""

'''
    table = ["", "", "#: Per message name: (packer factory, unpacker, checked decoder).",
             "MESSAGES: Final[dict[str, MessageFunctions]] = {"]
    table += [f'    "{layout.name}": ({ident}_packer, unpack_{ident}, decode_{ident}),'
              for layout, ident in zip(layouts, idents, strict=True)]
    table.append("}")
    return (header + prelude + f"\n#: SHA-256 of the DBC this module was generated from.\n"
            f'DBC_SHA256: Final = "{dbc_sha256}"\n'
            + "".join(message_source(layout) for layout in layouts) + "\n".join(table) + "\n")


def compile_message(layout: MessageLayout) -> MessageFunctions:
    """The functions of one message, compiled from :func:`message_source` at run time.

    The source is registered with :mod:`linecache` under a name that says which message it is,
    so a traceback through it shows the line that raised.
    """
    source = prelude_source() + message_source(layout)
    digest = hashlib.sha256(source.encode()).hexdigest()[:12]
    filename = f"<omr-fw codec {_identifier(layout.name)} 0x{layout.frame_id:03X} {digest}>"
    linecache.cache[filename] = (len(source), None, source.splitlines(keepends=True), filename)
    namespace: dict[str, Any] = {"__name__": f"omr_fw.protocol.codegen.<{filename}>"}
    exec(compile(source, filename, "exec"), namespace)  # noqa: S102 -- see the module docstring
    ident = _identifier(layout.name)
    return (namespace[f"{ident}_packer"], namespace[f"unpack_{ident}"],
            namespace[f"decode_{ident}"])


# -- the command ------------------------------------------------------------------------------


def shipped_source() -> str:
    """The module the generator writes for the shipped DBC (hash-checked on loading)."""
    from omr_fw.protocol.codec import message_layout  # noqa: PLC0415 (codec imports this module)
    from omr_fw.protocol.dbc import SHIPPED_DBC_SHA256, load_dbc  # noqa: PLC0415 (same)

    db = load_dbc()
    return module_source([message_layout(m) for m in db.messages], "dbc/omr.dbc",
                         SHIPPED_DBC_SHA256)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m omr_fw.protocol.codegen``: print, ``--write`` or ``--check`` the module."""
    p = argparse.ArgumentParser(
        prog="python -m omr_fw.protocol.codegen",
        description="The codec module generated from the shipped DBC (dbc/omr.dbc).")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help="write it to --output")
    mode.add_argument("--check", action="store_true",
                      help="exit 1 when --output differs from what would be written")
    p.add_argument("--output", type=Path, default=GENERATED_PATH,
                   help="the module file (default: the checked-in one)")
    args = p.parse_args(argv)
    from omr_fw.errors import OmrError  # noqa: PLC0415 (only the command needs it)

    try:
        source = shipped_source()
    except OmrError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2
    out: Path = args.output
    if args.write:
        try:
            out.write_text(source, encoding="utf-8")
        except OSError as exc:
            sys.stderr.write(f"error: {out}: cannot write ({exc.strerror or exc})\n")
            return 2
        return 0
    if args.check:
        try:
            current = out.read_text(encoding="utf-8")
        except OSError as exc:
            sys.stderr.write(f"error: {out}: cannot read ({exc.strerror or exc}); "
                             f"run `{WRITE_COMMAND}`\n")
            return 1
        if current != source:
            sys.stderr.write(f"error: {out} is not what the generator writes for dbc/omr.dbc: "
                             f"run `{WRITE_COMMAND}`\n")
            return 1
        return 0
    sys.stdout.write(source)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
