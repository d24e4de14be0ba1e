"""``omr-fw path show``: a path's figures before a bake, against values computed here."""

from __future__ import annotations

import re
import sys

import numpy as np
import pytest

from omr_fw.bake import bake
from omr_fw.config import load_config
from omr_fw.trajectory.bezier import BezierCurve

RR = "examples/rounded-rectangle.toml"
EIGHT = "examples/figure-eight.toml"


def figure(out: str, name: str) -> float:
    m = re.search(rf"^{name}: ([-0-9.]+)", out, re.MULTILINE)
    assert m, (name, out)
    return float(m.group(1))


def polyline_length_m(segments: list[list[list[float]]]) -> float:
    u = np.linspace(0.0, 1.0, 100001)
    return sum(float(np.sum(np.hypot(*np.diff(BezierCurve(s).evaluate(u), axis=0).T)))
               for s in segments)


def smallest_radius_m(segments: list[list[list[float]]]) -> float:
    """1 / max |κ| by central differences of the points, no derivative curves."""
    u = np.linspace(0.0, 1.0, 20001)
    h = u[1] - u[0]
    best = 0.0
    for s in segments:
        p = BezierCurve(s).evaluate(u)
        d1 = (p[2:] - p[:-2]) / (2 * h)
        d2 = (p[2:] - 2 * p[1:-1] + p[:-2]) / h**2
        k = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.hypot(*d1.T) ** 3
        best = max(best, float(np.max(k)))
    return 1.0 / best


def test_the_rounded_rectangle_figures_match_the_path_and_the_bake(cli):
    res = cli("path", "show", "--config", RR)
    assert res.code == 0, res.err
    cfg = load_config(RR)
    tables = bake(cfg)
    segs = [list(map(list, s)) for s in cfg.trajectory.segments_m]
    assert figure(res.out, "length") == pytest.approx(polyline_length_m(segs), abs=1e-4)
    # Four sides of 3 + 2 + 3 + 2 m and four quarter circles of 1.5 m, drawn as cubics.
    assert figure(res.out, "length") == pytest.approx(10 + 3 * np.pi, abs=2e-3)
    assert figure(res.out, "duration") == pytest.approx(tables.duration_s, abs=0.005)
    wheels = max(float(np.max(np.abs(tables.column(f"w{n}_ff_rad_s")))) for n in (1, 2, 3, 4))
    printed = figure(res.out, "maximum wheel speed")
    assert printed == pytest.approx(tables.header["max_wheel_speed_rad_s"], abs=5e-4)
    assert printed >= wheels - 5e-4
    assert figure(res.out, "minimum radius") == pytest.approx(smallest_radius_m(segs), abs=1e-4)
    # The tangent heading at the start of the first side, along +x, at the origin.
    assert "start pose: x = 0.0000 m, y = 0.0000 m, heading 0.00°" in res.out
    assert figure(res.out, "joins") == 7
    joins = [line for line in res.out.splitlines() if line.startswith("  ")]
    assert len(joins) == 7
    assert all(line.endswith("slowed through") for line in joins)
    assert "  1-2 at x = 3.0000 m, y = 0.0000 m: G1, a curvature jump" in res.out
    assert figure(res.out, "inflections") == 0
    assert res.out.rstrip().endswith("bake: ok")


def test_the_figure_eight_has_two_inflections_where_it_crosses_itself(cli):
    res = cli("path", "show", "--config", EIGHT)
    assert res.code == 0, res.err
    assert figure(res.out, "inflections") == 2
    length = figure(res.out, "length")
    found = re.findall(r"at x = (-?[0-9.]+) m, y = (-?[0-9.]+) m \(s = ([0-9.]+) m\)", res.out)
    assert len(found) == 2
    # Symmetric about both axes: it turns from one lobe to the other at the crossing, a quarter
    # and three quarters of the way round.
    for (x, y, s), share in zip(found, (0.25, 0.75), strict=True):
        assert abs(float(x)) < 1e-3
        assert abs(float(y)) < 1e-3
        assert float(s) == pytest.approx(share * length, abs=5e-3)
    assert "G2" in res.out


def test_what_the_bake_refuses_is_printed_after_the_figures(cli):
    res = cli("path", "show", "--config", RR, "--set", 'controller.design="paper"')
    assert res.code == 2        # as `config check` refuses it
    assert "duration: not baked" in res.out
    assert "start pose: not baked" in res.out
    assert figure(res.out, "length") == pytest.approx(10 + 3 * np.pi, abs=2e-3)
    assert res.out.count(", refused") == 7
    assert res.out.rstrip().endswith("bake: refused")
    last = res.err.strip().splitlines()[-1]
    assert last.startswith("error: the join of segments 1 and 2 at x = 3.0000 m")
    assert "uniform time scaling cannot slow through" in last


def test_a_configuration_problem_is_reported_like_config_check(cli):
    res = cli("path", "show", "--config", EIGHT, "--set", 'controller.design="paper"',
              "--set", "limits.wheel_speed_limit_rad_s=20")
    assert res.code == 2
    assert "bake: refused" in res.out
    assert figure(res.out, "minimum radius") > 0
    check = cli("config", "check", EIGHT, "--set", 'controller.design="paper"',
                "--set", "limits.wheel_speed_limit_rad_s=20")
    last = res.err.strip().splitlines()[-1]
    assert last == check.err.strip().splitlines()[-1].replace(f"{EIGHT}:", f"{EIGHT} with --set:")
    assert "the trajectory needs at its speed limit" in last


def test_the_plot_is_a_png(cli, tmp_path):
    pytest.importorskip("matplotlib")   # the plot extra
    out = tmp_path / "eight.png"
    res = cli("path", "show", "--config", EIGHT, "--plot", str(out))
    assert res.code == 0, res.err
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    refused = tmp_path / "refused.png"
    res = cli("path", "show", "--config", RR, "--set", 'controller.design="paper"',
              "--plot", str(refused))
    assert res.code == 2
    assert refused.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    nowhere = tmp_path / "missing" / "x.png"
    res = cli("path", "show", "--config", EIGHT, "--plot", str(nowhere))
    assert res.code == 2
    assert res.err.strip().splitlines()[-1] == (
        f"error: cannot write the plot (No such file or directory), {nowhere}")


def test_without_matplotlib_the_plot_says_what_to_install(cli, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    res = cli("path", "show", "--config", RR, "--plot", str(tmp_path / "x.png"))
    assert res.code == 2
    assert res.err.strip() == "error: plots need matplotlib: pip install 'omr-fw[plot]', --plot"


def test_a_refusal_only_the_bake_finds_is_its_error_and_exit_code(cli):
    # ζ < 1 through the figure eight's inflections: eq. 20 admits no g (the gains' check).
    res = cli("path", "show", "--config", EIGHT, "--set", 'controller.design="paper"',
              "--set", "controller.zeta=0.5")
    assert res.code == 3
    assert figure(res.out, "inflections") == 2
    assert res.out.rstrip().endswith("bake: refused")
    lines = res.err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("error: the path has a straight segment or an inflection")
    assert lines[0].endswith("with --set: controller.zeta")


def test_listing_the_commands_loads_neither_the_path_maths_nor_its_extras() -> None:
    # `omr-fw run` builds the same parser, so the path command's module must stay light.
    import subprocess

    code = ("import sys\nfrom omr_fw.cli import build_parser\nbuild_parser(['run'])\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('svgelements', 'matplotlib') or m.startswith(('omr_fw.trajectory', "
            "'omr_fw.bake', 'omr_fw.path_plot'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"
