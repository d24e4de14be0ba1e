"""Opening a python-can bus from flags, the ``[bus]`` config section and python-can's own config.

Where each setting comes from, first match wins:

* **interface**: the ``-i`` flag; else ``[bus] interface`` when non-empty; else python-can's
  configuration (``CAN_INTERFACE``, ``can.conf``/``~/.canrc``, read by ``can.util.load_config``);
  else ``socketcan``.
* **channel** and **bitrate**: the flag; else, when the interface came from python-can's
  configuration and that configuration names a channel/bitrate, those (a python-can setup is a
  set: an ``slcan`` interface with the ``[bus]`` default channel ``vcan0`` would make no sense);
  else ``[bus] channel`` / ``[bus] bitrate``. Other keys of python-can's configuration (e.g.
  ``tty_baudrate`` of slcan) are passed on when its interface is the one used.

Every failure to open becomes a :class:`~omr_fw.errors.BusError` naming the interface and
channel, with a hint (is the link up, does this machine have SocketCAN at all, is the serial
adapter there).

**Receive filters** (``omr-fw run --kernel-filter``): :func:`firmware_rx_filters` turns the IDs
the DBC addresses to the ``Firmware`` node into python-can ``can_filters``, which
:func:`open_bus` passes to ``can.Bus`` so they are in force from the first frame. On SocketCAN
python-can installs them in the kernel (``CAN_RAW_FILTER``): a busy shared bus (``can0`` with
other ECUs on it) then costs the loop nothing, and foreign frames never reach the firmware's
rejection counters. Other interfaces apply the same filters in python-can (user space) unless
their driver filters in hardware; there ``recv(0)`` returns None at every frame it drops, so
the firmware's drain asks :func:`rx_pending_probe` whether frames still wait. Error frames are
not affected (python-can subscribes to them with ``CAN_RAW_ERR_FILTER``, apart from the ID
filters).
"""

from __future__ import annotations

import errno
import queue
import select
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can

from omr_fw.config import BusConfig
from omr_fw.errors import BusError, ProtocolError

DEFAULT_INTERFACE = "socketcan"
_CORE_KEYS = ("interface", "channel", "bitrate")
#: The firmware's node name in the DBC (``BU_``): the receiver of the frames it consumes.
FIRMWARE_NODE = "Firmware"
#: Mask of an 11-bit identifier: every bit must match.
_SFF_MASK = 0x7FF


@dataclass(frozen=True)
class BusSettings:
    """What :func:`open_bus` passes to ``can.Bus``, and where the interface came from."""

    interface: str
    channel: str
    bitrate: int
    source: str
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def where(self) -> str:
        """``interface socketcan, channel vcan0``: the *where* of an error message."""
        return f"interface {self.interface}, channel {self.channel}"

    def __str__(self) -> str:
        return f"{self.interface}:{self.channel}"


def python_can_config() -> dict[str, Any]:
    """python-can's environment/file configuration; empty when it names no interface.

    ``can.util.load_config`` raises when no interface is configured (it checks "None" against
    the known interfaces), which here just means "nothing configured".
    """
    try:
        cfg = dict(can.util.load_config())
    except can.CanInterfaceNotImplementedError:
        return {}
    except (ValueError, TypeError) as exc:
        raise BusError(f"python-can configuration is invalid ({exc})",
                       "CAN_* environment variables or can.conf") from None
    return {k: _cast_bool(v) for k, v in cfg.items() if v is not None}


def _cast_bool(value: Any) -> Any:
    """``"True"``/``"false"`` from a config file as a bool.

    python-can 4.1 leaves them strings (4.6 casts them), and a string ``"False"`` would be
    truthy in the interface.
    """
    if isinstance(value, str) and value.strip().lower() in ("true", "false"):
        return value.strip().lower() == "true"
    return value


def resolve_bus(interface: str | None, channel: str | None, bitrate: int | None,
                cfg_bus: BusConfig) -> BusSettings:
    """Apply the precedence of the module docstring; no bus is opened."""
    extra: dict[str, Any] = {}
    pc_channel: Any = None
    pc_bitrate: Any = None
    if interface:
        iface, source = interface, "flag -i"
    elif cfg_bus.interface:
        iface, source = cfg_bus.interface, "[bus] interface"
    else:
        pc = python_can_config()
        if pc.get("interface"):
            iface, source = str(pc["interface"]), "python-can configuration"
            pc_channel, pc_bitrate = pc.get("channel"), pc.get("bitrate")
            extra = {k: v for k, v in pc.items() if k not in _CORE_KEYS}
        else:
            iface, source = DEFAULT_INTERFACE, "default"
    chan = channel or (str(pc_channel) if pc_channel not in (None, "") else cfg_bus.channel)
    rate = bitrate if bitrate is not None else (
        int(pc_bitrate) if pc_bitrate not in (None, "") else cfg_bus.bitrate)
    if rate <= 0:
        raise BusError(f"bitrate must be positive, got {rate}", "flag -b")
    return BusSettings(interface=iface, channel=chan, bitrate=rate, source=source, extra=extra)


#: What works without SocketCAN. Not ``-i virtual``: that bus exists inside one process, so
#: a firmware on it hears no motor, pose source or host and sits idle.
NO_SOCKETCAN_HINT = (
    "this machine has no SocketCAN (AF_CAN); on real hardware use a serial adapter (-i slcan "
    "-c /dev/ttyACM0); for several processes on this machine use -i udp_multicast inside a "
    "network namespace with only loopback (unshare -n, then ip link set lo up); to simulate "
    "the whole robot use omr-fw sim")


def _hint(settings: BusSettings, exc: BaseException) -> str:
    """What to try, for the usual ways opening a bus fails."""
    iface, chan = settings.interface, settings.channel
    code = getattr(exc, "errno", None)
    if code is None and isinstance(exc.__cause__, OSError):
        code = exc.__cause__.errno
    if iface == "socketcan":
        if code == errno.EAFNOSUPPORT:
            return NO_SOCKETCAN_HINT
        if code in (errno.EPERM, errno.EACCES):
            return ("permission denied: raw SocketCAN sockets need no group or capability, so a "
                    "security policy or sandbox refuses them (SELinux, AppArmor, seccomp)")
        if chan.startswith("vcan"):
            return (f"is {chan} up? sudo ip link add dev {chan} type vcan && "
                    f"sudo ip link set up {chan}")
        return (f"is {chan} up? sudo ip link set {chan} up type can bitrate "
                f"{settings.bitrate}")
    if iface in ("slcan", "serial", "robotell", "seeedstudio", "canalystii", "gs_usb"):
        if code in (errno.EPERM, errno.EACCES) or "ermission" in str(exc):
            return f"no permission to open {chan}: add yourself to the dialout group"
        return f"is the adapter plugged in and is it {chan}? (ls /dev/ttyACM* /dev/ttyUSB*)"
    if isinstance(exc, can.CanInterfaceNotImplementedError):
        return ("unknown or unavailable python-can interface: try socketcan, slcan or virtual, "
                "and install the adapter's driver package")
    return "check the interface name, the channel and the adapter"


def firmware_rx_ids(db: Any) -> tuple[int, ...]:
    """Standard IDs of the frames the DBC addresses to the firmware, ascending.

    The DBC is the one source of truth for who receives what: these are the messages with a
    signal whose receivers include :data:`FIRMWARE_NODE` (wheel feedback, pose, host command).
    A :class:`~omr_fw.errors.ProtocolError` when there are none (a DBC without the node would
    otherwise filter out everything, silently).
    """
    ids = sorted(int(m.frame_id) for m in db.messages
                 if not m.is_extended_frame and FIRMWARE_NODE in m.receivers)
    if not ids:
        raise ProtocolError(f"no standard frame is received by node {FIRMWARE_NODE}; a receive "
                            "filter would drop every frame", "DBC")
    return tuple(ids)


def firmware_rx_filters(db: Any) -> list[dict[str, Any]]:
    """python-can ``can_filters`` passing exactly :func:`firmware_rx_ids`.

    One exact-match filter per ID, 11-bit only (``"extended": False`` makes python-can add the
    EFF flag to the kernel's mask, so a 29-bit frame with the same low bits is dropped too).
    """
    return [{"can_id": fid, "can_mask": _SFF_MASK, "extended": False}
            for fid in firmware_rx_ids(db)]


def describe_filters(bus: can.BusABC, filters: list[dict[str, Any]]) -> str:
    """``7 IDs (0x010, 0x181, ...), in the kernel``: what ``--kernel-filter`` put in force.

    Where it is applied is python-can's own record (``_is_filtered`` is set by an interface
    whose kernel or hardware filters; python-can filters in user space otherwise).
    """
    ids = ", ".join(f"0x{int(f['can_id']):03X}" for f in filters)
    where = ("in the kernel/driver" if getattr(bus, "_is_filtered", False)
             else "in python-can (user space)")
    return f"{len(filters)} IDs ({ids}), {where}"


def open_bus(interface: str | None, channel: str | None, bitrate: int | None,
             cfg_bus: BusConfig, filters: list[dict[str, Any]] | None = None) -> can.BusABC:
    """Open the bus (a ``can.BusABC``); any failure is a :class:`BusError` with a hint.

    ``filters`` (python-can ``can_filters``, e.g. :func:`firmware_rx_filters`) are in force from
    the moment the bus is open; None receives everything.
    """
    settings = resolve_bus(interface, channel, bitrate, cfg_bus)
    return open_settings(settings, filters)


def open_settings(settings: BusSettings,
                  filters: list[dict[str, Any]] | None = None) -> can.BusABC:
    """Open a resolved :class:`BusSettings` (see :func:`open_bus`)."""
    kwargs = dict(settings.extra)
    if filters is not None:
        kwargs["can_filters"] = filters
    try:
        return can.Bus(interface=settings.interface, channel=settings.channel,
                       bitrate=settings.bitrate, **kwargs)
    except Exception as exc:  # python-can raises OSError, CanError, ValueError, ImportError...
        raise BusError(f"cannot open the CAN bus ({exc}); {_hint(settings, exc)}",
                       settings.where) from exc


#: The slcan line terminators (an answer or a frame ends in CR, an error in BEL).
_CR = 0x0D
_BEL = 0x07


def rx_pending_probe(bus: can.BusABC) -> Callable[[], bool] | None:
    """A check "are more frames waiting?" for buses whose ``recv(0)`` may return None early.

    A receive loop drains "until None"; where None can mean something other than "the queue is
    empty", it would stop with frames still waiting and fall further behind the bus every tick.
    With this check the loop reads on while frames wait, bounded by
    ``runtime.max_frames_per_tick`` as ever (every receive call counts, read or dropped):

    * **python-can filtering in user space** (``--kernel-filter`` on virtual, udp_multicast,
      slcan and every interface whose driver does not filter): ``BusABC.recv(0)`` returns None
      at the first frame its filter drops, however many frames wait behind it.
    * **udp_multicast**: with ``fd=False`` python-can drops a received CAN FD frame the same
      way.
    * **slcan**: python-can returns None at every line that is not a frame, and adapters of
      the Lawicel kind (Lawicel CANUSB, USBtin, CANable 2.0 firmware) answer each frame sent
      with such a line (``z`` + CR). The check asks whether the serial port holds bytes, or
      python-can holds a complete line it already read from the port (python-can 4.1 drains
      the port into its own buffer and hands out one line per call; 4.6 reads byte by byte).

    Where frames wait is asked of the bus itself: the virtual bus's queue, the socket behind
    ``fileno()`` (a zero-timeout ``select``), the serial port. None where None from ``recv(0)``
    means the queue is empty (SocketCAN with or without kernel filters, any bus without
    filters), and where the bus cannot say (an interface with neither queue nor file
    descriptor: there the drain still ends at the first dropped frame).
    """
    port = getattr(bus, "serialPortOrig", None)
    if port is not None:
        return _serial_pending(bus, port)
    if not _recv_may_end_early(bus):
        return None
    rx_queue = getattr(bus, "queue", None)       # python-can's virtual bus
    if isinstance(rx_queue, queue.Queue):
        return lambda: not rx_queue.empty()
    try:
        fd = int(bus.fileno())
    except (NotImplementedError, OSError, ValueError, TypeError):
        return None
    if fd < 0:
        return None

    def socket_readable() -> bool:
        try:
            return bool(select.select((fd,), (), (), 0.0)[0])
        except (OSError, ValueError):   # a socket gone away: the next recv reports it
            return False
    return socket_readable


def _recv_may_end_early(bus: can.BusABC) -> bool:
    """Whether ``recv(0)`` can drop a frame and return None (see :func:`rx_pending_probe`)."""
    if echoes_own_frames(bus):     # udp_multicast
        return True
    return bool(bus.filters) and not getattr(bus, "_is_filtered", False)


def _serial_pending(bus: can.BusABC, port: Any) -> Callable[[], bool]:
    """slcan: bytes in the serial port, or a complete line in python-can's buffer."""
    def more_waiting() -> bool:
        buffered = getattr(bus, "_buffer", None)    # python-can's slcan line buffer
        if buffered and (_CR in buffered or _BEL in buffered):
            return True
        try:
            return int(port.in_waiting) > 0
        except (OSError, ValueError):   # a port gone away: the next recv reports it
            return False
    return more_waiting


def echoes_own_frames(bus: can.BusABC) -> bool:
    """Whether the bus hands this process's own frames back to it, unmarked.

    python-can's ``udp_multicast`` does: every member of the group receives every datagram, its
    sender included, as ``is_rx = True`` (see :mod:`omr_fw.protocol.own_echo`). SocketCAN and
    the virtual bus hand back own frames only when asked (``receive_own_messages``), and then
    mark them ``is_rx = False``.
    """
    return type(bus).__module__.startswith("can.interfaces.udp_multicast")


def marks_own_frames(bus: can.BusABC) -> bool:
    """Whether ``is_rx = False`` on a received frame means this process sent it.

    Only on a bus opened with ``receive_own_messages``. Elsewhere the flag means something
    else: python-can's SocketCAN sets ``is_rx = False`` on every frame sent from this *host*
    (the kernel's MSG_DONTROUTE), so on vcan0 the emulator's frames, from another process,
    arrive so marked and must be taken as the other node's they are.
    """
    own = getattr(bus, "receive_own_messages", None)
    if own is None:
        own = getattr(bus, "_init_parameters", {}).get("receive_own_messages", False)
    return bool(own)
