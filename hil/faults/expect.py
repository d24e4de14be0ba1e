"""What each fault should make the firmware do: its fault code, whether and how fast it stops.

Computed from the firmware's timeouts and monitors in force (:class:`Context`, filled by the SIL
from the running setup), so that the SIL report can compare it with what did happen. A fault
whose outcome depends on chance or on the trajectory is *unjudged*.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from omr_fw.reaction_times import SLIP_WINDOW_S

#: Margin on every expected stop latency, for the tick quantisation of detection and stop [s].
STOP_MARGIN_S = 0.05
#: Replay delay [s] up to which an ODrive replay (taken without a counter check: the drive
#: follows setpoints that much older) is expected to trip nothing: five ticks at 100 Hz, the
#: default plant's motor lag. Longer delays are unjudged: whether a monitor trips then
#: depends on the trajectory's accelerations.
ODRIVE_REPLAY_SAFE_S = 0.05
#: CiA 402 cmd-corrupt: the generic profile's RPDO1 (controlword U16 + target I32, 48 bits) of
#: each of four drives is the frame least likely to lose an enable bit (controlword bits 0..3,
#: each of which takes a drive out of operation enabled): a flipped bit lands there with
#: probability 4/48, four frames a tick. A ZLAC8015D's controlword has an RPDO of its own (16
#: bits, two a tick: 1 - (12/16)^2 a tick), more likely still.
CIA402_ENABLE_BITS = 4
CIA402_RPDO_BITS = 48
CIA402_RPDOS_PER_TICK = 4
#: Largest chance that no enable bit flipped by the time a cmd-corrupt is judged.
CIA402_CORRUPT_MISS = 1e-6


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
    #: The motor backend (``[motors] protocol``): ``"omr"``, ``"odrive"`` or ``"cia402"``.
    protocol: str = "omr"
    #: ODrive and CiA 402: the drives' heartbeat cycle [s] and how far a heartbeat may lag the
    #: newest frame before the firmware stops counting the motors as enabled [s].
    heartbeat_s: float = 0.0
    heartbeat_limit_s: float = 0.0
    #: How long the firmware's Start waits for the motors to report enabled [s].
    arming_timeout_s: float = 1.0
    #: Whether the firmware had got past arming when the fault started (the SIL sets it).
    started: bool = True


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


def freshness(kind: str) -> ExpectFn:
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


def expect_pose_stuck(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    if p["mode"] == "frame":
        return freshness("pose")({"p": 1.0}, for_s, ctx)
    # Frozen values in valid frames: only the slip monitor sees the robot move and the pose not.
    limit = ctx.slip_time_s + SLIP_WINDOW_S + 2.0 * ctx.period_s
    if for_s < limit + 2.0 * ctx.period_s:
        # Shorter: when the pose thaws it jumps by what the robot moved meanwhile, which is a
        # PoseJump when that is more than the jump margin: it depends on the speed.
        return _unjudged()
    return _after(for_s, limit, ctx, "wheel_slip", limit + 0.05)


def expect_pose_jump(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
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
    # The motors brake themselves; the firmware sees CmdTimeout in the next feedback frame (an
    # ODrive's WATCHDOG_TIMER_EXPIRED in its next heartbeat).
    if ctx.protocol == "odrive":
        return ctx.motor_timeout_s + ctx.heartbeat_s + 2.0 * ctx.period_s
    if ctx.protocol == "cia402":
        # Each drive's heartbeat consumer: it faults by itself and its EMCY is read at once.
        return ctx.motor_timeout_s + 2.0 * ctx.period_s
    return ctx.motor_timeout_s + 0.02


def expect_cmd_loss(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    if float(p["p"]) < 1.0:
        return _unjudged()
    if ctx.protocol == "cia402":
        # The SYNC is lost with the RPDOs: no TPDO comes, the feedback goes stale first.
        return _after(for_s, ctx.feedback_timeout_s + ctx.period_s, ctx, "feedback_timeout",
                      _motor_timeout_stop(ctx))
    return _after(for_s, ctx.motor_timeout_s, ctx, "motor_fault", _motor_timeout_stop(ctx))


def expect_cmd_delay(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    gap_s = min(float(p["delay"]), for_s) + ctx.period_s    # no set reaches the motors
    if ctx.protocol == "cia402":
        # The SYNC waits with the RPDOs: the TPDOs pause as long; the disable is as late, or
        # the drives' heartbeat consumer stops them first.
        stop_s = min(gap_s, _motor_timeout_stop(ctx)) + 2.0 * ctx.period_s
        return _after(gap_s, ctx.feedback_timeout_s + ctx.period_s, ctx, "feedback_timeout",
                      stop_s)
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


def expect_cmd_replay(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    lag = int(p["lag"])
    if ctx.protocol in ("odrive", "cia402"):
        # No counter, no CRC: the drives take each replay after the genuine frame, seen or not
        # (any node may command them): they follow setpoints ``lag`` ticks old. Short: no fault.
        if lag * ctx.period_s <= ODRIVE_REPLAY_SAFE_S:
            return Expectation(fault=None, stop=False)
        return _unjudged()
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


def cia402_enable_bit_ticks(bits: int) -> int:
    """Ticks of a CiA 402 cmd-corrupt after which an enable bit has flipped, almost surely.

    Every frame has ``bits`` flipped; after these ticks some drive's controlword has lost an
    enable bit but for :data:`CIA402_CORRUPT_MISS`. Bound by the generic profile (see
    :data:`CIA402_ENABLE_BITS`): a tick passes without with probability
    ``(C(44, b) / C(48, b)) ** 4`` for ``b`` distinct bits a frame.
    """
    b = min(bits, CIA402_RPDO_BITS)
    keep = math.comb(CIA402_RPDO_BITS - CIA402_ENABLE_BITS, b) / math.comb(CIA402_RPDO_BITS, b)
    if keep == 0.0:
        return 1
    return math.ceil(math.log(CIA402_CORRUPT_MISS)
                     / (CIA402_RPDOS_PER_TICK * math.log(keep)))


def expect_cmd_corrupt(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    if ctx.protocol == "odrive":
        return _unjudged()      # no CRC: the drives apply it; its size decides what trips
    if ctx.protocol == "cia402":
        # No CRC either: the drives apply every corrupted RPDO. A flipped controlword bit 0..3
        # (switch on, enable voltage, quick stop, enable operation) takes the drive out of
        # operation enabled at once, and its next statusword says so: MotorFault. A flipped
        # target bit alone trips nothing for sure, so only a fault long enough that an enable
        # bit has flipped but for one chance in a million is judged.
        if float(p["p"]) < 1.0:
            return _unjudged()
        ticks = cia402_enable_bit_ticks(int(p["bits"]))
        if for_s < (ticks + 2) * ctx.period_s:
            return _unjudged()
        return _drive_fault(ctx, ticks * ctx.period_s)
    if float(p["p"]) < 1.0 or int(p["bits"]) > 3:
        return _unjudged()      # CRC-8 0x2F finds every 1- to 3-bit error in these frames
    return _after(for_s, ctx.motor_timeout_s, ctx, "motor_fault", _motor_timeout_stop(ctx))


def expect_cmd_reorder(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    if ctx.protocol in ("odrive", "cia402"):
        # No counter: the held set is applied after the newer one, a tick late; no fault. On
        # CiA 402 the held SYNC comes late too: that tick's TPDOs arrive with the next ones,
        # well within the feedback timeout.
        return Expectation(fault=None, stop=False)
    # A held tick's frames follow the next tick's: the newer set must pass the window.
    need = 3 if float(p["p"]) >= 1.0 else 2
    if ctx.motor_max_delta >= need:
        return Expectation(fault=None, stop=False)
    return _after(for_s, ctx.motor_timeout_s, ctx, "motor_fault", _motor_timeout_stop(ctx))


def expect_garbage(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    del p, for_s
    if ctx.protocol in ("odrive", "cia402"):
        # ODrive: a random frame in a drive's 32 IDs is a command to it (an Estop, a state
        # request, a random speed). CiA 402: one on a drive's RPDO with the mapped length is
        # applied (a random controlword and target), one on a drive's TPDO, heartbeat or EMCY
        # ID is taken by the firmware as that drive's (a random statusword, NMT state or error
        # code), NMT and SDO requests act on the drives. Chance decides what happens.
        return _unjudged()
    return Expectation(fault=None, stop=False)


def expect_send_error(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    if float(p["p"]) < 1.0:
        return _unjudged()
    limit = ctx.send_error_ticks * ctx.period_s
    # Nothing the firmware sends gets out: the disable goes when the fault ends, or the motors
    # time out first.
    stop_s = min(for_s + 2.0 * ctx.period_s, _motor_timeout_stop(ctx))
    return _after(for_s, limit, ctx, "send_error", stop_s)


def expect_bus_silent(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    del p
    fault, limit = "feedback_timeout", ctx.feedback_timeout_s
    if ctx.pose_needed and ctx.pose_timeout_s < limit:
        fault, limit = "pose_timeout", ctx.pose_timeout_s
    stop_s = min(for_s + 2.0 * ctx.period_s, _motor_timeout_stop(ctx))
    return _after(for_s, limit, ctx, fault, stop_s)


def expect_motor_stuck(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    if abs(ctx.wheel_rad_s[int(p["wheel"]) - 1]) < ctx.runaway_tolerance_rad_s + 2.0:
        return _unjudged()      # hardly told to turn: its standing still may go unnoticed
    limit = ctx.runaway_time_s + 2.0 * ctx.period_s
    if for_s < limit:
        # A shorter jam may still trip: the freed wheel needs (speed - tolerance) / accel to
        # catch up with its command, and that counts too. It depends on the wheel's speed.
        return _unjudged()
    return _after(for_s, limit, ctx, "motor_fault", limit)


def expect_motor_runaway(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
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


def expect_wheel_slip(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    lost_m_s = float(p["slip"]) * abs(ctx.wheel_rad_s[int(p["wheel"]) - 1]) * ctx.wheel_radius_m
    if lost_m_s < 0.25:
        # The disagreement is about half the surface speed the wheel loses: below 0.25 m/s
        # lost it sits near the default tolerance (0.05 m/s) and the trajectory decides.
        return _unjudged()
    limit = ctx.slip_time_s + SLIP_WINDOW_S + 2.0 * ctx.period_s
    # The window averages: a slip may trip up to a window before the limit, and a window after
    # it ends it still shows.
    return _after(for_s, limit, ctx, "wheel_slip", limit + 0.05, early_s=2.0 * SLIP_WINDOW_S)


def expect_overrun(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    del for_s
    skipped = round(float(p["late"]) / ctx.period_s)
    if skipped == ctx.overrun_limit_ticks:
        return _unjudged()
    if skipped < ctx.overrun_limit_ticks:
        return Expectation(fault=None, stop=False)
    return Expectation(fault="overrun", stop=True,
                       stop_within_s=float(p["late"]) + 2.0 * ctx.period_s + ctx.ramp_s
                       + STOP_MARGIN_S)


def _drive_fault(ctx: Context, limit_s: float) -> Expectation:
    """MotorFault once the firmware sees what the drive's heartbeat says, ``limit_s`` at most."""
    return Expectation(fault="motor_fault", stop=True,
                       stop_within_s=limit_s + 2.0 * ctx.period_s + ctx.ramp_s + STOP_MARGIN_S)


def expect_refuse_closed_loop(p: Mapping[str, Any], for_s: float, ctx: Context
                              ) -> Expectation:
    del p
    if ctx.started:
        return Expectation(fault=None, stop=False)      # in closed loop already: no request
    # The Start comes once pose and feedback are fresh (within a second of the first tick),
    # its refusal an arming timeout later; a refusal that ends before may let it arm.
    if for_s < ctx.arming_timeout_s + 1.0:
        return _unjudged()
    return Expectation(fault="motors_not_enabled", stop=False)


def expect_drive_error(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    del p, for_s
    if not ctx.started:
        return _unjudged()      # latched before the Start: its arming decides
    # The error is latched (for= does not matter): the next heartbeat carries it.
    return _drive_fault(ctx, ctx.heartbeat_s)


def expect_heartbeat_silent(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    del p
    if not ctx.started:
        return _unjudged()
    limit = ctx.heartbeat_limit_s
    # The last heartbeat came up to one cycle before the fault: it may trip that much earlier.
    expected = _after(for_s, limit, ctx, "motor_fault", limit, early_s=ctx.heartbeat_s)
    if not expected.stop:
        return expected
    return _drive_fault(ctx, limit)


def expect_drive_emcy(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    """A CiA 402 axis faults and its drive sends an EMCY: the firmware reads it next tick."""
    del p, for_s
    if not ctx.started:
        return _unjudged()      # latched before the Start: its arming decides
    return _drive_fault(ctx, ctx.period_s)


def expect_drive_reset(p: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
    """A CiA 402 drive resets: its boot-up message is a fault at once (its set-up is lost)."""
    del p, for_s
    if not ctx.started:
        return _unjudged()
    return _drive_fault(ctx, ctx.period_s)


def expect_master_heartbeat_lost(p: Mapping[str, Any], for_s: float, ctx: Context
                                 ) -> Expectation:
    """The firmware's heartbeat does not reach the CiA 402 drives.

    Each drive's consumer times out (``motor_timeout_s``: 0x1016 as the firmware wrote it) and
    faults by itself (0x6007 = 1): no torque, EMCY 0x8130, which the firmware reads at once. The
    last heartbeat went up to one cycle before the fault: it may trip that much earlier.
    """
    del p
    if not ctx.started:
        return _unjudged()
    expected = _after(for_s, ctx.motor_timeout_s, ctx, "motor_fault", ctx.motor_timeout_s,
                      early_s=ctx.heartbeat_s)
    if not expected.stop:
        return expected
    return _drive_fault(ctx, ctx.motor_timeout_s)
