"""Reproducible Gaussian noise streams: the same seed gives the same frames, bit for bit.

Why blocks: one ``Generator.standard_normal()`` call costs about a microsecond, so normals are
drawn 1024 at a time and handed out one by one; the sequence is the same as drawing them singly
in the same order. Each noise source gets its own child seed (:func:`streams`), so switching one
noise off does not change another's realisation.
"""

from __future__ import annotations

import numpy as np

BLOCK = 1024


class NormalStream:
    """Standard normal numbers from a PCG64 generator, one at a time."""

    __slots__ = ("_block", "_gen", "_i")

    def __init__(self, seed: np.random.SeedSequence) -> None:
        self._gen = np.random.Generator(np.random.PCG64(seed))
        self._block: list[float] = []
        self._i = 0

    def next(self) -> float:
        """The next standard normal number."""
        if self._i >= len(self._block):
            self._block = self._gen.standard_normal(BLOCK).tolist()
            self._i = 0
        value = self._block[self._i]
        self._i += 1
        return value


def streams(seed: int, count: int) -> list[NormalStream]:
    """``count`` independent streams derived from one seed."""
    return [NormalStream(child) for child in np.random.SeedSequence(seed).spawn(count)]
