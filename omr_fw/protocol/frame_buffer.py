"""The payload type of every frame this firmware builds: a bytearray that deep-copies cheaply.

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

from typing import Any


class FrameBuffer(bytearray):
    """A frame payload buffer; ``copy.deepcopy`` gives a plain ``bytearray`` copy of it."""

    __slots__ = ()

    def __deepcopy__(self, memo: dict[int, Any] | None) -> bytearray:
        """A copy of the bytes (there is nothing deeper to copy)."""
        return bytearray(self)
