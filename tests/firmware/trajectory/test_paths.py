"""Composite paths, their joins' continuity, waypoint splines and their stops (offline maths).

The tracking runs of the example paths are in tests/system/test_sil_paths.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from omr_fw.bake import bake, configured_path, time_scaling
from omr_fw.config import HOST_WAIT, PAPER_CONTROL_POINTS_M, Config, load_config, replace
from omr_fw.errors import ConfigError, DesignError
from omr_fw.trajectory.arclength import ArcLength
from omr_fw.trajectory.bezier import BezierCurve
from omr_fw.trajectory.composite import CompositeCurve
from omr_fw.trajectory.continuity import joins
from omr_fw.trajectory.profile import ProfileTiming
from omr_fw.trajectory.reference import curvature_1_m
from omr_fw.trajectory.waypoints import spline_path
from omr_fw.waypoints_csv import parse_waypoints

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"

#: A straight line, a quarter circle drawn at another parametric speed, a quintic: C0 and G1.
LINE = ((0.0, 0.0), (2.0, 0.0))
ARC = ((2.0, 0.0), (2.5523, 0.0), (3.0, 0.4477), (3.0, 1.0))
QUINTIC = ((3.0, 1.0), (3.0, 1.2), (3.0, 1.6), (2.6, 2.0), (2.0, 2.2), (1.5, 2.2))


def _column(tables: object, name: str) -> np.ndarray:
    data = np.asarray(tables.data)  # type: ignore[attr-defined]
    names = [c["name"] for c in tables.header["columns"]]  # type: ignore[attr-defined]
    return data[:, names.index(name)].astype(np.float64)


def _improved(**trajectory: object) -> Config:
    cfg = load_config(None, ["controller.design=improved"])
    return replace(cfg, "trajectory", **trajectory)


def test_one_segment_bakes_the_rows_of_control_points() -> None:
    one = replace(Config(), "trajectory", segments_m=(PAPER_CONTROL_POINTS_M,))
    a, b = bake(Config()), bake(one)
    assert np.asarray(a.data).tobytes() == np.asarray(b.data).tobytes()


def test_composite_parameter_keeps_the_speed_continuous_at_g1_joins() -> None:
    comp = CompositeCurve([BezierCurve(LINE), BezierCurve(ARC), BezierCurve(QUINTIC)])
    for u in comp.breaks[1:-1]:
        eps = 1e-9
        before, after = comp.speed(np.array([u - eps, u + eps]))
        assert after == pytest.approx(before, rel=1e-6)
        np.testing.assert_allclose(comp.evaluate(np.array([u - eps])),
                                   comp.evaluate(np.array([u + eps])), atol=1e-7)
    assert comp.breaks[0] == 0.0
    assert comp.breaks[-1] == 1.0


def test_composite_arc_length_is_the_sum_of_the_segments() -> None:
    segs = [BezierCurve(LINE), BezierCurve(ARC), BezierCurve(QUINTIC)]
    comp = CompositeCurve(segs)
    total = sum(s.length_m(2048, 16) for s in segs)
    arc = ArcLength(comp)
    assert arc.length_m == pytest.approx(total, rel=1e-12)
    assert comp.length_m() == pytest.approx(total, rel=1e-12)
    # u(s) at the first join is the break, to rounding.
    assert float(arc.u_of_s(2.0)[0]) == pytest.approx(comp.breaks[1], abs=1e-12)


def test_joins_report_gap_angle_and_curvature_jump() -> None:
    found = joins(CompositeCurve([BezierCurve(LINE), BezierCurve(ARC)]))
    (j,) = found
    assert (j.gap_m, j.angle_rad, j.kappa_before_1_m) == (0.0, 0.0, 0.0)
    assert j.kappa_after_1_m == pytest.approx(0.97847, abs=1e-5)   # (2/3)|ΔP0 × ΔP1| / |ΔP0|³
    assert not j.is_g2


def test_a_gap_is_refused_with_the_join_and_the_gap() -> None:
    cfg = _improved(segments_m=(LINE, ((2.0, 0.003), (3.0, 0.0))))
    with pytest.raises(DesignError) as exc:
        bake(cfg)
    assert "segments 1 and 2 at x = 2.0000 m, y = 0.0000 m" in exc.value.what
    assert "0.003 m away" in exc.value.what
    assert "C0" in exc.value.what
    assert exc.value.where == "trajectory.segments_m"


def test_a_tangent_break_is_refused_with_the_position_and_angle() -> None:
    cfg = _improved(segments_m=(LINE, ((2.0, 0.0), (3.0, 1.0))))
    with pytest.raises(DesignError) as exc:
        bake(cfg)
    assert "x = 2.0000 m, y = 0.0000 m" in exc.value.what
    assert "turns 45°" in exc.value.what
    assert "not G1" in exc.value.what


def test_the_paper_design_refuses_a_curvature_jump_saying_so() -> None:
    cfg = replace(Config(), "trajectory", segments_m=(LINE, ARC))
    with pytest.raises(DesignError) as exc:
        bake(cfg)
    assert "curvature jumps from 0 to 0.9785 1/m" in exc.value.what
    assert "paper design" in exc.value.what
    assert "improved" in exc.value.what


def test_a_constant_heading_drives_a_curvature_jump_at_speed() -> None:
    # The heading does not turn with the path, so the wheels see no step at the join.
    cfg = replace(load_config(None, ["controller.zeta=1.0"]), "trajectory",
                  segments_m=(LINE, ARC), heading_mode="constant")
    tables = bake(cfg)
    for w in range(1, 5):
        wheel = _column(tables, f"w{w}_ff_rad_s")
        assert float(np.max(np.abs(np.diff(wheel)))) < 0.2


def test_the_profile_slows_through_a_curvature_jump_within_the_wheel_limit() -> None:
    cfg = _improved(segments_m=(LINE, ARC, QUINTIC))
    tables = bake(cfg)
    step_rad_s = cfg.limits.wheel_accel_limit_rad_s2 / cfg.controller.rate_hz
    for w in range(1, 5):
        # The command steps by at most two periods of acceleration between rows: one for the
        # profile's own acceleration, one for the curvature step at the join.
        wheel = _column(tables, f"w{w}_ff_rad_s")
        assert float(np.max(np.abs(np.diff(wheel)))) <= 2.0 * step_rad_s * 1.01
    # At the join the wheel-speed step Δκ V (L + d) / 2r is one period's acceleration.
    path = configured_path(cfg)
    join = path.joins[0]
    limit = step_rad_s / (0.293 / 0.030 * abs(join.curvature_jump_1_m))
    timing = time_scaling(cfg, path.curve, path=path)
    assert isinstance(timing, ProfileTiming)
    s_m, v_m_s = timing.distance_m(np.linspace(0.0, timing.duration_s, 400_001))
    s_join = float(ArcLength(path.curve).s_of_u(join.u)[0])
    at_join = float(v_m_s[int(np.argmin(np.abs(s_m - s_join)))])
    assert 0.9 * limit <= at_join <= limit * (1.0 + 1e-4)
    assert float(np.max(_column(tables, "speed_m_s"))) > 3 * limit   # it slows at the join only


def test_only_one_way_of_giving_the_path() -> None:
    with pytest.raises(ConfigError, match="control_points_m and segments_m"):
        load_config(None, ["trajectory.control_points_m=[[0, 0], [1, 0]]",
                           "trajectory.segments_m=[[[0, 0], [1, 0]]]"])
    with pytest.raises(ConfigError, match="waypoint 2: expected"):
        load_config(None, ["trajectory.waypoints=[[0, 0], [1, 0, 2, 3]]"])


def test_spline_passes_through_the_waypoints_and_is_c2() -> None:
    pts = [(0.0, 0.0), (2.0, 0.5), (4.0, 0.0), (6.0, 1.5), (4.0, 3.0)]
    comp = spline_path(pts)
    np.testing.assert_allclose(comp.evaluate(comp.breaks), pts, atol=1e-12)
    for j in joins(comp):
        assert j.gap_m == 0.0
        assert j.angle_rad < 1e-9
        assert j.is_g2
    # Natural ends: no curvature where the robot starts and stops.
    assert curvature_1_m(comp, np.array([0.0, 1.0])) == pytest.approx([0.0, 0.0], abs=1e-12)


def test_a_closed_spline_is_periodic() -> None:
    pts = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0)]
    comp = spline_path(pts)
    d1 = comp.derivative().evaluate(np.array([0.0, 1.0]))
    np.testing.assert_allclose(d1[0], d1[1], atol=1e-12)
    k0, k1 = curvature_1_m(comp, np.array([0.0, 1.0]))
    assert k0 == pytest.approx(k1, rel=1e-9)
    assert k0 > 0.1


def test_repeated_waypoints_are_refused() -> None:
    cfg = _improved(waypoints=((0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (2.0, 1.0)))
    with pytest.raises(DesignError, match="waypoints 2 and 3 are the same point"):
        bake(cfg)


def test_csv_waypoints_load_relative_to_the_config(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)       # not the config's directory
    cfg = load_config(EXAMPLES / "waypoints.toml")
    assert cfg.trajectory.waypoints[3] == (6.0, 1.5, 2.0)
    assert cfg.trajectory.waypoint_headings_deg == ()
    assert cfg.trajectory.waypoints[0] == (0.0, 0.0)
    assert configured_path(cfg).key == "trajectory.waypoints_file"
    with pytest.raises(ConfigError, match="waypoints and waypoints_file"):
        load_config(EXAMPLES / "waypoints.toml", ["trajectory.waypoints=[[0, 0], [1, 1]]"])


def test_a_bad_csv_row_is_named_by_its_line(tmp_path: Path) -> None:
    (tmp_path / "w.csv").write_text("x_m,y_m,stop\n0,0,\n# a comment\n1,zero,\n2,1,\n")
    (tmp_path / "c.toml").write_text('[trajectory]\nwaypoints_file = "w.csv"\n')
    with pytest.raises(ConfigError) as exc:
        load_config(tmp_path / "c.toml")
    assert exc.value.where == f"{tmp_path / 'w.csv'}:4"
    assert "y_m: expected a number, got 'zero'" in exc.value.what
    (tmp_path / "c.toml").write_text('[trajectory]\nwaypoints_file = "gone.csv"\n')
    with pytest.raises(ConfigError) as exc:
        load_config(tmp_path / "c.toml")
    assert exc.value.where == str(tmp_path / "gone.csv")
    assert "not found" in exc.value.what


@pytest.mark.parametrize(("text", "line", "what"), [
    ("x_m,y_m\n0,0\n1\n", 3, "expected 2 values"),
    ("x_m,y_m,stop\n0,0,maybe\n1,1,\n", 2, "stop: expected"),
    ("x_m,y_m,stop,wait_s\n0,0,0,3\n1,1,,\n", 2, "not a stop"),
    ("x_m,y_m,wait_s\n0,0,-1\n1,1,\n", 2, "at least 0"),
    ("x_m,y_m,stop,wait_s\n0,0,0,host\n1,1,,\n", 2, "not a stop"),
    ("x_m,z\n0,0\n", 1, "header must name"),
    ("x_m,y_m\n0,nan\n1,1\n", 2, "finite"),
    ("x_m,y_m,heading_deg\n0,0,90\n1,1,north\n", 3, "heading_deg: expected a number"),
])
def test_bad_csv_rows(text: str, line: int, what: str) -> None:
    with pytest.raises(ConfigError) as exc:
        parse_waypoints(text, "w.csv")
    assert exc.value.where == f"w.csv:{line}"
    assert what in exc.value.what


def test_a_stop_comes_to_rest_and_waits() -> None:
    pts = ((0.0, 0.0), (2.0, 0.5), (4.0, 0.0), (6.0, 1.5), (4.0, 3.0), (1.0, 3.0))
    stop = tuple((*p, 2.0) if i == 3 else p for i, p in enumerate(pts))
    no_wait = tuple((*p, 0.0) if i == 3 else p for i, p in enumerate(pts))
    moving, waiting, halting = (bake(_improved(waypoints=w)) for w in (pts, stop, no_wait))
    x, y = _column(waiting, "x_m"), _column(waiting, "y_m")
    speed = _column(waiting, "speed_m_s")
    at = np.hypot(x - 6.0, y - 1.5) < 0.003          # within 3 mm of the stop
    assert np.count_nonzero(at & (speed == 0.0)) >= 200      # 2 s at 100 Hz, at rest
    assert float(np.min(np.hypot(_column(moving, "x_m") - 6.0,
                                 _column(moving, "y_m") - 1.5)
                        [_column(moving, "speed_m_s") == 0.0])) > 1.0   # no stop there
    assert waiting.header["duration_s"] == pytest.approx(halting.header["duration_s"] + 2.0,
                                                          abs=0.011)
    assert halting.header["duration_s"] > moving.header["duration_s"] + 1.0
    # Coming to rest within the profile's deceleration limit.
    dv = np.diff(_column(waiting, "speed_m_s")) * 100.0
    assert float(np.min(dv)) >= -0.5 * 1.02


def test_the_paper_design_refuses_stops() -> None:
    cfg = replace(Config(), "trajectory", waypoints=((0.0, 0.0), (1.0, 0.5, 1.0), (2.0, 0.0)))
    with pytest.raises(DesignError, match="uniform time scaling cannot come to rest"):
        bake(cfg)


def test_figure_eight_has_two_inflections() -> None:
    path = configured_path(load_config(EXAMPLES / "figure-eight.toml")).curve
    u = np.linspace(0.0, 1.0, 20001)
    k = curvature_1_m(path, u)
    signs = np.sign(k[k != 0.0])
    # Both passes through the crossing are inflections, inside the path (it starts at x = 3 m).
    assert np.count_nonzero(signs[:-1] != signs[1:]) == 2
    assert 1.0 < float(np.max(np.abs(k))) < 2.0


def test_waypoint_headings_are_the_schedule_at_the_waypoints(tmp_path: Path) -> None:
    (tmp_path / "w.csv").write_text("x_m,y_m,heading_deg\n0,0,0\n2,0.5,\n4,0,90\n6,1.5,\n"
                                    "4,3,180\n")
    (tmp_path / "c.toml").write_text('[controller]\ndesign = "improved"\n[trajectory]\n'
                                     'waypoints_file = "w.csv"\nheading_mode = "scheduled"\n')
    cfg = load_config(tmp_path / "c.toml")
    assert cfg.trajectory.waypoint_headings_deg == ((1.0, 0.0), (3.0, 90.0), (5.0, 180.0))
    tables = bake(cfg)
    x, y, phi = (_column(tables, n) for n in ("x_m", "y_m", "phi_rad"))
    for (px, py), deg in (((0.0, 0.0), 0.0), ((4.0, 0.0), 90.0), ((4.0, 3.0), 180.0)):
        k = int(np.argmin(np.hypot(x - px, y - py)))
        assert np.degrees(phi[k]) == pytest.approx(deg, abs=0.05)
    with pytest.raises(ConfigError, match="needs heading_mode"):
        load_config(tmp_path / "c.toml", ["trajectory.heading_mode=tangent"])
    with pytest.raises(ConfigError, match="increasing and from 1 to 2"):
        load_config(None, ["trajectory.waypoints=[[0, 0], [1, 1]]",
                           "trajectory.heading_mode=scheduled",
                           "trajectory.waypoint_headings_deg=[[1, 0], [3, 90]]"])


HOST_STOP_PTS = ((0.0, 0.0), (2.0, 0.5), (4.0, 0.0), (6.0, 1.5), (4.0, 3.0), (1.0, 3.0))


def test_a_stop_that_waits_for_the_host_is_a_row_at_rest_in_the_header() -> None:
    host = tuple((*p, HOST_WAIT) if i == 3 else p for i, p in enumerate(HOST_STOP_PTS))
    timed = tuple((*p, 2.0) if i in (1, 3) else p for i, p in enumerate(HOST_STOP_PTS))
    both = tuple((*p, 2.0) if i == 1 else (*p, HOST_WAIT) if i == 3 else p
                 for i, p in enumerate(HOST_STOP_PTS))
    halting = bake(_improved(waypoints=tuple(
        (*p, 0.0) if i == 3 else p for i, p in enumerate(HOST_STOP_PTS))))
    tables, timed_t, both_t = (bake(_improved(waypoints=w)) for w in (host, timed, both))
    for t in (tables, both_t):
        (row,) = t.header["host_stop_rows"]
        x, y, speed = (_column(t, n) for n in ("x_m", "y_m", "speed_m_s"))
        assert math.hypot(x[row] - 6.0, y[row] - 1.5) < 0.001
        assert speed[row] < 0.005                             # at rest there, within a tick
        assert t.header["stops"][-1]["wait_s"] == "host"
    # No time is baked for the host's wait: the loop holds there.
    assert tables.header["duration_s"] == pytest.approx(halting.header["duration_s"], abs=0.011)
    # A timed wait before it moves its row by the wait (against a stop there without one).
    halt_first = bake(_improved(waypoints=tuple(
        (*p, 0.0) if i == 1 else (*p, HOST_WAIT) if i == 3 else p
        for i, p in enumerate(HOST_STOP_PTS))))
    assert both_t.header["host_stop_rows"][0] - halt_first.header["host_stop_rows"][0] == \
        pytest.approx(200, abs=2)
    assert "host_stop_rows" not in timed_t.header


def test_host_waits_in_toml_and_csv(tmp_path: Path) -> None:
    cfg = load_config(None, ['trajectory.waypoints=[[0, 0], [1, 0.5, "host"], [2, 0, 1.5]]'])
    assert cfg.trajectory.waypoints == ((0.0, 0.0), (1.0, 0.5, HOST_WAIT), (2.0, 0.0, 1.5))
    rows, _ = parse_waypoints("x_m,y_m,stop,wait_s\n0,0,,\n1,0.5,1,host\n2,0,1,HOST\n", "w.csv")
    assert rows == ((0.0, 0.0), (1.0, 0.5, HOST_WAIT), (2.0, 0.0, HOST_WAIT))


@pytest.mark.parametrize(("wait", "what"), [
    ('"later"', "a number of seconds or \"host\", got 'later'"),
    ("-1", "at least 0 s or \"host\", got -1")])
def test_a_bad_wait_in_toml_is_named(wait: str, what: str) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config(None, [f"trajectory.waypoints=[[0, 0], [1, 0.5, {wait}], [2, 0]]"])
    assert what in exc.value.what
    assert str(exc.value.where).endswith("trajectory.waypoints[1]")
