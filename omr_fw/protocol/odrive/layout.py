"""ODrive CAN Simple frame layouts: loading the shipped DBC and deriving ``struct`` packers from it.

CAN Simple signals are little-endian, byte-aligned integers and IEEE float32 values, so every
frame the firmware packs or unpacks in the loop is one precompiled :class:`struct.Struct`
derived here from the DBC message (the DBC stays the one source of the layout): a field per
byte-aligned signal of 8, 16 or 32 bits, pad bytes elsewhere. ``pack_into`` writes a
preallocated buffer and ``unpack_from`` reads a received one; neither builds a frame per tick.
Sub-byte signals (the heartbeat's flags) are not fields; a message that must be packed may have
none (:func:`derive_layout` with ``pack=True``).
"""

from __future__ import annotations

import importlib.resources
import struct
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import cantools

from omr_fw.errors import ProtocolError
from omr_fw.files import TEXT_FILE_CAP_BYTES, read_regular_file
from omr_fw.protocol.odrive.dbc_source import FIRMWARES, message_name

_INT_CODES = {8: "b", 16: "h", 32: "i"}


def odrive_dbc_file(firmware: str) -> str:
    """Path of the shipped DBC of firmware line ``firmware``."""
    return str(importlib.resources.files("omr_fw") / "dbc" / f"odrive-cansimple-{firmware}.dbc")


@lru_cache(maxsize=2)
def load_odrive_dbc(firmware: str) -> Any:
    """The shipped CAN Simple DBC of ``firmware`` ("0.6" or "0.5"), loaded strictly by cantools.

    ProtocolError naming the file when it cannot be read or parsed, or says it is for another
    firmware line (its ``CanSimpleFirmware`` attribute).
    """
    if firmware not in FIRMWARES:
        raise ProtocolError(f"no CAN Simple DBC for ODrive firmware {firmware!r} (known: "
                            f"{', '.join(FIRMWARES)})", "motors.odrive_firmware")
    path = odrive_dbc_file(firmware)
    data = read_regular_file(path, TEXT_FILE_CAP_BYTES, ProtocolError, "a DBC file")
    try:
        db: Any = cantools.database.load_string(data.decode("cp1252"), database_format="dbc",
                                                strict=True)
    except Exception as exc:  # cantools raises many types for a malformed file
        raise ProtocolError(f"not a valid DBC ({exc})", path) from None
    attr = db.dbc.attributes.get("CanSimpleFirmware") if db.dbc is not None else None
    if attr is None or attr.value != firmware:
        raise ProtocolError(f"not the CAN Simple DBC of firmware {firmware} (CanSimpleFirmware "
                            f"{None if attr is None else attr.value!r})", path)
    return db


@dataclass(frozen=True)
class Layout:
    """One message's frame: its ID, DLC, the struct of its byte-aligned fields and their names."""

    name: str
    frame_id: int
    length: int
    fmt: struct.Struct
    fields: tuple[str, ...]
    cycle_ms: int


def derive_layout(msg: Any, *, pack: bool = False) -> Layout:
    """The :class:`Layout` of cantools message ``msg``.

    ProtocolError for a layout struct cannot express (big-endian, scaled, overlapping, a float
    not 32 bits; with ``pack``, any sub-byte signal, which packing would zero).
    """
    where = f"DBC message {msg.name}"
    parts = ["<"]
    fields: list[str] = []
    at = 0
    for sig in sorted(msg.signals, key=lambda s: s.start):
        if sig.byte_order != "little_endian" or sig.scale != 1 or sig.offset != 0:
            raise ProtocolError(f"signal {sig.name} is not a little-endian raw value", where)
        aligned = sig.start % 8 == 0 and (sig.length in _INT_CODES or sig.is_float)
        if not aligned:
            if pack:
                raise ProtocolError(f"signal {sig.name} is not byte-aligned", where)
            continue
        if sig.is_float and sig.length != 32:
            raise ProtocolError(f"float signal {sig.name} is not 32 bits", where)
        start = sig.start // 8
        if start < at:
            raise ProtocolError(f"signal {sig.name} overlaps the one before", where)
        if start > at:
            parts.append(f"{start - at}x")
        code = "f" if sig.is_float else _INT_CODES[sig.length]
        parts.append(code if sig.is_signed or sig.is_float else code.upper())
        fields.append(sig.name)
        at = start + sig.length // 8
    if at > msg.length:
        raise ProtocolError(f"signals end at byte {at}, beyond the DLC {msg.length}", where)
    if at < msg.length:
        parts.append(f"{msg.length - at}x")
    return Layout(msg.name, msg.frame_id, msg.length, struct.Struct("".join(parts)),
                  tuple(fields), msg.cycle_time or 0)


def node_layout(db: Any, node_id: int, name: str, *, pack: bool = False) -> Layout:
    """The layout of message ``name`` (``Heartbeat``, ``Set_Input_Vel``, ...) of one node."""
    try:
        msg = db.get_message_by_name(message_name(node_id, name))
    except KeyError:
        raise ProtocolError(f"DBC has no message {message_name(node_id, name)!r}",
                            "DBC") from None
    return derive_layout(msg, pack=pack)
