"""``--foxglove [ADDR:PORT]``: the recording's topics live over Foxglove's WebSocket protocol.

The server is the Foxglove SDK's own, started on the same SDK context as the recording's
channels (:class:`omr_fw.telemetry.recording.Recording`), so the file and the live view carry
the same topics from the one place that defines them. It binds 127.0.0.1 unless another
address is given: the view exposes the robot's state to whoever can reach the port. A client
that reads too slowly loses its oldest messages in the SDK's per-client queue; the firmware's
loop is never held up by a client.
"""

from __future__ import annotations

from typing import Any

from omr_fw.errors import UsageError

#: The address served when ``--foxglove`` is given without one (Foxglove's default port).
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
DEFAULT_ADDRESS = f"{DEFAULT_HOST}:{DEFAULT_PORT}"
#: The port the documentation gives ``omr-hil emulate --foxglove`` beside a firmware's 8765.
EMULATOR_PORT = 8766


def parse_address(text: str, flag: str = "--foxglove") -> tuple[str, int]:
    """``ADDR:PORT`` (``[v6]:PORT`` for IPv6) as (host, port); port 0 picks a free one.

    "" (the flag given without a value) is :data:`DEFAULT_ADDRESS`.
    """
    text = text or DEFAULT_ADDRESS
    host, sep, port_text = text.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not sep or not host or not port_text.isdigit() or int(port_text) > 65535:
        raise UsageError(f"not ADDR:PORT (for example {DEFAULT_ADDRESS})", f"{flag} {text}")
    return host, int(port_text)


class Subscriptions:
    """Notes a client's subscription to a topic sent once (the path), to send it again.

    The SDK calls :meth:`on_subscribe` from its own thread; the writer reads and clears
    :attr:`due` at its next tick, so a client that joins mid-run also gets the path.
    """

    def __init__(self, topics: tuple[str, ...]) -> None:
        self._topics = topics
        self.due = False

    def on_subscribe(self, client: Any, channel: Any) -> None:  # noqa: ARG002 (the SDK's API)
        """A client subscribed: to a topic sent once, so send it again at the next tick."""
        if channel.topic in self._topics:
            self.due = True


def start_server(fg: Any, ctx: Any, address: tuple[str, int], listener: Any = None,
                 flag: str = "--foxglove") -> Any:
    """The SDK's WebSocket server on ``address`` for the channels of ``ctx``."""
    host, port = address
    try:
        return fg.start_server(name="omr-fw", host=host, port=port, context=ctx,
                               server_listener=listener)
    except Exception as exc:  # the SDK raises its own error type for a port in use
        where = f"{flag} {host}:{port}"
        if "in use" in str(exc):
            other = EMULATOR_PORT if port != EMULATOR_PORT else EMULATOR_PORT + 1
            raise UsageError(f"port {port} is in use (another omr-fw or omr-hil serving "
                             f"Foxglove? a firmware and an emulator on one machine need two "
                             f"ports, e.g. omr-hil emulate --foxglove {host}:{other})",
                             where) from None
        raise UsageError(f"cannot serve Foxglove there ({exc})", where) from None


def url_of(server: Any, address: tuple[str, int]) -> str:
    """The ``ws://`` address clients connect to (with the port the server got for port 0)."""
    host = address[0]
    shown = f"[{host}]" if ":" in host else host
    return f"ws://{shown}:{server.port}"
