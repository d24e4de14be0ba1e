"""Reading matplotlib figures back in tests: the title, the artists of a mark, a line's points.

Tests check what a figure draws through its objects, never its pixels; the drawing code tags
each mark's artists with a ``gid``.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def suptitle(fig: Any) -> str:
    """The figure's own title (``Figure.get_suptitle`` from matplotlib 3.8 on)."""
    getter = getattr(fig, "get_suptitle", None)
    return str(getter() if getter is not None else fig._suptitle.get_text())


def by_gid(ax: Any, gid: str) -> list[Any]:
    """The artists of ``ax`` tagged ``gid``, in drawing order."""
    return [a for a in ax.get_children() if a.get_gid() == gid]


def xy(line: Any) -> np.ndarray:
    """A line's points, ``(n, 2)``."""
    return np.column_stack([np.asarray(line.get_xdata(), float),
                            np.asarray(line.get_ydata(), float)])
