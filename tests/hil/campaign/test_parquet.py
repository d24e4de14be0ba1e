"""The results table as Parquet beside the CSV (the parquet extra): typed, the CSV's content,
rewritten at checkpoints and when the campaign ends, resumed like the CSV."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import pytest

from hil.campaign import parquet

pq = pytest.importorskip("pyarrow.parquet")

SHORT = Path(__file__).resolve().parents[3] / "docs" / "campaigns" / "short.toml"


def csv_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def same_cell(text: str, value: Any) -> bool:
    """A Parquet value read back against the CSV's text of the same cell."""
    if text == "":
        return value is None
    if isinstance(value, bool):
        return text == ("true" if value else "false")
    if isinstance(value, float):
        return (math.isnan(value) and math.isnan(float(text))) or float(text) == value
    if isinstance(value, int):
        return int(text) == value
    return bool(text == value)


def assert_same_table(csv_path: Path, parquet_path: Path) -> None:
    rows = csv_rows(csv_path)
    table = pq.read_table(parquet_path)
    assert table.column_names == list(rows[0])
    assert table.num_rows == len(rows)
    back = table.to_pylist()
    for row, got in zip(rows, back, strict=True):
        bad = [k for k in row if not same_cell(row[k], got[k])]
        assert not bad, (row["index"], bad[:3], [(row[k], got[k]) for k in bad[:3]])


def test_the_parquet_file_holds_the_csv_typed(tmp_path: Path, cli: Any) -> None:
    camp = tmp_path / "c.toml"
    camp.write_text(SHORT.read_text(encoding="utf-8"))
    res = cli("campaign", str(camp), "--workers", "0", "--json")
    assert res.code == 0, res.err
    table_csv = camp.with_suffix(".results.csv")
    table_pq = camp.with_suffix(".results.parquet")
    assert table_pq.exists()
    assert f"\"parquet\": \"{table_pq}\"" in res.out
    assert_same_table(table_csv, table_pq)
    schema = pq.read_schema(table_pq)
    types = {name: str(schema.field(name).type) for name in schema.names}
    assert types["index"] == "int64"
    assert types["noise_seed"] == "int64"
    assert types["failed"] == "bool"
    assert types["max_pos_err_m"] == "double"
    assert types["plant.motor_lag_s"] == "double"
    assert types["command"] == "string"
    assert types["plant.wheel_slip"] == "string"                  # four numbers in one cell


def test_a_resumed_campaign_rewrites_the_parquet_file_from_every_row(tmp_path: Path,
                                                                    cli: Any) -> None:
    camp = tmp_path / "c.toml"
    camp.write_text(SHORT.read_text(encoding="utf-8"))
    assert cli("campaign", str(camp), "--workers", "0").code == 0
    table_csv = camp.with_suffix(".results.csv")
    table_pq = camp.with_suffix(".results.parquet")
    full = table_csv.read_text().splitlines(keepends=True)
    table_csv.write_text("".join(full[:3]) + full[3][:25])      # stopped during run 3's row
    table_pq.unlink()
    assert cli("campaign", str(camp), "--workers", "0").code == 0
    assert pq.read_table(table_pq).num_rows == 6
    assert_same_table(table_csv, table_pq)


def test_column_types_come_from_the_text() -> None:
    assert parquet.column_values(["true", "", "false"]) == ("bool", [True, None, False])
    assert parquet.column_values(["1", "-2", ""]) == ("int64", [1, -2, None])
    assert parquet.column_values(["1", "0.5"]) == ("float64", [1.0, 0.5])
    kind, values = parquet.column_values(["nan", "inf", "1e-05"])
    assert kind == "float64"
    assert math.isnan(values[0])
    assert values[1:] == [math.inf, 1e-05]
    assert parquet.column_values([str(2**63), "1"])[0] == "float64"   # beyond int64
    assert parquet.column_values(["0.1 0.2", "1"])[0] == "string"
    assert parquet.column_values(["", ""]) == ("string", [None, None])


def test_a_checkpoint_writes_once_its_interval_has_passed(tmp_path: Path) -> None:
    now = [0.0]
    snap = parquet.Snapshots(tmp_path / "t.parquet", every_s=30.0, clock=lambda: now[0])
    rows = [{"index": "0", "x": "1.5"}]
    now[0] = 29.9
    assert not snap.checkpoint(["index", "x"], rows)
    assert not snap.path.exists()
    now[0] = 30.0
    assert snap.checkpoint(["index", "x"], rows)
    assert pq.read_table(snap.path).to_pylist() == [{"index": 0, "x": 1.5}]
    rows.append({"index": "1", "x": ""})
    now[0] = 59.0
    assert not snap.checkpoint(["index", "x"], rows)                 # 29 s after the last write
    assert pq.read_table(snap.path).num_rows == 1
    now[0] = 60.0
    assert snap.checkpoint(["index", "x"], rows)
    assert pq.read_table(snap.path).to_pylist()[1] == {"index": 1, "x": None}
