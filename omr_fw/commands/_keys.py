r"""Terminal bytes to drive keys: arrows' escape sequences, letters, control characters.

The terminal runs without ISIG (see :mod:`._terminal`), so Ctrl-C, Ctrl-D, Ctrl-Z and Ctrl-\
arrive here as bytes and all mean QUIT: no key leaves the robot driving while the tool is
suspended. An arrow is ``ESC [ X`` or ``ESC O X`` (with modifier parameters, ``ESC [ 1 ; 5 A``,
it is still the arrow); other sequences are skipped whole. A lone Esc is told from the start of
a sequence by time: when nothing follows within :data:`ESC_TIMEOUT_S` it is QUIT. Esc followed
by another byte (Alt+key) is QUIT too. Times are arguments, so tests run on a simulated clock.
"""

from __future__ import annotations

import math

from omr_fw.commands._teleop import Key

#: Seconds after a lone Esc byte before it counts as the Esc key, not a sequence's start. A
#: sequence split across reads (SSH) arrives within this; a real Esc quits this much later.
ESC_TIMEOUT_S = 0.1

ESC = 0x1B
#: Single bytes and what they mean (upper case too, so Caps Lock changes nothing).
BYTE_KEYS: dict[int, Key] = {
    **{ord(c): Key.FORWARD for c in "wW"}, **{ord(c): Key.BACK for c in "sS"},
    **{ord(c): Key.LEFT for c in "aA"}, **{ord(c): Key.RIGHT for c in "dD"},
    **{ord(c): Key.TURN_LEFT for c in ",<"}, **{ord(c): Key.TURN_RIGHT for c in ".>"},
    ord(" "): Key.STOP, **{ord(c): Key.FASTER for c in "+="},
    **{ord(c): Key.SLOWER for c in "-_"}, **{ord(c): Key.QUIT for c in "qQ"},
    0x03: Key.QUIT, 0x04: Key.QUIT, 0x1A: Key.QUIT, 0x1C: Key.QUIT,
}
#: Final bytes of the arrow sequences.
ARROWS = {ord("A"): Key.FORWARD, ord("B"): Key.BACK, ord("C"): Key.RIGHT, ord("D"): Key.LEFT}


class KeyDecoder:
    """Bytes in (any split), keys out; :meth:`flush` turns a lone Esc into QUIT in time."""

    def __init__(self, esc_timeout_s: float = ESC_TIMEOUT_S) -> None:
        """``esc_timeout_s``: how long an Esc waits for the rest of a sequence."""
        self.esc_timeout_s = esc_timeout_s
        #: The bytes of an unfinished escape sequence.
        self._seq = bytearray()
        self._esc_s = -math.inf

    def feed(self, data: bytes, now_s: float) -> list[Key]:
        """The keys in ``data`` (received at ``now_s``), then any lone Esc that timed out."""
        keys = self.flush(now_s)
        for byte in data:
            key = self._byte(byte, now_s)
            if key is not None:
                keys.append(key)
        return keys

    def _byte(self, byte: int, now_s: float) -> Key | None:
        seq = self._seq
        if not seq:
            if byte == ESC:
                seq.append(byte)
                self._esc_s = now_s
                return None
            return BYTE_KEYS.get(byte)
        if len(seq) == 1:
            if byte in (ord("["), ord("O")):
                seq.append(byte)
                return None
            seq.clear()
            return Key.QUIT             # Esc, or Esc + key (Alt+key)
        if 0x40 <= byte <= 0x7E:        # a sequence's final byte
            seq.clear()
            return ARROWS.get(byte)
        seq.append(byte)
        if len(seq) > 16:               # not a sequence a terminal sends: drop it
            seq.clear()
        return None

    def flush(self, now_s: float) -> list[Key]:
        """QUIT when a lone Esc has waited ``esc_timeout_s`` for more; else nothing."""
        if len(self._seq) == 1 and now_s - self._esc_s >= self.esc_timeout_s:
            self._seq.clear()
            return [Key.QUIT]
        return []

    def deadline_s(self) -> float:
        """When :meth:`flush` must be called next (inf: no Esc waiting)."""
        return self._esc_s + self.esc_timeout_s if len(self._seq) == 1 else math.inf
