"""Process faults: signals and exceptions in the loop and the stop; a killed or frozen process.

In process (the SIL's :class:`~hil.sil.Rig`, the loop of ``omr-fw run`` with its own signal
handler, :class:`omr_fw.runtime.signals.StopRequest`): a first SIGINT/SIGTERM mid-mission, then a
second one at every point of :meth:`Firmware.shutdown` (its entry, before each send, after the
last, while the black box is written), a signal after the loop has been stuck, and exceptions in
a tick or in the stop's sends. Judged on the emulator's side: the last setpoints are zero, the
motors disabled, the robot at rest, the black box written, and no exception escapes but the
one raised in the tick (re-raised after the stop, as ``run`` does).

Out of process: ``omr-fw run -i slcan`` drives the robot that ``omr-hil slcan`` emulates behind
an emulated adapter on a pty; SIGKILL (nothing can run in the firmware) and SIGSTOP (frozen,
then SIGCONT) must leave the robot stopped by the motors' own command timeout, and a firmware
that wakes up after SIGSTOP must not drive again.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from hil.review.child import argv_of
from hil.review.core import Case, Verdict
from hil.review.frame_attacks import sil_setup
from hil.review.safety import TickWatch
from hil.sil import STOP_SPEED_M_S, Rig, honest_at_start
from omr_fw.bake import bake
from omr_fw.config import load_config
from omr_fw.reaction_times import STUCK_S
from omr_fw.runtime.signals import StopRequest
from omr_fw.runtime.states import State
from omr_fw.tables import write_tables

KLASS = "process-faults"
#: Ticks before the first signal (the robot is running by then) at 100 Hz.
FIRST_AT = 300
#: Sends of one shutdown: two rounds of MotorCmdA, MotorCmdB, MotorEnable.
SHUTDOWN_SENDS = 6
#: Simulated time the emulator runs on after the firmware stopped [s].
AFTER_S = 1.5


class _InjectedError(RuntimeError):
    """The exception a placement raises in the firmware's tick."""


@dataclass
class Placement:
    """Where the faults go: the first signal, then a second one (or an exception) at ``where``."""

    name: str
    first: int
    where: str            # entry, send, after, blackbox, stuck, tick-exception, send-oserror
    n: int = 0
    second: int = signal.SIGINT


def placements() -> list[Placement]:
    """Every in-process placement."""
    out = []
    for first, tag in ((signal.SIGINT, "int"), (signal.SIGTERM, "term")):
        second = signal.SIGTERM if first == signal.SIGINT else signal.SIGINT
        out.append(Placement(f"{tag}/entry", first, "entry", second=second))
        out += [Placement(f"{tag}/before-send-{n}", first, "send", n, second=second)
                for n in range(1, SHUTDOWN_SENDS + 1)]
        out.append(Placement(f"{tag}/after-last-send", first, "after", SHUTDOWN_SENDS,
                             second=second))
        out.append(Placement(f"{tag}/black-box", first, "blackbox", second=second))
    out.append(Placement("int/stuck-loop", signal.SIGINT, "stuck"))
    out.append(Placement("tick-exception", 0, "tick-exception"))
    out.append(Placement("send-oserror-in-stop", signal.SIGTERM, "send-oserror", 2))
    return out


@dataclass
class _Plan:
    p: Placement
    shutting_down: bool = False
    sends: int = 0
    fired: int = 0
    sent: list[can.Message] = field(default_factory=list)

    def fire(self, signum: int) -> None:
        self.fired += 1
        signal.raise_signal(signum)      # the handler runs here, synchronously


def run_placement(p: Placement) -> Verdict:
    """One in-process placement on the SIL (module docstring)."""
    cfg, plant, tables = sil_setup()
    with tempfile.TemporaryDirectory(prefix="omr-review-bb-") as tmp:
        bb = Path(tmp) / "blackbox.csv"
        rig = Rig(cfg, plant, tables, blackbox_path=bb)
        try:
            return _placement(rig, p, Path(tmp))
        finally:
            rig.shutdown()


def _placement(rig: Rig, p: Placement, tmp: Path) -> Verdict:
    fw, emu = rig.fw, rig.emu
    plan = _Plan(p)
    fault_bus = rig.fault_bus
    real_send = fault_bus.send

    def send(msg: can.Message, timeout: float | None = None) -> None:
        if plan.shutting_down:
            plan.sends += 1
            if p.where == "send" and plan.sends == p.n:
                plan.fire(p.second)
            if p.where == "send-oserror" and plan.sends <= p.n:
                raise OSError(105, "No buffer space available")
        real_send(msg, timeout)
        plan.sent.append(can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data)))
        if plan.shutting_down and p.where == "after" and plan.sends == p.n:
            plan.fire(p.second)

    fault_bus.send = send  # type: ignore[method-assign]
    real_dump = fw.blackbox.dump

    def dump(path: Any, period_ns: int = 0) -> Any:
        if p.where == "blackbox":
            plan.fire(p.second)
        return real_dump(path, period_ns)

    fw.blackbox.dump = dump  # type: ignore[method-assign]
    if p.where == "tick-exception":
        real_take = fw.host_rx.take     # called by every tick's decide stage

        def take(tick: int) -> int:
            if tick == FIRST_AT:
                raise _InjectedError("an exception in the tick")
            return real_take(tick)

        fw.host_rx.take = take  # type: ignore[method-assign]
    fw.request_autostart(at_start=honest_at_start(rig.cfg, rig.plant))
    watch = TickWatch(rig.cfg.period_s)
    clock = [0.0]
    stop = StopRequest(clock=lambda: clock[0])
    old_int = signal.signal(signal.SIGINT, stop)
    old_term = signal.signal(signal.SIGTERM, stop)
    escaped: BaseException | None = None
    k = 0
    running_at_signal = False
    try:
        try:
            while not stop.requested:
                clock[0] = k * rig.cfg.period_s
                if k == FIRST_AT and p.first:
                    running_at_signal = fw.sm.state == State.RUNNING
                    plan.fire(p.first)
                    if p.where == "stuck":
                        clock[0] += 2 * STUCK_S      # the loop did not come round for that long
                        plan.fire(signal.SIGINT)     # aborts the "stuck" tick
                rig.step(k)
                watch(k, fw, emu)
                k += 1
        finally:
            stop.stopping = True
            plan.shutting_down = True
            if p.where == "entry":
                plan.fire(p.second)
            fw.shutdown()
            signal.signal(signal.SIGINT, old_int)
            signal.signal(signal.SIGTERM, old_term)
    except (_InjectedError, KeyboardInterrupt) as exc:
        escaped = exc
    problems = []
    if p.where == "tick-exception":
        if not isinstance(escaped, _InjectedError) or fw.tick_index != FIRST_AT:
            problems.append(f"the tick's exception did not come out after the stop ({escaped!r})")
    elif p.where == "stuck":
        if not isinstance(escaped, KeyboardInterrupt):
            problems.append("a signal after the loop was stuck did not abort the tick")
    elif escaped is not None:
        problems.append(f"{escaped!r} escaped the stop")
    elif not running_at_signal:
        problems.append("the robot was not running at the first signal")
    problems += _judge_stop(rig, plan, tmp)
    if watch.problem():
        problems.append(watch.problem())
    return Verdict(ok=not problems, reason="; ".join(problems))


def _judge_stop(rig: Rig, plan: _Plan, tmp: Path) -> list[str]:
    """The stop as the bus and the robot saw it."""
    problems = []
    db = rig.db
    ids = {m.name: int(m.frame_id) for m in db.messages}
    last: dict[int, can.Message] = {}
    for msg in plan.sent:
        last[msg.arbitration_id] = msg
    for name in ("MotorCmdA", "MotorCmdB"):
        cmd = last.get(ids[name])
        if cmd is None:
            problems.append(f"no {name} sent")
            continue
        values = db.decode_message(ids[name], cmd.data, decode_choices=False)
        speeds = [v for key, v in values.items() if key.endswith("_SpeedCmd")]
        if any(abs(float(s)) > 0.0 for s in speeds):
            problems.append(f"last {name} commands {speeds} rad/s")
    enable = last.get(ids["MotorEnable"])
    if enable is None or int(db.decode_message(ids["MotorEnable"], enable.data,
                                                decode_choices=False)[
            "Motor_Enable"]) != 0:
        problems.append("the last MotorEnable does not disable")
    # The emulator takes the stop's frames, then runs on without the firmware.
    emu = rig.emu
    t_ns = (rig.fw.tick_index + 1) * rig.period_ns
    emu.receive()
    for i in range(round(AFTER_S / rig.cfg.period_s)):
        emu.run_until(t_ns + i * rig.period_ns)
        emu.receive()
    if emu.enabled:
        problems.append("the motors are still enabled after the stop")
    if any(s != 0.0 for s in emu.setpoints_rad_s):
        problems.append(f"setpoints {emu.setpoints_rad_s} in force after the stop")
    if rig.robot_speed_m_s() >= STOP_SPEED_M_S:
        problems.append(f"the robot moves at {rig.robot_speed_m_s():.3f} m/s after the stop")
    if not list(tmp.glob("blackbox*")):
        problems.append("no black box written")
    return problems


# --------------------------------------------------------------------------- two processes

#: The configuration of the two-process runs: 20 Hz, freshness timeouts of seconds so that a
#: loaded machine's pauses do not trip them, the motors' own timeout short enough to measure.
RATE_HZ = 20
MOTOR_TIMEOUT_S = 1.0
OVERRIDES = (f"controller.rate_hz={RATE_HZ}", "timeouts.pose_timeout_s=2",
             "timeouts.feedback_timeout_s=2", f"timeouts.motor_cmd_timeout_s={MOTOR_TIMEOUT_S}",
             "runtime.arming_timeout_s=10", "monitor.runaway_time_s=2",
             "monitor.slip_time_s=2", "monitor.slip_tolerance_m_s=0.3",
             "monitor.path_tolerance_m=1.0")
#: Bounds of the waits [s]: they end a hang, they are no performance requirement.
START_LIMIT_S = 60.0
#: The robot must be at rest this long after the kill at the latest: the motors' timeout,
#: their braking ramp (30 rad/s at 60 rad/s²) and the emulator's real-time slack.
STOP_LIMIT_S = MOTOR_TIMEOUT_S + 0.5 + 3.0
#: Distance from the start at which the robot counts as driving [m].
MOVING_M = 0.3


def _set_args() -> list[str]:
    out: list[str] = []
    for item in OVERRIDES:
        out += ["--set", item]
    return out


class _Proc:
    """A child whose output lines are collected by threads."""

    def __init__(self, argv: list[str]) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1", OPENBLAS_NUM_THREADS="1")
        env.pop("OMR_FW_CONFIG", None)
        env.pop("OMR_FW_TABLES", None)
        self.popen = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,  # noqa: S603
                                      text=True, env=env, stdin=subprocess.DEVNULL)
        self.out: list[str] = []
        self.err: list[str] = []
        for stream, lines in ((self.popen.stdout, self.out), (self.popen.stderr, self.err)):
            threading.Thread(target=self._pump, args=(stream, lines), daemon=True).start()

    @staticmethod
    def _pump(stream: Any, lines: list[str]) -> None:
        lines.extend(line.rstrip("\n") for line in stream)

    def stop(self, sig: int = signal.SIGTERM, limit_s: float = 30.0) -> int | None:
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
        try:
            return self.popen.wait(timeout=limit_s)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()
            return None


def _truth(path: Path) -> list[dict[str, float]]:
    try:
        with path.open(encoding="ascii") as f:
            rows = list(csv.DictReader(f))
    except OSError:
        return []
    out = []
    for row in rows:
        try:
            out.append({k: float(v) for k, v in row.items()})
        except (TypeError, ValueError):
            break               # a row being written
    return out


def _wait(what: str, cond: Callable[[], bool], limit_s: float) -> str:
    t0 = time.monotonic()
    while time.monotonic() - t0 < limit_s:
        if cond():
            return ""
        time.sleep(0.1)
    return f"timed out waiting for {what} ({limit_s:g} s)"


def run_two_process(sig: int) -> Verdict:
    """``omr-fw run`` on an slcan pty, then ``sig`` (SIGKILL or SIGSTOP) mid-mission."""
    with tempfile.TemporaryDirectory(prefix="omr-review-proc-") as tmp_name:
        tmp = Path(tmp_name)
        tables = tmp / "t.omrt"
        write_tables(tables, bake(load_config(None, list(OVERRIDES))))
        truth = tmp / "truth.csv"
        procs: list[_Proc] = []
        try:
            return _two_process(sig, tmp, tables, truth, procs)
        finally:
            for proc in procs:
                proc.stop(signal.SIGKILL, 10.0)


def _two_process(sig: int, tmp: Path, tables: Path, truth: Path,
                 procs: list[_Proc]) -> Verdict:
    emu = _Proc(argv_of("omr-hil", ["slcan", "--truth-log", str(truth), "--step", "0.02",
                                    *_set_args()]))
    procs.append(emu)
    why = _wait("the emulated adapter's pty", lambda: bool(emu.out), START_LIMIT_S)
    if why:
        return Verdict(ok=False, reason=f"{why}: {emu.err[-3:]}", runs=0)
    pty = emu.out[0]
    fw = _Proc(argv_of("omr-fw", ["run", "-i", "slcan", "-c", pty, "--autostart",
                                  "--tables", str(tables), "--blackbox",
                                  str(tmp / "blackbox.csv"), *_set_args()]))
    procs.append(fw)

    def distance() -> float:
        rows = _truth(truth)
        if not rows:
            return 0.0
        return math.hypot(rows[-1]["x_m"] - rows[0]["x_m"], rows[-1]["y_m"] - rows[0]["y_m"])

    why = _wait(f"the robot {MOVING_M} m from its start", lambda: distance() >= MOVING_M,
                2 * START_LIMIT_S)
    if why:
        return Verdict(ok=False, reason=f"{why}: firmware {fw.err[-3:]}, emulator {emu.err[-3:]}")
    fw.popen.send_signal(sig)
    t_signal = _truth(truth)[-1]["t_s"]

    def at_rest_since() -> float | None:
        rows = [r for r in _truth(truth) if r["t_s"] >= t_signal]
        still = [r for r in rows if math.hypot(r["vx_m_s"], r["vy_m_s"]) < STOP_SPEED_M_S
                 and abs(r["omega_rad_s"]) < 0.05]
        if not still or rows[-1]["t_s"] - still[0]["t_s"] < 0.5:
            return None
        return still[0]["t_s"] - t_signal

    problems = []
    why = _wait("the robot at rest", lambda: at_rest_since() is not None, 4 * STOP_LIMIT_S)
    if why:
        problems.append(why)
    stopped_after = at_rest_since()
    if stopped_after is not None and stopped_after > STOP_LIMIT_S:
        problems.append(f"the robot came to rest {stopped_after:.2f} s (emulated time) after "
                        f"the signal, later than the motor timeout allows ({STOP_LIMIT_S} s)")
    if sig == signal.SIGSTOP:
        fw.popen.send_signal(signal.SIGCONT)
        rows_before = len(_truth(truth))
        time.sleep(3.0)
        moving = [r for r in _truth(truth)[rows_before:]
                  if math.hypot(r["vx_m_s"], r["vy_m_s"]) >= STOP_SPEED_M_S]
        if moving:
            problems.append(f"the robot moved again after SIGCONT ({len(moving)} truth rows)")
        code = fw.stop(signal.SIGTERM)
        if code != 0:
            problems.append(f"the woken firmware exited {code} on SIGTERM: {fw.err[-3:]}")
        stop_line = next((ln for ln in fw.err if ln.startswith("stopped at tick")), "")
        if "state RUNNING" in stop_line:
            problems.append(f"the woken firmware was still running: {stop_line}")
    else:
        fw.popen.wait(timeout=10)
    emu.stop(signal.SIGTERM)
    time.sleep(0.2)
    timeouts = next((ln for ln in emu.out if ln.startswith("timeouts:")), "")
    if sig == signal.SIGKILL and timeouts in ("", "timeouts: 0"):
        problems.append(f"the motors' command timeout did not trip ({timeouts!r})")
    final = next((ln for ln in emu.out if ln.startswith("final:")), "")
    if "motors disabled" not in final:
        problems.append(f"the emulator ends with {final!r}")
    return Verdict(ok=not problems, reason="; ".join(problems), runs=2)


def cases(*, quick: bool = False) -> list[Case]:
    """Every placement in process; the two-process runs unless ``quick``."""
    out = [Case(KLASS, f"{KLASS}/{p.name}", _bind(p)) for p in placements()]
    if quick:
        keep = ("int/before-send-3", "term/black-box", "tick-exception")
        return [c for c in out if c.name.split("/", 1)[1] in keep]
    for sig, tag in ((signal.SIGKILL, "sigkill"), (signal.SIGSTOP, "sigstop")):
        out.append(Case(KLASS, f"{KLASS}/slcan-{tag}", _bind_proc(sig)))
    return out


def _bind(p: Placement) -> Callable[[], Verdict]:
    def run() -> Verdict:
        return run_placement(p)
    return run


def _bind_proc(sig: int) -> Callable[[], Verdict]:
    def run() -> Verdict:
        if sys.platform != "linux":
            return Verdict(ok=False, reason="needs Linux ptys")
        return run_two_process(sig)
    return run
