"""A path drawn in a vector editor: one SVG ``<path>`` (or shape) as Bézier segments in metres.

Parsing is svgelements' (the optional extra ``svg``): it follows the SVG specification for the
path syntax, shapes (``rect`` with ``rx``, ``circle``, ...), nested ``transform`` attributes,
units and the viewBox, with no dependencies of its own. Its output is taken in the root
``<svg>``'s user units (the viewBox coordinates, px where there is none): the viewport's mapping
to px is undone, so ``--scale`` is metres per unit of the coordinates the drawing was made in
(Inkscape: mm with the default document, so 0.001).

Each SVG segment becomes a Bézier segment of its own degree: a line of degree 1, a quadratic of
degree 2, a cubic of degree 3. An elliptical arc becomes cubics, as few as keep every point
within ``tolerance_m`` of the arc (:func:`arc_deviation_bound`). The y axis is flipped (SVG's
points down, the robot's world frame up) and the path is translated so it starts at ``start_m``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from omr_fw.errors import ConfigError
from omr_fw.trajectory.bezier import FloatArray
from omr_fw.trajectory.continuity import GAP_TOL_M

#: Largest deviation of an arc's cubics from the arc [m] when none is given: a twentieth of the
#: 0.5 cm tracking bar.
ARC_TOLERANCE_M = 2.5e-4
#: Samples per cubic at which an arc's deviation is measured (the bound is checked on them).
DEVIATION_SAMPLES = 257
#: Most cubics one arc may become (a full circle within 1 nm of 1 km needs far fewer).
MAX_ARC_PIECES = 256
#: Digits after the point kept in the written coordinates [m]: 1e-12 m moves a tangent by far
#: less than the G1 tolerance on any control leg longer than a micrometre.
DECIMALS = 12


@dataclass(frozen=True)
class Imported:
    """The segments [m] and what the import did to the arcs."""

    segments_m: list[FloatArray]
    arcs: int
    arc_pieces: int
    arc_deviation_m: float


def _affine(arc: Any) -> tuple[FloatArray, FloatArray]:
    """(centre, A) of an svgelements Arc: its points are centre + A (cos t, sin t)."""
    rot = float(arc.get_rotation())
    c, s = math.cos(rot), math.sin(rot)
    return (np.array([float(arc.center.x), float(arc.center.y)]),
            np.array([[c, -s], [s, c]]) @ np.diag([float(arc.rx), float(arc.ry)]))


def arc_deviation_bound(arc: Any, pieces: Sequence[FloatArray]) -> float:
    """An upper bound [user units] of how far the cubics ``pieces`` stray from ``arc``.

    The arc is the image of a unit-circle arc under p = c + A q; a point of a cubic maps back
    to q, whose distance from the unit circle is ||q| − 1|, and A moves that by at most its
    largest singular value, max(rx, ry). Measured on :data:`DEVIATION_SAMPLES` points per cubic.
    """
    centre, a = _affine(arc)
    inverse = np.linalg.inv(a)
    r_max = float(np.linalg.norm(a, 2))
    tt = np.linspace(0.0, 1.0, DEVIATION_SAMPLES)[:, None]
    worst = 0.0
    for p in pieces:
        pts = ((1 - tt) ** 3 * p[0] + 3 * (1 - tt) ** 2 * tt * p[1]
               + 3 * (1 - tt) * tt ** 2 * p[2] + tt ** 3 * p[3])
        q = (pts - centre) @ inverse.T
        worst = max(worst, float(np.max(np.abs(np.hypot(q[:, 0], q[:, 1]) - 1.0))) * r_max)
    return worst


def _cubics(arc: Any, n: int) -> list[FloatArray]:
    """``n`` cubics of equal sweep along ``arc``, each the affine image of a circle's cubic.

    A unit-circle arc of sweep Δ gets handles of length 4/3 tan(Δ/4) along its end tangents
    (its midpoint on the circle). The arc's own end points are kept exactly, so the joins
    with its neighbours stay where the drawing has them.
    """
    centre, a = _affine(arc)
    t = float(arc.get_start_t()) + float(arc.sweep) * np.linspace(0.0, 1.0, n + 1)
    k = 4.0 / 3.0 * math.tan(float(arc.sweep) / n / 4.0)
    on = centre + np.stack((np.cos(t), np.sin(t)), axis=1) @ a.T
    tangent = np.stack((-np.sin(t), np.cos(t)), axis=1) @ a.T
    on[0] = (float(arc.start.x), float(arc.start.y))
    on[-1] = (float(arc.end.x), float(arc.end.y))
    return [np.array([on[i], on[i] + k * tangent[i], on[i + 1] - k * tangent[i + 1], on[i + 1]])
            for i in range(n)]


def arc_to_cubics(arc: Any, tolerance: float) -> tuple[list[FloatArray], float]:
    """The fewest cubics (at least one per quarter turn) within ``tolerance`` of ``arc``.

    Returns the cubics and their deviation bound [user units]. A quarter turn per cubic strays
    by 2.7e-4 of the radius; the error falls with the sixth power of the pieces' sweep.
    """
    n = max(1, math.ceil(abs(float(arc.sweep)) / (math.pi / 2) - 1e-9))
    while True:
        pieces = _cubics(arc, n)
        dev = arc_deviation_bound(arc, pieces)
        if dev <= tolerance or n >= MAX_ARC_PIECES:
            return pieces, dev
        n += 1


def _missing(svg_path: str, path_id: str) -> str:
    """Why svgelements has no element ``path_id``: none in the file, or one it dropped.

    svgelements leaves out what it cannot render (text, path data it cannot parse, such as a
    NaN): the file's own XML tells the two apart.
    """
    import xml.etree.ElementTree as ET  # noqa: PLC0415 (only for this message)

    try:
        found = [e for e in ET.parse(svg_path).iter() if e.get("id") == path_id]  # noqa: S314
    except (OSError, ET.ParseError):
        found = []
    if not found:
        return "no element with this id in the file"
    tag = found[0].tag.rpartition("}")[2]
    return (f"the <{tag}> with this id is no path or shape svgelements can read (bad path data, "
            f"or an element that draws no outline)")


def _element(svg_path: str, path_id: str) -> Any:
    import svgelements  # noqa: PLC0415 (the optional extra, loaded only by the import)

    where = f"{svg_path}: path {path_id!r}"
    try:
        doc = svgelements.SVG.parse(svg_path)
    except FileNotFoundError:
        raise ConfigError("no such file", svg_path) from None
    except (OSError, ValueError, SyntaxError) as exc:   # ElementTree's ParseError is one
        raise ConfigError(f"not a readable SVG file ({exc})", svg_path) from None
    elem = doc.get_element_by_id(path_id)
    if elem is None:
        raise ConfigError(_missing(svg_path, path_id), where)
    if not isinstance(elem, svgelements.Shape):
        raise ConfigError(f"the element is a {type(elem).__name__}, not a path or shape",
                          where)
    path = svgelements.Path(elem)
    if doc.viewbox_transform:
        path = path * ~svgelements.Matrix(doc.viewbox_transform)
        path.reify()
    return path


def read_svg(svg_path: str, path_id: str, scale_m_per_unit: float,
             start_m: tuple[float, float] = (0.0, 0.0),
             tolerance_m: float = ARC_TOLERANCE_M) -> Imported:
    """The element ``path_id`` of ``svg_path`` as Bézier segments [m] (see the module docstring).

    Raises :class:`ConfigError` naming the file and id: the file cannot be parsed, has no such
    element, or the element is no path, draws nothing, or has more than one subpath (a second
    ``M`` would be a jump of the robot).
    """
    import svgelements  # noqa: PLC0415 (the optional extra, loaded only by the import)

    where = f"{svg_path}: path {path_id!r}"
    path = _element(svg_path, path_id)
    raw: list[FloatArray] = []
    arcs = pieces = 0
    deviation = 0.0
    moves = 0
    for seg in path.segments():
        if isinstance(seg, svgelements.Move):
            moves += 1
            if moves > 1 and raw:
                raise ConfigError(f"the path has more than one subpath (a second move-to at "
                                  f"x = {seg.end.x:g}, y = {seg.end.y:g} in user units); the "
                                  f"robot drives one continuous path", where)
            continue
        if isinstance(seg, svgelements.Arc) and seg.rx and seg.ry:
            cubics, dev = arc_to_cubics(seg, tolerance_m / scale_m_per_unit)
            raw += cubics
            arcs += 1
            pieces += len(cubics)
            deviation = max(deviation, dev * scale_m_per_unit)
            continue
        pts: tuple[Any, ...]
        if isinstance(seg, (svgelements.Line, svgelements.Close, svgelements.Arc)):
            pts = (seg.start, seg.end)          # a zero-radius arc is a line (SVG 1.1 F.6.2)
        elif isinstance(seg, svgelements.QuadraticBezier):
            pts = (seg.start, seg.control, seg.end)
        elif isinstance(seg, svgelements.CubicBezier):
            pts = (seg.start, seg.control1, seg.control2, seg.end)
        else:
            raise ConfigError(f"cannot import a {type(seg).__name__} segment", where)
        if any(q is None for q in pts):
            raise ConfigError("the path data does not start with a move-to (M)", where)
        raw.append(np.array([[float(q.x), float(q.y)] for q in pts]))
    if not raw:
        raise ConfigError("the path draws nothing (no segment of non-zero length)", where)
    kept: list[FloatArray] = []
    for p in raw:
        with np.errstate(over="ignore", invalid="ignore"):
            m = p * np.array([scale_m_per_unit, -scale_m_per_unit])   # SVG's y points down
        if not np.all(np.isfinite(m)):
            raise ConfigError(f"a point is not finite in metres ({scale_m_per_unit:g} m per "
                              f"unit)", where)
        if np.max(np.hypot(*(m - m[0]).T)) <= GAP_TOL_M:
            continue            # stays put (a closing line onto the start): no segment
        if kept and np.hypot(*(m[0] - kept[-1][-1])) <= GAP_TOL_M:
            m[0] = kept[-1][-1]  # rounding of the parser's arithmetic, or a dropped segment
        kept.append(m)
    if not kept:
        raise ConfigError("the path draws nothing (no segment of non-zero length)", where)
    with np.errstate(over="ignore", invalid="ignore"):
        shift = np.asarray(start_m) - kept[0][0]
        out = [np.round(m + shift, DECIMALS) + 0.0 for m in kept]
    if not all(np.all(np.isfinite(m)) for m in out):
        raise ConfigError(f"a point is not finite in metres ({scale_m_per_unit:g} m per unit)",
                          where)
    return Imported(out, arcs, pieces, deviation)
