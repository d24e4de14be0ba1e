"""Loading the DBC (``dbc/omr.dbc``, shipped inside the package) and reading facts from it.

The DBC is the one source of truth for frame layout, IDs, cycle times, E2E data IDs and the
protocol version; code asks this module instead of restating them.

**Identity.** The DBC in use is named by its SHA-256. The shipped file must hash to
:data:`SHIPPED_DBC_SHA256` (an edited ``dbc/omr.dbc`` inside an installed package is refused);
another DBC is used only when the configuration names it, ``[bus] dbc`` with the hash it must
have in ``[bus] dbc_sha256``. :func:`load_dbc_for` applies that rule and then the invariants of
:mod:`omr_fw.protocol.dbc_invariants` to whichever DBC it is; :func:`dbc_sha256_of` reads the
hash back from the loaded database (for start-up lines, the tables header, reports).
"""

from __future__ import annotations

import hashlib
import importlib.resources
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import cantools

from omr_fw.config import BusConfig, SourceCycles
from omr_fw.errors import ConfigError, ProtocolError
from omr_fw.files import TEXT_FILE_CAP_BYTES, read_regular_file

#: The protocol version this firmware speaks (the DBC's ``OmrDbcVersion`` attribute).
SUPPORTED_DBC_VERSION = 4
#: SHA-256 of the shipped ``dbc/omr.dbc``: a protocol change updates it in the same commit.
SHIPPED_DBC_SHA256 = "3c6697a3219294710c77b767d5de15fbd40842e523b25d7a74c71247ed3cd2cd"
_SHA256_HEX = re.compile(r"[0-9a-f]{64}")
#: Attribute of a loaded database that carries its :class:`DbcIdentity`.
_IDENTITY_ATTR = "omr_identity"


def default_dbc_path() -> Path:
    """Path of the DBC shipped with the package."""
    return Path(str(importlib.resources.files("omr_fw") / "dbc" / "omr.dbc"))


@dataclass(frozen=True)
class DbcIdentity:
    """Which DBC is in use: its file, its SHA-256 (hex), whether it is the shipped one."""

    path: str
    sha256: str
    shipped: bool

    def describe(self) -> str:
        """For start-up lines: the hash and where the file came from."""
        origin = "the shipped DBC" if self.shipped else "named in [bus] dbc"
        return f"sha256 {self.sha256} ({origin}: {self.path})"


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes; ProtocolError naming the file when it cannot be read.

    Read as every DBC is (:func:`omr_fw.files.read_regular_file`): a FIFO or a device named as
    the DBC is refused, not read forever.
    """
    data = read_regular_file(str(path), TEXT_FILE_CAP_BYTES, ProtocolError, "a DBC file")
    return hashlib.sha256(data).hexdigest()


def dbc_identity(bus: BusConfig) -> DbcIdentity:
    """The DBC ``[bus]`` selects, its hash checked: the shipped one, or the one it names.

    ConfigError for a named DBC without a well-formed ``dbc_sha256``; ProtocolError when a
    file's hash is not the one expected (naming both hashes and the file).
    """
    want = bus.dbc_sha256.strip().lower()
    if want and not _SHA256_HEX.fullmatch(want):
        raise ConfigError(f"must be 64 hex digits (a SHA-256), got {bus.dbc_sha256!r}",
                          "bus.dbc_sha256")
    if not bus.dbc:
        path = str(default_dbc_path())
        got = file_sha256(path)
        if got != SHIPPED_DBC_SHA256 and not (want and got == want):
            raise ProtocolError(
                f"the shipped DBC was modified (sha256 {got}, this omr-fw ships "
                f"{SHIPPED_DBC_SHA256}): reinstall omr-fw, or copy the file elsewhere and name "
                f"it in [bus] dbc with its dbc_sha256", path)
        if want and want != got:
            raise ProtocolError(f"sha256 {got}, [bus] dbc_sha256 expects {want}", path)
        return DbcIdentity(path, got, shipped=got == SHIPPED_DBC_SHA256)
    got = file_sha256(bus.dbc)
    if not want:
        raise ConfigError(f"a DBC other than the shipped one needs its SHA-256 in "
                          f"[bus] dbc_sha256 (this file's is {got})", "bus.dbc_sha256")
    if got != want:
        raise ProtocolError(f"sha256 {got}, [bus] dbc_sha256 expects {want}", bus.dbc)
    return DbcIdentity(bus.dbc, got, shipped=got == SHIPPED_DBC_SHA256)


def load_dbc_for(bus: BusConfig) -> Any:
    """The DBC of ``[bus]`` (see :func:`dbc_identity`), loaded and its invariants checked."""
    from omr_fw.protocol.dbc_invariants import check_dbc  # noqa: PLC0415 (imports e2e)

    ident = dbc_identity(bus)
    db = _load_identified(ident)
    check_dbc(db, load_dbc(), ident.path)
    return db


@lru_cache(maxsize=4)
def _load_identified(ident: DbcIdentity) -> Any:
    """The database of one file content (cached by path and hash: an edited file reloads)."""
    db = load_dbc.__wrapped__(ident.path)
    setattr(db, _IDENTITY_ATTR, ident)
    return db


def dbc_sha256_of(db: Any) -> str | None:
    """The SHA-256 of a database loaded by :func:`load_dbc_for` or :func:`load_dbc` ()."""
    ident = getattr(db, _IDENTITY_ATTR, None)
    return ident.sha256 if isinstance(ident, DbcIdentity) else None


def dbc_identity_of(db: Any) -> DbcIdentity | None:
    """The :class:`DbcIdentity` a loaded database carries (None for other databases)."""
    ident = getattr(db, _IDENTITY_ATTR, None)
    return ident if isinstance(ident, DbcIdentity) else None


@lru_cache(maxsize=4)
def load_dbc(path: str | None = None) -> Any:
    """Load and check a DBC (strict: overlapping signals or bad lengths are errors).

    Without ``path`` the shipped DBC, refused when its hash is not :data:`SHIPPED_DBC_SHA256`.
    Raises :class:`ProtocolError` naming the file when it cannot be read, is not a DBC, or speaks
    another protocol version. A ``path`` is loaded as it is; :func:`load_dbc_for` is the loader
    that checks a configured DBC's hash and invariants.
    """
    ident = dbc_identity(BusConfig()) if path is None else None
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
    if ident is not None:
        setattr(db, _IDENTITY_ATTR, ident)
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
