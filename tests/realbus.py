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

The loop rate is 20 Hz and every freshness/command timeout and monitor time is 2 s ("timeouts
in seconds"), so that Python's pauses on a slow machine do not trip the watchdogs. The slip
monitor's tolerance is 0.3 m/s: it compares the firmware's tick clock with the emulator's
simulated time, and on an emulated CPU those drift apart by more than real slip would; the
emulator steps every 20 ms (its frames still go out at their DBC cycle, sampled at their own
times) so that its loop keeps up with wall time on an emulated CPU. Waits are for states (the
robot moved, the process printed its banner) with limits that only bound a hang: five times
longer in the VM (``OMR_VM=1``, set by ``tests/vm/run-in-vm.sh``).
"""

from __future__ import annotations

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

ROOT = Path(__file__).resolve().parents[1]
DBC = ROOT / "dbc" / "omr.dbc"
RATE_HZ = 20
#: The configuration of every real-bus run: 20 Hz, and watchdogs in seconds.
OVERRIDES = (f"controller.rate_hz={RATE_HZ}", "timeouts.pose_timeout_s=2",
             "timeouts.feedback_timeout_s=2", "timeouts.motor_cmd_timeout_s=2",
             "runtime.arming_timeout_s=10", "monitor.runaway_time_s=2",
             "monitor.slip_time_s=2", "monitor.slip_tolerance_m_s=0.3")
#: The emulator's real-time step [s] in these runs.
EMULATOR_STEP_S = 0.02
#: Upper bounds of the waits [s]: they end a hang, they are not performance requirements
#: (a process starts in ~1 s on a workstation, in up to a minute under qemu's emulated CPU).
_SLOWDOWN = 5.0 if os.environ.get("OMR_VM") == "1" else 1.0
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
        herr[i] = abs((phi[i] - ref_phi[j] + math.pi) % (2 * math.pi) - math.pi)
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


_STOPPED = re.compile(r"stopped at tick (?P<tick>\d+): state (?P<state>\w+), fault (?P<fault>\w+),"
                      r" overruns (?P<overruns>\d+), frames sent (?P<sent>\d+), received frames "
                      r"rejected (?P<rejected>\d+)")


def firmware_stop_line(fw: Proc) -> dict[str, str]:
    """The fields of ``omr-fw run``'s last line, ``stopped at tick ...``."""
    for line in reversed(fw.err):
        m = _STOPPED.search(line)
        if m:
            return m.groupdict()
    raise AssertionError(f"omr-fw run printed no stop line\n{fw.text()}")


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
