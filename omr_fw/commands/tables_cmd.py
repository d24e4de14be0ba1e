"""``omr-fw tables info|export``: look into a baked tables file."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import IO, Any

import numpy as np

from omr_fw.errors import TablesError
from omr_fw.tables import Tables, default_tables_path, describe, read_tables, summarize

#: CSV names of the first columns; every other stored column follows under its own name.
CSV_NAMES = {"k1_1_s": "k1", "k2_1_s": "k2", "k3_1_s": "k3"}
CSV_FIRST = ("x_m", "y_m", "phi_rad", "vx_m_s", "vy_m_s", "omega_rad_s", "k1_1_s", "k2_1_s",
             "k3_1_s")


def add_subparser(subparsers: Any) -> None:
    """Register ``tables`` and its actions."""
    parser = subparsers.add_parser("tables", help="inspect or export a baked tables file")
    actions = parser.add_subparsers(title="actions", dest="action", metavar="ACTION",
                                    required=True)
    info = actions.add_parser("info", help="header and summary figures of a tables file")
    info.add_argument("file", metavar="FILE", nargs="?",
                      help=f"tables file; default: {default_tables_path()}")
    info.add_argument("--json", action="store_true",
                      help="print one JSON object on one line instead")
    info.set_defaults(func=_info)
    export = actions.add_parser("export", help="write the rows as CSV")
    export.add_argument("file", metavar="FILE", help="tables file")
    export.add_argument("--csv", metavar="OUT", required=True,
                        help="CSV file to write ('-' = standard output)")
    export.set_defaults(func=_export)


def _path(args: argparse.Namespace) -> Path:
    return Path(args.file) if args.file else default_tables_path()


def _info(args: argparse.Namespace) -> int:
    path = _path(args)
    tables = read_tables(path)
    summary = {"file": str(path), **summarize(tables)}
    if args.json:
        print(json.dumps(summary, ensure_ascii=False, allow_nan=False, separators=(",", ":")))
        return 0
    h = tables.header
    print(f"{path}: omr-fw tables, format version {h['format_version']}, baked by omr-fw "
          f"{h.get('tool_version', '?')} at {h.get('created', '?')}")
    print(f"config hash {h.get('config_hash', '?')}")
    print(f"DBC sha256 {h.get('dbc_sha256') or 'not recorded (baked before the field existed)'}")
    print(describe(summary))
    print("columns:")
    for i, c in enumerate(h["columns"]):
        print(f"  {i:2d} {c['name']:<15} [{c['unit']}] {c.get('doc', '')}")
    return 0


def _export(args: argparse.Namespace) -> int:
    tables = read_tables(args.file)
    if args.csv == "-":
        _write_csv(tables, sys.stdout)
        return 0
    try:
        with Path(args.csv).open("w", encoding="utf-8", newline="") as fh:
            _write_csv(tables, fh)
    except OSError as exc:
        raise TablesError(f"cannot write the CSV ({exc.strerror or exc})", args.csv) from None
    print(f"wrote {tables.n_rows} rows to {args.csv}", file=sys.stderr)
    return 0


def _write_csv(tables: Tables, fh: IO[str]) -> None:
    """``t_s`` (k / rate, computed) then the stored columns, float32 values round-tripping."""
    order = [*CSV_FIRST, *(c for c in tables.columns if c not in CSV_FIRST)]
    names = ["t_s", *(CSV_NAMES.get(c, c) for c in order)]
    cols = [tables.col(c) for c in order]
    t_s = np.arange(tables.n_rows, dtype=np.float64) / tables.rate_hz
    out = np.column_stack((t_s, tables.data[:, cols].astype(np.float64)))
    fmt = ["%.10g"] + ["%.9g"] * len(cols)  # 9 significant digits round-trip a float32
    fh.write(",".join(names) + "\n")
    np.savetxt(fh, out, fmt=fmt, delimiter=",")
