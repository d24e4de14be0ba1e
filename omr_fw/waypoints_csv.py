"""Waypoints from a CSV file (``trajectory.waypoints_file``): ``trajectory.waypoints`` rows.

The file has a header naming its columns: ``x_m`` and ``y_m`` [m], and optionally ``stop``
(1/0, true/false, yes/no or empty), ``wait_s`` [s] (empty = 0, ``host`` = until the host sends
Resume; only on a stop) and
``heading_deg`` (the robot's heading there, empty = none; ``trajectory.waypoint_headings_deg``).
Lines that are empty or start with ``#`` are skipped. Every bad row is refused with its line
number, so a file measured by hand or exported from a survey tool is fixed where it is wrong.

It lives outside :mod:`omr_fw.trajectory` because the configuration, which the robot loads too,
reads it: the waypoints are part of what the tables were baked for.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from omr_fw.config import HOST_WAIT, HOST_WAIT_WORD
from omr_fw.errors import ConfigError
from omr_fw.files import TEXT_FILE_CAP_BYTES, read_regular_file

COLUMNS = ("x_m", "y_m", "stop", "wait_s", "heading_deg")
_TRUE = {"1", "true", "yes"}
_FALSE = {"0", "false", "no", ""}


Rows = tuple[tuple[float, ...], ...]
Headings = tuple[tuple[float, float], ...]


def read_waypoints(path: str | Path) -> tuple[Rows, Headings]:
    """The waypoints of the CSV file ``path`` and their headings.

    Waypoints are (x, y) or, for a stop, (x, y, wait_s) (:data:`~omr_fw.config.HOST_WAIT`
    for one that waits for the host); headings (waypoint number from 1,
    heading [deg]) for the rows that give one.
    """
    data = read_regular_file(path, TEXT_FILE_CAP_BYTES, ConfigError, "a CSV file")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ConfigError("not a CSV file (not UTF-8 text)", str(path)) from None
    return parse_waypoints(text, str(path))


def _number(text: str, column: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{column}: expected a number, got {text!r}", where) from None
    if not math.isfinite(value):
        raise ConfigError(f"{column}: expected a finite number, got {text!r}", where)
    return value


def parse_waypoints(text: str, source: str) -> tuple[Rows, Headings]:
    """Parse CSV ``text``; errors name ``source:LINE``."""
    rows = [(n, line) for n, line in enumerate(text.splitlines(), start=1)
            if line.strip() and not line.lstrip().startswith("#")]
    if not rows:
        raise ConfigError("no header line (expected columns x_m, y_m and optionally stop, "
                          "wait_s, heading_deg)", source)
    head_line, head = rows[0]
    names = [c.strip() for c in next(csv.reader([head]))]
    unknown = [c for c in names if c not in COLUMNS]
    if unknown or "x_m" not in names or "y_m" not in names or len(set(names)) != len(names):
        raise ConfigError(f"the header must name x_m and y_m and may name stop, wait_s and "
                          f"heading_deg, each once; got {', '.join(names)}",
                          f"{source}:{head_line}")
    out: list[tuple[float, ...]] = []
    headings: list[tuple[float, float]] = []
    for n, line in rows[1:]:
        where = f"{source}:{n}"
        cells = [c.strip() for c in next(csv.reader(io.StringIO(line)))]
        if len(cells) != len(names):
            raise ConfigError(f"expected {len(names)} values ({', '.join(names)}), got "
                              f"{len(cells)}", where)
        row = dict(zip(names, cells, strict=True))
        x = _number(row["x_m"], "x_m", where)
        y = _number(row["y_m"], "y_m", where)
        flag = row.get("stop", "").lower()
        if flag not in _TRUE | _FALSE:
            raise ConfigError(f"stop: expected 1/0, true/false, yes/no or empty, got "
                              f"{row['stop']!r}", where)
        wait_text = row.get("wait_s", "")
        if wait_text.lower() == HOST_WAIT_WORD:
            wait = HOST_WAIT
        else:
            wait = _number(wait_text, "wait_s", where) if wait_text else 0.0
            if wait < 0.0:
                raise ConfigError(f"wait_s: must be at least 0 or {HOST_WAIT_WORD}, got "
                                  f"{wait_text}", where)
        if wait != 0.0 and flag not in _TRUE:
            raise ConfigError("wait_s is given but the row is not a stop (stop = 1)", where)
        out.append((x, y, wait) if flag in _TRUE else (x, y))
        heading_text = row.get("heading_deg", "")
        if heading_text:
            headings.append((float(len(out)), _number(heading_text, "heading_deg", where)))
    if len(out) < 2:
        raise ConfigError(f"need at least two waypoints, got {len(out)}", source)
    return tuple(out), tuple(headings)
