"""``omr-fw path import``: SVG paths to ``[trajectory] segments_m``, from drawings made here."""

from __future__ import annotations

import itertools
import json
import math
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("svgelements")      # the svg extra (CI's dev install has it)

from omr_fw.config import load_config
from omr_fw.trajectory.bezier import BezierCurve

SVG = ('<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" {vb}>{body}</svg>')


def drawing(tmp_path: Path, body: str, *, w: str = "100", h: str = "100", vb: str = "",
            name: str = "d.svg") -> Path:
    path = tmp_path / name
    path.write_text(SVG.format(w=w, h=h, vb=vb, body=body), encoding="utf-8")
    return path


def segments(text: str) -> list[np.ndarray]:
    return [np.array(s, dtype=float) for s in tomllib.loads(text)["trajectory"]["segments_m"]]


def assert_error(res, *parts: str) -> None:
    assert res.code != 0, res
    lines = res.err.strip().splitlines()
    assert len(lines) == 1, res.err
    assert lines[0].startswith("error: "), res.err
    for part in parts:
        assert part in lines[0], (part, res.err)


ROUNDED = '<rect id="box" x="10" y="10" width="40" height="20" rx="5"/>'


def test_a_rounded_rectangle_becomes_lines_and_cubics_joined_smoothly(cli, tmp_path):
    svg = drawing(tmp_path, ROUNDED)
    out = tmp_path / "box.toml"
    res = cli("path", "import", str(svg), "--path-id", "box", "--scale", "0.1", "-o", str(out))
    assert res.code == 0, res.err
    assert "7 join(s): 0 corner(s)" in res.err
    assert "warning" not in res.err
    segs = segments(out.read_text(encoding="utf-8"))
    assert [len(s) - 1 for s in segs] == [1, 3] * 4           # sides and quarter circles
    assert segs[0][0].tolist() == [0.0, 0.0]                  # starts at the origin
    assert segs[0][-1].tolist() == pytest.approx([3.0, 0.0])  # (40 - 2·5) · 0.1 m along x
    # SVG's y points down: the rectangle's next side runs to negative y in metres.
    assert segs[2][-1].tolist() == pytest.approx([3.5, -1.5])
    for a, b in itertools.pairwise(segs):
        assert a[-1].tolist() == b[0].tolist()
    assert segs[-1][-1].tolist() == pytest.approx([0.0, 0.0], abs=1e-12)
    # The configuration takes the section as written and its joins are all G1: the improved
    # design slows through the curvature jumps, the paper design refuses them.
    cfg = load_config(str(out))
    assert len(cfg.trajectory.segments_m) == 8
    improved = cli("config", "check", str(out), "--set", 'controller.design="improved"')
    assert improved.code == 0, improved.err
    assert "the curvature jumps" in cli("config", "check", str(out)).err


def test_start_places_the_first_point(cli, tmp_path):
    svg = drawing(tmp_path, ROUNDED)
    res = cli("path", "import", str(svg), "--path-id", "box", "--scale", "0.1",
              "--start", "1.5,-2")
    assert res.code == 0, res.err
    segs = segments(res.out)
    assert segs[0][0].tolist() == [1.5, -2.0]
    assert segs[0][-1].tolist() == pytest.approx([4.5, -2.0])


def deviation_from_circle(segs: list[np.ndarray], centre: tuple[float, float],
                          radius: float) -> float:
    u = np.linspace(0.0, 1.0, 2001)
    return max(float(np.max(np.abs(np.hypot(*(BezierCurve(s).evaluate(u) - centre).T)
                                   - radius))) for s in segs)


@pytest.mark.parametrize("tol", [2.5e-4, 1e-6])
def test_an_arc_becomes_cubics_within_the_tolerance(cli, tmp_path, tol):
    # A half circle of radius 10 units = 1 m from (0, 0) to (20, 0).
    svg = drawing(tmp_path, '<path id="a" d="M 0 0 A 10 10 0 0 1 20 0"/>')
    res = cli("path", "import", str(svg), "--path-id", "a", "--scale", "0.1",
              "--arc-tolerance-m", str(tol))
    assert res.code == 0, res.err
    segs = segments(res.out)
    assert all(len(s) == 4 for s in segs)
    dev = deviation_from_circle(segs, (1.0, 0.0), 1.0)
    assert dev <= tol
    # A cubic over a sweep θ strays about 2.725e-4 (θ / 90°)⁶ of the radius: the fewest within
    # 2.5e-4 m are 3 (60° each: 2.4e-5 m; 90°: 2.7e-4 m), within 1e-6 m 6 (30°: 3.7e-7 m;
    # 36°: 1.1e-6 m).
    assert len(segs) == (3 if tol == 2.5e-4 else 6)
    # Sweep flag 1 turns clockwise on screen (y down): over the top of the screen, so through
    # positive y in metres once the axis is flipped.
    ys = np.concatenate([BezierCurve(s).evaluate(np.linspace(0, 1, 101))[:, 1] for s in segs])
    assert ys.min() >= -1e-12
    assert ys.max() == pytest.approx(1.0, abs=tol)


def test_a_closed_circle_is_cubics_only_all_joins_g2(cli, tmp_path):
    # The closing line of a shape lands on its start: it adds no segment of zero length.
    svg = drawing(tmp_path, '<circle id="c" cx="50" cy="50" r="20"/>')
    res = cli("path", "import", str(svg), "--path-id", "c", "--scale", "0.1")
    assert res.code == 0, res.err
    segs = segments(res.out)
    assert [len(s) for s in segs] == [4] * 8                 # 2 m radius: two cubics a quarter
    assert "7 join(s): 0 corner(s) the bake refuses, 0 curvature jump(s)" in res.err
    assert deviation_from_circle(segs, (-2.0, 0.0), 2.0) <= 2.5e-4
    assert segs[-1][-1].tolist() == [0.0, 0.0]


def test_transforms_and_the_viewbox_are_applied(cli, tmp_path):
    body = ('<g transform="translate(30,20) rotate(90)">'
            '<path id="t" d="M 0 0 L 10 0 Q 20 0 20 10" transform="scale(2)"/></g>')
    svg = drawing(tmp_path, body, w="100mm", h="100mm", vb='viewBox="0 0 100 100"')
    res = cli("path", "import", str(svg), "--path-id", "t", "--scale", "0.001")
    assert res.code == 0, res.err
    line, quad = segments(res.out)
    # scale(2) then rotate(90): +x of the path is +y on screen, -y in metres; in viewBox units
    # (mm), not the 3.78 px a mm is at 96 dpi.
    np.testing.assert_allclose(line, [[0.0, 0.0], [0.0, -0.02]], atol=1e-12)
    np.testing.assert_allclose(quad, [[0.0, -0.02], [0.0, -0.04], [-0.02, -0.04]], atol=1e-12)


def test_a_polygon_corner_is_reported_with_its_position(cli, tmp_path):
    svg = drawing(tmp_path, '<polygon id="tri" points="0,0 10,0 10,10"/>')
    out = tmp_path / "tri.toml"
    res = cli("path", "import", str(svg), "--path-id", "tri", "--scale", "0.1", "-o", str(out))
    assert res.code == 0, res.err
    warnings = [w for w in res.err.splitlines() if w.startswith("warning: ")]
    assert len(warnings) == 2, res.err
    assert "segments 1 and 2 at x = 1.0000 m, y = 0.0000 m: the tangent turns 90°" in warnings[0]
    assert "segments 2 and 3 at x = 1.0000 m, y = -1.0000 m: the tangent turns 135°" \
        in warnings[1]
    assert "2 corner(s)" in res.err
    refused = cli("config", "check", str(out))
    assert refused.code != 0
    assert "the tangent turns 90° (a corner, not G1)" in refused.err


@pytest.mark.parametrize(("body", "path_id", "what"), [
    ('<path id="p" d="M 0 0 L 1 0"/>', "q", "no element with this id"),
    ('<g id="p"><path d="M 0 0 L 1 0"/></g>', "p", "not a path or shape"),
    ('<path id="p" d=""/>', "p", "draws nothing"),
    ('<path id="p" d="M 0 0 L 0 0"/>', "p", "draws nothing"),
    ('<path id="p" d="M 0 0 L 1 0 M 5 5 L 6 5"/>', "p", "more than one subpath"),
    ('<path id="p" d="L 5 5"/>', "p", "does not start with a move-to"),
    ('<path id="p" d="M 0 0 L nan 0"/>', "p", "the <path> with this id is no path or shape"),
    ('<text id="p">hello</text>', "p", "the <text> with this id is no path or shape"),
    ('<path id="p" d="M 0 0 L 1e308 0 L 1e308 1e308"/>', "p", "not finite in metres"),
])
def test_bad_paths_are_one_error_naming_the_file_and_id(cli, tmp_path, body, path_id, what):
    svg = drawing(tmp_path, body)
    res = cli("path", "import", str(svg), "--path-id", path_id, "--scale", "1")
    assert_error(res, what, f"{svg}: path '{path_id}'")


def test_a_file_that_is_no_svg_is_one_error_naming_it(cli, tmp_path):
    bad = tmp_path / "bad.svg"
    bad.write_text("<svg><path id='p' d='M 0 0", encoding="utf-8")
    assert_error(cli("path", "import", str(bad), "--path-id", "p", "--scale", "1"),
                 "not a readable SVG file", str(bad))
    missing = tmp_path / "missing.svg"
    assert_error(cli("path", "import", str(missing), "--path-id", "p", "--scale", "1"),
                 "no such file", str(missing))


@pytest.mark.parametrize(("flag", "value"), [("--scale", "0"), ("--scale", "x"),
                                             ("--start", "1"), ("--start", "1,nan"),
                                             ("--arc-tolerance-m", "-1")])
def test_bad_flags_are_one_error_naming_the_flag(cli, tmp_path, flag, value):
    svg = drawing(tmp_path, ROUNDED)
    args = {"--scale": "0.1", flag: value}
    res = cli("path", "import", str(svg), "--path-id", "box",
              *(x for kv in args.items() for x in kv))
    assert_error(res, flag)


def test_without_svgelements_it_says_what_to_install(cli, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "svgelements", None)     # import raises ImportError
    svg = drawing(tmp_path, ROUNDED)
    res = cli("path", "import", str(svg), "--path-id", "box", "--scale", "0.1")
    assert_error(res, "pip install 'omr-fw[svg]'")


def test_the_deviation_bound_is_an_upper_bound_on_an_ellipse():
    import svgelements

    from omr_fw.trajectory.svg import arc_to_cubics

    arc = next(s for s in svgelements.Path("M 10 0 A 10 4 30 1 0 0 10")
               if isinstance(s, svgelements.Arc))
    pieces, bound = arc_to_cubics(arc, 1e-3)
    assert bound <= 1e-3
    assert pieces[0][0].tolist() == [10.0, 0.0]
    assert pieces[-1][-1].tolist() == [0.0, 10.0]
    # The distance of each cubic's points from the ellipse (its radii as SVG scales them up to
    # reach the end point), by a dense sampling of the ellipse.
    t = np.linspace(0.0, 2.0 * math.pi, 200001)
    rot, rx, ry = float(arc.get_rotation()), float(arc.rx), float(arc.ry)
    ex = arc.center.x + rx * np.cos(t) * math.cos(rot) - ry * np.sin(t) * math.sin(rot)
    ey = arc.center.y + rx * np.cos(t) * math.sin(rot) + ry * np.sin(t) * math.cos(rot)
    worst = 0.0
    for p in pieces:
        for q in BezierCurve(p).evaluate(np.linspace(0.0, 1.0, 65)):
            worst = max(worst, float(np.min(np.hypot(ex - q[0], ey - q[1]))))
    assert worst <= bound + 1e-6


def test_an_imported_drawing_bakes_and_tracks_within_the_bars(cli, tmp_path):
    # A 4.5 × 2.5 m track with 0.75 m corners, drawn in a 60 × 40 mm document: the improved
    # design through the lockstep SIL on the default plant (simulated clock).
    svg = drawing(tmp_path, '<rect id="track" x="5" y="5" width="45" height="25" rx="7.5"/>',
                  w="60mm", h="40mm", vb='viewBox="0 0 60 40"')
    out = tmp_path / "track.toml"
    assert cli("path", "import", str(svg), "--path-id", "track", "--scale", "0.1",
               "-o", str(out)).code == 0
    res = cli("sim", "--plant", "default", "--design", "improved", "--config", str(out),
              "--json")
    assert res.code == 0, res.err
    report = json.loads(res.out)
    assert report["outcome"] == "finished", report
    assert report["max_pos_err_m"] <= 0.005                   # the bar: 0.5 cm (0.052 cm)
    assert report["max_heading_err_deg"] <= 0.2               # the bar: 0.2° (0.119°)
    assert report["final_speed_m_s"] == 0.0
