"""``omr-fw tune``: the paper's sweeps through the SIL on the ideal plant at 10 Hz (coarse grid,
one process), what they find (docs/derivation.md, "The paper's tuning, swept"), and every bad
input."""

from __future__ import annotations

import contextlib
import io
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hil import tuning
from omr_fw.config import load_config
from tests.support.figures import suptitle

COARSE = ("tune", "--plant", "ideal", "--rate", "10", "--zetas", "0.01,0.19,0.99",
          "--gs", "1e-5,3e-5", "--workers", "0")


@pytest.fixture(scope="module")
def coarse() -> dict[str, Any]:
    """The coarse sweep, run once through the CLI (in this process)."""
    from omr_fw.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main([*COARSE, "--json"]) == 0
    capture = {"text": out.getvalue()}
    assert capture["text"].count("\n") == 1                    # one line of JSON
    result: dict[str, Any] = json.loads(capture["text"])
    return result


def test_zeta_sweep_falls_steadily_and_misses_the_papers_optimum(coarse) -> None:
    zeta = coarse["sweeps"][0]
    assert (zeta["name"], zeta["parameter"]) == ("zeta", "zeta")
    assert f"{zeta['fixed']['g']:.3g}" == "4.66e-07"           # eq. 20 bound at ζ = 0.01
    errs = [p["max_pos_err_m"] for p in zeta["points"]]
    # docs/derivation.md: 1.98 cm at 0.01, 1.47 at 0.19, 1.04 at 0.99.
    assert errs[0] == pytest.approx(0.0198, rel=0.03)
    assert errs[1] == pytest.approx(0.0147, rel=0.03)
    assert errs[2] == pytest.approx(0.0104, rel=0.05)
    assert errs[0] > errs[1] > errs[2]
    assert zeta["best"] == 2                                   # not ζ = 0.19
    assert all(p["final_state"] == "finished" and p["error"] is None for p in zeta["points"])


def test_g_sweep_is_almost_flat(coarse) -> None:
    g = coarse["sweeps"][1]
    assert g["fixed"]["zeta"] == 0.19
    errs = [p["max_pos_err_m"] for p in g["points"]]
    assert errs[0] == pytest.approx(0.014669, rel=0.01)        # 1.4669 cm at 1e-5
    assert errs[1] == pytest.approx(0.014644, rel=0.01)        # 1.4644 cm at 3e-5
    assert abs(errs[0] - errs[1]) / errs[1] < 0.005
    assert g["best"] == 1                                      # the paper's g = 3e-5
    assert (coarse["plant"], coarse["rate_hz"], coarse["criterion"], coarse["points"]) == \
        ("ideal", 10.0, "max_pos", 5)


def test_table_marks_the_best_point(coarse) -> None:
    text = tuning.format_result(coarse)
    heads = [line for line in text.splitlines() if line.startswith("sweep ")]
    assert heads[0].startswith("sweep zeta (zeta; ")
    assert "g = 4.66278e-07" in heads[0]
    assert heads[1].startswith("sweep g (g; ")
    assert "zeta = 0.19" in heads[1]
    best = [line for line in text.splitlines() if line.startswith("*")]
    assert len(best) == 2
    assert best[0].split()[1] == "0.99"
    assert "5 points in" in text


def test_plot_writes_a_png(coarse, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    out = tuning.write_plot(coarse, tmp_path / "tune.png")
    assert out.stat().st_size > 10_000


def test_plot_axes_name_their_units_and_the_title_the_run(coarse) -> None:
    pytest.importorskip("matplotlib")
    from omr_fw.revision import revision

    fig = tuning.tune_figure(coarse)
    assert suptitle(fig) == f"paper design, plant ideal, 10 Hz, {revision()}"
    zeta, g = fig.axes
    assert (zeta.get_xlabel(), g.get_xlabel()) == ("damping ratio ζ [1]", "gain g [1/m²]")
    assert zeta.get_ylabel() == g.get_ylabel() == "max position error [cm]"
    # The points are drawn in the unit the label names: centimetres, not the report's metres.
    (line, *_) = zeta.get_lines()
    np.testing.assert_allclose(np.asarray(line.get_xdata(), float), [0.01, 0.19, 0.99])
    np.testing.assert_allclose(np.asarray(line.get_ydata(), float),
                               [100 * p["max_pos_err_m"] for p in coarse["sweeps"][0]["points"]])
    heading = tuning.tune_figure({**coarse, "criterion_key": "rms_heading_err_deg"})
    assert heading.axes[0].get_ylabel() == "RMS heading error [deg]"


def test_plot_without_matplotlib_says_how_to_install(cli, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    res = cli(*COARSE, "--plot", "x.png")
    assert res.code == 2
    assert "pip install 'omr-fw[plot]'" in res.err


@pytest.mark.parametrize(("args", "message"), [
    (("--zetas", "0.1,abc"), "expected comma-separated numbers, got '0.1,abc', --zetas"),
    (("--gs=1e-5,-1e-5",), "-1e-05 is outside (0, inf], --gs"),
    (("--sweep", "zeta,kp"), "unknown sweep 'kp' (known: zeta, g, floor), --sweep"),
    (("--workers", "-1"), "expected 0 to 256 workers, got -1, --workers"),
    (("--g-at", "1,2"), "expected one number, got '1,2', --g-at"),
    (("--plant", "nope.toml"), "file not found, nope.toml"),
])
def test_bad_input_names_the_flag(cli, args: tuple[str, ...], message: str) -> None:
    res = cli(*COARSE, *args)
    assert res.code == 2, res.err
    assert res.err.startswith("error: ")
    assert message in res.err


def test_a_straight_path_needs_an_explicit_g(cli) -> None:
    res = cli(*COARSE, "--set", "trajectory.control_points_m=[[0, 0], [2, 0]]")
    assert res.code == 2
    assert "--g-at" in res.err


def test_a_refused_design_is_a_result_not_a_crash() -> None:
    """The improved design's floor with ζ < 1: the bake refuses it, the sweep reports it."""
    from hil.campaign.executor import LoopExecutor

    cfg = load_config(None, ["controller.rate_hz=10"], design="improved")
    sweep = tuning.Sweep("zeta", "zeta", {}, (tuning.Point(zeta=0.5, g=3e-5),))
    result = tuning.run(cfg, [sweep], ["--json", "--plant", "ideal", "--design", "improved",
                                       "--rate", "10"], LoopExecutor())
    row, = result["sweeps"][0]["points"]
    assert row["max_pos_err_m"] is None
    assert "floor on ωn" in row["error"]
    assert row["omega_n_floor_1_s"] == 4.0
    assert result["sweeps"][0]["best"] is None
    sweeps = tuning.plan(cfg, tuning.default_sweeps(cfg), floors=(1.0, 2.0))
    assert [(s.name, len(s.points)) for s in sweeps] == [("floor", 2)]
    assert sweeps[0].fixed == {"zeta": 1.0, "g": 3e-5}


#: Three points, one the bake refuses (ζ 0.5 under the improved design's floor): every kind of
#: row, on a short path.
TINY = ("tune", "--plant", "default", "--design", "improved", "--sweep", "floor,g",
        "--floors", "1,4", "--gs", "3e-5", "--zeta-at", "0.5",
        "--set", "trajectory.control_points_m=[[0,0],[0.5,0],[1,0.5],[1,1]]", "--json")


def test_the_points_give_the_same_result_in_process_and_on_two_dask_workers(cli) -> None:
    pytest.importorskip("distributed")
    results = []
    for workers in ("0", "2"):
        res = cli(*TINY, "--workers", workers)
        assert res.code == 6, res.err                       # the g sweep has no best
        results.append(json.loads(res.out))
    assert results[0]["executor"] == "in this process"
    assert results[1]["executor"] == "on 2 local Dask workers"
    for r in results:
        for s in r["sweeps"]:
            for p in s["points"]:
                p.pop("wall_s")
        r.pop("wall_s")
        r.pop("executor")
    assert results[0] == results[1]
    floor, g = results[0]["sweeps"]
    assert [p["omega_n_floor_1_s"] for p in floor["points"]] == [1.0, 4.0]
    assert all(p["outcome"] == "finished" for p in floor["points"])
    assert floor["best"] is not None
    assert "floor on ωn" in g["points"][0]["error"]
    assert g["best"] is None
