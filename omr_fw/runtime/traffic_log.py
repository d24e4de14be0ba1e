"""The traffic log of ``--log``: every frame the firmware receives and sends, each with its time.

The firmware sends from one reused ``can.Message`` per ID (its timestamp never moves, and python-can
marks a message ``is_rx`` by default), and python-can's writers put a default channel (``vcan0``
in a ``.log`` file) on a message without one. So each sent frame is logged as a copy with
``is_rx = False``, the time of the send and the bus channel; a received frame keeps its own
timestamp (the bus's, on python-can's wall-clock time base) and gets the bus channel when it has
none. With a ``time_s`` clock (the SIL's simulated time from 0) both directions are stamped by it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import can


class TrafficLog:
    """A python-can listener (``can.Logger``) fed with correctly stamped copies of the traffic."""

    def __init__(self, listener: Any, channel: str,
                 time_s: Callable[[], float] | None = None) -> None:
        """``channel``: the bus's (``can0``, ``/dev/ttyACM0``); ``time_s``: None = wall clock."""
        self.listener = listener
        self.channel = channel
        self._time_s = time_s

    def sent(self, msg: can.Message) -> None:
        """Log a frame just sent (a copy: the sender reuses ``msg``)."""
        t = self._time_s() if self._time_s is not None else time.time()
        self.listener.on_message_received(can.Message(
            timestamp=t, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
            data=bytes(msg.data), is_rx=False, channel=self.channel))

    def received(self, msg: can.Message) -> None:
        """Log a frame just received."""
        if self._time_s is not None or msg.channel is None:
            msg = can.Message(
                timestamp=self._time_s() if self._time_s is not None else msg.timestamp,
                arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame,
                is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch,
                error_state_indicator=msg.error_state_indicator, dlc=msg.dlc,
                data=bytes(msg.data), is_rx=True,
                channel=msg.channel if msg.channel is not None else self.channel)
        self.listener.on_message_received(msg)
