"""Received frames to their receivers, by arbitration ID, with a counter for every rejection.

The firmware on a bus never crashes on a frame (rule 8): :meth:`Inbox.feed` classifies every
``can.Message`` — wrong frame type, unknown ID, or whatever the receiver's E2E and range checks
say — and counts it. Invariant: ``accepted_total + rejected_total`` is the number of frames fed.
Halves of a two-frame set that never found their partner were accepted as frames and are
reported apart, as ``counters["incomplete_pair"]`` (the receivers' ``incomplete_pairs``).

Only the newest frame of a source counts in a tick: every receiver keeps the last accepted
value, so an earlier frame on the same ID in the same tick (frames that queued up) is
overwritten before the loop reads it. Such frames are accepted (their counters keep the E2E
sequence) and counted apart, in :attr:`Inbox.superseded` (not a rejection reason).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import can

from omr_fw.errors import ProtocolError
from omr_fw.protocol.e2e import RxStatus

Bytes = bytes | bytearray | memoryview
Accept = Callable[[int, Bytes, int], int]

_RX_INTERNAL_ERROR = RxStatus.INTERNAL_ERROR   # module globals: cheaper than enum attributes
_RX_UNHANDLED_ID = RxStatus.UNHANDLED_ID
_RX_UNKNOWN_ID = RxStatus.UNKNOWN_ID


class Receiver(Protocol):
    """What the inbox dispatches to: the IDs it consumes and a never-raising ``accept``."""

    @property
    def frame_ids(self) -> tuple[int, ...]:
        """Arbitration IDs consumed."""
        ...

    def accept(self, frame_id: int, data: Bytes, tick: int) -> int:
        """Take one frame; returns an RxStatus (0 = accepted)."""
        ...


class Inbox:
    """Dispatch by ID to receivers; per-reason rejection counts.

    :attr:`counters` is a plain dict, updated live: ``counters["bad_crc"]`` is the number of
    frames rejected for :attr:`RxStatus.BAD_CRC <omr_fw.protocol.e2e.RxStatus>`, and so on for
    every reason by its lower-case name, plus ``incomplete_pair``. Callers may add keys of their
    own (e.g. receive errors of the bus); :meth:`count` reads one reason by code. The last
    rejection is kept in :attr:`last_rejected_id`, :attr:`last_rejected_status` and
    :attr:`last_rejected_tick` for diagnostics. ``feed`` builds no containers.
    """

    def __init__(self, db: Any, *receivers: Receiver) -> None:
        """Map every receiver's IDs; ProtocolError if an ID is not in ``db`` or taken twice.

        A receiver of another protocol's frames (a motor backend with its own DBC) names that
        database as its ``dbc`` attribute: its IDs are checked against it instead.
        """
        known = {int(m.frame_id) for m in db.messages if not m.is_extended_frame}
        by_id: dict[int, Receiver] = {}
        for rx in receivers:
            rx_db = getattr(rx, "dbc", None)
            rx_known = known
            if rx_db is not None:
                rx_known = {int(m.frame_id) for m in rx_db.messages if not m.is_extended_frame}
                known |= rx_known
            for fid in rx.frame_ids:
                if fid not in rx_known:
                    raise ProtocolError(f"receiver {type(rx).__name__} consumes ID 0x{fid:03X}, "
                                        f"which the DBC does not define", "DBC")
                if fid in by_id:
                    raise ProtocolError(f"ID 0x{fid:03X} has two receivers", "DBC")
                by_id[fid] = rx
        self._known = frozenset(known)
        self._pair_receivers = tuple(rx for rx in receivers if hasattr(rx, "incomplete_pairs"))
        # Per ID: the receiver, its bound accept (one lookup per frame instead of two plus a
        # method binding) and, for a receiver that pairs halves, a one-slot cell with the
        # incomplete-pair count last seen: the total over all receivers is summed again only
        # when that receiver's count moved (two pose frames a tick, it rarely does).
        # Last, per ID a one-slot cell with the tick of its last accepted frame (superseded).
        self._route: dict[int, tuple[Any, Accept, list[int] | None, list[int]]] = {}
        cells: dict[int, list[int]] = {}
        for fid, rx in by_id.items():
            cell = cells.setdefault(id(rx), [0]) if rx in self._pair_receivers else None
            self._route[fid] = (rx, rx.accept, cell, [-1])
        self._names = tuple(s.name.lower() for s in RxStatus)
        self.counters: dict[str, int] = {}
        self.accepted_total = 0
        self.rejected_total = 0
        #: Accepted frames overwritten by a newer frame on their ID in the same tick.
        self.superseded = 0
        self.last_rejected_id = -1
        self.last_rejected_status = 0
        self.last_rejected_tick = -1
        self.last_error = ""
        self.reset_counters()

    def feed(self, msg: can.Message, tick: int) -> int:
        """Classify and dispatch one received ``can.Message``; its RxStatus. Never raises."""
        status: int
        if msg.is_error_frame or msg.is_remote_frame or msg.is_fd or msg.is_extended_id:
            status = self._kind_status(msg)
        else:
            fid = msg.arbitration_id
            route = self._route.get(fid)
            if route is not None:
                rx, accept, pairs_seen, accepted_tick = route
                try:
                    status = accept(fid, msg.data, tick)
                except Exception as exc:  # a receiver bug must not stop the loop: count it
                    status = _RX_INTERNAL_ERROR
                    self.last_error = f"{type(rx).__name__}: {exc!r}"
                if pairs_seen is not None:
                    pairs = rx.incomplete_pairs
                    if pairs != pairs_seen[0]:
                        pairs_seen[0] = pairs
                        self.counters["incomplete_pair"] = self.incomplete_pairs - \
                            self._pairs_base
                # Only a receiver accepts (0): every other branch sets a rejection, so the
                # one test for acceptance is here.
                if status == 0:
                    if accepted_tick[0] == tick:
                        self.superseded += 1
                    else:
                        accepted_tick[0] = tick
                    self.accepted_total += 1
                    return status
            elif fid in self._known:
                status = _RX_UNHANDLED_ID
            else:
                status = _RX_UNKNOWN_ID
        if not isinstance(status, int) or not 0 < status < len(self._names):
            status = _RX_INTERNAL_ERROR     # a receiver returned something else: a bug
        self.counters[self._names[status]] += 1
        self.rejected_total += 1
        self.last_rejected_id = msg.arbitration_id
        self.last_rejected_status = status
        self.last_rejected_tick = tick
        return status

    @staticmethod
    def _kind_status(msg: can.Message) -> int:
        """The rejection of a frame this bus never carries (error, remote, FD, 29-bit)."""
        if msg.is_error_frame:
            return RxStatus.ERROR_FRAME
        if msg.is_remote_frame:
            return RxStatus.REMOTE_FRAME
        if msg.is_fd:
            return RxStatus.FD_FRAME
        return RxStatus.EXTENDED_ID

    @property
    def incomplete_pairs(self) -> int:
        """Halves of two-frame sets dropped without their partner, over all receivers, ever."""
        total = 0
        for rx in self._pair_receivers:
            total += int(getattr(rx, "incomplete_pairs", 0))
        return total

    def count(self, status: int) -> int:
        """Frames rejected for one reason (``RxStatus.OK``: frames accepted)."""
        return self.counters[self._names[status]] if status else self.accepted_total

    def reset_counters(self) -> None:
        """Zero every count (e.g. at the start of a run); keys callers added are zeroed too."""
        for key in self.counters:
            self.counters[key] = 0
        for name in self._names[1:]:
            self.counters[name] = 0
        self.counters["incomplete_pair"] = 0
        self.superseded = 0
        self._pairs_base = self.incomplete_pairs
        self.accepted_total = 0
        self.rejected_total = 0
        self.last_rejected_id = -1
        self.last_rejected_status = 0
        self.last_rejected_tick = -1
        self.last_error = ""
