"""The frames this firmware builds: payloads and messages that deep-copy cheaply.

python-can's virtual bus (the SIL's and the default ``omr-fw run`` bus) deep-copies each sent
``can.Message`` once per receiver, and ``copy.deepcopy`` of a plain ``bytearray`` goes through the
generic reduce protocol (``__reduce_ex__``, ``copyreg``, ``_reconstruct``): about 2.5 µs of the
4.3 µs that copying a message costs on CPython 3.11 (``python bench/hotspots.py``). A payload
holds only byte values, so its deep copy is a plain copy; :class:`FrameBuffer` says so.

It is a ``bytearray`` in every other respect: python-can's interfaces that pad, extend or take a
writable buffer of ``Message.data`` (gs_usb, ixxat) keep working, and a received frame's data is
whatever the interface gives (a plain ``bytearray``).
"""

from __future__ import annotations

import copy
from typing import Any

import can


class FrameBuffer(bytearray):
    """A frame payload buffer; ``copy.deepcopy`` gives a plain ``bytearray`` copy of it."""

    __slots__ = ()

    def __deepcopy__(self, memo: dict[int, Any] | None) -> bytearray:
        """A copy of the bytes (there is nothing deeper to copy)."""
        return bytearray(self)


class TxMessage(can.Message):
    """One of the firmware's reusable transmit messages; its deep copy is field by field.

    python-can's ``Message.__deepcopy__`` rebuilds the copy through ``Message.__init__`` and
    deep-copies the channel and the payload through ``copy.deepcopy``: about 1.6 µs of the 5 µs
    a virtual-bus send costs, twice or more a tick. The fields are numbers, booleans, a channel
    name and the payload, so a copy of each, the payload as a new ``bytearray``, is the same
    independent frame (a plain ``can.Message``; a test sets every slot python-can defines and
    checks the copy carries it). Any other bus ignores this: SocketCAN and the serial
    interfaces serialise the frame and never copy it.
    """

    __slots__ = ()

    def __deepcopy__(self, memo: dict[int, Any] | None) -> can.Message:
        """An equal, independent ``can.Message``.

        A channel that is not a plain value (None, a name, a number) is deep-copied, as
        python-can's own copy does.
        """
        out = can.Message.__new__(can.Message)
        out.timestamp = self.timestamp
        out.arbitration_id = self.arbitration_id
        out.is_extended_id = self.is_extended_id
        out.is_remote_frame = self.is_remote_frame
        out.is_error_frame = self.is_error_frame
        channel = self.channel
        out.channel = channel if channel is None or type(channel) in (str, int) \
            else copy.deepcopy(channel, memo)
        out.dlc = self.dlc
        out.data = bytearray(self.data)
        out.is_fd = self.is_fd
        out.is_rx = self.is_rx
        out.bitrate_switch = self.bitrate_switch
        out.error_state_indicator = self.error_state_indicator
        return out
