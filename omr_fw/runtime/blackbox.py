"""A black-box recorder: the last N seconds of inputs, state and outputs, one row per tick.

Preallocated at start-up (one ``array('d')`` of ``capacity × len(FIELDS)`` slots, a row per
tick), so recording a tick is one slice assignment into existing slots and allocates nothing.
A row is filled by name: each field has a slot index (:data:`SLOT`, and module constants for the
tick path) derived from :data:`FIELDS`, so the CSV header and the values under it cannot drift
apart when a field is added or moved.

The ring is written to CSV (or to MCAP for Foxglove when the name ends in ``.mcap``:
:mod:`omr_fw.telemetry.blackbox_mcap`, imported only then), oldest row first, on each fault and
on exit, each to a file of its
own (:class:`DumpNames`): a fault dump is never overwritten by a later fault or by the exit
dump, so the seconds before an incident are kept whatever happened after. Files are created
with ``O_CREAT | O_EXCL | O_NOFOLLOW``: an existing file or a planted symlink at the name is
never written through (the next free name ``-1``, ``-2``, ... is taken instead), and
:func:`check_writable` says at start-up when nothing could be written at all.
"""

from __future__ import annotations

import math
import os
from array import array
from dataclasses import dataclass
from pathlib import Path

#: Recorded fields, in CSV column order.
FIELDS = (
    "tick", "state", "fault", "row", "x_m", "y_m", "phi_rad", "pose_age_ticks",
    "fb_w1_rad_s", "fb_w2_rad_s", "fb_w3_rad_s", "fb_w4_rad_s",
    "e_xr_m", "e_yr_m", "e_phi_rad",
    "cmd_w1_rad_s", "cmd_w2_rad_s", "cmd_w3_rad_s", "cmd_w4_rad_s", "enabled", "rx_rejected",
)
#: Slot index of each field in a row.
SLOT: dict[str, int] = {name: i for i, name in enumerate(FIELDS)}

# The tick path's slot indices, by name (module constants: a dict lookup per field per tick
# would cost more than the copy itself).
TICK = SLOT["tick"]
STATE = SLOT["state"]
FAULT = SLOT["fault"]
ROW = SLOT["row"]
X_M = SLOT["x_m"]
Y_M = SLOT["y_m"]
PHI_RAD = SLOT["phi_rad"]
POSE_AGE_TICKS = SLOT["pose_age_ticks"]
FB_W1 = SLOT["fb_w1_rad_s"]
FB_W2 = SLOT["fb_w2_rad_s"]
FB_W3 = SLOT["fb_w3_rad_s"]
FB_W4 = SLOT["fb_w4_rad_s"]
E_XR_M = SLOT["e_xr_m"]
E_YR_M = SLOT["e_yr_m"]
E_PHI_RAD = SLOT["e_phi_rad"]
CMD_W1 = SLOT["cmd_w1_rad_s"]
CMD_W2 = SLOT["cmd_w2_rad_s"]
CMD_W3 = SLOT["cmd_w3_rad_s"]
CMD_W4 = SLOT["cmd_w4_rad_s"]
ENABLED = SLOT["enabled"]
RX_REJECTED = SLOT["rx_rejected"]

#: Flags of every black-box file: a new file, never through a symlink.
_OPEN_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
#: Other names tried when a dump's name is taken.
_MAX_SUFFIX = 100


class BlackBox:
    """Ring buffer of the last ``capacity`` ticks; :meth:`dump` writes it oldest first."""

    def __init__(self, capacity: int) -> None:
        """``capacity`` ticks are kept (e.g. 10 s × rate)."""
        self.capacity = max(1, capacity)
        self.width = len(FIELDS)
        self._ring = array("d", bytes(8 * self.width * self.capacity))
        self._next = 0
        self.count = 0

    def new_row(self) -> array[float]:
        """A row buffer of the right width for :meth:`record` (the caller fills and reuses it)."""
        return array("d", bytes(8 * self.width))

    def record(self, values: array[float] | list[float]) -> None:
        """Store one tick (``values`` in :data:`FIELDS` order, filled by :data:`SLOT`).

        An ``array('d')`` row (:meth:`new_row`) is copied with one slice assignment, the tick
        path's way; a list is accepted too, converted first (allocates: tests, tools).
        """
        if not isinstance(values, array):
            values = array("d", values)
        if len(values) != self.width:
            raise ValueError(f"a black-box row has {self.width} fields, got {len(values)}")
        i = self._next
        start = i * self.width
        self._ring[start:start + self.width] = values
        i += 1
        self._next = 0 if i == self.capacity else i
        if self.count < self.capacity:
            self.count += 1

    def latest_into(self, out: array[float]) -> bool:
        """Copy the last recorded tick into ``out`` (a :meth:`new_row`); False when none yet.

        A recorder reads each tick's row this way, between ticks (the firmware's tick path
        never calls it).
        """
        if self.count == 0:
            return False
        start = ((self._next - 1) % self.capacity) * self.width
        out[:] = self._ring[start:start + self.width]
        return True

    def rows(self) -> list[list[float]]:
        """The recorded ticks, oldest first."""
        w = self.width
        ring = self._ring
        first = (self._next - self.count) % self.capacity
        out = []
        for n in range(self.count):
            start = ((first + n) % self.capacity) * w
            out.append(ring[start:start + w].tolist())
        return out

    def named_rows(self) -> list[dict[str, float]]:
        """The recorded ticks, oldest first, each as ``{field: value}``."""
        return [dict(zip(FIELDS, row, strict=True)) for row in self.rows()]

    def dump(self, path: str | Path, period_ns: int = 0) -> Path:
        """Write the ring as CSV (header row = :data:`FIELDS`) to a new file; returns its path.

        A name ending in ``.mcap`` is written as MCAP instead, each row stamped with its tick
        × ``period_ns`` (the loop period). ``path`` is created (``O_EXCL | O_NOFOLLOW``, mode
        0644, missing parent directories made); when that name exists (a file, a directory, a
        symlink), ``<stem>-1<suffix>``, ``-2`` ... are tried instead. Nothing is ever written
        through a link or over a file. An ``OSError`` when no name could be created.
        """
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.suffix == ".mcap":
            from omr_fw.telemetry.blackbox_mcap import write_rows  # noqa: PLC0415 (the extra)

            rows = self.rows()
            fd, written = _create(p)
            with os.fdopen(fd, "w+b") as fb:
                try:
                    write_rows(fb, rows, period_ns)
                except OSError:
                    raise
                except Exception as exc:  # the SDK's own errors: a failed dump, as for the CSV
                    raise OSError(f"cannot write MCAP ({exc})") from exc
            return written
        text = ",".join(FIELDS) + "\n" + "".join(
            ",".join(_fmt(v) for v in row) + "\n" for row in self.rows())
        fd, written = _create(p)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        return written


def _create(path: Path) -> tuple[int, Path]:
    """A new file at ``path`` or at the first free ``<stem>-N<suffix>`` beside it."""
    for n in range(_MAX_SUFFIX + 1):
        candidate = path if n == 0 else path.with_name(f"{path.stem}-{n}{path.suffix}")
        try:
            return os.open(candidate, _OPEN_FLAGS, 0o644), candidate
        except FileExistsError:     # O_EXCL: any entry at the name, a symlink included
            continue
    raise FileExistsError(f"{path} and {_MAX_SUFFIX} other names beside it exist")


@dataclass(frozen=True)
class DumpNames:
    """Where the dumps of one run go: ``<stem><suffix>`` on exit, one file per fault beside it.

    A fault at loop time t (ticks × period since the loop's tick 0) goes to
    ``<stem>-fault-t<t, ms resolution>s-<fault>.csv``, e.g.
    ``blackbox-20261216-171000-fault-t12.340s-feedback_timeout.csv``.
    """

    exit_path: Path

    def fault_path(self, time_s: float, fault: str) -> Path:
        """The file of a fault at loop time ``time_s`` named ``fault`` (lower case)."""
        p = self.exit_path
        return p.with_name(f"{p.stem}-fault-t{time_s:.3f}s-{fault}{p.suffix or '.csv'}")


def check_writable(path: str | Path) -> str | None:
    """Why a black-box file at ``path`` could not be written, or None when it can.

    Checked at start-up so that a black box that cannot work is said before the run, not
    discovered after an incident: the name is a directory, a directory on the way is a file,
    the directory cannot be made or written to, or the name is a symlink (never followed).
    """
    p = Path(path)
    if p.is_symlink():
        return "it is a symlink (black-box files never follow links; another name is used)"
    if p.is_dir():
        return "it is a directory"
    parent = p.parent
    for up in (parent, *parent.parents):
        if up.exists() or up.is_symlink():
            if not up.is_dir():
                return f"{up} is not a directory"
            if not os.access(up, os.W_OK | os.X_OK):
                what = "directory" if up == parent else "directory to create it in"
                return f"no permission to write to the {what} {up}"
            return None
    return None


def _fmt(v: float) -> str:
    if math.isfinite(v) and v == int(v) and abs(v) < 1e15:
        return str(int(v))
    return repr(v)
