"""The results table as Parquet beside the CSV, where ``pyarrow`` is installed (``parquet`` extra).

The CSV stays the journal: a row is appended and flushed as its run ends, which is what makes a
stopped campaign resumable, and Parquet files cannot be appended to. The Parquet file is a typed
snapshot of the whole table (``CAMPAIGN.results.parquet`` beside ``CAMPAIGN.results.csv``),
rewritten from the rows the CSV holds at every checkpoint (at most every :data:`EVERY_S` of
wall time while the campaign runs, and when it ends or is stopped) to a temporary file renamed
over the old one: it never holds a row the CSV lacks and is never half-written, and a table
whose columns grew (another motor protocol's report) needs nothing special. Rewriting costs
time in the number of rows, once per checkpoint: milliseconds for thousands of rows.

Column types come from the CSV text, so a resumed table gets the same types as a fresh one:
every cell ``true``/``false`` → bool, every cell an integer that fits in 64 bits → int64, every
cell a number → float64 (the CSV's ``repr`` text reads back as the same double), else string;
an empty cell is null. Per-wheel values (four numbers in one cell) stay text.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: Longest wall time between two snapshots while a campaign runs [s].
EVERY_S = 30.0
_INT = re.compile(r"-?[0-9]+")


def available() -> bool:
    """Whether pyarrow imports (the ``parquet`` extra)."""
    try:
        import pyarrow.parquet  # noqa: F401, PLC0415 (optional extra, lazily)
    except ImportError:
        return False
    return True


def parquet_path(csv_path: str | Path) -> Path:
    """Where the snapshot of ``csv_path`` goes: the same name with ``.parquet``."""
    return Path(csv_path).with_suffix(".parquet")


def column_values(cells: list[str]) -> tuple[str, list[Any]]:
    """One CSV column's type name (bool, int64, float64, string) and typed values (None: empty)."""
    given = [c for c in cells if c != ""]
    kind = "string"
    if given and all(c in ("true", "false") for c in given):
        kind = "bool"
    elif given and all(_INT.fullmatch(c) and -2**63 <= int(c) < 2**63 for c in given):
        kind = "int64"
    elif given and all(_is_float(c) for c in given):
        kind = "float64"
    convert: dict[str, Callable[[str], Any]] = {
        "bool": lambda c: c == "true", "int64": int, "float64": float, "string": str}
    return kind, [None if c == "" else convert[kind](c) for c in cells]


def _is_float(text: str) -> bool:
    try:
        value = float(text)
    except ValueError:
        return False
    return math.isfinite(value) or text.lower().lstrip("+-") in ("nan", "inf", "infinity")


def write(path: str | Path, columns: list[str], rows: list[dict[str, str]]) -> Path:
    """Write ``rows`` (CSV text by column) as one Parquet file, atomically; returns its path."""
    import pyarrow as pa  # noqa: PLC0415 (optional extra, lazily)
    import pyarrow.parquet as pq  # noqa: PLC0415

    types = {"bool": pa.bool_(), "int64": pa.int64(), "float64": pa.float64(),
             "string": pa.string()}
    arrays = []
    for col in columns:
        kind, values = column_values([r.get(col, "") for r in rows])
        arrays.append(pa.array(values, type=types[kind]))
    out = Path(path)
    tmp = out.with_name(out.name + ".tmp")
    pq.write_table(pa.Table.from_arrays(arrays, names=list(columns)), tmp)
    tmp.replace(out)
    return out


class Snapshots:
    """Rewrites the Parquet snapshot of a results table at most every ``every_s`` seconds."""

    def __init__(self, path: str | Path, every_s: float = EVERY_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.path = Path(path)
        self.every_s = every_s
        self.clock = clock
        self.last_s = clock()

    def due(self) -> bool:
        """Whether ``every_s`` has passed since the last write (ask before building the rows)."""
        return self.clock() - self.last_s >= self.every_s

    def checkpoint(self, columns: list[str], rows: list[dict[str, str]]) -> bool:
        """Write when ``every_s`` has passed since the last write; whether it wrote."""
        if not self.due():
            return False
        self.write(columns, rows)
        return True

    def write(self, columns: list[str], rows: list[dict[str, str]]) -> None:
        """Write now."""
        write(self.path, columns, rows)
        self.last_s = self.clock()
