"""Velocity mode's link: HostVelocity in (firmware side) and out (host side).

HostVelocity is a cyclic stream (GenMsgCycleTime, 50 ms) with its own E2E data IDs, so a
HostCommand frame can never pass for one. The receiver applies the host counter rule of
:mod:`omr_fw.protocol.host_link` with the stream's own limit: a frame more than the session gap
after the last E2E-valid one starts a new sender session (every ``omr-fw host drive`` process
counts from its ``--counter``); within a session the counter must move by 1 or 2 (one lost
frame), and an unchanged counter is REPEATED and rejected, so a stuck or replayed frame cannot
keep the deadman of :mod:`omr_fw.runtime.states` from running out.

The firmware builds this receiver only when ``[drive] velocity_mode = true``; otherwise the
inbox rejects HostVelocity frames as ``unhandled_id`` and nothing a host sends moves the robot.
"""

from __future__ import annotations

from typing import Any

from omr_fw.errors import ProtocolError
from omr_fw.protocol.codec import MessageCodec, build_codecs
from omr_fw.protocol.e2e import COUNTER_MODULUS, CounterCheck, RxStatus
from omr_fw.protocol.host_link import (
    DEFAULT_SESSION_GAP_S,
    SessionCheckedReceiver,
    session_gap_ticks_for,
)

VELOCITY_MESSAGE = "HostVelocity"
#: Largest counter step within a session: one lost frame of the stream.
VELOCITY_MAX_DELTA = 2
#: Bad frames in a row after which the check needs the stream to prove it moves again.
VELOCITY_MAX_BAD_IN_ROW = 3


def _codec(codecs: dict[str, MessageCodec]) -> MessageCodec:
    try:
        return codecs[VELOCITY_MESSAGE]
    except KeyError:
        raise ProtocolError(f"DBC has no message {VELOCITY_MESSAGE!r}", "DBC") from None


class HostVelocityReceiver(SessionCheckedReceiver):
    """The newest accepted body velocity and its receive tick; :meth:`take` once per tick."""

    def __init__(self, db: Any, codecs: dict[str, MessageCodec] | None = None, *,
                 period_s: float = 0.01, session_gap_s: float = DEFAULT_SESSION_GAP_S) -> None:
        """Locate the signals; the session gap in loop ticks (``period_s``: the loop period)."""
        codecs = codecs if codecs is not None else build_codecs(db)
        self._codec = _codec(codecs)
        self._i_vx = self._codec.index("Host_Vx")
        self._i_vy = self._codec.index("Host_Vy")
        self._i_omega = self._codec.index("Host_Omega")
        self._scratch = self._codec.new_values()
        self.check = CounterCheck(max_delta=VELOCITY_MAX_DELTA,
                                  max_bad_in_row=VELOCITY_MAX_BAD_IN_ROW, sync_frames=0)
        self.session_gap_ticks = session_gap_ticks_for(period_s, session_gap_s)
        #: Arbitration IDs this receiver consumes.
        self.frame_ids: tuple[int, ...] = (self._codec.frame_id,)
        self._last_valid_tick = -1
        #: The last accepted request, robot frame [m/s, m/s, rad/s].
        self.vx_m_s = 0.0
        self.vy_m_s = 0.0
        self.omega_rad_s = 0.0
        #: Tick of the last accepted frame (-1 = never).
        self.rx_tick = -1
        #: Frames accepted.
        self.accepted = 0
        self._pending_tick = -1

    def accept(self, frame_id: int, data: bytes | bytearray | memoryview, tick: int) -> int:
        """Take one HostVelocity frame; returns an RxStatus (0 = accepted)."""
        values = self._scratch
        status = self._decode_in_session(frame_id, data, tick, values)
        if status:
            return status
        self.vx_m_s = values[self._i_vx]
        self.vy_m_s = values[self._i_vy]
        self.omega_rad_s = values[self._i_omega]
        self.rx_tick = tick
        self._pending_tick = tick
        self.accepted += 1
        return RxStatus.OK

    def take(self, tick: int) -> bool:
        """Whether a frame was accepted since the last take, at or before ``tick``."""
        pending = self._pending_tick
        if pending < 0 or pending > tick:
            return False
        self._pending_tick = -1
        return True

    def stale(self, tick: int, timeout_ticks: int) -> bool:
        """No accepted frame within ``timeout_ticks`` before ``tick`` (or none ever)."""
        return self.rx_tick < 0 or tick - self.rx_tick > timeout_ticks


class HostVelocityTransmitter:
    """Host side: HostVelocity frames with counters from ``first_counter`` (+1 per frame)."""

    def __init__(self, db: Any, codecs: dict[str, MessageCodec] | None = None,
                 first_counter: int = 0) -> None:
        """``first_counter`` 0..15: where this sender session's counter starts."""
        if not 0 <= first_counter < COUNTER_MODULUS:
            raise ValueError(f"counter must be 0..15, got {first_counter}")
        codecs = codecs if codecs is not None else build_codecs(db)
        self._codec = _codec(codecs)
        self._values = self._codec.new_values()
        self._i = (self._codec.index("Host_Vx"), self._codec.index("Host_Vy"),
                   self._codec.index("Host_Omega"))
        self.counter = first_counter
        self.frame_id = self._codec.frame_id

    def velocity_frame(self, vx_m_s: float, vy_m_s: float,
                       omega_rad_s: float) -> tuple[int, bytearray]:
        """A new frame for a body velocity (robot frame); the counter advances.

        Values beyond the DBC's range saturate there (the codec clamps); the firmware applies
        its own ``[drive]`` limits in any case.
        """
        v = self._values
        v[self._i[0]] = vx_m_s
        v[self._i[1]] = vy_m_s
        v[self._i[2]] = omega_rad_s
        data = self._codec.encode(v, self.counter)
        self.counter = (self.counter + 1) % COUNTER_MODULUS
        return self.frame_id, data
