"""Loading the DBC (``dbc/omr.dbc``, shipped inside the package) and reading facts from it.

The DBC is the one source of truth for frame layout, IDs, cycle times, E2E data IDs and the
protocol version; code asks this module instead of restating them.
"""

from __future__ import annotations

import importlib.resources
from functools import lru_cache
from pathlib import Path
from typing import Any

import cantools

from omr_fw.config import SourceCycles
from omr_fw.errors import ProtocolError
from omr_fw.files import TEXT_FILE_CAP_BYTES, read_regular_file

#: The protocol version this firmware speaks (the DBC's ``OmrDbcVersion`` attribute).
SUPPORTED_DBC_VERSION = 1


def default_dbc_path() -> Path:
    """Path of the DBC shipped with the package."""
    return Path(str(importlib.resources.files("omr_fw") / "dbc" / "omr.dbc"))


@lru_cache(maxsize=4)
def load_dbc(path: str | None = None) -> Any:
    """Load and check a DBC (strict: overlapping signals or bad lengths are errors).

    Raises :class:`ProtocolError` naming the file when it cannot be read, is not a DBC, or speaks
    another protocol version.
    """
    p = str(path) if path is not None else str(default_dbc_path())
    try:
        data = read_regular_file(p, TEXT_FILE_CAP_BYTES, ProtocolError, "a DBC file")
    except ProtocolError as exc:
        if exc.what == "file not found":
            raise ProtocolError("DBC file not found", p) from None
        raise
    try:
        # cp1252: the encoding cantools' load_file reads a DBC file with.
        db = cantools.database.load_string(data.decode("cp1252"), database_format="dbc",
                                           strict=True)
    except RecursionError:
        raise ProtocolError("not a valid DBC (nested too deeply)", p) from None
    except Exception as exc:  # cantools raises many types for a malformed file
        raise ProtocolError(f"not a valid DBC ({_brief(exc)})", p) from None
    version = dbc_version(db)
    if version != SUPPORTED_DBC_VERSION:
        raise ProtocolError(
            f"DBC has OmrDbcVersion {version}, this firmware speaks {SUPPORTED_DBC_VERSION}", p)
    return db


def _brief(exc: Exception) -> str:
    text = str(exc).replace("\n", " ")
    return text if len(text) <= 200 else text[:197] + "..."


def dbc_version(db: Any) -> int | None:
    """The ``OmrDbcVersion`` attribute of the database, or None when absent."""
    attrs = getattr(db.dbc, "attributes", None) or {}
    attr = attrs.get("OmrDbcVersion")
    return int(attr.value) if attr is not None else None


def message(db: Any, name: str) -> Any:
    """A message by name, with a :class:`ProtocolError` when the DBC lacks it."""
    try:
        return db.get_message_by_name(name)
    except KeyError:
        raise ProtocolError(f"DBC has no message {name!r}", "DBC") from None


def cycle_time_s(db: Any, name: str) -> float | None:
    """``GenMsgCycleTime`` of a message in seconds; None for an event-driven message."""
    ms = message(db, name).cycle_time
    return None if not ms else ms / 1000.0


def source_cycles(db: Any) -> SourceCycles:
    """Cycle times of the pose and wheel-feedback frames the firmware watches."""
    pose = cycle_time_s(db, "PoseA")
    fb = cycle_time_s(db, "WheelFb1")
    if pose is None or fb is None:
        raise ProtocolError("PoseA and WheelFb1 need a GenMsgCycleTime", "DBC")
    return SourceCycles(pose_s=pose, feedback_s=fb)
