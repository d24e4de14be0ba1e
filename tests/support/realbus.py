"""What the two-process tests on real buses share (SocketCAN ``vcan0``, slcan over a pty).

Each such test runs ``omr-hil`` and ``omr-fw run --autostart`` as two processes for a stretch of
real time, then judges the run from what the processes left behind, never from how fast
anything happened (under qemu's emulated CPU a second of Python may take a minute):

* the **capture** (``candump -L`` on vcan0, the emulated adapter's frame log over slcan): every
  line must decode with ``cantools decode dbc/omr.dbc``; the firmware's frames must carry valid
  E2E CRCs (computed by cantools, not by the firmware's codec); after SIGTERM the last setpoints
  are zero and the last enable frame disables;
* the emulator's **truth log**: the robot moved along the baked path (distance from the path,
  progress along it) and came to rest;
* the processes' **last words**: the firmware's stop line (state, fault, rejected frames) and
  the emulator's final state (motors disabled, setpoints in force zero).

The loop rate is 20 Hz and every freshness/command timeout and monitor time is 2 s (5 s in
the VM: :data:`WATCHDOG_S`), so that Python's pauses on a slow machine do not trip the
watchdogs. The slip monitor's tolerance is 0.3 m/s: it compares the firmware's tick clock with
the emulator's simulated time, and on an emulated CPU those drift apart by more than real slip
would; the
emulator steps every 50 ms, the firmware's period (its frames still go out at their DBC cycle,
sampled at their own times; a command acts within one firmware period), so that it wakes and
polls the bus 20 times a second rather than 50. Waits are for states (the robot moved, the
process printed its banner) with limits that only bound a hang: five times longer in the VM
(``OMR_VM=1``, set by ``tests/vm/run-in-vm.sh``).

A slow machine is judged apart from a defect (:func:`judge_rejections`): the loop's overruns
and the emulator's late steps are counted (:class:`Pace`, with each process's CPU share over
the run: the headroom), and the only rejections tolerated are the counter jumps such stalls
cause, as many as they can explain. A fault, any other rejection, or a wrong last frame on
the wire fails, and the failure names the rejections by reason and the overruns.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cantools
import numpy as np
from cantools.autosar.end_to_end import compute_profile2_crc

from hil.angles import wrap_angle_rad

ROOT = Path(__file__).resolve().parents[2]
DBC = ROOT / "dbc" / "omr.dbc"
RATE_HZ = 20
_IN_VM = os.environ.get("OMR_VM") == "1"
#: Watchdog and monitor times of these runs [s]. In the VM, 5 s: on a busy host the emulated
#: CPU stalls a process for over a second at a time (measured: the firmware's loop skipped up to
#: 25 ticks at once, 1.25 s, and the emulator was late meanwhile, so its 2 s motor timeout
#: tripped and the firmware saw a motor fault). Watchdog timing is tested on the simulated
#: clock; a stall longer than this still faults the run, and fails it.
WATCHDOG_S = 5.0 if _IN_VM else 2.0
#: The keys whose safety bound the VM's longer watchdogs lift (``[unsafe] allow``).
_VM_LIFTED = ("timeouts.pose_timeout_s", "timeouts.feedback_timeout_s",
              "timeouts.motor_cmd_timeout_s", "runtime.arming_timeout_s",
              "monitor.runaway_time_s", "monitor.slip_time_s")
#: The configuration of every real-bus run: 20 Hz, and watchdogs in seconds.
OVERRIDES = (f"controller.rate_hz={RATE_HZ}", f"timeouts.pose_timeout_s={WATCHDOG_S:g}",
             f"timeouts.feedback_timeout_s={WATCHDOG_S:g}",
             f"timeouts.motor_cmd_timeout_s={WATCHDOG_S:g}",
             f"runtime.arming_timeout_s={5 * WATCHDOG_S:g}",
             f"monitor.runaway_time_s={WATCHDOG_S:g}", f"monitor.slip_time_s={WATCHDOG_S:g}",
             "monitor.slip_tolerance_m_s=0.3",
             # Beyond the safety bounds (2 s watchdogs, 10 s arming) in the VM only, by name.
             *((f'unsafe.allow={json.dumps(list(_VM_LIFTED))}',) if _IN_VM else ()))
#: The emulator's real-time step [s] in these runs: the firmware's period (see above).
EMULATOR_STEP_S = 1.0 / RATE_HZ
#: Upper bounds of the waits [s]: they end a hang, they are not performance requirements
#: (a process starts in ~1 s on a workstation, in up to a minute under qemu's emulated CPU).
_SLOWDOWN = 5.0 if _IN_VM else 1.0
START_LIMIT_S = 60.0 * _SLOWDOWN
MOVE_LIMIT_S = 60.0 * _SLOWDOWN
STOP_LIMIT_S = 30.0 * _SLOWDOWN
#: The stretch of the mission each run covers: until the robot is this far from its start.
MOVE_TARGET_M = 2.5
#: Largest distance of the robot (truth) from the baked path over that stretch [m] for it to
#: count as having moved *along the path*. The paper's controller keeps it to a few cm (22 mm
#: measured on a workstation and in the VM); going straight from the start would leave the path
#: by 0.40 m within 2.5 m. The bound is loose on purpose: how well the robot tracks depends on
#: how punctual both processes are, which an emulated CPU does not promise (the figure is
#: reported, not judged).
PATH_TOLERANCE_M = 0.20
FIRMWARE_FRAMES = ("MotorEnable", "MotorCmdA", "MotorCmdB", "FwStatus", "FwTelemetry")
EMULATOR_FRAMES = ("WheelFb1", "WheelFb2", "WheelFb3", "WheelFb4", "PoseA", "PoseB")
STATE_RUNNING = 2
STATUS_ENABLED = 1
#: Marks the line in a real-bus test's output with its :class:`Pace` figures as JSON (read by
#: tests/system/test_socketcan_vm.py from the VM's console).
HEADROOM_MARK = "omr-headroom:"


def set_args() -> list[str]:
    """``--set K=V`` for every key of :data:`OVERRIDES`."""
    out: list[str] = []
    for item in OVERRIDES:
        out += ["--set", item]
    return out


def script(name: str) -> str:
    """The console script ``name`` of the running interpreter's environment."""
    path = Path(sys.executable).with_name(name)
    if not path.exists():
        raise AssertionError(f"{name} is not installed next to {sys.executable}: "
                             "pip install -e '.[dev]'")
    return str(path)


def bake_tables(path: Path) -> Path:
    """Tables for :data:`OVERRIDES`, baked in this process (the workstation's job)."""
    from omr_fw.cli import main
    assert main(["bake-tables", *set_args(), "-o", str(path)]) == 0
    return path


class Proc:
    """A child process whose stdout and stderr are collected line by line by two threads."""

    def __init__(self, name: str, argv: Sequence[str], *, cwd: Path | None = None,
                 stdout: Any = None) -> None:
        self.name = name
        self.argv = list(argv)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.popen = subprocess.Popen(self.argv, stdout=stdout or subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True, cwd=cwd, env=env)
        self.out: list[str] = []
        self.err: list[str] = []
        self._threads = [threading.Thread(target=self._pump, args=(s, lines), daemon=True)
                         for s, lines in ((self.popen.stdout, self.out),
                                          (self.popen.stderr, self.err)) if s is not None]
        for t in self._threads:
            t.start()

    @staticmethod
    def _pump(stream: Any, lines: list[str]) -> None:
        lines.extend(line.rstrip("\n") for line in stream)

    def alive(self) -> bool:
        return self.popen.poll() is None

    def cpu_s(self) -> float:
        """CPU time the (running) process has used so far [s], user plus system, from /proc.

        Its growth over a stretch of wall time is the process's share of a CPU there: the
        headroom figure of a real-time run (near or above 1.0 it cannot keep up on this
        machine). 0.0 where /proc is not there or the process has gone.
        """
        try:
            fields = Path(f"/proc/{self.popen.pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            return 0.0
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def text(self) -> str:
        return "\n".join([f"{self.name} ({' '.join(self.argv[:3])} ...):", *self.out,
                          *self.err])

    def signal_and_wait(self, sig: int = signal.SIGTERM,
                        limit_s: float = STOP_LIMIT_S) -> int:
        """Send ``sig`` and wait for the exit (SIGKILL and fail if it does not come)."""
        if self.alive():
            self.popen.send_signal(sig)
        try:
            code = self.popen.wait(timeout=limit_s)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
            raise AssertionError(f"{self.name} did not exit within {limit_s:g} s of signal "
                                 f"{sig}\n{self.text()}") from None
        self.join_output()
        return code

    def join_output(self) -> None:
        """Wait until everything the (exited) process printed is collected."""
        for t in self._threads:
            t.join(timeout=10)

    def kill(self) -> None:
        """Cleanup of a failed test: no process outlives it."""
        if self.alive():
            self.popen.kill()
            self.popen.wait()


class Processes:
    """The processes of one run: on the way out every one is stopped, none outlives the test.

    When the run fails, each still running process gets SIGTERM first (so the firmware and the
    emulator print their last words: stop line, run summary, final state) and the failure is
    raised again with everything every process printed.
    """

    def __init__(self) -> None:
        self.procs: list[Proc] = []

    def add(self, proc: Proc) -> Proc:
        self.procs.append(proc)
        return proc

    def __enter__(self) -> Processes:
        return self

    def __exit__(self, kind: Any, exc: BaseException | None, tb: Any) -> None:
        if exc is None:
            for p in self.procs:
                p.kill()
            return
        for p in self.procs:
            if p.alive():
                p.popen.send_signal(signal.SIGTERM)
        for p in self.procs:
            try:
                p.popen.wait(timeout=STOP_LIMIT_S)
            except subprocess.TimeoutExpired:
                p.kill()
            p.join_output()
        if not isinstance(exc, AssertionError):
            return
        outputs = "\n".join(p.text() for p in self.procs)
        raise AssertionError(f"{exc}\n--- what the processes printed ---\n{outputs}") from None


def wait_for(what: str, condition: Callable[[], bool], procs: Sequence[Proc],
             limit_s: float, check: Callable[[], None] | None = None) -> None:
    """Poll ``condition`` until true; fail naming ``what`` if a process dies or at the limit.

    ``check`` may fail the wait early (e.g. the firmware reported a fault: no need to wait for
    a robot that will not move).
    """
    end = time.monotonic() + limit_s
    while not condition():
        if check is not None:
            check()
        dead = [p for p in procs if not p.alive()]
        if dead:
            raise AssertionError(f"waiting for {what}: {dead[0].name} exited with "
                                 f"{dead[0].popen.returncode}\n"
                                 + "\n".join(p.text() for p in procs))
        if time.monotonic() > end:
            raise AssertionError(f"no {what} within {limit_s:g} s\n"
                                 + "\n".join(p.text() for p in procs))
        time.sleep(0.2)


def has_line(proc: Proc, text: str, *, stream: str = "err") -> Callable[[], bool]:
    lines = proc.err if stream == "err" else proc.out
    return lambda: any(text in line for line in lines)


# -- the truth log ----------------------------------------------------------------------------

class TruthFollower:
    """Reads the complete rows the emulator has written so far (it writes line by line)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: list[list[float]] = []
        self._offset = 0
        self._columns: list[str] | None = None

    def poll(self) -> list[list[float]]:
        if not self.path.exists():
            return self.rows
        with self.path.open("rb") as f:
            f.seek(self._offset)
            chunk = f.read()
        end = chunk.rfind(b"\n")
        if end < 0:
            return self.rows
        self._offset += end + 1
        for line in chunk[:end].decode().splitlines():
            if self._columns is None:
                self._columns = line.split(",")
            else:
                self.rows.append([float(v) for v in line.split(",")])
        return self.rows

    def col(self, name: str) -> int:
        assert self._columns is not None, f"{self.path} has no header yet"
        return self._columns.index(name)

    def distance_from_start_m(self) -> float:
        rows = self.poll()
        if len(rows) < 2:
            return 0.0
        ix, iy = self.col("x_m"), self.col("y_m")
        return math.hypot(rows[-1][ix] - rows[0][ix], rows[-1][iy] - rows[0][iy])

    def at_rest_after(self, n_rows: int) -> bool:
        """A row newer than row ``n_rows`` has all four wheels at zero speed."""
        rows = self.poll()
        if len(rows) <= n_rows:
            return False
        w = [self.col(f"w{i}_rad_s") for i in range(1, 5)]
        return all(abs(rows[-1][i]) < 1e-9 for i in w)


@dataclass(frozen=True)
class Tracking:
    """How the robot (truth) followed the baked path while it moved."""

    rows: int
    moved_m: float
    progress_m: float
    max_path_dist_m: float
    rms_path_dist_m: float
    max_heading_err_deg: float

    def __str__(self) -> str:
        return (f"moved {self.moved_m:.3f} m, {self.progress_m:.3f} m along the path; distance "
                f"to the path max {self.max_path_dist_m * 1000:.1f} mm, rms "
                f"{self.rms_path_dist_m * 1000:.1f} mm; heading error max "
                f"{self.max_heading_err_deg:.2f}° ({self.rows} truth rows)")


def tracking(follower: TruthFollower, tables_path: Path) -> Tracking:
    """Distance of every truth row to the reference polyline, heading error at the nearest
    point, and the arc length of the last row's nearest point (progress along the path)."""
    from omr_fw.tables import read_tables

    t = read_tables(tables_path)
    ref = np.column_stack([t.column("x_m"), t.column("y_m")]).astype(np.float64)
    ref_phi = np.asarray(t.column("phi_rad"), dtype=np.float64)
    rows = np.asarray(follower.poll(), dtype=np.float64)
    xy = rows[:, [follower.col("x_m"), follower.col("y_m")]]
    phi = rows[:, follower.col("phi_rad")]
    a, b = ref[:-1], ref[1:]
    ab = b - a
    seg_len2 = np.maximum((ab * ab).sum(axis=1), 1e-18)
    s_cum = np.concatenate([[0.0], np.cumsum(np.sqrt((ab * ab).sum(axis=1)))])
    dists = np.empty(len(xy))
    herr = np.empty(len(xy))
    along = np.empty(len(xy))
    for i, p in enumerate(xy):
        u = np.clip(((p - a) * ab).sum(axis=1) / seg_len2, 0.0, 1.0)
        d = np.hypot(*(a + u[:, None] * ab - p).T)
        j = int(np.argmin(d))
        dists[i] = d[j]
        along[i] = s_cum[j] + u[j] * math.sqrt(seg_len2[j])
        herr[i] = abs(wrap_angle_rad(phi[i] - ref_phi[j]))
    moved = float(np.hypot(*(xy[-1] - xy[0])))
    return Tracking(rows=len(xy), moved_m=moved, progress_m=float(along[-1] - along[0]),
                    max_path_dist_m=float(dists.max()),
                    rms_path_dist_m=float(np.sqrt((dists ** 2).mean())),
                    max_heading_err_deg=math.degrees(float(herr.max())))


# -- the capture --------------------------------------------------------------------------------

_DECODED = re.compile(r"^\((?P<ts>[\d.]+)\)\s+\S+\s+(?P<id>[0-9A-Fa-f]+)#(?P<data>[0-9A-Fa-f]*)"
                      r"\s+::\s+(?P<name>\w+)\((?P<signals>.*)\)$")
_DIRECTION = re.compile(r"\s+[RT]$")


@dataclass
class Capture:
    """Every frame of a capture as ``cantools decode`` printed it."""

    lines: int
    frames: list[tuple[str, bytes, dict[str, float]]] = field(default_factory=list)

    def count(self, name: str) -> int:
        return sum(1 for n, _, _ in self.frames if n == name)

    def last(self, name: str) -> dict[str, float]:
        for n, _, values in reversed(self.frames):
            if n == name:
                return values
        raise AssertionError(f"no {name} frame in the capture")

    def index_of_last(self, name: str) -> int:
        return max(i for i, (n, _, _) in enumerate(self.frames) if n == name)


def decode_capture(path: Path) -> Capture:
    """Run ``cantools decode dbc/omr.dbc`` on the capture; fail on any line it cannot decode.

    python-can's ``.log`` writer appends a direction flag (`` R``/`` T``) to ``candump -L``'s
    line format, which cantools 39 (the lowest version supported) does not read: it is dropped
    before decoding.
    """
    raw = [_DIRECTION.sub("", line) for line in path.read_text().splitlines()]
    assert raw, f"the capture {path} is empty"
    proc = subprocess.run([script("cantools"), "decode", "--single-line", "--no-decode-choices",
                           str(DBC)], input="\n".join(raw) + "\n", capture_output=True,
                          text=True, check=False, timeout=STOP_LIMIT_S * 2)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout.splitlines()
    assert len(out) == len(raw), f"cantools decode printed {len(out)} lines for {len(raw)}"
    cap = Capture(lines=len(raw))
    bad = []
    for line in out:
        m = _DECODED.match(line)
        if m is None:
            bad.append(line)
            continue
        values = {}
        for item in m["signals"].split(", "):
            key, _, value = item.partition(": ")
            values[key] = float(value.split(" ")[0])
        cap.frames.append((m["name"], bytes.fromhex(m["data"]), values))
    assert not bad, f"{len(bad)} of {len(raw)} frames of {path} do not decode, e.g. {bad[:3]}"
    return cap


def check_e2e(cap: Capture, names: Sequence[str]) -> int:
    """Every frame of ``names`` has the CRC cantools computes for its counter; how many."""
    db: Any = cantools.database.load_file(str(DBC))
    ids = {n: [int(x) for x in str(db.get_message_by_name(n).dbc.attributes["E2E_DataIDs"]
                                     .value).split(",")] for n in names}
    n_checked = 0
    for name, data, _ in cap.frames:
        if name in ids:
            crc = compute_profile2_crc(data, ids[name][data[1] & 0xF])
            assert data[0] == crc, f"{name} {data.hex()} has CRC {data[0]}, cantools says {crc}"
            n_checked += 1
    return n_checked


def check_safe_stop_on_the_wire(cap: Capture) -> None:
    """The run was real (enabled, moving, RUNNING), and the last commands are zero + disable."""
    for name in (*FIRMWARE_FRAMES, *EMULATOR_FRAMES):
        assert cap.count(name) > 0, f"no {name} frame in the capture"
    assert any(v.get("Motor_Enable") == 1 for n, _, v in cap.frames if n == "MotorEnable")
    assert any(abs(v["W1_SpeedCmd"]) > 1.0 for n, _, v in cap.frames if n == "MotorCmdA")
    assert any(v["Fw_State"] == STATE_RUNNING for n, _, v in cap.frames if n == "FwStatus")
    a, b, en = cap.last("MotorCmdA"), cap.last("MotorCmdB"), cap.last("MotorEnable")
    assert (a["W1_SpeedCmd"], a["W2_SpeedCmd"], b["W3_SpeedCmd"], b["W4_SpeedCmd"]) == \
        (0.0, 0.0, 0.0, 0.0), (a, b)
    assert en["Motor_Enable"] == 0, en


_STOPPED = re.compile(r"stopped at tick (?P<tick>-?\d+): state (?P<state>\w+), fault "
                      r"(?P<fault>\w+), overruns (?P<overruns>\d+), frames sent (?P<sent>\d+), "
                      r"received frames rejected (?P<rejected>\d+)"
                      r"(?: \((?P<reasons>[\w ,]+)\))?(?:, extra counts \((?P<extra>[\w ,]+)\))?")


def parse_stop_line(line: str) -> dict[str, str] | None:
    """The fields of ``omr-fw run``'s stop line ``stopped at tick ...``; None for another line.

    ``reasons`` and ``extra`` are the parenthesised ``name count`` lists ("" when absent):
    read them with :func:`counts_of`.
    """
    m = _STOPPED.search(line)
    return None if m is None else {k: v or "" for k, v in m.groupdict().items()}


def firmware_stop_line(fw: Proc) -> dict[str, str]:
    """The fields of the last stop line ``omr-fw run`` printed (see :func:`parse_stop_line`)."""
    for line in reversed(fw.err):
        fields = parse_stop_line(line)
        if fields is not None:
            return fields
    raise AssertionError(f"omr-fw run printed no stop line\n{fw.text()}")


def counts_of(items: str) -> dict[str, int]:
    """``"wrong_sequence 12, syncing 56"`` as ``{"wrong_sequence": 12, "syncing": 56}``."""
    out: dict[str, int] = {}
    for item in filter(None, (i.strip() for i in items.split(","))):
        name, _, count = item.rpartition(" ")
        out[name] = int(count)
    return out


#: The rejections a stall causes by itself. The firmware's receive queue in the kernel holds a
#: bounded number of frames; while its loop stalls (overruns) or the emulator sends the frames
#: of its late steps in one burst, the queue fills and the kernel drops frames, so a stream's
#: alive counter jumps: WRONG_SEQUENCE, then SYNCING for the next frame (CounterCheck's resync,
#: ``sync_frames`` = 1). Any other reason is a defect (a bad CRC, a repeated frame, a value out
#: of range: the sender or the receiver is wrong), slow machine or not.
STALL_REASONS = ("wrong_sequence", "syncing")
#: Streams whose counters the firmware checks in these runs: one jump each per stall at most.
CHECKED_STREAMS = len(EMULATOR_FRAMES)
_PACE = re.compile(r"simulated (?P<sim>[\d.]+) s in (?P<wall>[\d.]+) s "
                   r"\((?P<late>\d+) late steps\)")


@dataclass(frozen=True)
class Pace:
    """How well both processes kept up with wall time: the headroom of a real-time run."""

    ticks: int              #: loop ticks due until the stop (the stop line's tick + 1)
    overruns: int           #: of them, skipped because the loop was a whole period late
    emulator_steps: int     #: the emulator's steps (simulated time / step)
    emulator_late: int      #: of them, begun more than one step late
    firmware_cpu: float     #: CPU share of the firmware's loop (1.0 = one CPU busy)
    emulator_cpu: float     #: CPU share of the emulator meanwhile
    emulator_pace: float = 1.0  #: the emulator's simulated time over its wall time

    def __str__(self) -> str:
        return (f"firmware {self.overruns} overruns in {self.ticks} ticks "
                f"({_pct(self.overruns, self.ticks)}), {self.firmware_cpu:.0%} of a CPU; "
                f"emulator {self.emulator_late} late steps of {self.emulator_steps} "
                f"({_pct(self.emulator_late, self.emulator_steps)}), "
                f"{self.emulator_cpu:.0%} of a CPU, simulated time {self.emulator_pace:.0%} of "
                f"wall time")

    @property
    def emulator_kept_up(self) -> bool:
        """Whether the robot lived in (nearly) real time: see :data:`KEPT_UP_PACE`."""
        return self.emulator_pace >= KEPT_UP_PACE

    def figures(self) -> dict[str, float | bool]:
        """The figures as fractions, for a machine-read summary."""
        return {"overrun_fraction": self.overruns / max(1, self.ticks),
                "emulator_late_fraction": self.emulator_late / max(1, self.emulator_steps),
                "firmware_cpu": self.firmware_cpu, "emulator_cpu": self.emulator_cpu,
                "emulator_pace": self.emulator_pace, "tracking_judged": self.emulator_kept_up}


#: Below this ratio of simulated to wall time the emulator could not keep up even by catching
#: up (each step still costs its CPU): the robot moves in slow motion while the firmware's
#: reference runs on wall time, so how closely it follows the path says nothing about the
#: firmware, and is reported but not judged (a real-time claim this machine cannot test).
#: Measured in the VM on a busy host: 0.83 tracked to 104 mm of the path, 100 % late steps
#: left it by 569 mm.
KEPT_UP_PACE = 0.8


def judge_tracking(track: Tracking, run: Pace, context: str) -> str:
    """Fail unless the robot moved along the path; only its progress when the emulator did not
    keep up (:data:`KEPT_UP_PACE`). Returns what was judged, for the report."""
    assert track.progress_m >= 0.8 * MOVE_TARGET_M, context
    if not run.emulator_kept_up:
        return (f"distance to the path not judged: the emulator simulated only "
                f"{run.emulator_pace:.0%} of wall time (below {KEPT_UP_PACE:.0%})")
    assert track.max_path_dist_m < PATH_TOLERANCE_M, context
    return f"distance to the path judged (below {PATH_TOLERANCE_M * 1000:.0f} mm)"


def _pct(part: int, whole: int) -> str:
    return f"{part / whole:.1%}" if whole else "-"


class CpuShare:
    """The CPU shares of processes over a stretch of wall time (from :meth:`start` on)."""

    def __init__(self, *procs: Proc) -> None:
        self.procs = procs
        self._t0_s = 0.0
        self._cpu0_s: list[float] = []

    def start(self) -> None:
        self._t0_s = time.monotonic()
        self._cpu0_s = [p.cpu_s() for p in self.procs]

    def shares(self) -> tuple[float, ...]:
        """Each process's CPU time since :meth:`start` over the wall time since (1.0 = a CPU)."""
        wall_s = max(1e-9, time.monotonic() - self._t0_s)
        return tuple((p.cpu_s() - c0) / wall_s for p, c0 in zip(self.procs, self._cpu0_s,
                                                                 strict=True))


def pace(stop: dict[str, str], emulator_out: Sequence[str], step_s: float,
         cpu: tuple[float, ...]) -> Pace:
    """The :class:`Pace` of a run from the firmware's stop line and the emulator's stdout (its
    run summary); ``cpu`` is the two processes' CPU shares (firmware, emulator)."""
    m = next((m for line in emulator_out if (m := _PACE.search(line))), None)
    if m is None:
        raise AssertionError("omr-hil printed no run summary:\n" + "\n".join(emulator_out))
    return Pace(ticks=int(stop["tick"]) + 1, overruns=int(stop["overruns"]),
                emulator_steps=round(float(m["sim"]) / step_s), emulator_late=int(m["late"]),
                firmware_cpu=cpu[0], emulator_cpu=cpu[1],
                emulator_pace=float(m["sim"]) / max(1e-9, float(m["wall"])))


def judge_rejections(stop: dict[str, str], run: Pace) -> str:
    """Fail unless the firmware's rejections are what the run's stalls explain; a summary.

    Tolerated: :data:`STALL_REASONS` only, and only as many as stalls can cause. Every stall
    (a skipped tick of the firmware, a late step of the emulator) can make each checked
    stream's counter jump once, and every jump costs one WRONG_SEQUENCE and at most one
    SYNCING frame. A run without a single stall must have no rejection at all.
    """
    reasons = counts_of(stop["reasons"])
    rejected = int(stop["rejected"])
    summary = (f"{rejected} received frames rejected "
               f"({', '.join(f'{k} {v}' for k, v in reasons.items()) or 'none'}); {run}")
    assert sum(reasons.values()) == rejected, f"the reasons do not add up: {summary}"
    other = {k: v for k, v in reasons.items() if k not in STALL_REASONS}
    assert not other, f"rejections that no stall explains ({other}): {summary}"
    jumps, syncing = reasons.get("wrong_sequence", 0), reasons.get("syncing", 0)
    stalls = run.overruns + run.emulator_late
    assert jumps <= CHECKED_STREAMS * stalls, \
        f"more counter jumps than {CHECKED_STREAMS} streams x {stalls} stalls explain: {summary}"
    assert syncing <= jumps, f"more syncing frames than counter jumps: {summary}"
    return summary


def emulator_final(emu: Proc) -> str:
    """The emulator's ``final: motors ..., setpoints in force ...`` line."""
    for line in reversed(emu.out):
        if line.startswith("final: "):
            return line
    raise AssertionError(f"omr-hil printed no final state\n{emu.text()}")


def emulator_pace(emu: Proc) -> str:
    """The emulator's ``simulated X s in Y s (N late steps)`` line: did it keep wall time?"""
    for line in emu.out:
        if line.startswith("simulated "):
            return "emulator " + line
    raise AssertionError(f"omr-hil printed no run summary\n{emu.text()}")


def report(capsys: Any, text: str) -> None:
    """Print past pytest's capture: the figures of a real-bus run belong in every log."""
    with capsys.disabled():
        print(f"\n  {text}", flush=True)
