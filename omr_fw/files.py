"""Reading an input file the user names: a regular file, of bounded size, or a clear error.

Every file omr-fw and omr-hil read on a user's word (configuration, plant, tables, DBC) goes
through :func:`read_regular_file`, so none of them can be made to block or to exhaust memory:
``/dev/zero`` or ``/dev/urandom`` would be read without end, and a FIFO with no writer blocks
``open`` itself. The file is opened non-blocking, checked to be a regular file on the open
descriptor (no window between a check and the open), and read up to its cap.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from omr_fw.errors import OmrError

#: Largest configuration, plant or DBC file read [bytes]: the shipped ones are a few kB.
TEXT_FILE_CAP_BYTES = 1 << 20
#: Largest tables file read [bytes]: 10 kHz for a 20-minute mission with every optional column
#: (21 float32 columns) is about 200 MB.
TABLES_FILE_CAP_BYTES = 256 << 20


def read_regular_file(path: str | Path, cap_bytes: int, error: type[OmrError],
                      what: str) -> bytes:
    """The bytes of the regular file ``path``, at most ``cap_bytes`` of them.

    Raises ``error`` (with the path as its place) when the file is missing, not a regular file
    (a directory, a FIFO, a device), unreadable or larger than the cap; ``what`` names the
    expected kind of file in the message ("a TOML file").
    """
    where = str(path)
    try:
        fd = os.open(where, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise error("file not found", where) from None
    except IsADirectoryError:
        raise error(f"is a directory, expected {what}", where) from None
    except PermissionError:
        raise error("permission denied", where) from None
    except OSError as exc:
        raise error(f"cannot open ({exc.strerror or exc})", where) from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise error(f"is a directory, expected {what}", where)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"not a regular file ({_kind(st.st_mode)}), expected {what}", where)
        if st.st_size > cap_bytes:
            raise error(f"{st.st_size} bytes, larger than the {cap_bytes}-byte limit for "
                        f"{what}", where)
        chunks: list[bytes] = []
        size = 0
        while size <= cap_bytes:
            chunk = os.read(fd, min(1 << 20, cap_bytes + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        if size > cap_bytes:
            raise error(f"larger than the {cap_bytes}-byte limit for {what}", where)
        return b"".join(chunks)
    except OSError as exc:
        if exc.errno == errno.EISDIR:
            raise error(f"is a directory, expected {what}", where) from None
        raise error(f"cannot read ({exc.strerror or exc})", where) from None
    finally:
        os.close(fd)


def _kind(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a plain file"
