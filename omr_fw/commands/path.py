"""``omr-fw path import|show``: a path from an SVG drawing, and a path's figures before a bake.

``import`` needs the optional extra ``svg`` (svgelements), ``show --plot`` the extra ``plot``
(matplotlib); both, and the offline maths, are imported inside the functions, so listing the
commands (and ``omr-fw run``, which builds the same parser) loads none of them.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from omr_fw.commands._common import add_config_args, at_source, config_from_args
from omr_fw.errors import UsageError


def add_subparser(subparsers: Any) -> None:
    """Register ``path`` and its two actions."""
    parser = subparsers.add_parser("path", help="import a path from SVG, show a path's figures")
    actions = parser.add_subparsers(title="actions", dest="action", metavar="ACTION",
                                    required=True)
    imp = actions.add_parser(
        "import", help="write the [trajectory] section of an SVG path (needs omr-fw[svg])",
        description="Read one path (or shape) of an SVG file: lines, quadratic and cubic "
                    "Béziers become segments of their degree, elliptical arcs cubics within "
                    "--arc-tolerance-m; transforms are applied, the y axis is flipped and the "
                    "path placed at --start. Writes `[trajectory] segments_m` and reports, on "
                    "stderr, the joins a bake would refuse.")
    imp.add_argument("svg", metavar="FILE.svg", help="the SVG drawing")
    imp.add_argument("--path-id", required=True, metavar="ID", help="id of the path element")
    imp.add_argument("--scale", required=True, metavar="M_PER_UNIT",
                     help="metres per SVG user unit (the viewBox's unit; 0.001 for mm)")
    imp.add_argument("--start", metavar="X,Y",
                     help="where the path starts [m]; default: 0,0")
    imp.add_argument("--arc-tolerance-m", metavar="M",
                     help="largest distance of an arc's cubics from the arc [m]; default: "
                          "0.00025")
    imp.add_argument("-o", "--output", metavar="FILE",
                     help="write the section to FILE instead of stdout")
    imp.set_defaults(func=_import)
    show = actions.add_parser(
        "show", help="print a path's length, duration, radius, wheel speed, joins, "
                     "inflections and what the bake refuses",
        description="The configured path's figures before it is baked (the tables are "
                    "computed in memory, not written). Exits non-zero, after the figures, when "
                    "the configuration or the bake would be refused.")
    add_config_args(show)
    show.add_argument("--plot", metavar="FILE.png",
                      help="draw the path, its marks, curvature and speed (needs omr-fw[plot])")
    show.set_defaults(func=_show)


def _positive(text: str, flag: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise UsageError(f"expected a number, got {text!r}", flag) from None
    if not (math.isfinite(value) and value > 0.0):
        raise UsageError(f"expected a finite number greater than 0, got {text!r}", flag)
    return value


def _point(text: str, flag: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        x, y = (float(p) for p in parts)
    except ValueError:
        raise UsageError(f"expected X,Y in metres, got {text!r}", flag) from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise UsageError(f"expected finite X,Y in metres, got {text!r}", flag)
    return x, y


def _num(v: float) -> str:
    """A coordinate as TOML: the shortest text that reads back as the same float."""
    return repr(float(v))


def _import(args: argparse.Namespace) -> int:
    try:
        import svgelements  # noqa: F401
    except ImportError:
        raise UsageError("reading SVG needs svgelements: pip install 'omr-fw[svg]'",
                         "omr-fw path import") from None
    from omr_fw.config import MAX_SEGMENTS
    from omr_fw.errors import ConfigError
    from omr_fw.trajectory.bezier import BezierCurve
    from omr_fw.trajectory.composite import CompositeCurve
    from omr_fw.trajectory.continuity import ANGLE_TOL_RAD, GAP_TOL_M, joins
    from omr_fw.trajectory.svg import ARC_TOLERANCE_M, read_svg

    scale = _positive(args.scale, "--scale")
    start = (0.0, 0.0) if args.start is None else _point(args.start, "--start")
    tol = (ARC_TOLERANCE_M if args.arc_tolerance_m is None
           else _positive(args.arc_tolerance_m, "--arc-tolerance-m"))
    got = read_svg(args.svg, args.path_id, scale, start, tol)
    where = f"{args.svg}: path {args.path_id!r}"
    if len(got.segments_m) > MAX_SEGMENTS:
        raise ConfigError(f"{len(got.segments_m)} segments, more than the {MAX_SEGMENTS} "
                          f"trajectory.segments_m takes", where)
    rows = ",\n".join("  [" + ", ".join(f"[{_num(x)}, {_num(y)}]" for x, y in seg) + "]"
                      for seg in got.segments_m)
    arcs = (f"; {got.arcs} arc(s) as {got.arc_pieces} cubic(s) within "
            f"{got.arc_deviation_m:.3g} m" if got.arcs else "")
    text = (f"# from {Path(args.svg).name}, path {args.path_id!r}, {scale:g} m per unit, "
            f"{len(got.segments_m)} segment(s){arcs}\n"
            f"[trajectory]\nsegments_m = [\n{rows},\n]\n")
    if args.output:
        try:
            Path(args.output).write_text(text, encoding="utf-8")
        except OSError as exc:
            raise UsageError(f"cannot write the file ({exc.strerror})", args.output) from None
        print(f"wrote {args.output}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    found = (joins(CompositeCurve([BezierCurve(s) for s in got.segments_m]))
             if len(got.segments_m) > 1 else [])
    bad = [j for j in found if j.gap_m > GAP_TOL_M or j.angle_rad > ANGLE_TOL_RAD]
    for j in bad:
        print(f"warning: {j.name}: the tangent turns {math.degrees(j.angle_rad):.4g}° (a "
              f"corner, not G1), which the bake refuses; round the corner in the drawing, "
              f"{where}", file=sys.stderr)
    jumps = sum(1 for j in found if j not in bad and not j.is_g2)
    print(f"{len(found)} join(s): {len(bad)} corner(s) the bake refuses, {jumps} curvature "
          f"jump(s) (slowed through by the improved design, refused by the paper design with "
          f"the tangent heading)", file=sys.stderr)
    return 0


def _show(args: argparse.Namespace) -> int:
    from omr_fw.bake import bake, configured_path, refuses_curvature_jumps
    from omr_fw.config import effective
    from omr_fw.config_check import problems, refuse
    from omr_fw.errors import DesignError
    from omr_fw.protocol.dbc import load_dbc_for
    from omr_fw.trajectory.arclength import ArcLength
    from omr_fw.trajectory.continuity import ANGLE_TOL_RAD, GAP_TOL_M, check_joins
    from omr_fw.trajectory.reference import curvature_summary
    from omr_fw.trajectory.survey import inflections

    if args.plot:
        try:
            import matplotlib as mpl  # noqa: F401
        except ImportError:
            raise UsageError("plots need matplotlib: pip install 'omr-fw[plot]'",
                             "--plot") from None
    cfg = config_from_args(args)
    source = (args.config or "defaults") + (" with --set" if args.overrides else "")
    where = at_source(source)
    found = problems(cfg, load_dbc_for(cfg.bus), trajectory=True)
    path = configured_path(cfg)
    curve = path.curve
    arc = ArcLength(curve)
    rho_min_m = curvature_summary(curve).rho_min_m
    bends = inflections(curve, arc)
    refusal: DesignError | None = None
    try:
        tables = bake(cfg, where)
    except DesignError as exc:
        tables, refusal = None, exc
    segments = len(curve.breaks) - 1
    out = [f"path: {path.key} of {source}, {segments} segment(s)",
           f"length: {arc.length_m:.4f} m"]
    if tables is not None:
        h = tables.header
        out += [(f"duration: {tables.duration_s:.2f} s ({h['controller_design']} design, "
                f"{h['time_scaling']} time scaling, {tables.rate_hz:g} Hz)"),
                (f"maximum wheel speed: {h['max_wheel_speed_rad_s']:.3f} rad/s (limit "
                f"{h['wheel_speed_limit_rad_s']:g} rad/s)"),
                (f"start pose: x = {float(tables.column('x_m')[0]):.4f} m, y = "
                 f"{float(tables.column('y_m')[0]):.4f} m, heading "
                 f"{math.degrees(float(tables.column('phi_rad')[0])):.2f}°")]
    else:
        out += ["duration: not baked (the bake refuses, below)",
                "maximum wheel speed: not baked", "start pose: not baked"]
    out.append("minimum radius: " + ("∞ (straight)" if math.isinf(rho_min_m)
                                     else f"{rho_min_m:.4f} m"))
    out.append(f"joins: {len(path.joins)}")
    jumps_refused = refuses_curvature_jumps(cfg)
    profile = effective(cfg).time_scaling == "profile"
    for j in path.joins:
        kind = ("a gap" if j.gap_m > GAP_TOL_M else "a corner, not G1"
                if j.angle_rad > ANGLE_TOL_RAD else "G2" if j.is_g2 else "G1, a curvature jump")
        try:
            check_joins([j], "", refuse_curvature_jumps=jumps_refused)
            verdict = ("" if j.is_g2 else ", slowed through" if profile
                       else ", no wheel-speed step with this heading")
        except DesignError:
            verdict = ", refused"
        out.append(f"  {j.index + 1}-{j.index + 2} at x = {j.point_m[0]:.4f} m, y = "
                   f"{j.point_m[1]:.4f} m: {kind} (gap {j.gap_m:.3g} m, tangent turns "
                   f"{math.degrees(j.angle_rad):.3g}°, curvature {j.kappa_before_1_m + 0.0:.4g} → "
                   f"{j.kappa_after_1_m + 0.0:.4g} 1/m){verdict}")
    out.append(f"inflections: {len(bends)}")
    out += [f"  at x = {b.point_m[0]:.4f} m, y = {b.point_m[1]:.4f} m (s = {b.s_m:.3f} m)"
            for b in bends]
    errors = [p for p in found if p.severity == "error"]
    out.append("bake: " + ("refused" if refusal is not None or errors else "ok"))
    print("\n".join(out))
    if args.plot:
        from omr_fw.path_plot import plot_path
        from omr_fw.revision import figure_title

        title = figure_title(design=cfg.controller.design, plant=None,
                             rate_hz=cfg.controller.rate_hz)
        try:
            plot_path(args.plot, path, arc, bends, tables, title=title)
        except OSError as exc:
            raise UsageError(f"cannot write the plot ({exc.strerror})", args.plot) from None
        print(f"wrote {args.plot}")
    for line in refuse(found, where):
        print(line, file=sys.stderr)
    if refusal is not None:
        raise refusal
    return 0
