"""Own frames handed back by the bus, told from another node's frames.

CAN controllers do not receive their own frames, and python-can marks a copy it hands back on
request (``receive_own_messages=True`` on SocketCAN or the virtual bus) with ``is_rx = False``.
python-can's ``udp_multicast`` does neither: every process on the group receives every datagram
(``IP_MULTICAST_LOOP``), its own included, with ``is_rx = True``, and python-can offers no way
out (``receive_own_messages=True`` raises "not yet implemented" in 4.1 and 4.6 alike). Without
help the firmware takes its own setpoints for another node's (BadFrames on Start).

:class:`OwnEchoes` remembers the payloads sent on each of this process's IDs and recognises an
echo as an exact copy of one not yet echoed; each send explains one echo. A copy of a recent
frame from elsewhere is thereby taken for an echo too, but it carries a counter the receivers
have already consumed (their counter check rejects it as repeated or out of sequence), so it
cannot command anything; a frame that is not an exact copy is still another node's.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable

Bytes = bytes | bytearray | memoryview

#: Sent payloads kept per ID: far more than are in flight between two drains, and fewer than
#: the 16 counter values, so an echo never matches a frame a counter cycle older.
DEFAULT_DEPTH = 8


class OwnEchoes:
    """Payloads sent per ID, each matched by at most one echo."""

    def __init__(self, frame_ids: Iterable[int], depth: int = DEFAULT_DEPTH) -> None:
        """``frame_ids``: the IDs this process sends; ``depth``: payloads kept per ID."""
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self._sent: dict[int, deque[bytes]] = {int(fid): deque(maxlen=depth)
                                               for fid in frame_ids}
        #: Echoes recognised so far.
        self.echoes = 0

    def note(self, frame_id: int, data: Bytes) -> None:
        """Record one frame as sent (a copy: the caller's buffer is reused)."""
        sent = self._sent.get(frame_id)
        if sent is not None:
            sent.append(bytes(data))

    def take(self, frame_id: int, data: Bytes) -> bool:
        """True (and forget that send) when this frame is the echo of one this process sent."""
        sent = self._sent.get(frame_id)
        if not sent:
            return False
        payload = bytes(data)
        try:
            sent.remove(payload)
        except ValueError:
            return False
        self.echoes += 1
        return True
