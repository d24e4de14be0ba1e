"""The pose sample from the pose source: PoseA (valid, x, y) + PoseB (heading, age), paired.

A pose is two frames; using one half with the other half of another sample would mix positions
and headings of different instants. The DBC's design: both halves of one sample carry the **same
counter**, +1 per sample. So a sample exists only when a PoseA and then the PoseB with its
counter have arrived, the PoseB the next E2E-valid frame of its stream and within
``pair_window_ticks`` of the PoseA (the window stops a half left from before a sender restart,
whose counter value has come round again, from pairing with a new one). Each message also passes
its own E2E check (CRC and :class:`~omr_fw.protocol.e2e.CounterCheck`).

The order matters: accepting either order would pair a sender's PoseB whose counter runs one
ahead of its PoseA with the PoseA of the *next* sample, one pose cycle later (equal counters,
halves 10 ms apart). PoseA goes first on the bus anyway: a sender sends the pair back to back in
frame-ID order, and with both queued the lower ID wins arbitration. A half whose partner never
comes is never used: it is counted in :attr:`PoseReceiver.incomplete_pairs` (a PoseA replaced
by a newer one or followed by a PoseB of another counter, a PoseB without its PoseA before it).
"""

from __future__ import annotations

import math
from typing import Any

from omr_fw.errors import ProtocolError
from omr_fw.protocol.codec import MessageCodec, build_codecs, choice_code
from omr_fw.protocol.dbc import cycle_time_s
from omr_fw.protocol.e2e import (
    DEFAULT_MAX_BAD_IN_ROW,
    DEFAULT_MAX_DELTA,
    DEFAULT_SYNC_FRAMES,
    CounterCheck,
    RxStatus,
)

POSE_MESSAGES = ("PoseA", "PoseB")
_RX_OK = RxStatus.OK                # module globals: cheaper than enum class attributes
#: Statuses of a frame not from the pose source at all (its counter and pairing untouched).
_E2E_FAILURES = (RxStatus.BAD_LENGTH, RxStatus.BAD_CRC)


def pair_window_ticks_for(db: Any, period_s: float) -> int:
    """Pairing window for a loop period: one pose cycle plus one tick, in ticks.

    The halves are sent back to back, so they arrive well within one cycle; the extra tick lets
    halves drained in consecutive ticks pair at any loop rate. The window stays far below the
    16 cycles after which a counter value comes round again.
    """
    cycle_s = cycle_time_s(db, POSE_MESSAGES[0])
    if cycle_s is None:
        raise ProtocolError("PoseA needs a GenMsgCycleTime", "DBC")
    return math.ceil(cycle_s / period_s - 1e-9) + 1


class PoseReceiver:
    """Latest complete pose sample: :attr:`x_m`, :attr:`y_m`, :attr:`phi_rad`, :attr:`age_s`.

    :attr:`valid` is the source's ``Pose_Valid`` flag of that sample; :attr:`rx_tick` the tick
    the sample completed (-1 = never); :attr:`samples` counts complete samples. Nothing changes
    until a pair completes.
    """

    def __init__(self, db: Any, codecs: dict[str, MessageCodec] | None = None, *,
                 period_s: float = 0.01,
                 max_delta: int = DEFAULT_MAX_DELTA,
                 max_bad_in_row: int = DEFAULT_MAX_BAD_IN_ROW,
                 sync_frames: int = DEFAULT_SYNC_FRAMES) -> None:
        """``period_s``: the loop period [s] (``cfg.period_s``), which sets the pairing window."""
        codecs = codecs if codecs is not None else build_codecs(db)
        try:
            a, b = codecs[POSE_MESSAGES[0]], codecs[POSE_MESSAGES[1]]
        except KeyError as exc:
            raise ProtocolError(f"DBC has no message {exc.args[0]!r}", "DBC") from None
        self._a, self._b = a, b
        self._ia_valid, self._ia_x, self._ia_y = (a.index("Pose_Valid"), a.index("Pose_X"),
                                                  a.index("Pose_Y"))
        self._ib_phi, self._ib_age = b.index("Pose_Phi"), b.index("Pose_Age")
        self._valid_code = choice_code(a, "Pose_Valid", "Valid")
        self._half = (a.new_values(), b.new_values())  # pending half of each message
        self._scratch = a.new_values(), b.new_values()
        self._half_counter = [-1, -1]  # -1 = no pending half
        self._half_tick = [0, 0]
        #: Largest tick distance between the halves of one sample.
        self.pair_window_ticks = pair_window_ticks_for(db, period_s)
        #: Arbitration IDs this receiver consumes.
        self.frame_ids: tuple[int, ...] = (a.frame_id, b.frame_id)
        self.checks = (CounterCheck(max_delta, max_bad_in_row, sync_frames),
                       CounterCheck(max_delta, max_bad_in_row, sync_frames))
        # Per ID, what accept needs in one lookup: slot, decoder, counter check, scratch.
        self._route = {c.frame_id: (i, c.decode_checked, self.checks[i], self._scratch[i])
                       for i, c in enumerate((a, b))}
        self.x_m = 0.0
        self.y_m = 0.0
        self.phi_rad = 0.0
        self.age_s = 0.0
        self.valid = False
        self.rx_tick = -1
        self.samples = 0
        self.incomplete_pairs = 0

    def accept(self, frame_id: int, data: bytes | bytearray | memoryview, tick: int) -> int:
        """Take one PoseA/PoseB frame; returns an RxStatus (0 = the half was accepted).

        A PoseA waits for the next E2E-valid PoseB: a PoseB of another counter, or one the
        counter check rejects, means its partner was lost, and it is dropped; a PoseB pairs only
        with the PoseA waiting for it and is never kept waiting itself.
        """
        route = self._route.get(frame_id)
        if route is None:
            return RxStatus.UNKNOWN_ID
        slot, decode, check, scratch = route
        status = decode(data, check, scratch)
        if status in _E2E_FAILURES:
            return status  # not from the pose source: changes nothing
        other = 1 - slot
        partner = self._half_counter[other]
        if partner >= 0:
            self._half_counter[other] = -1
        if status:
            if partner >= 0:
                self.incomplete_pairs += 1
            return status
        if self._half_counter[slot] >= 0:
            self.incomplete_pairs += 1  # superseded before its partner came
            self._half_counter[slot] = -1
        counter = data[1] & 0x0F
        if partner >= 0:    # slot is 1: only a PoseA waits
            if partner == counter and tick - self._half_tick[other] <= self.pair_window_ticks:
                self._complete(self._half[0], scratch, tick)
                return _RX_OK
            self.incomplete_pairs += 1  # the partner of the pending half is lost
        if slot:
            self.incomplete_pairs += 1  # a PoseB without its PoseA before it
            return _RX_OK
        self._half[slot][:] = scratch
        self._half_counter[slot] = counter
        self._half_tick[slot] = tick
        return _RX_OK

    def _complete(self, a: list[float], b: list[float], tick: int) -> None:
        self.valid = int(a[self._ia_valid]) == self._valid_code
        self.x_m = a[self._ia_x]
        self.y_m = a[self._ia_y]
        self.phi_rad = b[self._ib_phi]
        self.age_s = b[self._ib_age]
        self.rx_tick = tick
        self.samples += 1
