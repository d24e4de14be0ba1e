"""The results table: one CSV row per finished run, appended as each run ends.

Every row carries the campaign file's SHA-256, so a table is never resumed by another campaign;
on opening, rows already there are read back and their indices are not run again. A row cut
short by a stopped campaign (its last line incomplete) is dropped and that run done again. The
columns are those of the first row; a later row with new keys (another motor protocol's report)
rewrites the file with the union of both.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

from omr_fw.errors import ConfigError

#: The columns every row starts with, in this order.
LEAD = ("index", "campaign_sha256", "failed", "outcome", "outcome_reason", "design", "rate_hz",
        "noise_seed", "inject", "fault", "stop_latency_s", "run_wall_s", "command")


class ResultsTable:
    """A CSV results file opened for one campaign (``sha256``), resumable."""

    def __init__(self, path: str | Path, sha256: str) -> None:
        self.path = Path(path)
        self.sha256 = sha256
        self.columns: list[str] = []
        self.rows: dict[int, dict[str, str]] = {}
        if self.path.exists():
            self._read()

    def _read(self) -> None:
        with self.path.open(newline="", encoding="utf-8") as fh:
            text = fh.read()
        complete = text.endswith("\n")
        lines = list(csv.reader(text.splitlines(keepends=True)))
        if not lines:
            return
        header, body = lines[0], lines[1:]
        if "index" not in header or "campaign_sha256" not in header:
            raise ConfigError("not a campaign results table (no index and campaign_sha256 "
                              "columns)", str(self.path))
        if body and not complete:
            body = body[:-1]
        for values in body:
            if len(values) != len(header):
                continue
            row = dict(zip(header, values, strict=True))
            if row["campaign_sha256"] != self.sha256:
                raise ConfigError(f"written by another campaign file (sha256 "
                                  f"{row['campaign_sha256'][:12]}..., this one "
                                  f"{self.sha256[:12]}...): give another --results file",
                                  str(self.path))
            self.rows[int(row["index"])] = row
        self.columns = header
        self._rewrite()

    def ordered(self) -> list[dict[str, str]]:
        """The rows (CSV text by column) by run index."""
        return [self.rows[i] for i in sorted(self.rows)]

    def done(self) -> set[int]:
        """Indices of the runs already in the table."""
        return set(self.rows)

    def append(self, row: dict[str, Any]) -> None:
        """Write one finished run's row and flush it to disk."""
        text = {k: _cell(v) for k, v in row.items()}
        text["campaign_sha256"] = self.sha256
        new = [k for k in text if k not in self.columns]
        self.rows[int(row["index"])] = text
        if new:
            lead = [k for k in LEAD if k in text or k in self.columns]
            rest = sorted((set(self.columns) | set(text)) - set(lead))
            self.columns = lead + rest
            self._rewrite()
            return
        with self.path.open("a", newline="", encoding="utf-8") as fh:
            csv.DictWriter(fh, self.columns, restval="").writerow(text)
            fh.flush()
            os.fsync(fh.fileno())

    def _rewrite(self) -> None:
        tmp = self.path.with_name(self.path.name + ".tmp")
        with tmp.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, self.columns, restval="")
            writer.writeheader()
            for index in sorted(self.rows):
                writer.writerow(self.rows[index])
            fh.flush()
            os.fsync(fh.fileno())
        tmp.replace(self.path)


def _cell(value: Any) -> str:
    """A value as CSV text: floats by ``repr`` (exact), None as empty, bools as true/false."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return " ".join(repr(v) if isinstance(v, float) else str(v) for v in value)
    return str(value)
