r"""The terminal side of the keyboard drive: key-at-a-time input, and the mode put back.

POSIX termios only (Linux, a Raspberry Pi, macOS); there is no Windows console support. The mode
keeps output processing (``\n`` still starts a line) and turns off line buffering, echo, signal
keys (ISIG: Ctrl-C and Ctrl-Z come in as bytes and quit, so the drive always ends through its
stop) and flow control (IXON: Ctrl-S would freeze the status line). Keys typed before the drive
starts are discarded, so type-ahead cannot move the robot.
"""

from __future__ import annotations

import os
import termios
from collections.abc import Iterator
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
