"""Fault injection for the SIL: named knobs, as in ArduPilot SITL and PX4.

ArduPilot SITL's ``SIM_*`` parameters and PX4's failure injection name the ways a part fails
(off, stuck, garbage, wrong, slow, delayed, intermittent); these are the same for this robot.

``omr-fw sim --inject NAME[:at=S,for=S,KEY=VALUE,...]``: every fault starts ``at`` simulated
seconds after the start of the run and lasts ``for`` seconds (0 = one tick); every parameter
has a default (:data:`REGISTRY`, printed by ``omr-fw sim --list-faults``). Where each acts:

* **rx** — between the bus and the firmware (:class:`FaultBus`, receive side): frames lost,
  frozen, replaced by wrong values. The firmware's own E2E and freshness checks must catch it.
* **tx** — between the firmware and the bus (:class:`FaultBus`, send side): frames lost,
  delayed, corrupted, reordered, replayed by the channel, or ``send()`` raising as python-can
  does on ENOBUFS or bus-off. The firmware does not see its own frames, so only the motor
  controllers' E2E check and their command timeout stand between such a fault and the wheels.
* **node** — a third node on the bus (:class:`InjectorNode`): garbage at a bus load, or a node
  replaying the firmware's frames (seen by everyone, the firmware included).
* **plant** — the emulator's hooks (:meth:`hil.emulator.Emulator.jam_wheel`, ``run_away``,
  ``set_slip``): motors and wheels that do not do what they are told.
* **loop** — the SIL skips firmware ticks as a late real-time loop does (:class:`FaultRunner`).

Each fault also says what should happen (:meth:`FaultSpec.expectation`), from the firmware's
timeouts and monitors in force (:class:`Context`): the SIL report compares it with what did.
The SIL's virtual bus has no arbitration: a garbage flood does not delay the genuine frames as
it would on a real bus (where high-priority garbage starves everyone: that is ``bus-silent``).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from hil.angles import wrap_angle_rad
from hil.codec import FrameCodec
from hil.emulator import NS_PER_S, Emulator
from omr_fw.errors import UsageError
from omr_fw.protocol.busload import frame_bits_worst_case
from omr_fw.runtime.monitors import SLIP_WINDOW_S

#: Flag the faults are given with (named in every error).
FLAG = "--inject"
#: Default start of a fault [s of simulated time from the start of the run].
DEFAULT_AT_S = 10.0
#: Default duration of a fault [s].
DEFAULT_FOR_S = 1.0
#: Largest ``at`` and ``for`` a fault is parsed with [s]; :func:`check_within` then bounds them
#: by the mission.
MAX_FAULT_TIME_S = 86400.0
#: Largest pose-jump offset [m]: the pose frame's signals carry ±838.86 m.
MAX_JUMP_M = 100.0
#: Margin on every expected stop latency, for the tick quantisation of detection and stop [s].
STOP_MARGIN_S = 0.05

POSE_MESSAGES = ("PoseA", "PoseB")
FEEDBACK_MESSAGES = ("WheelFb1", "WheelFb2", "WheelFb3", "WheelFb4")
COMMAND_MESSAGES = ("MotorCmdA", "MotorCmdB", "MotorEnable")


# --------------------------------------------------------------------------- specification


@dataclass(frozen=True)
class Param:
    """One parameter of a fault: name, default, unit, meaning and what values it takes."""

    name: str
    default: float | int | str
    unit: str
    doc: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()

    def parse(self, text: str, where: str) -> float | int | str:
        """The value of ``text``; UsageError naming ``where`` and the bad part otherwise."""
        if self.choices:
            if text not in self.choices:
                raise UsageError(f"{self.name} must be one of {', '.join(self.choices)}, got "
                                 f"{text!r}", where)
            return text
        try:
            value: float | int = int(text) if isinstance(self.default, int) else float(text)
        except ValueError:
            kind = "an integer" if isinstance(self.default, int) else "a number"
            raise UsageError(f"{self.name} must be {kind}, got {text!r}", where) from None
        if not math.isfinite(value):
            raise UsageError(f"{self.name} must be finite, got {text!r}", where)
        if self.lo is not None and value < self.lo:
            raise UsageError(f"{self.name} must be >= {self.lo:g}, got {text}", where)
        if self.hi is not None and value > self.hi:
            raise UsageError(f"{self.name} must be <= {self.hi:g}, got {text}", where)
        return value


@dataclass(frozen=True)
class Context:
    """What a fault's expected reaction depends on (the SIL fills it from the running setup)."""

    period_s: float
    pose_needed: bool
    pose_timeout_s: float
    feedback_timeout_s: float
    motor_timeout_s: float
    motor_max_delta: int
    send_error_ticks: int
    runaway_tolerance_rad_s: float
    runaway_time_s: float
    slip_time_s: float
    overrun_limit_ticks: int
    jump_margin_m: float
    #: Longest braking ramp of a wheel: its speed limit over its acceleration limit [s].
    ramp_s: float
    #: Acceleration limit of the plant's wheels [rad/s²] (0 = none).
    accel_rad_s2: float
    #: Cycle of the pose and feedback frames [s] (the DBC's, whatever the loop rate).
    source_cycle_s: float
    #: Wheel radius [m] (the configured one).
    wheel_radius_m: float
    #: The commanded speed of each wheel when the fault starts [rad/s at the wheel]: a stuck or
    #: slipping wheel only shows while it is told to turn.
    wheel_rad_s: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Expectation:
    """What should happen: the firmware's fault code (None = no fault) and whether it stops.

    ``stop_within_s``: the ground-truth robot speed is below the stop threshold this long after
    the injection at the latest. ``judged`` is False where the outcome depends on chance or on
    the trajectory (an intermittent fault, a duration close to a timeout): then the report
    does not call the run right or wrong.
    """

    fault: str | None
    stop: bool
    stop_within_s: float | None = None
    judged: bool = True


ExpectFn = Callable[[Mapping[str, Any], float, Context], Expectation]


@dataclass(frozen=True)
class FaultSpec:
    """A named fault: what it models, where it acts, its parameters, its expected reaction."""

    name: str
    summary: str
    reaction: str
    where: str
    params: tuple[Param, ...]
    expect: ExpectFn
    default_for_s: float = DEFAULT_FOR_S

    def expectation(self, params: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
        """The expected reaction of this fault with these parameters, for this long."""
        return self.expect(params, for_s, ctx)


def _unjudged() -> Expectation:
    return Expectation(fault=None, stop=False, judged=False)


def _after(for_s: float, limit_s: float, ctx: Context, fault: str, stop_s: float, *,
           early_s: float = 0.0) -> Expectation:
    """A fault that trips once it lasts longer than ``limit_s``.

    Unjudged from ``early_s`` + 2 ticks before the limit to 2 ticks after it: what happens
    right after a fault ends can still make it trip (``early_s``, e.g. the E2E resync after a
    gap in a stream costs two more frames).
    """
    if limit_s - early_s - 2.0 * ctx.period_s <= for_s <= limit_s + 2.0 * ctx.period_s:
        return _unjudged()
    if for_s < limit_s:
        return Expectation(fault=None, stop=False)
    return Expectation(fault=fault, stop=True, stop_within_s=stop_s + ctx.ramp_s + STOP_MARGIN_S)


def _freshness(kind: str) -> ExpectFn:
    def expect(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
        if float(p["p"]) < 1.0:
            return _unjudged()
        if kind == "pose":
            if not ctx.pose_needed:
                return Expectation(fault=None, stop=False)
            limit = ctx.pose_timeout_s
        else:
            limit = ctx.feedback_timeout_s
        # After the gap the receiver's counter check resyncs: two more frames go (WRONG_SEQUENCE,
        # SYNCING) before a sample is accepted again, and the pose carries its age.
        return _after(for_s, limit, ctx, f"{kind}_timeout", limit + 2.0 * ctx.period_s,
                      early_s=3.0 * ctx.source_cycle_s + ctx.period_s)
    return expect


def _expect_pose_stuck(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    if p["mode"] == "frame":
        return _freshness("pose")({"p": 1.0}, for_s, ctx)
    # Frozen values in valid frames: only the slip monitor sees the robot move and the pose not.
    limit = ctx.slip_time_s + SLIP_WINDOW_S + 2.0 * ctx.period_s
    if for_s < limit + 2.0 * ctx.period_s:
        # Shorter: when the pose thaws it jumps by what the robot moved meanwhile, which is a
        # PoseJump when that is more than the jump margin: it depends on the speed.
        return _unjudged()
    return _after(for_s, limit, ctx, "wheel_slip", limit + 0.05)


def _expect_pose_jump(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    jump_m = math.hypot(float(p["dx"]), float(p["dy"]))
    if jump_m < ctx.jump_margin_m and abs(float(p["dphi"])) < 1.0:
        return Expectation(fault=None, stop=False)    # within the noise margin: accepted
    if jump_m < 2.0 * ctx.jump_margin_m + 0.05 and abs(float(p["dphi"])) < 5.0:
        return _unjudged()
    if not ctx.pose_needed:
        return Expectation(fault=None, stop=False)
    return _after(for_s, ctx.pose_timeout_s, ctx, "pose_jump",
                  ctx.pose_timeout_s + 2.0 * ctx.period_s)


def _motor_timeout_stop(ctx: Context) -> float:
    # The motors brake themselves; the firmware sees CmdTimeout in the next feedback frame.
    return ctx.motor_timeout_s + 0.02


def _expect_cmd_loss(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    if float(p["p"]) < 1.0:
        return _unjudged()
    return _after(for_s, ctx.motor_timeout_s, ctx, "motor_fault", _motor_timeout_stop(ctx))


def _expect_cmd_delay(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    gap_s = min(float(p["delay"]), for_s) + ctx.period_s    # no set reaches the motors
    return _after(gap_s, ctx.motor_timeout_s, ctx, "motor_fault", _motor_timeout_stop(ctx))


def replay_outcome(lag: int, max_delta: int) -> str:
    """What a motor controller's alive-counter check does with a stream replayed ``lag`` late.

    Each genuine frame is followed by the replay of the frame ``lag`` frames older; the check
    re-anchors on every frame it sees. The genuine frame passes when ``lag + 1 <= max_delta``,
    the replay when ``16 - lag <= max_delta``: ``"rejected"`` (replays rejected, genuine
    frames pass), ``"taken_over"`` (the replayed stream passes and the genuine one does not:
    a replay aligned with the 16-value counter cycle, which E2E cannot detect), or
    ``"jammed"`` (both rejected: nothing passes and the motors time out).
    """
    lag %= 16
    if lag + 1 <= max_delta:
        return "rejected"
    if 16 - lag <= max_delta:
        return "taken_over"
    return "jammed"


def _expect_cmd_replay(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    lag = int(p["lag"])
    outcome = replay_outcome(lag, ctx.motor_max_delta)
    if int(p["seen"]):
        # Nothing is replayed before lag + 1 frames of an ID were heard while the fault is on
        # (MotorCmdA/B: one a tick): a shorter fault replays nothing, so nothing happens.
        heard = max(1.0, for_s / ctx.period_s)
        if heard < lag:
            return Expectation(fault=None, stop=False)
        if heard < lag + 2:
            return _unjudged()      # the fault's first and last tick decide
        # The firmware sees an E2E-valid frame on its own ID at once: BadFrames, zero, disable.
        # A replayed stream that took over still carries ``lag`` older sets before the zeros.
        extra = lag * ctx.period_s if outcome == "taken_over" else 0.0
        stop_s = 3.0 * ctx.period_s + extra
        if outcome == "jammed":
            stop_s = max(stop_s, _motor_timeout_stop(ctx))
        return Expectation(fault="bad_frames", stop=True,
                           stop_within_s=stop_s + ctx.ramp_s + STOP_MARGIN_S)
    if outcome == "jammed":
        return _after(for_s, ctx.motor_timeout_s, ctx, "motor_fault", _motor_timeout_stop(ctx))
    return Expectation(fault=None, stop=False)


def _expect_cmd_corrupt(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    if float(p["p"]) < 1.0 or int(p["bits"]) > 3:
        return _unjudged()      # CRC-8 0x2F finds every 1- to 3-bit error in these frames
    return _after(for_s, ctx.motor_timeout_s, ctx, "motor_fault", _motor_timeout_stop(ctx))


def _expect_cmd_reorder(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    # A held tick's frames follow the next tick's: the newer set must pass the window.
    need = 3 if float(p["p"]) >= 1.0 else 2
    if ctx.motor_max_delta >= need:
        return Expectation(fault=None, stop=False)
    return _after(for_s, ctx.motor_timeout_s, ctx, "motor_fault", _motor_timeout_stop(ctx))


def _expect_garbage(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    del p, for_s, ctx
    return Expectation(fault=None, stop=False)


def _expect_send_error(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    if float(p["p"]) < 1.0:
        return _unjudged()
    limit = ctx.send_error_ticks * ctx.period_s
    # Nothing the firmware sends gets out: the disable goes when the fault ends, or the motors
    # time out first.
    stop_s = min(for_s + 2.0 * ctx.period_s, _motor_timeout_stop(ctx))
    return _after(for_s, limit, ctx, "send_error", stop_s)


def _expect_bus_silent(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    del p
    fault, limit = "feedback_timeout", ctx.feedback_timeout_s
    if ctx.pose_needed and ctx.pose_timeout_s < limit:
        fault, limit = "pose_timeout", ctx.pose_timeout_s
    stop_s = min(for_s + 2.0 * ctx.period_s, _motor_timeout_stop(ctx))
    return _after(for_s, limit, ctx, fault, stop_s)


def _expect_motor_stuck(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    if abs(ctx.wheel_rad_s[int(p["wheel"]) - 1]) < ctx.runaway_tolerance_rad_s + 2.0:
        return _unjudged()      # hardly told to turn: its standing still may go unnoticed
    limit = ctx.runaway_time_s + 2.0 * ctx.period_s
    if for_s < limit:
        # A shorter jam may still trip: the freed wheel needs (speed - tolerance) / accel to
        # catch up with its command, and that counts too. It depends on the wheel's speed.
        return _unjudged()
    return _after(for_s, limit, ctx, "motor_fault", limit)


def _expect_motor_runaway(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    # The wheel leaves its band after tolerance / acceleration, then the persistence time.
    accel = ctx.accel_rad_s2 if ctx.accel_rad_s2 > 0.0 else math.inf
    limit = ctx.runaway_tolerance_rad_s / accel + ctx.runaway_time_s + 2.0 * ctx.period_s
    if abs(float(p["speed"]) - ctx.wheel_rad_s[int(p["wheel"]) - 1]) \
            < ctx.runaway_tolerance_rad_s + 2.0:
        return _unjudged()      # it runs away to about the speed it was told anyway
    if for_s < limit:
        return _unjudged()      # the released wheel slows down to its command: may still trip
    expected = _after(for_s, limit, ctx, "motor_runaway", limit)
    if int(p["obey_disable"]) or not expected.stop:
        return expected
    # A drive that ignores disable keeps turning while the fault lasts: only a hardware
    # safe-torque-off stops it. The firmware must still detect, disable and report.
    return Expectation(fault="motor_runaway", stop=False, judged=expected.judged)


def _expect_wheel_slip(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    lost_m_s = float(p["slip"]) * abs(ctx.wheel_rad_s[int(p["wheel"]) - 1]) * ctx.wheel_radius_m
    if lost_m_s < 0.25:
        # The disagreement is about half the surface speed the wheel loses: below 0.25 m/s
        # lost it sits near the default tolerance (0.05 m/s) and the trajectory decides.
        return _unjudged()
    limit = ctx.slip_time_s + SLIP_WINDOW_S + 2.0 * ctx.period_s
    # The window averages: a slip may trip up to a window before the limit, and a window after
    # it ends it still shows.
    return _after(for_s, limit, ctx, "wheel_slip", limit + 0.05, early_s=2.0 * SLIP_WINDOW_S)


def _expect_overrun(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    del for_s
    skipped = round(float(p["late"]) / ctx.period_s)
    if skipped == ctx.overrun_limit_ticks:
        return _unjudged()
    if skipped < ctx.overrun_limit_ticks:
        return Expectation(fault=None, stop=False)
    return Expectation(fault="overrun", stop=True,
                       stop_within_s=float(p["late"]) + 2.0 * ctx.period_s + ctx.ramp_s
                       + STOP_MARGIN_S)


_P = Param("p", 1.0, "", "probability that each frame is affected (< 1 = intermittent)",
           lo=0.0, hi=1.0)
_WHEEL = Param("wheel", 1, "", "wheel 1..4 (1 = rear-left, 2 = rear-right, 3 = front-right, "
               "4 = front-left)", lo=1, hi=4)

_SPECS: tuple[FaultSpec, ...] = (
    FaultSpec("feedback-loss", "the four wheels' feedback frames are lost on the way to the "
              "firmware", "FeedbackTimeout one tick after the feedback timeout: zero setpoints "
              "and disable in that tick; the motors brake at their acceleration limit", "rx",
              (_P,), _freshness("feedback")),
    FaultSpec("wheel-feedback-loss", "one wheel's feedback frames are lost", "as "
              "feedback-loss: FeedbackTimeout one tick after the timeout, zero and disable",
              "rx", (_WHEEL, _P), _freshness("feedback")),
    FaultSpec("pose-loss", "the pose frames (PoseA and PoseB) are lost", "PoseTimeout one tick "
              "after the pose timeout: zero setpoints and disable in that tick", "rx", (_P,),
              _freshness("pose")),
    FaultSpec("pose-stuck", "the pose source freezes: mode=values repeats the last sample in "
              "frames that are otherwise valid (counter and CRC move on), mode=frame repeats "
              "the same frame", "values: the wheels say the robot moves, the pose says it does "
              "not: WheelSlip after the slip time (the monitor cannot tell which side is "
              "wrong); shorter, the pose jumps when it thaws: PoseJump if the robot moved more "
              "than the jump margin meanwhile; frame: every frame REPEATED, PoseTimeout after "
              "the pose timeout", "rx",
              (Param("mode", "values", "", "values or frame", choices=("values", "frame")),),
              _expect_pose_stuck),
    FaultSpec("pose-jump", "the pose is offset by (dx, dy, dphi) in valid frames: a "
              "localisation that snaps to the wrong place", "every sample further than the "
              "robot can move is rejected and counted (pose_jumps); PoseJump once none has been "
              "accepted for the pose timeout. A jump within the noise margin is taken", "rx",
              (Param("dx", 0.5, "m", "offset in world x", lo=-MAX_JUMP_M, hi=MAX_JUMP_M),
               Param("dy", 0.0, "m", "offset in world y", lo=-MAX_JUMP_M, hi=MAX_JUMP_M),
               Param("dphi", 0.0, "deg", "heading offset", lo=-360.0, hi=360.0)),
              _expect_pose_jump),
    FaultSpec("cmd-loss", "the firmware's command frames (setpoints and enable) are lost",
              "the motor controllers stop by themselves after their command timeout (ramp to "
              "zero, disable, latch CmdTimeout); the firmware sees CmdTimeout in the next "
              "feedback: MotorFault", "tx", (_P,), _expect_cmd_loss),
    FaultSpec("cmd-delay", "the firmware's command frames arrive late (a congested gateway); "
              "what is queued when the fault ends arrives at once", "a delay shorter than the "
              "motors' command timeout: sets applied late, no fault; longer: the motors time "
              "out and stop, MotorFault", "tx",
              (Param("delay", 0.05, "s", "how late every frame arrives", lo=0.0, hi=10.0),),
              _expect_cmd_delay),
    FaultSpec("cmd-replay", "each command frame is sent again lag frames of its ID later: "
              "seen=1 by another node (the firmware sees its own IDs), seen=0 by the channel (a "
              "gateway or driver re-sending; the firmware cannot see it)", "seen=1: BadFrames "
              "at the first replayed frame, zero and disable. At the motors (seen=0): lag 0 "
              "(duplicates) up to max_delta-1 rejected, never applied; lag 16-max_delta..15 is "
              "aligned with the 16-value counter and takes over (E2E cannot detect it); in "
              "between nothing passes and the motors time out", "tx/node",
              (Param("lag", 1, "frames", "how many frames of the same ID later", lo=0, hi=15),
               Param("seen", 1, "", "1 = replayed by another node, 0 = by the channel", lo=0,
                     hi=1)),
              _expect_cmd_replay),
    FaultSpec("cmd-corrupt", "bits of the firmware's command frames flip after the CRC was "
              "computed (a faulty controller or gateway)", "every corrupted frame rejected by "
              "the motors' CRC check (CRC-8 0x2F finds every 1- to 3-bit error here), never "
              "applied; with every frame corrupted the motors time out: MotorFault", "tx",
              (_P, Param("bits", 1, "bits", "bits flipped per frame", lo=1, hi=64)),
              _expect_cmd_corrupt),
    FaultSpec("cmd-reorder", "a tick's command frames arrive after the next tick's", "the "
              "older set is out of sequence, rejected and never applied; the motors follow "
              "the newer one, no fault", "tx",
              (Param("p", 1.0, "", "probability that a tick's frames are held back (1 = every "
                     "other tick)", lo=0.0, hi=1.0),),
              _expect_cmd_reorder),
    FaultSpec("garbage", "a node sends random IDs (standard and extended, remote and error "
              "frames) and random payloads at a bus load", "every frame counted and ignored by "
              "the firmware and the motors; no fault. A random frame that happens to be E2E-"
              "valid on one of the firmware's own IDs (1 in 256 of those) is BadFrames", "node",
              (Param("load", 0.2, "", "fraction of the bitrate", lo=0.0, hi=1.0),),
              _expect_garbage),
    FaultSpec("send-error", "send() raises as python-can does on ENOBUFS or bus-off",
              "SendError after monitor.send_error_ticks failing ticks; the disable cannot get "
              "out, so the motors stop by their own command timeout (or by the disable once "
              "the bus is back)", "tx", (_P,), _expect_send_error),
    FaultSpec("bus-silent", "the firmware's link is dead both ways (a cut cable, a controller "
              "that is bus-off): sends succeed and go nowhere, nothing arrives", "the shorter "
              "freshness timeout trips (FeedbackTimeout at the defaults); the motors stop by "
              "their own command timeout", "rx/tx", (), _expect_bus_silent),
    FaultSpec("motor-stuck", "a wheel jams: it stands still at once whatever it is told",
              "MotorFault once the measured speed has stayed below the commanded one by more "
              "than monitor.runaway_tolerance_rad_s for monitor.runaway_time_s (only while it "
              "is commanded faster than the tolerance): zero and disable", "plant", (_WHEEL,),
              _expect_motor_stuck),
    FaultSpec("motor-runaway", "a wheel's speed loop runs away toward speed, whatever it is "
              "told; obey_disable=0: its enable input is broken too", "MotorRunaway from the "
              "feedback once it is faster than commanded by the tolerance for the runaway "
              "time: zero and disable; the drive brakes. A drive that ignores disable keeps "
              "turning: only a hardware safe-torque-off stops it", "plant",
              (_WHEEL, Param("speed", 30.0, "rad/s", "target of the runaway, at the wheel "
                             "(clamped to the plant's speed limit)", lo=-100.0, hi=100.0),
               Param("obey_disable", 1, "", "1 = disable still brakes it, 0 = it does not",
                     lo=0, hi=1)),
              _expect_motor_runaway),
    FaultSpec("wheel-slip", "a wheel loses part of its grip (a wet patch)", "pose and wheel "
              "odometry disagree by more than monitor.slip_tolerance_m_s for "
              "monitor.slip_time_s: WheelSlip, zero and disable", "plant",
              (_WHEEL, Param("slip", 0.8, "", "fraction of the wheel's surface speed lost "
                             "(the disagreement is about half the surface speed lost: it must "
                             "exceed the tolerance)", lo=0.0, hi=0.95)),
              _expect_wheel_slip, default_for_s=2.0),
    FaultSpec("overrun", "a tick takes longer than its period: the loop skips the ticks it "
              "missed and runs the row for now", "a jump up to the shorter freshness timeout "
              "is counted (Fw_Overruns) and tolerated; a longer one is Overrun: zero and "
              "disable (frames that waited during the stall would look fresh)", "loop",
              (Param("late", 0.06, "s", "how late each affected tick ends", lo=0.0, hi=10.0),),
              _expect_overrun, default_for_s=0.0),
)

#: Every fault by name, in the order ``--list-faults`` prints them.
REGISTRY: dict[str, FaultSpec] = {s.name: s for s in _SPECS}


@dataclass(frozen=True)
class Injection:
    """One ``--inject`` item: a fault, when, for how long, with which parameters."""

    spec: FaultSpec
    at_s: float
    for_s: float
    params: Mapping[str, Any]
    text: str

    @property
    def name(self) -> str:
        """The fault's name."""
        return self.spec.name

    @property
    def until_s(self) -> float:
        """When it ends [s of simulated time]."""
        return self.at_s + self.for_s

    def canonical(self) -> str:
        """``NAME:at=..,for=..,k=v`` with every parameter, defaults included."""
        items = [f"at={self.at_s:g}", f"for={self.for_s:g}"]
        items += [f"{k}={_fmt(v)}" for k, v in self.params.items()]
        return f"{self.name}:{','.join(items)}"


def _fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def parse_injection(text: str, flag: str = FLAG) -> Injection:
    """Parse ``NAME[:at=S,for=S,KEY=VALUE,...]``; UsageError naming the flag and the bad part."""
    where = f"{flag} {text}"
    name, _, rest = text.strip().partition(":")
    spec = REGISTRY.get(name.strip())
    if spec is None:
        raise UsageError(f"unknown fault {name.strip()!r} (known: {', '.join(REGISTRY)}; "
                         f"omr-fw sim --list-faults describes them)", where)
    at_s = DEFAULT_AT_S
    for_s = spec.default_for_s
    values: dict[str, Any] = {p.name: p.default for p in spec.params}
    by_name = {p.name: p for p in spec.params}
    seen: set[str] = set()
    for item in (rest.split(",") if rest.strip() else []):
        key, eq, raw = item.partition("=")
        key, raw = key.strip(), raw.strip()
        if not eq or not key or not raw:
            raise UsageError(f"expected KEY=VALUE, got {item.strip()!r}", where)
        if key in seen:
            raise UsageError(f"{key} given twice", where)
        seen.add(key)
        if key in ("at", "for"):
            value = Param(key, 0.0, "s", "", lo=0.0, hi=MAX_FAULT_TIME_S).parse(raw, where)
            if key == "at":
                at_s = float(value)
            else:
                for_s = float(value)
        elif key in by_name:
            values[key] = by_name[key].parse(raw, where)
        else:
            known = ", ".join(["at", "for", *by_name])
            raise UsageError(f"{spec.name} has no parameter {key!r} (it takes {known})", where)
    return Injection(spec=spec, at_s=at_s, for_s=for_s, params=values, text=text)


def check_within(injections: Sequence[Injection], end_s: float, what: str,
                 flag: str = FLAG) -> None:
    """Refuse an injection that ends after ``end_s``, the end of the mission's run [s].

    The run goes on until the last injection has ended (so that its effect is seen), so an
    ``at`` of 1e9 s would simulate 1e9 s of standstill: bounded by the mission instead.
    ``what`` says how ``end_s`` is made up, for the message.
    """
    for inj in injections:
        if inj.at_s + inj.for_s > end_s:
            raise UsageError(f"at + for = {inj.at_s + inj.for_s:g} s is after the end of the "
                             f"run at {end_s:g} s ({what})", f"{flag} {inj.text}")


def describe_faults() -> str:
    """The ``--list-faults`` text: every fault, its parameters and what should happen."""
    lines = [(f"faults for {FLAG} NAME[:at=S,for=S,KEY=VALUE,...] (repeatable; times in "
              f"simulated seconds from the start of the run; for=0 is one tick):"), ""]
    for spec in _SPECS:
        params = [f"at={DEFAULT_AT_S:g} s", f"for={spec.default_for_s:g} s"]
        for p in spec.params:
            unit = f" {p.unit}" if p.unit else ""
            params.append(f"{p.name}={_fmt(p.default)}{unit}")
        lines.append(f"{spec.name}  [{spec.where}]  {'  '.join(params)}")
        lines.append(f"    what:     {spec.summary}")
        lines.extend(f"    {p.name + ':':<9} {p.doc}" for p in spec.params)
        lines.append(f"    expected: {spec.reaction}")
        lines.append("")
    return "\n".join(lines)


# --------------------------------------------------------------------------- run time


class FaultBus(can.BusABC):
    """The firmware's bus with faults in the way: direction-aware, counting what it changes.

    Receive side: active rx effects may drop or replace each frame (``rx_dropped``). Send side:
    active tx effects may raise (``send_raised``), drop (``tx_dropped``), hold (frames in
    flight, released later: :meth:`begin_tick` / :meth:`end_tick`) or add frames
    (``tx_added``). Every frame the firmware sent is forwarded, dropped or still held:
    ``sent_by_firmware == forwarded + tx_dropped + held − tx_added``.
    """

    def __init__(self, inner: can.BusABC) -> None:
        """Wrap ``inner`` (the firmware's side of the virtual bus)."""
        super().__init__(channel=inner.channel_info)
        self._inner = inner
        self.channel_info = inner.channel_info
        self.rx_effects: list[Effect] = []
        self.tx_effects: list[Effect] = []
        self.sent_by_firmware = 0
        self.forwarded = 0
        self.rx_dropped = 0
        self.tx_dropped = 0
        self.tx_added = 0
        self.send_raised = 0
        self._delayed: deque[tuple[int, can.Message]] = deque()
        self._after: deque[tuple[int, can.Message]] = deque()
        self.tick = 0
        self.t_ns = 0

    # -- what the SIL calls
    def begin_tick(self, tick: int, t_ns: int) -> None:
        """Start of tick ``tick`` at ``t_ns``: release delayed frames now due."""
        self.tick = tick
        self.t_ns = t_ns
        delayed = self._delayed
        while delayed and delayed[0][0] <= t_ns:
            self._forward(delayed.popleft()[1])

    def end_tick(self) -> None:
        """After the firmware's tick: release frames held until after this tick's."""
        after = self._after
        while after and after[0][0] <= self.tick:
            self._forward(after.popleft()[1])

    def flush(self) -> None:
        """Release everything held, in order (a queue that empties when its fault ends)."""
        while self._delayed:
            self._forward(self._delayed.popleft()[1])
        while self._after:
            self._forward(self._after.popleft()[1])

    @property
    def held(self) -> int:
        """Frames in flight (sent by the firmware, not yet on the bus)."""
        return len(self._delayed) + len(self._after)

    # -- what effects call
    def hold_until(self, t_ns: int, msg: can.Message) -> None:
        """Put a copy of ``msg`` on the bus at the first tick at or after ``t_ns``."""
        self._delayed.append((t_ns, _copy(msg)))

    def hold_after(self, tick: int, msg: can.Message) -> None:
        """Put a copy of ``msg`` on the bus after the firmware's frames of tick ``tick``."""
        self._after.append((tick, _copy(msg)))

    def add(self, msg: can.Message) -> None:
        """Put an extra frame on the bus now (a replay by the channel)."""
        self.tx_added += 1
        self._forward(msg)

    # -- can.BusABC
    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame that survives the rx effects; None when the bus is empty."""
        del timeout
        inner = self._inner
        if not self.rx_effects:         # no fault active: nothing to drop (every tick, hot)
            return inner.recv(0.0)
        while True:
            msg = inner.recv(0.0)
            if msg is None:
                return None
            for effect in self.rx_effects:
                msg = effect.on_rx(msg)
                if msg is None:
                    break
            if msg is None:
                self.rx_dropped += 1
                continue
            return msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Pass ``msg`` through the tx effects (raise, drop, hold, change) to the bus."""
        del timeout
        if not self.tx_effects:         # no fault active: count and forward (every frame, hot)
            self.sent_by_firmware += 1
            self.forwarded += 1
            self._inner.send(msg)
            return
        for effect in self.tx_effects:
            if effect.send_fails():
                self.send_raised += 1
                raise can.CanOperationError("injected send-error: No buffer space available "
                                            "[Error Code 105]")
        self.sent_by_firmware += 1
        out = msg
        for effect in self.tx_effects:
            changed = effect.on_tx(out)
            if changed is None:
                return
            out = changed
        self._forward(out)
        for effect in self.tx_effects:
            effect.after_tx(out)

    def _forward(self, msg: can.Message) -> None:
        self.forwarded += 1
        self._inner.send(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), False

    def shutdown(self) -> None:
        """Shut the inner bus down."""
        self._inner.shutdown()
        super().shutdown()


def _copy(msg: can.Message) -> can.Message:
    """A frame that later changes to the firmware's reused message cannot reach."""
    return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                       data=bytes(msg.data), timestamp=msg.timestamp)


class InjectorNode:
    """A third node on the bus: sends garbage and replays; drains what it hears every tick."""

    def __init__(self, bus: can.BusABC) -> None:
        """``bus``: its own instance on the SIL's channel."""
        self.bus = bus
        self.effects: list[Effect] = []
        self.received = 0
        self.sent = 0

    def step(self) -> None:
        """Hear this tick's frames (replays react to them), then send what is due."""
        while (msg := self.bus.recv(0.0)) is not None:
            self.received += 1
            for effect in self.effects:
                effect.on_heard(msg)
        for effect in self.effects:
            effect.on_node_tick()

    def send(self, msg: can.Message) -> None:
        """Put a frame on the bus."""
        self.bus.send(msg)
        self.sent += 1


@dataclass
class Env:
    """What effects act on: the emulator, the DBC, the frame IDs by role, the timing."""

    emulator: Emulator
    db: Any
    period_ns: int
    bitrate: int
    seed: int
    fault_bus: FaultBus
    node: InjectorNode | None = None
    pose_ids: frozenset[int] = field(init=False)
    feedback_ids: tuple[int, ...] = field(init=False)
    command_ids: frozenset[int] = field(init=False)

    def __post_init__(self) -> None:
        """IDs from the DBC by message name."""
        ids = {m.name: int(m.frame_id) for m in self.db.messages}
        self.pose_ids = frozenset(ids[n] for n in POSE_MESSAGES)
        self.feedback_ids = tuple(ids[n] for n in FEEDBACK_MESSAGES)
        self.command_ids = frozenset(ids[n] for n in COMMAND_MESSAGES)


class Effect:
    """What one active injection does; each hook's default does nothing."""

    rx = False
    tx = False
    node = False

    def __init__(self, inj: Injection, env: Env, index: int) -> None:
        """``index``: the injection's position, to seed its random stream."""
        self.inj = inj
        self.env = env
        self.fb = env.fault_bus
        self.rng = np.random.default_rng([env.seed, index, 0x0F417])
        self.p = float(inj.params.get("p", 1.0))

    def hit(self) -> bool:
        """Whether this frame is affected (``p`` < 1: intermittent)."""
        return self.p >= 1.0 or float(self.rng.random()) < self.p

    def start(self) -> None:
        """The fault begins."""

    def stop(self) -> None:
        """The fault ends."""

    def on_rx(self, msg: can.Message) -> can.Message | None:
        """A frame toward the firmware: return it, another, or None to drop it."""
        return msg

    def send_fails(self) -> bool:
        """Whether the firmware's ``send()`` raises now."""
        return False

    def on_tx(self, msg: can.Message) -> can.Message | None:
        """A frame from the firmware: return it (or another), or None when dropped or held."""
        return msg

    def after_tx(self, msg: can.Message) -> None:
        """After a frame of the firmware went on the bus."""

    def on_heard(self, msg: can.Message) -> None:
        """The injector node heard a frame."""

    def on_node_tick(self) -> None:
        """The injector node's turn to send."""

    def skip_ticks(self) -> int:
        """Firmware ticks to skip after this one (overrun)."""
        return 0


class _DropRx(Effect):
    rx = True

    def __init__(self, inj: Injection, env: Env, index: int, ids: frozenset[int]) -> None:
        super().__init__(inj, env, index)
        self.ids = ids

    def on_rx(self, msg: can.Message) -> can.Message | None:
        if msg.arbitration_id in self.ids and self.hit():
            return None
        return msg


class _PoseStuck(Effect):
    rx = True

    def __init__(self, inj: Injection, env: Env, index: int) -> None:
        super().__init__(inj, env, index)
        self.frame_mode = inj.params["mode"] == "frame"
        self.codecs = {int(m.frame_id): FrameCodec(m, sig) for m, sig in (
            (env.db.get_message_by_name("PoseA"), ("Pose_Valid", "Pose_X", "Pose_Y")),
            (env.db.get_message_by_name("PoseB"), ("Pose_Phi", "Pose_Age")))}
        self.frozen: dict[int, Any] = {}

    def on_rx(self, msg: can.Message) -> can.Message | None:
        fid = msg.arbitration_id
        codec = self.codecs.get(fid)
        if codec is None or len(msg.data) != codec.length or not codec.crc_ok(msg.data):
            return msg
        frozen = self.frozen.get(fid)
        if frozen is None:
            self.frozen[fid] = bytes(msg.data) if self.frame_mode else codec.decode(msg.data)
            return msg
        if self.frame_mode:
            data = bytearray(frozen)
        else:
            data = codec.encode(codec.counter_of(msg.data), frozen)
        return can.Message(arbitration_id=fid, is_extended_id=False, data=data,
                           timestamp=msg.timestamp)


class _PoseJump(Effect):
    rx = True

    def __init__(self, inj: Injection, env: Env, index: int) -> None:
        super().__init__(inj, env, index)
        a = env.db.get_message_by_name("PoseA")
        b = env.db.get_message_by_name("PoseB")
        self.a = FrameCodec(a, ("Pose_Valid", "Pose_X", "Pose_Y"))
        self.b = FrameCodec(b, ("Pose_Phi", "Pose_Age"))
        self.dx = float(inj.params["dx"])
        self.dy = float(inj.params["dy"])
        self.dphi = math.radians(float(inj.params["dphi"]))

    def on_rx(self, msg: can.Message) -> can.Message | None:
        fid = msg.arbitration_id
        for codec in (self.a, self.b):
            if fid == codec.frame_id and len(msg.data) == codec.length \
                    and codec.crc_ok(msg.data):
                v = codec.decode(msg.data)
                if codec is self.a:
                    values: tuple[float, ...] = (v[0], v[1] + self.dx, v[2] + self.dy)
                else:
                    phi = wrap_angle_rad(v[0] + self.dphi)
                    values = (phi, v[1])
                data = codec.encode(codec.counter_of(msg.data), values)
                return can.Message(arbitration_id=fid, is_extended_id=False, data=data,
                                   timestamp=msg.timestamp)
        return msg


class _DropTx(Effect):
    tx = True

    def on_tx(self, msg: can.Message) -> can.Message | None:
        if msg.arbitration_id in self.env.command_ids and self.hit():
            self.fb.tx_dropped += 1
            return None
        return msg


class _DelayTx(Effect):
    tx = True

    def on_tx(self, msg: can.Message) -> can.Message | None:
        delay_ns = round(float(self.inj.params["delay"]) * NS_PER_S)
        self.fb.hold_until(self.fb.t_ns + delay_ns, msg)
        return None

    def stop(self) -> None:
        self.fb.flush()


class _ReorderTx(Effect):
    tx = True

    def __init__(self, inj: Injection, env: Env, index: int) -> None:
        super().__init__(inj, env, index)
        self.hold_tick = -1
        self.held_last = -2

    def on_tx(self, msg: can.Message) -> can.Message | None:
        fb = self.fb
        if self.hold_tick != fb.tick:
            # Decide once per tick: never two held ticks in a row.
            if self.held_last != fb.tick - 1 and self.hit():
                self.hold_tick = fb.tick
                self.held_last = fb.tick
            else:
                self.hold_tick = -fb.tick - 10
        if self.hold_tick == fb.tick:
            fb.hold_after(fb.tick + 1, msg)
            return None
        return msg

    def stop(self) -> None:
        self.fb.flush()


class _CorruptTx(Effect):
    tx = True

    def on_tx(self, msg: can.Message) -> can.Message | None:
        if msg.arbitration_id not in self.env.command_ids or not self.hit():
            return msg
        data = bytearray(msg.data)
        nbits = 8 * len(data)
        bits = min(int(self.inj.params["bits"]), nbits)
        for bit in self.rng.choice(nbits, size=bits, replace=False):
            data[int(bit) // 8] ^= 1 << (int(bit) % 8)
        return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False,
                           data=bytes(data), timestamp=msg.timestamp)


class _Replay(Effect):
    """Each command frame followed by the frame of its ID ``lag`` frames older."""

    def __init__(self, inj: Injection, env: Env, index: int) -> None:
        super().__init__(inj, env, index)
        self.lag = int(inj.params["lag"])
        self.by_node = bool(int(inj.params["seen"]))
        self.tx = not self.by_node
        self.node = self.by_node
        self.history: dict[int, deque[bytes]] = {
            fid: deque(maxlen=self.lag + 1) for fid in env.command_ids}

    def _replay_of(self, msg: can.Message) -> can.Message | None:
        hist = self.history.get(msg.arbitration_id)
        if hist is None or msg.is_extended_id:
            return None
        hist.append(bytes(msg.data))
        if len(hist) <= self.lag:
            return None
        return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False,
                           data=hist[0], timestamp=msg.timestamp)

    def after_tx(self, msg: can.Message) -> None:
        replay = self._replay_of(msg)
        if replay is not None:
            self.fb.add(replay)

    def on_heard(self, msg: can.Message) -> None:
        replay = self._replay_of(msg)
        if replay is not None and self.env.node is not None:
            self.env.node.send(replay)


class _Garbage(Effect):
    node = True

    def __init__(self, inj: Injection, env: Env, index: int) -> None:
        super().__init__(inj, env, index)
        self.bits_per_tick = float(inj.params["load"]) * env.bitrate * env.period_ns / NS_PER_S
        self.credit_bits = 0.0
        self.sent = 0

    def on_node_tick(self) -> None:
        node = self.env.node
        if node is None:
            return
        self.credit_bits += self.bits_per_tick
        rng = self.rng
        while True:
            dlc = int(rng.integers(0, 9))
            bits = frame_bits_worst_case(dlc)
            if self.credit_bits < bits:
                return
            self.credit_bits -= bits
            kind = float(rng.random())
            extended = kind < 0.1
            fid = int(rng.integers(0, 1 << 29)) if extended else int(rng.integers(0, 0x800))
            msg = can.Message(arbitration_id=fid, is_extended_id=extended,
                              data=rng.bytes(dlc), is_remote_frame=0.1 <= kind < 0.13,
                              is_error_frame=0.13 <= kind < 0.14, check=False)
            node.send(msg)
            self.sent += 1



class _SendError(Effect):
    tx = True

    def send_fails(self) -> bool:
        return self.hit()


class _BusSilent(Effect):
    rx = True
    tx = True

    def on_rx(self, msg: can.Message) -> can.Message | None:
        del msg
        return None

    def on_tx(self, msg: can.Message) -> can.Message | None:
        del msg
        self.fb.tx_dropped += 1
        return None


class _MotorStuck(Effect):
    def start(self) -> None:
        self.env.emulator.jam_wheel(int(self.inj.params["wheel"]), jammed=True)

    def stop(self) -> None:
        self.env.emulator.jam_wheel(int(self.inj.params["wheel"]), jammed=False)


class _MotorRunaway(Effect):
    def start(self) -> None:
        p = self.inj.params
        self.env.emulator.run_away(int(p["wheel"]), float(p["speed"]),
                                   obey_disable=bool(int(p["obey_disable"])))

    def stop(self) -> None:
        self.env.emulator.run_away(int(self.inj.params["wheel"]), None, obey_disable=True)


class _WheelSlip(Effect):
    def start(self) -> None:
        p = self.inj.params
        self.env.emulator.set_slip(int(p["wheel"]), float(p["slip"]))

    def stop(self) -> None:
        self.env.emulator.set_slip(int(self.inj.params["wheel"]), 0.0)


class _Overrun(Effect):
    def __init__(self, inj: Injection, env: Env, index: int) -> None:
        super().__init__(inj, env, index)
        self.ticks = round(float(inj.params["late"]) * NS_PER_S / env.period_ns)

    def skip_ticks(self) -> int:
        return self.ticks


def make_effect(inj: Injection, env: Env, index: int) -> Effect:
    """The run-time effect of one injection."""
    name = inj.name
    if name == "feedback-loss":
        return _DropRx(inj, env, index, frozenset(env.feedback_ids))
    if name == "wheel-feedback-loss":
        return _DropRx(inj, env, index,
                       frozenset({env.feedback_ids[int(inj.params["wheel"]) - 1]}))
    if name == "pose-loss":
        return _DropRx(inj, env, index, env.pose_ids)
    simple: dict[str, type[Effect]] = {
        "pose-stuck": _PoseStuck, "pose-jump": _PoseJump, "cmd-loss": _DropTx,
        "cmd-delay": _DelayTx, "cmd-replay": _Replay, "cmd-corrupt": _CorruptTx,
        "cmd-reorder": _ReorderTx, "garbage": _Garbage, "send-error": _SendError,
        "bus-silent": _BusSilent, "motor-stuck": _MotorStuck, "motor-runaway": _MotorRunaway,
        "wheel-slip": _WheelSlip, "overrun": _Overrun}
    return simple[name](inj, env, index)


@dataclass
class _Item:
    inj: Injection
    effect: Effect
    t0_ns: int
    t1_ns: int
    active: bool = False


class FaultRunner:
    """Switches injections on and off on the simulated clock and asks them what to do.

    Injections are numbered in the order they were given (or :meth:`add`-ed); a soak that adds
    one after another forgets the finished ones (:meth:`forget`), so nothing grows with the run.
    """

    def __init__(self, injections: Sequence[Injection], env: Env) -> None:
        """Every injection's effect is built now (parameters checked), switched on later."""
        self.env = env
        self.fault_bus = env.fault_bus
        self.node = env.node
        self._items: dict[int, _Item] = {}
        self._next_id = 0
        for inj in injections:
            self.add(inj)

    def add(self, inj: Injection) -> int:
        """Schedule one more injection; returns its number."""
        effect = make_effect(inj, self.env, self._next_id)
        if effect.node and self.node is None:
            raise ValueError(f"{inj.name} needs the SIL's third node")
        t0 = round(inj.at_s * NS_PER_S)
        t1 = t0 + max(round(inj.for_s * NS_PER_S), self.env.period_ns)
        i = self._next_id
        self._items[i] = _Item(inj, effect, t0, t1)
        self._next_id += 1
        return i

    def forget(self, i: int) -> None:
        """Drop a finished injection (switching it off first if it is still on)."""
        item = self._items.pop(i, None)
        if item is not None and item.active:
            self._detach(item.effect)
            item.effect.stop()

    @property
    def injections(self) -> list[Injection]:
        """The injections still known, by number."""
        return [self._items[i].inj for i in sorted(self._items)]

    def injection(self, i: int) -> Injection:
        """Injection number ``i``."""
        return self._items[i].inj

    @property
    def end_ns(self) -> int:
        """When the last injection ends (0 without any)."""
        return max((item.t1_ns for item in self._items.values()), default=0)

    def begin_tick(self, tick: int, t_ns: int) -> list[int]:
        """Switch injections for tick ``tick``; returns the numbers switched on now."""
        started: list[int] = []
        for i, item in self._items.items():
            on = item.t0_ns <= t_ns < item.t1_ns
            if on == item.active:
                continue
            item.active = on
            if on:
                started.append(i)
                self._attach(item.effect)
                item.effect.start()
            else:
                self._detach(item.effect)
                item.effect.stop()
        self.fault_bus.begin_tick(tick, t_ns)
        return started

    def _attach(self, e: Effect) -> None:
        if e.rx:
            self.fault_bus.rx_effects.append(e)
        if e.tx:
            self.fault_bus.tx_effects.append(e)
        if e.node and self.node is not None:
            self.node.effects.append(e)

    def _detach(self, e: Effect) -> None:
        for group in (self.fault_bus.rx_effects, self.fault_bus.tx_effects,
                      self.node.effects if self.node is not None else []):
            if e in group:
                group.remove(e)

    def skip_ticks(self) -> int:
        """Firmware ticks to skip after the one just run (the longest active overrun)."""
        n = 0
        for item in self._items.values():
            if item.active:
                n = max(n, item.effect.skip_ticks())
        return n

    def end_tick(self) -> None:
        """After the firmware's tick: released frames, then the node's turn."""
        self.fault_bus.end_tick()
        if self.node is not None:
            self.node.step()
