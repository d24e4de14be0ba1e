"""``omr-fw path import``: a path from an SVG drawing.

``import`` needs the optional extra ``svg`` (svgelements); it and the offline maths are
imported inside the function, so listing the commands (and ``omr-fw run``, which builds the
same parser) loads none of them.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from omr_fw.errors import UsageError


def add_subparser(subparsers: Any) -> None:
    """Register ``path`` and its two actions."""
    parser = subparsers.add_parser("path", help="import a path from SVG")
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
    from omr_fw.config import MAX_CONTROL_POINTS, MAX_SEGMENTS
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
            f"{got.arc_deviation_m:.2g} m" if got.arcs else "")
    text = (f"# from {Path(args.svg).name}, path {args.path_id!r}, {scale:g} m per unit, "
            f"{len(got.segments_m)} segment(s){arcs}\n"
            f"[trajectory]\nsegments_m = [\n{rows},\n]\n")
    assert max(len(s) for s in got.segments_m) <= MAX_CONTROL_POINTS   # degrees 1 to 3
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
