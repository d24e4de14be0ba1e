"""``omr-fw campaign``: the campaign file, the draws, the executors (plain loop and Dask on
127.0.0.1), the resumable results table, the replay commands and the report."""

from __future__ import annotations

import csv
import functools
import json
import os
import shlex
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("distributed")      # the campaign extra (CI's dev install has it)

from hil.campaign import worker
from hil.campaign.dask_executor import LOOPBACK_SCHEDULER, DaskExecutor
from hil.campaign.executor import LoopExecutor
from hil.campaign.report import wilson
from hil.campaign.sampling import run_spec
from hil.campaign.spec import load_campaign
from omr_fw.errors import ConfigError

#: A short mission (about 3 s) with every kind of draw and a fault half of the runs get: the
#: file the benchmark runs too.
SHORT = Path(__file__).resolve().parents[3] / "docs" / "campaigns" / "short.toml"
CAMPAIGN = SHORT.read_text(encoding="utf-8")


def comparable(path: Path) -> dict[str, dict[str, str]]:
    """The table by index, without the wall-clock columns."""
    with path.open(newline="") as fh:
        return {r["index"]: {k: v for k, v in r.items() if k not in worker.WALL_KEYS}
                for r in csv.DictReader(fh)}


@pytest.fixture
def camp(tmp_path: Path) -> Path:
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN)
    return path


@pytest.fixture(scope="module")
def loop_table(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The campaign run once by the plain loop (``--workers 0``)."""
    from omr_fw.cli import main

    path = tmp_path_factory.mktemp("loop") / "c.toml"
    path.write_text(CAMPAIGN)
    assert main(["campaign", str(path), "--workers", "0", "--json"]) == 0
    return path.with_suffix(".results.csv")


def test_every_run_depends_on_the_file_and_its_index_only(camp: Path) -> None:
    c = load_campaign(camp)
    runs = [run_spec(c, i) for i in range(6)]
    assert [run_spec(c, i) for i in (5, 0, 3)] == [runs[5], runs[0], runs[3]]
    assert len({r.argv for r in runs}) == 6
    assert {r.params["design"] for r in runs} == {"paper", "improved"}
    slip = runs[0].params["plant.wheel_slip"]
    assert len(slip) == 4
    assert len(set(slip)) == 4
    assert all(0.025 <= r.params["plant.motor_lag_s"] <= 0.075 for r in runs)
    assert all(r.params["plant.pose_delay_s"] >= 0.0 for r in runs)
    assert 0 < sum(bool(r.params["inject"]) for r in runs) < 6
    other = load_campaign(_write(camp.parent, "d.toml", CAMPAIGN.replace("seed = 7", "seed = 8")))
    assert run_spec(other, 0).argv != runs[0].argv


def test_the_table_has_a_row_per_run_with_every_sim_metric(loop_table: Path) -> None:
    rows = comparable(loop_table)
    assert sorted(rows, key=int) == [str(i) for i in range(6)]
    row = rows["0"]
    for col in ("max_pos_err_m", "rms_heading_err_deg", "frames_sha256", "outcome",
                "monitors.slip_worst_m_s", "frames.balanced", "plant.wheel_slip",
                "stop_latency_s", "fault", "command"):
        assert col in row
    injected = [r for r in rows.values() if r["inject"]]
    assert all(r["fault"] == "feedback-loss" for r in injected)


def test_the_replay_command_gives_the_same_metrics(loop_table: Path) -> None:
    rows = comparable(loop_table)
    row = next(r for r in rows.values() if r["inject"])
    argv = shlex.split(row["command"])
    assert argv[:2] == ["omr-fw", "sim"]
    exe = str(Path(sys.executable).with_name("omr-fw"))
    proc = subprocess.run([exe, *argv[1:]], capture_output=True, text=True, check=False)
    report = worker.flatten(json.loads(proc.stdout))
    compared = [k for k in report if k not in worker.WALL_KEYS]
    assert len(compared) > 40
    from hil.campaign.results import _cell
    assert {k: _cell(report[k]) for k in compared} == {k: row[k] for k in compared}


def test_one_dask_worker_and_two_give_the_loops_table(tmp_path: Path, loop_table: Path) -> None:
    from omr_fw.cli import main

    tables = []
    for n in (1, 2):
        path = _write(tmp_path, f"w{n}.toml", CAMPAIGN)
        assert main(["campaign", str(path), "--workers", str(n), "--json"]) == 0
        tables.append(comparable(path.with_suffix(".results.csv")))
    assert tables[0] == tables[1] == comparable(loop_table)


def test_a_running_scheduler_gives_the_same_table(tmp_path: Path, loop_table: Path) -> None:
    from distributed import LocalCluster

    from omr_fw.cli import main

    path = _write(tmp_path, "s.toml", CAMPAIGN)
    make: Any = LocalCluster                             # distributed has no annotations
    with make(n_workers=2, threads_per_worker=1, host="127.0.0.1",
              scheduler_kwargs=LOOPBACK_SCHEDULER) as cluster:
        assert main(["campaign", str(path), "--scheduler", cluster.scheduler_address]) == 0
        assert len(cluster.workers) == 2                  # the cluster outlives the campaign
        assert {"omr-run", "omr-bake"} <= set(cluster.scheduler.task_prefixes)   # and ran it
    assert comparable(path.with_suffix(".results.csv")) == comparable(loop_table)


def test_an_unreachable_scheduler_is_one_error_line(camp: Path, cli: Any) -> None:
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        res = cli("campaign", str(camp), "--scheduler", "tcp://127.0.0.1:9")
    assert res.code == 2
    line, = res.err.strip().splitlines()
    assert line.startswith("error: cannot reach the Dask scheduler")
    assert line.endswith("--scheduler tcp://127.0.0.1:9")


def test_a_stopped_campaign_resumes_without_repeating_a_run(camp: Path, cli: Any) -> None:
    assert cli("campaign", str(camp), "--workers", "0").code == 0
    table = camp.with_suffix(".results.csv")
    full = table.read_text().splitlines(keepends=True)
    # stopped after three rows, in the middle of writing the fourth
    table.write_text("".join(full[:4]) + full[4][:30])
    with table.open(newline="") as fh:
        before = {r["index"]: r for r in csv.DictReader(fh) if r["index"] in "012"}
    res = cli("campaign", str(camp), "--workers", "0", "--json")
    assert res.code == 0
    assert json.loads(res.out)["done"] == 6
    assert "campaign: 4/6 runs" in res.err
    with table.open(newline="") as fh:
        after = {r["index"]: r for r in csv.DictReader(fh)}
    assert sorted(after, key=int) == [str(i) for i in range(6)]
    for index, row in before.items():
        assert after[index]["run_wall_s"] == row["run_wall_s"]     # not run again
    res = cli("campaign", str(camp), "--workers", "0")
    assert res.code == 0
    assert "campaign:" not in res.err                              # nothing left to run


def test_a_table_of_another_campaign_is_refused(camp: Path, cli: Any) -> None:
    assert cli("campaign", str(camp), "--workers", "0").code == 0
    camp.write_text(CAMPAIGN.replace("runs = 6", "runs = 7"))
    res = cli("campaign", str(camp), "--workers", "0")
    assert res.code == 2
    line, = res.err.strip().splitlines()
    assert line.startswith("error: written by another campaign file")
    assert line.endswith(str(camp.with_suffix(".results.csv")))


def _die_once(marker: str, index: int, argv: tuple[str, ...], tables: bytes) -> dict[str, Any]:
    """Kill the worker running run 2 the first time it starts, then run as usual."""
    if index == 2 and not Path(marker).exists():
        Path(marker).write_text("died")
        os.kill(os.getpid(), signal.SIGKILL)
    return worker.run_one(index, argv, tables)


def _always_die(index: int, argv: tuple[str, ...], tables: bytes) -> dict[str, Any]:
    if index == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return worker.run_one(index, argv, tables)


@pytest.fixture
def by_value() -> Any:
    """Ship this module's functions to the Dask workers by value (they cannot import tests/)."""
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield
    cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


def test_a_killed_worker_loses_no_result(camp: Path, tmp_path: Path, by_value: Any) -> None:
    c = load_campaign(camp)
    specs = [run_spec(c, i) for i in range(4)]
    marker = tmp_path / "marker"
    rows: list[dict[str, Any]] = []
    errors: list[tuple[int, str]] = []
    ex = DaskExecutor(workers=2, run_fn=functools.partial(_die_once, str(marker)))
    try:
        ex.run(specs, rows.append, lambda i, m: errors.append((i, m)))
    finally:
        ex.close()
    assert marker.exists()                                   # run 2's worker did die
    assert errors == []
    assert sorted(r["index"] for r in rows) == [0, 1, 2, 3]  # and run 2 was run again
    expected: list[dict[str, Any]] = []
    LoopExecutor().run(specs[2:3], expected.append, lambda i, m: None)
    got = next(r for r in rows if r["index"] == 2)
    assert {k: v for k, v in got.items() if k not in worker.WALL_KEYS} == {
        k: v for k, v in expected[0].items() if k not in worker.WALL_KEYS}


def test_a_run_whose_worker_keeps_dying_is_reported(camp: Path, by_value: Any) -> None:
    c = load_campaign(camp)
    specs = [run_spec(c, i) for i in range(3)]
    rows: list[dict[str, Any]] = []
    errors: list[tuple[int, str]] = []
    ex = DaskExecutor(workers=1, run_fn=_always_die, allowed_failures=0)
    try:
        ex.run(specs, rows.append, lambda i, m: errors.append((i, m)))
    finally:
        ex.close()
    # run 1 is reported; a task that shared the dying worker may be reported with it, but
    # every run is accounted for: a row or an error, never neither
    lost = dict(errors)
    assert "KilledWorker" in lost[1]
    assert sorted([r["index"] for r in rows] + list(lost)) == [0, 1, 2]


BAD = [
    ("[campaign]\nseed = 1\n", "campaign.runs"),
    ("[campaign]\nruns = 0\n", "campaign.runs"),
    ("[campaign]\nruns = 2\nwho = 1\n", "campaign.who"),
    ("[campaign]\nruns = 2\ndesigns = ['fast']\n", "campaign.designs"),
    ("[campaign]\nruns = 2\n[knobs.motor_lag]\ndist = 'uniform'\nlow = 0\nhigh = 1\n",
     "knobs.motor_lag"),
    ("[campaign]\nruns = 2\n[knobs.motor_lag_s]\ndist = 'beta'\n", "knobs.motor_lag_s.dist"),
    ("[campaign]\nruns = 2\n[knobs.motor_lag_s]\ndist = 'uniform'\nlow = 1\n",
     "knobs.motor_lag_s.high"),
    ("[campaign]\nruns = 2\n[knobs.motor_lag_s]\ndist = 'normal'\nmean = 0\nsigma = -1\n",
     "knobs.motor_lag_s.sigma"),
    (("[campaign]\nruns = 2\n[knobs.motor_lag_s]\ndist = 'uniform'\nlow = 0\nhigh = 1\n"
     "per_wheel = true\n"), "knobs.motor_lag_s.per_wheel"),
    ("[campaign]\nruns = 2\n[[faults]]\nname = 'gremlins'\nat_s = 1\n", "faults[0].name"),
    ("[campaign]\nruns = 2\n[[faults]]\nname = 'feedback-loss'\n", "faults[0].at_s"),
    ("[campaign]\nruns = 2\n[[faults]]\nname = 'feedback-loss'\nat_s = 1\nprobability = 2\n",
     "faults[0].probability"),
    (("[campaign]\nruns = 2\n[[faults]]\nname = 'feedback-loss'\nat_s = 1\n"
      "params = {volume = 3}\n"), "faults[0].params.volume"),
    # drawn values the plant refuses: named with the run, the plant key and the file
    ("[campaign]\nruns = 2\n[knobs.motor_lag_s]\ndist = 'uniform'\nlow = 20\nhigh = 30\n",
     "plant.motor_lag_s"),
    ("[campaign]\nruns = 2\n[[faults]]\nname = 'feedback-loss'\nat_s = -1\n", "--inject"),
]


@pytest.mark.parametrize(("text", "key"), BAD)
def test_a_bad_campaign_file_is_one_error_line(tmp_path: Path, cli: Any, text: str,
                                               key: str) -> None:
    path = _write(tmp_path, "bad.toml", text)
    res = cli("campaign", str(path), "--workers", "0")
    assert res.code == 2
    line, = res.err.strip().splitlines()
    assert line.startswith("error: ")
    assert key in line
    assert str(path) in line
    assert not path.with_suffix(".results.csv").exists()


def test_bad_file_errors_name_the_key_in_the_api(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"knobs\.motor_lag_s\.low"):
        load_campaign(_write(tmp_path, "b.toml", "[campaign]\nruns = 1\n[knobs.motor_lag_s]\n"
                                                 "dist = 'uniform'\nlow = 2\nhigh = 1\n"))


def test_wilson_interval() -> None:
    low, high = wilson(0, 200)
    assert low == 0.0
    assert 0.018 < high < 0.019                               # the rule of three's neighbour
    low, high = wilson(10, 100)
    assert 0.055 < low < 0.056                                # textbook values 5.52 %,
    assert 0.174 < high < 0.175                               # and 17.44 %
    assert wilson(0, 0) == (0.0, 1.0)


def test_the_report_counts_failures_per_design_and_compares_knobs() -> None:
    from hil.campaign.report import summarise

    def row(i: int, design: str, failed: int, lag: float) -> dict[str, str]:
        return {"index": str(i), "failed": "true" if failed else "false", "design": design,
                "outcome": "faulted" if failed else "finished", "command": f"cmd {i}",
                "max_pos_err_m": str(0.1 * i), "plant.motor_lag_s": repr(lag),
                "plant.wheel_slip": "0.1 0.2 0.3 0.4"}

    rows = [row(0, "paper", 0, 0.02), row(1, "paper", 1, 0.08),
            row(2, "improved", 0, 0.04), row(3, "improved", 0, 0.03)]
    s = summarise(rows, 5)
    assert (s["runs"], s["done"], s["failures"], s["failure_rate"]) == (5, 4, 1, 0.25)
    assert s["by_design"]["paper"]["failures"] == 1
    assert s["by_design"]["improved"]["failures"] == 0
    assert [w["index"] for w in s["worst"]] == [1, 3, 2, 0]       # failures first
    assert s["errors"]["max_pos_err_m"]["q100"] == pytest.approx(0.3)
    assert s["knobs_failed_vs_not"]["plant.motor_lag_s"] == pytest.approx(
        {"failed": 0.08, "not_failed": 0.03})
    assert s["knobs_failed_vs_not"]["plant.wheel_slip"]["failed"] == pytest.approx(0.25)


def test_the_documented_campaign_file_builds_every_run() -> None:
    from hil.campaign.worker import build

    docs = Path(__file__).resolve().parents[3] / "docs"
    c = load_campaign(docs / "campaigns" / "default-pm50.toml")
    assert (c.runs, c.designs) == (200, ("paper", "improved"))
    for i in (0, 199):
        _, cfg, plant = build(run_spec(c, i).argv)
        assert 15.0 <= plant.wheel_speed_limit_rad_s <= 45.0
        assert cfg.controller.design == run_spec(c, i).params["design"]


def _write(directory: Path, name: str, text: str) -> Path:
    path = directory / name
    path.write_text(text)
    return path


def test_the_remembered_bake_key_is_the_bake_key(camp: Path) -> None:
    """The executors' key memo: what differs between runs but the design leaves the key alone."""
    c = load_campaign(camp)
    memo: dict[tuple[str, ...], str] = {}
    specs = [run_spec(c, i) for i in range(6)]
    for spec in specs:
        assert worker.bake_key(spec.argv, memo) == worker.bake_key(spec.argv)
    assert len(memo) == len({s.params["design"] for s in specs}) == 2
    argv = specs[0].argv
    kept = worker.config_argv(argv)
    assert not any(a.startswith("plant.") for a in kept)
    assert "--seed" not in kept
    assert "--design" in kept
    assert "trajectory.control_points_m=[[0,0],[0.5,0],[1,0.5],[1,1]]" in kept


def test_the_progress_line_gives_runs_failures_and_time_left() -> None:
    """On the simulated clock: 10 s a run, 2 of 40 already done (1 failed) when it started."""
    import io

    from hil.fw_commands.campaign import _Progress

    now = [100.0]
    out = io.StringIO()
    progress = _Progress(40, 2, 1, stream=out, clock=lambda: now[0])
    for i in range(4):
        now[0] += 10.0
        progress.add(failed=i == 1)
    now[0] += 10.0
    progress.add(failed=False, lost=True)
    lines = out.getvalue().splitlines()
    assert lines == ["campaign: 4/40 runs, 2 failed, 360 s left",          # every 2 runs
                     "campaign: 6/40 runs, 2 failed, 340 s left"]
    for _ in range(33):
        progress.add(failed=False)
    assert out.getvalue().splitlines()[-1] == "campaign: 39/40 runs, 2 failed, 1 lost, 0 s left"


def test_a_local_clusters_workers_run_without_the_profiler() -> None:
    """Its per-run CPU cost (bench/campaign.py) buys nothing without a dashboard."""
    import dask

    ex = DaskExecutor(workers=1)
    try:
        seen = ex.client.run(dask.config.get, "distributed.worker.profile.enabled")
    finally:
        ex.close()
    assert list(seen.values()) == [False]
    assert dask.config.get("distributed.worker.profile.enabled") is True   # only in there
