r"""An emulated USB serial CAN adapter speaking slcan (Lawicel ASCII) on a pseudo-terminal.

CANable and USBtin adapters appear as ``/dev/ttyACM0`` and speak short ASCII commands ending in
CR; python-can's ``slcan`` interface drives them. This module is such an adapter, so that the
firmware's serial path (``omr-fw run -i slcan -c /dev/pts/N``) runs against the emulated robot
without hardware. :class:`SlcanPtyBus` has two sides:

* the **host side** is the slave end of a pty (:attr:`SlcanPtyBus.tty_path`), opened by the host
  exactly as a USB adapter's tty would be;
* the **CAN side** is the :class:`can.BusABC` itself: the emulator's nodes ``send()`` their frames
  onto the bus through it and ``recv()`` what the host transmits (:class:`hil.emulator.Emulator`
  takes it as its bus).

What it speaks (enough for python-can's ``slcan`` interface, and for a terminal):

===========================  ===============================================================
``O`` / ``L`` / ``C``        open the CAN channel, open it listen-only, close it
``S0``..``S8``, ``sXXYY``    bitrate by code (10k..1M) or by BTR0/BTR1 (8 MHz SJA1000 clock);
                             only while closed
``V`` / ``v`` / ``N``        hardware+software version ``V1013``, software version ``v0113``,
                             serial number ``NOMR1``
``F``                        status flags (while open): bit 3 data overrun (frames towards the
                             host dropped), bit 7 bus error (opened at another bitrate than the
                             bus's); cleared by reading them, as on Lawicel adapters
``Z0``                       timestamps off (the only mode: ``Z1`` is refused)
``t`` ``T`` ``r`` ``R``      transmit a standard/extended data/remote frame (while open, not in
                             listen-only mode); answered ``z``/``Z`` + CR as Lawicel adapters do
(empty line)                 acknowledged (python-can sends one while setting the bitrate)
===========================  ===============================================================

Replies are CR for success and BEL (``\a``) for an error; anything else is refused with BEL.
That is the ``lawicel`` dialect (Lawicel CANUSB, USBtin; CANable 2.0 answers CR where these
answer ``z``). The original CANable firmware (the most common adapter) answers nothing but the
queries ``V``/``v``/``N``/``F``: that is the ``canable`` dialect, the default. The difference
matters to a host: python-can's ``slcan`` ``recv(0)`` returns None at every answer line, so a
loop that drains "until None" stops at each one (see ``tests/hil/test_slcan.py``).
While the channel is open, frames on the bus go to the host as ``t``/``T``/``r``/``R`` lines
without timestamps; error frames have no slcan form and are not forwarded.

Faults a real adapter shows, modelled because users hit them:

* **wrong bitrate**: opened at a bitrate other than the bus's, the adapter exchanges no frames
  (they are counted) and ``F`` reports a bus error;
* **host not reading**: the queue towards USB is bounded (``queue_limit_bytes``, as an adapter's
  FIFO is); frames that do not fit are dropped, counted and flagged as a data overrun;
* **host gone without closing**: the pty stays (this object holds the slave open, so the master
  never sees a hang-up and a new host can open the same path); ``C`` discards what was queued.

No wall clock affects what is forwarded; timestamps of the optional frame log (every frame through
the adapter, both directions) are wall time, as ``candump -L`` writes them.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import termios
import time
import tty
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

#: slcan bitrate commands ``S0``..``S8`` [bit/s] (the Lawicel/CANable table python-can uses).
BITRATE_CODES = {"0": 10_000, "1": 20_000, "2": 50_000, "3": 100_000, "4": 125_000,
                 "5": 250_000, "6": 500_000, "7": 750_000, "8": 1_000_000}
#: CAN clock of the ``sXXYY`` registers [Hz]: an SJA1000 on a 16 MHz crystal (python-can's
#: slcan interface requires ``BitTiming(f_clock=8_000_000)``).
BTR_CLOCK_HZ = 8_000_000
OK = b"\r"
ERROR = b"\a"
HW_VERSION = "10"
SW_VERSION = "13"
SERIAL_NUMBER = "OMR1"
#: Status flag bits of the ``F`` reply.
FLAG_DATA_OVERRUN = 0x08
FLAG_BUS_ERROR = 0x80
#: A command longer than this without CR is garbage (the longest, ``T`` + 8 bytes, is 26).
MAX_COMMAND_BYTES = 64
#: Which adapters' answers to emulate (see the module docstring).
DIALECTS = ("canable", "lawicel")
#: Answers the ``canable`` dialect does not send (acknowledgements, not query results).
_ACKS = frozenset({OK, ERROR, b"z" + OK, b"Z" + OK})
_HEX = frozenset("0123456789abcdefABCDEF")


def log_channel(device: str) -> str:
    """``device`` as a candump log's channel: its letters and digits (``/dev/pts/3`` → ``devpts3``).

    cantools and can-utils read the channel of a log line as an interface name; a path's
    slashes would make every line unreadable to them.
    """
    return "".join(ch for ch in device if ch.isascii() and ch.isalnum()) or "slcan"


@dataclass
class SlcanStats:
    """What went through the adapter (counters since it was created)."""

    frames_to_host: int = 0
    frames_from_host: int = 0
    #: bus frames dropped because the queue towards the host was full (data overrun).
    overrun_drops: int = 0
    #: bus frames not forwarded because the channel was closed (normal before ``O``).
    not_forwarded_closed: int = 0
    #: frames not exchanged because the host opened the channel at another bitrate.
    bitrate_mismatch_drops: int = 0
    #: error frames on the bus (slcan cannot carry them).
    error_frames_dropped: int = 0
    commands: int = 0
    #: commands answered with BEL.
    refused: int = 0
    #: times the channel was opened (``O``/``L``).
    opens: int = 0


def btr_bitrate(btr0: int, btr1: int, clock_hz: int = BTR_CLOCK_HZ) -> float:
    """Bitrate [bit/s] of SJA1000 bus-timing registers BTR0/BTR1 at CAN clock ``clock_hz``.

    A bit is 1 + (TSEG1 + 1) + (TSEG2 + 1) time quanta of (BRP + 1) clock periods.
    """
    brp = (btr0 & 0x3F) + 1
    tseg1 = (btr1 & 0x0F) + 1
    tseg2 = ((btr1 >> 4) & 0x07) + 1
    return clock_hz / (brp * (1 + tseg1 + tseg2))


def encode_frame(msg: can.Message) -> bytes:
    """The slcan line (with CR) of a classic CAN frame, as an adapter sends it to the host."""
    if msg.is_extended_id:
        head = f"{'R' if msg.is_remote_frame else 'T'}{msg.arbitration_id:08X}{msg.dlc:d}"
    else:
        head = f"{'r' if msg.is_remote_frame else 't'}{msg.arbitration_id:03X}{msg.dlc:d}"
    body = "" if msg.is_remote_frame else bytes(msg.data[:msg.dlc]).hex().upper()
    return (head + body).encode("ascii") + OK


def decode_frame(line: str) -> can.Message | None:
    """A ``t``/``T``/``r``/``R`` command (without CR) as a frame; None when it is malformed."""
    kind = line[:1]
    id_len = 3 if kind in ("t", "r") else 8
    if kind not in ("t", "T", "r", "R") or len(line) < 1 + id_len + 1:
        return None
    id_txt, dlc_txt, data_txt = line[1:1 + id_len], line[1 + id_len], line[2 + id_len:]
    if not set(id_txt) <= _HEX or not dlc_txt.isdigit() or not set(data_txt) <= _HEX:
        return None
    can_id, dlc = int(id_txt, 16), int(dlc_txt)
    remote = kind in ("r", "R")
    if dlc > 8 or can_id > (0x7FF if id_len == 3 else 0x1FFFFFFF):
        return None
    if len(data_txt) != (0 if remote else 2 * dlc):
        return None
    return can.Message(arbitration_id=can_id, is_extended_id=id_len == 8,
                       is_remote_frame=remote, dlc=dlc,
                       data=None if remote else bytes.fromhex(data_txt))


class SlcanPtyBus(can.BusABC):
    """The adapter: slcan on a pty towards the host, a python-can bus towards the emulator.

    ``bus_bitrate`` is the bitrate of the emulated CAN bus [bit/s]; the host must open the
    channel at it to exchange frames. ``link`` makes a symlink to the pty (a stable name such
    as ``/tmp/ttyOMR0`` instead of ``/dev/pts/N``). ``listener`` (e.g. a ``can.Logger``) gets
    every frame through the adapter with a wall-clock timestamp and the channel the host opens
    (the link, else the pty), as the host's own log names it; ``is_rx`` is from the host's
    point of view (False for what the host transmitted). ``dialect`` is one of
    :data:`DIALECTS`.
    """

    def __init__(self, *, bus_bitrate: int, link: str | Path | None = None,
                 listener: can.Listener | None = None, queue_limit_bytes: int = 4096,
                 dialect: str = "canable", **kwargs: Any) -> None:
        """Create the pty (raw: no echo, no CR/LF translation) and the optional link."""
        if bus_bitrate <= 0:
            raise ValueError(f"bus bitrate must be positive, got {bus_bitrate}")
        if dialect not in DIALECTS:
            raise ValueError(f"dialect must be one of {', '.join(DIALECTS)}, got {dialect!r}")
        self.dialect = dialect
        self._master, self._slave = os.openpty()
        try:
            tty.setraw(self._slave)
            os.set_blocking(self._master, False)
            self.tty_path = os.ttyname(self._slave)
            self.link = Path(link) if link is not None else None
            if self.link is not None:
                _make_link(self.link, self.tty_path)
        except BaseException:
            os.close(self._master)
            os.close(self._slave)
            raise
        #: The channel of the frame log's entries: the device the host opens (``omr-fw run -i
        #: slcan -c``), spelt as a candump log needs an interface name: letters and digits only.
        self.host_channel = log_channel(str(self.link) if self.link is not None
                                        else self.tty_path)
        self.bus_bitrate = bus_bitrate
        self.bitrate: float = float(bus_bitrate)  # what the host set last (S/s)
        self.is_open = False
        self.listen_only = False
        self.stats = SlcanStats()
        self._flags = 0
        self._listener = listener
        self._queue_limit = queue_limit_bytes
        self._to_host = bytearray()
        self._cmd = bytearray()
        self._from_host: deque[can.Message] = deque()
        self._closed = False
        super().__init__(channel=self.tty_path, **kwargs)
        self.channel_info = f"emulated slcan adapter on {self.tty_path}"

    # -- CAN side: what the emulator's nodes see --------------------------------------------

    def send(self, msg: can.Message, timeout: float | None = None) -> None:  # noqa: ARG002
        """A frame on the CAN bus: forwarded to the host while the channel is open.

        Never blocks (``timeout`` is moot): a full queue towards the host drops the frame, as
        an adapter's FIFO overflows.
        """
        if self._closed:
            raise can.CanOperationError(f"the adapter on {self.tty_path} is shut down")
        st = self.stats
        if msg.is_error_frame:
            st.error_frames_dropped += 1
        elif not self.is_open:
            st.not_forwarded_closed += 1
        elif not self._bitrate_matches():
            st.bitrate_mismatch_drops += 1
        else:
            line = encode_frame(msg)
            if len(self._to_host) + len(line) > self._queue_limit:
                st.overrun_drops += 1
                self._flags |= FLAG_DATA_OVERRUN
            else:
                self._to_host += line
                st.frames_to_host += 1
                self._log(msg, is_rx=True)
        self._service()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """Serve the host (answer commands, pass queued frames on), then return one frame."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            self._service()
            if self._from_host:
                return self._from_host.popleft(), False
            wait = None if deadline is None else deadline - time.monotonic()
            if wait is not None and wait <= 0:
                return None, False
            writers = [self._master] if self._to_host else []
            select.select([self._master], writers, [], wait)

    def shutdown(self) -> None:
        """Close the pty (the host then reads EOF/EIO, as on unplugging) and remove the link."""
        if self._closed:
            return
        self._closed = True
        super().shutdown()
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        if self.link is not None and self.link.is_symlink() \
                and str(self.link.readlink()) == self.tty_path:
            self.link.unlink()

    # -- host side ------------------------------------------------------------------------

    def _service(self) -> None:
        """Write what is queued towards the host; read, answer and queue what it sent."""
        if self._closed:
            return
        if self._to_host:
            try:
                written = os.write(self._master, self._to_host)
            except (BlockingIOError, InterruptedError):
                written = 0
            del self._to_host[:written]
        while True:
            try:
                chunk = os.read(self._master, 4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:   # EIO: no slave end open (cannot happen while we hold one)
                if exc.errno == errno.EIO:
                    return
                raise
            if not chunk:
                return
            self._feed(chunk)

    def _feed(self, chunk: bytes) -> None:
        for byte in chunk:
            if byte == 0x0D:
                self._answer(self._command(bytes(self._cmd)))
                self._cmd.clear()
            elif byte == 0x0A and not self._cmd:
                continue                       # LF after CR (a terminal's Enter): ignored
            elif len(self._cmd) >= MAX_COMMAND_BYTES:
                self._cmd.clear()
                self.stats.refused += 1
                self._answer(ERROR)
            else:
                self._cmd.append(byte)

    def _answer(self, reply: bytes) -> None:
        if self.dialect == "canable" and reply in _ACKS:
            return
        # Replies are never dropped: the host waits for them (the queue limit is for frames).
        self._to_host += reply
        try:
            written = os.write(self._master, self._to_host)
        except (BlockingIOError, InterruptedError):
            written = 0
        del self._to_host[:written]

    def _command(self, raw: bytes) -> bytes:
        """The reply to one command line (without its CR)."""
        self.stats.commands += 1
        try:
            line = raw.decode("ascii")
        except UnicodeDecodeError:
            line = "\x00"
        reply = self._dispatch(line)
        if reply == ERROR:
            self.stats.refused += 1
        return reply

    def _dispatch(self, line: str) -> bytes:
        kind, arg = line[:1], line[1:]
        if line == "":
            return OK
        if kind in ("t", "T", "r", "R"):
            return self._host_frame(line)
        if kind in ("O", "L") and not arg:
            if self.is_open:
                # CANable's open is idempotent (python-can opens twice when it sets a bitrate);
                # Lawicel adapters refuse an open channel.
                same = self.listen_only == (kind == "L")
                return OK if self.dialect == "canable" and same else ERROR
            self.is_open, self.listen_only = True, kind == "L"
            self.stats.opens += 1
            return OK
        if line == "C":
            self.is_open = self.listen_only = False
            self._to_host.clear()
            with contextlib.suppress(termios.error):
                termios.tcflush(self._slave, termios.TCIFLUSH)   # frames the host never read
            return OK
        if kind == "S" and arg in BITRATE_CODES and not self.is_open:
            self.bitrate = float(BITRATE_CODES[arg])
            return OK
        if kind == "s" and len(arg) == 4 and set(arg) <= _HEX and not self.is_open:
            self.bitrate = btr_bitrate(int(arg[:2], 16), int(arg[2:], 16))
            return OK
        if line == "V":
            return f"V{HW_VERSION}{SW_VERSION}".encode("ascii") + OK
        if line == "v":
            return f"v01{SW_VERSION}".encode("ascii") + OK
        if line == "N":
            return f"N{SERIAL_NUMBER}".encode("ascii") + OK
        if line == "F" and self.is_open:
            flags = self._flags | (0 if self._bitrate_matches() else FLAG_BUS_ERROR)
            self._flags = 0
            return f"F{flags:02X}".encode("ascii") + OK
        if line == "Z0":
            return OK
        return ERROR

    def _host_frame(self, line: str) -> bytes:
        msg = decode_frame(line)
        if msg is None or not self.is_open or self.listen_only:
            return ERROR
        if not self._bitrate_matches():
            self.stats.bitrate_mismatch_drops += 1
            self._flags |= FLAG_BUS_ERROR
            return ERROR
        msg.timestamp = time.time()
        msg.channel = self.tty_path
        self._from_host.append(msg)
        self.stats.frames_from_host += 1
        self._log(msg, is_rx=False)
        return (b"Z" if msg.is_extended_id else b"z") + OK

    def _bitrate_matches(self) -> bool:
        """Within 1 %: a BTR setting is an approximation of the nominal rate."""
        return abs(self.bitrate - self.bus_bitrate) <= 0.01 * self.bus_bitrate

    def _log(self, msg: can.Message, *, is_rx: bool) -> None:
        if self._listener is None:
            return
        self._listener.on_message_received(can.Message(
            timestamp=time.time(), arbitration_id=msg.arbitration_id,
            is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
            dlc=msg.dlc, data=msg.data, is_rx=is_rx, channel=self.host_channel))


def _make_link(link: Path, target: str) -> None:
    """Point ``link`` at ``target``; an existing symlink is replaced, any other file is not."""
    if link.is_symlink():
        link.unlink()
    elif link.exists():
        raise FileExistsError(errno.EEXIST, "exists and is not a symlink", str(link))
    link.symlink_to(target)
