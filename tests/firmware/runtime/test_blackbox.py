"""The black box keeps the last N ticks, oldest first, by name, and writes each dump to a new file.

Its rows are checked against the frames on the bus of a SIL run, its fault dump against the exit
dump, and its files against planted symlinks and files.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

import can
import cantools
import pytest

from omr_fw.runtime.blackbox import FIELDS, BlackBox, check_writable


def test_ring_keeps_the_most_recent_ticks_in_order(tmp_path: Path) -> None:
    bb = BlackBox(capacity=5)
    for k in range(12):
        bb.record([float(k)] + [k * 0.5] * (len(FIELDS) - 1))
    rows = bb.rows()
    assert [r[0] for r in rows] == [7, 8, 9, 10, 11]
    path = bb.dump(tmp_path / "sub" / "bb.csv")
    with path.open() as fh:
        table = list(csv.reader(fh))
    assert tuple(table[0]) == FIELDS
    assert [int(r[0]) for r in table[1:]] == [7, 8, 9, 10, 11]
    assert float(table[-1][4]) == 5.5


def test_partial_ring(tmp_path: Path) -> None:
    bb = BlackBox(capacity=100)
    bb.record([1.0] * len(FIELDS))
    assert bb.count == 1
    assert len(bb.rows()) == 1


# --------------------------------------------------------------------------- by name, in a SIL
def _sil(tmp_path: Path) -> tuple[Any, Any]:
    from hil.plant_config import load_plant
    from hil.sil import Rig
    from omr_fw.bake import bake
    from omr_fw.config import Config

    cfg = Config()
    return Rig(cfg, load_plant("default", []), bake(cfg),
               blackbox_path=tmp_path / "bb.csv"), cfg


def test_rows_hold_what_was_on_the_bus(tmp_path: Path) -> None:
    """Each row's feedback and command columns are the values the frames of that tick carried,
    decoded by cantools from a listener on the bus: a swap of columns fails here."""
    from omr_fw.protocol.dbc import default_dbc_path

    db: Any = cantools.database.load_file(str(default_dbc_path()))
    rig, cfg = _sil(tmp_path)
    listener = can.Bus(interface="virtual", channel=rig.channel)
    fb = [0.0] * 4
    cmd = [0.0] * 4
    enable = 0.0
    expected: dict[int, dict[str, float]] = {}
    try:
        rig.fw.request_autostart()
        for k in range(round(2.0 / cfg.period_s)):
            rig.step(k)
            while (msg := listener.recv(0.0)) is not None:
                m = db.get_message_by_frame_id(msg.arbitration_id)
                v: Any = m.decode(msg.data, decode_choices=False)
                if m.name.startswith("WheelFb"):
                    n = int(m.name[-1])
                    fb[n - 1] = v[f"W{n}_Speed"]
                elif m.name == "MotorCmdA":
                    cmd[0], cmd[1] = v["W1_SpeedCmd"], v["W2_SpeedCmd"]
                elif m.name == "MotorCmdB":
                    cmd[2], cmd[3] = v["W3_SpeedCmd"], v["W4_SpeedCmd"]
                elif m.name == "MotorEnable":
                    enable = v["Motor_Enable"]
            expected[k] = {**{f"fb_w{i + 1}_rad_s": fb[i] for i in range(4)},
                           **{f"cmd_w{i + 1}_rad_s": cmd[i] for i in range(4)},
                           "enabled": enable, "tick": k, "state": int(rig.fw.sm.state)}
        rows = rig.fw.blackbox.named_rows()
    finally:
        listener.shutdown()
        rig.shutdown()
    moving = [r for r in rows if abs(r["cmd_w1_rad_s"] - r["fb_w1_rad_s"]) > 0.05]
    assert len(moving) > 20                      # feedback lags the command: they differ
    for row in rows:
        want = expected[int(row["tick"])]
        for key, value in want.items():
            # the bus carries 1e-5 rad/s steps; the black box the unquantised command
            assert row[key] == pytest.approx(value, abs=1e-5), (row["tick"], key)


def test_a_fault_dump_is_kept_and_the_exit_dump_is_separate(tmp_path: Path) -> None:
    from hil.faults import parse_injection
    from hil.plant_config import load_plant
    from hil.sil import run_sil
    from omr_fw.bake import bake
    from omr_fw.config import Config

    cfg = Config()
    seen: list[Any] = []
    run_sil(cfg, load_plant("default", []), bake(cfg), stop_after_s=4.0,
            inject=[parse_injection("feedback-loss:at=2,for=5")],
            observer=lambda k, fw, emu: seen.append(fw) if not seen else None,
            blackbox_path=tmp_path / "bb.csv")
    fw = seen[0]
    faults = sorted(tmp_path.glob("bb-fault-*.csv"))
    assert len(faults) == 1
    fault_text = faults[0].read_text()
    fault_rows = list(csv.DictReader(fault_text.splitlines()))
    fault_tick = int(fault_rows[-1]["tick"])
    assert faults[0].name == f"bb-fault-t{fault_tick * cfg.period_s:.3f}s-feedback_timeout.csv"
    assert int(fault_rows[-1]["fault"]) == int(fw.sm.fault) != 0
    fw.shutdown()                  # the exit dump: later rows, another file
    exit_rows = list(csv.DictReader((tmp_path / "bb.csv").read_text().splitlines()))
    assert int(exit_rows[-1]["tick"]) > fault_tick
    assert faults[0].read_text() == fault_text           # the moment of the fault is kept
    assert fw.blackbox_files == [faults[0], tmp_path / "bb.csv"]
    fw.shutdown()                  # twice: nothing more written
    assert len(list(tmp_path.iterdir())) == 2


def test_a_planted_symlink_or_file_is_never_written_through(tmp_path: Path) -> None:
    bb = BlackBox(capacity=3)
    bb.record([1.0] * len(FIELDS))
    target = tmp_path / "precious"
    target.write_text("keep me")
    (tmp_path / "bb.csv").symlink_to(target)
    (tmp_path / "bb-1.csv").write_text("old dump")
    written = bb.dump(tmp_path / "bb.csv")
    assert written == tmp_path / "bb-2.csv"
    assert target.read_text() == "keep me"
    assert (tmp_path / "bb-1.csv").read_text() == "old dump"
    assert written.read_text().startswith("tick,state")


@pytest.mark.parametrize("case", ["directory", "under a file", "symlink", "unwritable"])
def test_check_writable_names_why(tmp_path: Path, case: str) -> None:
    path = tmp_path / "bb.csv"
    if case == "directory":
        path.mkdir()
        want = "is a directory"
    elif case == "under a file":
        (tmp_path / "file").write_text("")
        path = tmp_path / "file" / "sub" / "bb.csv"
        want = "is not a directory"
    elif case == "symlink":
        path.symlink_to(tmp_path / "elsewhere")
        want = "symlink"
    else:
        if os.geteuid() == 0:
            pytest.skip("root may write anywhere")
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        path = locked / "bb.csv"
        want = "no permission"
    assert want in (check_writable(path) or "")
    assert check_writable(tmp_path / "new" / "bb.csv") is None


def test_run_warns_at_start_up_when_the_black_box_cannot_be_written(cli: Any,
                                                                    tmp_path: Path) -> None:
    from omr_fw.cli import main

    tables = tmp_path / "t.omrt"
    assert main(["bake-tables", "-o", str(tables)]) == 0
    (tmp_path / "file").write_text("")
    bad = tmp_path / "file" / "bb.csv"
    res = cli("run", "-i", "virtual", "-c", "omr-bb-warn", "--tables", str(tables),
              "--duration", "0.05", "--blackbox", str(bad))
    assert res.code == 0
    lines = res.err.splitlines()
    warn = [line for line in lines if line.startswith("warning: the black box cannot be")]
    assert warn
    assert str(bad) in warn[0]
    assert lines.index(warn[0]) < lines.index(next(x for x in lines if x.startswith("running")))
    assert any(line.startswith("warning: the black box was not written") for line in lines)
