r"""The terminal side of the keyboard drive: key-at-a-time input, and the mode put back.

POSIX termios only (Linux, a Raspberry Pi, macOS); there is no Windows console support. The mode
keeps output processing (``\n`` still starts a line) and turns off line buffering, echo, signal
keys (ISIG: Ctrl-C and Ctrl-Z come in as bytes and quit, so the drive always ends through its
stop) and flow control (IXON: Ctrl-S would freeze the status line). Keys typed before the drive
starts are discarded, so type-ahead cannot move the robot. Output goes straight to the file
descriptor (no Python buffer), so a terminal that went away loses the status line and nothing
else: no buffered text fails again at exit.
"""

from __future__ import annotations

import errno
import os
import select
import termios
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from typing import IO, Any


def tty_fd_of(stream: IO[Any]) -> int | None:
    """The file descriptor of ``stream`` when it is a terminal, else None."""
    try:
        fd = stream.fileno()
    except (OSError, ValueError, AttributeError):  # io.UnsupportedOperation is an OSError
        return None
    return fd if os.isatty(fd) else None


def key_mode(attrs: list[Any]) -> list[Any]:
    """``attrs`` (from tcgetattr) changed for reading single keys; the input is not changed."""
    new = [*attrs[:6], list(attrs[6])]
    new[0] &= ~(termios.IXON | termios.ICRNL)
    new[3] &= ~(termios.ICANON | termios.ECHO | termios.ISIG | termios.IEXTEN)
    new[6][termios.VMIN] = 1
    new[6][termios.VTIME] = 0
    return new


@contextmanager
def keys_mode(fd: int) -> Iterator[None]:
    """The terminal ``fd`` in key mode for the block; its mode restored on every way out.

    Restoring uses TCSANOW (TCSADRAIN would wait for output nobody reads on a terminal that
    went away); a terminal that is gone (EIO) cannot be restored, and that is not an error.
    """
    saved = termios.tcgetattr(fd)
    termios.tcsetattr(fd, termios.TCSANOW, key_mode(saved))
    termios.tcflush(fd, termios.TCIFLUSH)
    try:
        yield
    finally:
        with suppress(termios.error, OSError):
            termios.tcsetattr(fd, termios.TCSANOW, saved)


class TerminalOut:
    """Writes to the terminal; a terminal that went away (EIO, EPIPE) silences it, no error."""

    def __init__(self, fd: int) -> None:
        """``fd``: where the status line goes (the terminal)."""
        self.fd = fd
        self.gone = False
        self._shown = ""

    def write(self, text: str) -> None:
        """Write ``text`` as it is."""
        if self.gone:
            return
        try:
            os.write(self.fd, text.encode())
        except OSError:
            self.gone = True

    def show(self, line: str) -> None:
        """Redraw the status line in place when it changed (cut to the terminal's width)."""
        if line == self._shown:
            return
        self._shown = line
        try:
            width = os.get_terminal_size(self.fd).columns
        except OSError:
            width = 0
        if width > 1:       # 0: a terminal that does not say
            line = line[:width - 1]
        self.write("\r" + line + "\x1b[K")


def terminal_read(fd: int) -> Callable[[float], bytes | None]:
    """``read`` over a terminal fd: a hung-up terminal (EIO) reads as the end of input."""
    def read(timeout_s: float) -> bytes | None:
        """Bytes, None when none came within ``timeout_s``, b"" at the end of input."""
        ready, _, _ = select.select([fd], [], [], timeout_s)
        if not ready:
            return None
        try:
            return os.read(fd, 1024)
        except OSError as exc:
            if exc.errno == errno.EIO:
                return b""
            raise
    return read
