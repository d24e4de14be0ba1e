"""``omr-fw host watch --plot``: the robot's pose track from FwPose, drawn while it is watched.

Two forms, for the two places a host runs:

* ``--plot FILE.png``: the figure is rewritten every ``--plot-every`` seconds (default 1 s) and
  once more at the end, for a Raspberry Pi over SSH or any headless machine; the file is
  replaced whole (written beside it, then renamed), so a viewer never reads half a PNG.
* ``--plot`` alone: a matplotlib window, redrawn at most every ``--plot-every`` seconds (default
  0.2 s), where a display exists; without one it is an error that names the file form.

What is drawn: the track of FwPose positions (the firmware's estimate), an arrow at the latest
pose showing its heading, and, when a configuration file is in effect (``--config``,
``$OMR_FW_CONFIG`` or the system configuration), the reference of its trajectory baked in memory
with a marker at the row FwTelemetry's progress points at (0.5 % steps, the signal's
resolution). FwStatus's state and fault title the axes. Without a configuration file the host
cannot know which path the firmware flies, so none is drawn.

The watch loop receives every frame in the main loop and calls :meth:`WatchPlot.redraw_if_due`
between frames; redraws are limited to one per ``--plot-every`` (never more than
:data:`MAX_REDRAW_HZ`), and spaced so that drawing takes at most :data:`MAX_DRAW_SHARE` of the
loop's time however slowly the machine draws (:class:`RedrawClock`): frames that arrive during a
redraw wait in the bus's receive queue and are read right after it. The data
(:class:`WatchTrack`) is kept apart from the drawing: tests check the track's points. The track
keeps the last :data:`MAX_TRACK_POSES` poses (an hour of FwPose at its 100 ms cycle), so a
watch left running does not grow without bound. matplotlib and the offline maths are imported
only when ``--plot`` is given (this module is loaded by ``omr-fw run``'s parser).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omr_fw.errors import UsageError

#: Most redraws per second, whichever form.
MAX_REDRAW_HZ = 5.0
#: Default seconds between rewrites of the file form, and between redraws of the window.
DEFAULT_FILE_EVERY_S = 1.0
DEFAULT_WINDOW_EVERY_S = 1.0 / MAX_REDRAW_HZ
#: Longest ``--plot-every`` [s].
MAX_EVERY_S = 3600.0
#: Most of the loop's time spent drawing: a slow redraw spaces the next ones further apart.
MAX_DRAW_SHARE = 0.25
#: Poses the track keeps (the oldest go first).
MAX_TRACK_POSES = 36_000
#: Most poses of the track drawn as its line (every k-th, the latest always): more points than
#: a window has pixels only slow the redraw down.
MAX_DRAWN_POSES = 4_000
#: Backends that cannot open a window (matplotlib falls back to Agg without a display).
_NON_INTERACTIVE = ("agg", "cairo", "pdf", "pgf", "ps", "svg", "template")


def add_plot_args(parser: argparse.ArgumentParser) -> None:
    """``--plot [FILE.png]`` and ``--plot-every S`` of ``host watch``."""
    parser.add_argument("--plot", nargs="?", const="", metavar="FILE.png",
                        help="draw the pose track (FwPose), its heading and the configured "
                             "reference: rewrite FILE.png every --plot-every seconds, or, "
                             "without FILE, in a window (needs omr-fw[plot])")
    parser.add_argument("--plot-every", type=float, metavar="S",
                        help=f"seconds between redraws (default {DEFAULT_FILE_EVERY_S:g} for "
                             f"a file, {DEFAULT_WINDOW_EVERY_S:g} for a window; at least "
                             f"{1.0 / MAX_REDRAW_HZ:g})")


@dataclass
class WatchTrack:
    """What the watch has seen, for the figure: poses, progress, state; no drawing here."""

    #: (x [m], y [m], φ [rad]) of each accepted FwPose, oldest first.
    poses: deque[tuple[float, float, float]] = field(
        default_factory=lambda: deque(maxlen=MAX_TRACK_POSES))
    #: The reference rows' positions [m] (x, y), when a configuration gave them.
    reference_xy: list[tuple[float, float]] | None = None
    #: Where the reference came from (a file name), for the legend.
    reference_source: str = ""
    #: What the figure's title says beyond the revision: the configuration's design and rate.
    configured: str = ""
    #: Fw_Progress of the last FwTelemetry [%], None before the first.
    progress_pct: float | None = None
    state: str = "?"
    fault: str = "?"

    def add_pose(self, x_m: float, y_m: float, phi_rad: float) -> None:
        """One accepted FwPose."""
        self.poses.append((x_m, y_m, phi_rad))

    def reference_point(self) -> tuple[float, float] | None:
        """The reference row the last progress points at (None: no reference or progress)."""
        ref, pct = self.reference_xy, self.progress_pct
        if not ref or pct is None or not math.isfinite(pct):
            return None
        row = round(min(100.0, max(0.0, pct)) / 100.0 * (len(ref) - 1))
        return ref[row]


class RedrawClock:
    """When the next redraw is due: at most one per ``every_s``, and drawing at most a share.

    A redraw that took ``d`` seconds (:meth:`drew`) holds the next one off for ``d /
    max_share`` from its start, so that however slow the machine draws, the loop spends at
    most ``max_share`` of its time drawing and the rest receiving. ``every_s`` is met within
    :data:`TOLERANCE_S`, so that a clock ticking in exact steps of a divisor of it (seen
    through float sums) does not skip a redraw.
    """

    TOLERANCE_S = 1e-6

    def __init__(self, every_s: float, max_share: float = MAX_DRAW_SHARE) -> None:
        """The first call of :meth:`due` is due."""
        self.every_s = every_s
        self.max_share = max_share
        self._last_s: float | None = None
        self._gap_s = every_s

    def due(self, now_s: float) -> bool:
        """Whether to redraw at ``now_s`` (and, when so, that one starts now)."""
        if self._last_s is not None and now_s - self._last_s < self._gap_s - self.TOLERANCE_S:
            return False
        self._last_s = now_s
        return True

    def drew(self, took_s: float) -> None:
        """The redraw that :meth:`due` allowed took ``took_s``: space the next one by it."""
        self._gap_s = max(self.every_s, took_s / self.max_share)


class WatchPlot:
    """The track, its figure and where it goes (a file or a window), fed by the watch loop."""

    def __init__(self, track: WatchTrack, out: Path | None, every_s: float,
                 clock: Callable[[], float]) -> None:
        """``out`` None: a window (pyplot); else the PNG file rewritten every ``every_s``."""
        self.track = track
        self.out = out
        self.redraws = 0
        self._clock = clock
        self._schedule = RedrawClock(every_s)
        self._drawing = _Drawing(track, window=out is None)

    def frame(self, name: str, values: dict[str, float], label: Callable[[str, float], str]
              ) -> None:
        """An accepted frame of the firmware's: ``name`` and its decoded values."""
        track = self.track
        if name == "FwPose":
            track.add_pose(values["Fw_PoseX"], values["Fw_PoseY"], values["Fw_PosePhi"])
        elif name == "FwTelemetry":
            track.progress_pct = values["Fw_Progress"]
        elif name == "FwStatus":
            track.state = label("Fw_State", values["Fw_State"])
            track.fault = label("Fw_FaultCode", values["Fw_FaultCode"])

    def redraw_if_due(self) -> bool:
        """Redraw (and rewrite the file) when the schedule says so; cheap otherwise.

        Returns False once the window was closed (the watch ends), True otherwise.
        """
        start_s = self._clock()
        if not self._schedule.due(start_s):
            return True
        try:
            return self.redraw()
        finally:
            self._schedule.drew(self._clock() - start_s)

    def redraw(self) -> bool:
        """Draw the track now and show it (window) or replace the file; False: window closed."""
        self._drawing.update()
        self.redraws += 1
        if self.out is None:
            return self._drawing.show()
        _replace_png(self._drawing, self.out)
        return True

    def close(self) -> None:
        """The last redraw (a file shows the whole watch), then the window closes."""
        try:
            self.redraw()
        finally:
            self._drawing.close()


class _Drawing:
    """The matplotlib side: one axes, artists updated in place from a :class:`WatchTrack`."""

    def __init__(self, track: WatchTrack, *, window: bool) -> None:
        from omr_fw.revision import revision

        self.track = track
        self._shown = False
        if window:
            import matplotlib.pyplot as plt

            self._plt: Any = plt
            self.fig = plt.figure(figsize=(7, 7))
        else:
            from matplotlib.figure import Figure

            self._plt = None
            self.fig = Figure(figsize=(7, 7))
        ax = self.ax = self.fig.add_subplot()
        ax.set(xlabel="x [m]", ylabel="y [m]", aspect="equal")
        ax.grid(visible=True, alpha=0.3)
        known = f"{track.configured}, " if track.configured else ""
        self.fig.suptitle(f"omr-fw host watch: pose track (FwPose), {known}{revision()}",
                          fontsize=9)
        if track.reference_xy:
            rx, ry = zip(*track.reference_xy, strict=True)
            ax.plot(rx, ry, "k--", lw=1.0, label=f"reference ({track.reference_source})",
                    gid="reference")
        self.ref_point = ax.plot([], [], "o", color="0.3", ms=7, mfc="none",
                                 label="reference at Fw_Progress", gid="reference-point")[0]
        self.track_line = ax.plot([], [], color="tab:blue", lw=1.2, label="track (estimate)",
                                  gid="track")[0]
        self.heading: Any = None
        ax.legend(fontsize=8, loc="upper right")

    def update(self) -> None:
        track, ax = self.track, self.ax
        poses = list(track.poses)
        drawn = _thinned(poses, MAX_DRAWN_POSES)
        self.track_line.set_data([p[0] for p in drawn], [p[1] for p in drawn])
        point = track.reference_point()
        self.ref_point.set_data([] if point is None else [point[0]],
                                [] if point is None else [point[1]])
        if self.heading is not None:
            self.heading.remove()
            self.heading = None
        if poses:
            x, y, phi = poses[-1]
            length_m = max(0.05, 0.05 * _extent_m(poses, track.reference_xy))
            self.heading = ax.quiver([x], [y], [length_m * math.cos(phi)],
                                     [length_m * math.sin(phi)], angles="xy",
                                     scale_units="xy", scale=1.0, color="tab:red", width=0.006,
                                     gid="heading")
        progress = "—" if track.progress_pct is None else f"{track.progress_pct:.1f} %"
        ax.set_title(f"state {track.state}, fault {track.fault}, progress {progress}, "
                     f"{len(poses)} poses", fontsize=9)
        ax.relim()
        ax.autoscale_view()

    def show(self) -> bool:
        """Let the window draw and handle its events; False once the user closed it."""
        plt = self._plt
        if not plt.fignum_exists(self.fig.number):
            return False
        if not self._shown:
            plt.show(block=False)
            self._shown = True
        self.fig.canvas.draw_idle()
        self.fig.canvas.flush_events()
        return True

    def close(self) -> None:
        if self._plt is not None:
            self._plt.close(self.fig)


def _thinned(poses: list[tuple[float, float, float]], most: int
             ) -> list[tuple[float, float, float]]:
    """At most ``most`` of ``poses``, evenly strided, the first and the latest included."""
    if len(poses) <= most:
        return poses
    stride = -(-(len(poses) - 1) // (most - 1))
    kept = poses[::stride]
    return kept if kept[-1] is poses[-1] else [*kept, poses[-1]]


def _extent_m(poses: list[tuple[float, float, float]],
              reference: list[tuple[float, float]] | None) -> float:
    """The diagonal of what is drawn [m], for an arrow that stays visible at any zoom."""
    xs = [p[0] for p in poses] + [p[0] for p in reference or ()]
    ys = [p[1] for p in poses] + [p[1] for p in reference or ()]
    return math.hypot(max(xs) - min(xs), max(ys) - min(ys))


def _replace_png(drawing: _Drawing, out: Path) -> None:
    """Write the figure beside ``out`` and rename it over ``out`` (readers see whole files)."""
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        drawing.fig.savefig(tmp, dpi=100, format="png")
        tmp.replace(out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UsageError(f"cannot write the plot ({exc.strerror})", str(out)) from None


def open_watch_plot(args: argparse.Namespace, clock: Callable[[], float]) -> WatchPlot | None:
    """The plot of ``--plot`` (None without it), checked before the bus opens.

    Refused with one ``error:`` line: matplotlib missing (the ``plot`` extra), a window without
    a display, a ``--plot-every`` out of range, or a file that cannot be written (the first
    write happens here, with the empty track).
    """
    if args.plot is None:
        if args.plot_every is not None:
            raise UsageError("only with --plot", "--plot-every")
        return None
    try:
        import matplotlib as mpl  # noqa: F401 (the extra is installed)
    except ImportError:
        raise UsageError("plots need matplotlib: pip install 'omr-fw[plot]'", "--plot") \
            from None
    window = args.plot == ""
    every_s = args.plot_every if args.plot_every is not None else (
        DEFAULT_WINDOW_EVERY_S if window else DEFAULT_FILE_EVERY_S)
    if not (math.isfinite(every_s) and 1.0 / MAX_REDRAW_HZ <= every_s <= MAX_EVERY_S):
        raise UsageError(f"must be {1.0 / MAX_REDRAW_HZ:g} to {MAX_EVERY_S:g} seconds (at most "
                         f"{MAX_REDRAW_HZ:g} redraws a second), got {every_s:g}",
                         "--plot-every")
    if window:
        import matplotlib.pyplot as plt

        backend = str(plt.get_backend()).lower()
        if backend in _NON_INTERACTIVE or backend.startswith("module://matplotlib_inline"):
            raise UsageError(f"no display for a window (matplotlib backend {backend}): give "
                             "--plot FILE.png to write the figure to a file instead", "--plot")
    track = _track_with_reference(args)
    plot = WatchPlot(track, None if window else Path(args.plot), every_s, clock)
    plot.redraw_if_due()
    return plot


def _track_with_reference(args: argparse.Namespace) -> WatchTrack:
    """An empty track, with the reference rows of the configuration file in effect, if any."""
    from omr_fw.commands._common import at_source, config_from_args, resolve_config_arg

    source = resolve_config_arg(args)
    if source is None:
        return WatchTrack()
    from omr_fw.bake import bake
    from omr_fw.errors import DesignError

    cfg = config_from_args(args)
    try:
        tables = bake(cfg, at_source(source))
    except DesignError as exc:
        print(f"warning: no reference drawn: the bake refuses {source} ({exc})",
              file=sys.stderr)
        return WatchTrack()
    x, y = tables.column("x_m"), tables.column("y_m")
    name = Path(source).name
    return WatchTrack(reference_xy=[(float(a), float(b)) for a, b in zip(x, y, strict=True)],
                      reference_source=name,
                      configured=(f"{name}: {cfg.controller.design} design, "
                                  f"{cfg.controller.rate_hz:g} Hz"))
