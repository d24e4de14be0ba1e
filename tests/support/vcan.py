"""Whether SocketCAN's vcan0 is usable here: the SocketCAN tests run directly when it is,
and the VM leg runs them in a VM when it is not."""

from __future__ import annotations

import socket
from pathlib import Path

CHANNEL = "vcan0"


def vcan0_missing() -> str | None:
    """Why SocketCAN tests cannot run here, or None when ``vcan0`` is usable."""
    family = getattr(socket, "AF_CAN", None)
    if family is None:
        return "this Python has no socket.AF_CAN"
    try:
        socket.socket(family, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        return f"the kernel has no SocketCAN ({exc.strerror})"
    if not Path(f"/sys/class/net/{CHANNEL}").exists():
        return (f"no {CHANNEL} (sudo modprobe vcan && sudo ip link add dev {CHANNEL} type vcan "
                f"&& sudo ip link set up {CHANNEL})")
    return None
