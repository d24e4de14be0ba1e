"""The fault catalogue: every named fault, what it models, where it acts, its parameters.

:data:`REGISTRY` is what ``omr-fw sim --list-faults`` prints (:func:`describe_faults`) and what
``docs/faults.md`` is generated from; each entry's expected reaction is computed in
:mod:`hil.faults.expect`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hil.faults.expect import (
    Context,
    Expectation,
    ExpectFn,
    expect_bus_silent,
    expect_cmd_corrupt,
    expect_cmd_delay,
    expect_cmd_loss,
    expect_cmd_reorder,
    expect_cmd_replay,
    expect_drive_emcy,
    expect_drive_error,
    expect_drive_reset,
    expect_garbage,
    expect_heartbeat_silent,
    expect_master_heartbeat_lost,
    expect_motor_runaway,
    expect_motor_stuck,
    expect_overrun,
    expect_pose_jump,
    expect_pose_stuck,
    expect_refuse_closed_loop,
    expect_send_error,
    expect_wheel_slip,
    freshness,
)
from omr_fw.errors import UsageError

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
class FaultSpec:
    """A named fault: what it models, where it acts, its parameters, its expected reaction."""

    name: str
    summary: str
    reaction: str
    where: str
    params: tuple[Param, ...]
    expect: ExpectFn
    default_for_s: float = DEFAULT_FOR_S
    #: The reaction on the ODrive backend where it differs from :attr:`reaction` ("": same).
    reaction_odrive: str = ""
    #: The reaction on the CiA 402 backend where it differs from :attr:`reaction` ("": same).
    reaction_cia402: str = ""
    #: The motor backends (``[motors] protocol``) the fault applies to.
    protocols: tuple[str, ...] = ("omr", "odrive")
    default_at_s: float = DEFAULT_AT_S

    def expectation(self, params: Mapping[str, Any], for_s: float, ctx: Context) -> Expectation:
        """The expected reaction of this fault with these parameters, for this long."""
        return self.expect(params, for_s, ctx)


_P = Param("p", 1.0, "", "probability that each frame is affected (< 1 = intermittent)",
           lo=0.0, hi=1.0)
_WHEEL = Param("wheel", 1, "", "wheel 1..4 (1 = rear-left, 2 = rear-right, 3 = front-right, "
               "4 = front-left)", lo=1, hi=4)

_SPECS: tuple[FaultSpec, ...] = (
    FaultSpec("feedback-loss", "the four wheels' feedback frames are lost on the way to the "
              "firmware", "FeedbackTimeout one tick after the feedback timeout: zero setpoints "
              "and disable in that tick; the motors brake at their acceleration limit", "rx",
              (_P,), freshness("feedback"),
              reaction_odrive="the drives' heartbeats and encoder estimates are lost: "
              "FeedbackTimeout as on omr (the estimates' timeout is the shorter one)"),
    FaultSpec("wheel-feedback-loss", "one wheel's feedback frames are lost", "as "
              "feedback-loss: FeedbackTimeout one tick after the timeout, zero and disable",
              "rx", (_WHEEL, _P), freshness("feedback"),
              reaction_odrive="one drive's heartbeat and encoder estimates are lost: as "
              "feedback-loss"),
    FaultSpec("pose-loss", "the pose frames (PoseA and PoseB) are lost", "PoseTimeout one tick "
              "after the pose timeout: zero setpoints and disable in that tick", "rx", (_P,),
              freshness("pose")),
    FaultSpec("pose-stuck", "the pose source freezes: mode=values repeats the last sample in "
              "frames that are otherwise valid (counter and CRC move on), mode=frame repeats "
              "the same frame", "values: the wheels say the robot moves, the pose says it does "
              "not: WheelSlip after the slip time (the monitor cannot tell which side is "
              "wrong); shorter, the pose jumps when it thaws: PoseJump if the robot moved more "
              "than the jump margin meanwhile; frame: every frame REPEATED, PoseTimeout after "
              "the pose timeout", "rx",
              (Param("mode", "values", "", "values or frame", choices=("values", "frame")),),
              expect_pose_stuck),
    FaultSpec("pose-jump", "the pose is offset by (dx, dy, dphi) in valid frames: a "
              "localisation that snaps to the wrong place", "every sample further than the "
              "robot can move is rejected and counted (pose_jumps); PoseJump once none has been "
              "accepted for the pose timeout. A jump within the noise margin is taken", "rx",
              (Param("dx", 0.5, "m", "offset in world x", lo=-MAX_JUMP_M, hi=MAX_JUMP_M),
               Param("dy", 0.0, "m", "offset in world y", lo=-MAX_JUMP_M, hi=MAX_JUMP_M),
               Param("dphi", 0.0, "deg", "heading offset", lo=-360.0, hi=360.0)),
              expect_pose_jump),
    FaultSpec("cmd-loss", "the firmware's command frames (setpoints and enable) are lost",
              "the motor controllers stop by themselves after their command timeout (ramp to "
              "zero, disable, latch CmdTimeout); the firmware sees CmdTimeout in the next "
              "feedback: MotorFault", "tx", (_P,), expect_cmd_loss,
              reaction_odrive="every CAN Simple command is lost: each drive's watchdog "
              "expires after its watchdog_timeout (the plant's motor timeout), latches "
              "WATCHDOG_TIMER_EXPIRED and goes IDLE; the firmware sees the error in the next "
              "heartbeat: MotorFault"),
    FaultSpec("cmd-delay", "the firmware's command frames arrive late (a congested gateway); "
              "what is queued when the fault ends arrives at once", "a delay shorter than the "
              "motors' command timeout: sets applied late, no fault; longer: the motors time "
              "out and stop, MotorFault", "tx",
              (Param("delay", 0.05, "s", "how late every frame arrives", lo=0.0, hi=10.0),),
              expect_cmd_delay,
              reaction_odrive="as on omr, the drives' watchdog being the command timeout "
              "(MotorFault from the next heartbeat)"),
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
              expect_cmd_replay,
              reaction_odrive="no counter and no CRC: the drives take each replay after the "
              "genuine frame, from the channel or another node alike, and follow setpoints "
              "lag ticks old: no fault up to 50 ms of lag (unjudged beyond). The firmware "
              "counts another node's frames on its command IDs as rejected, nothing more"),
    FaultSpec("cmd-corrupt", "bits of the firmware's command frames flip after the CRC was "
              "computed (a faulty controller or gateway)", "every corrupted frame rejected by "
              "the motors' CRC check (CRC-8 0x2F finds every 1- to 3-bit error here), never "
              "applied; with every frame corrupted the motors time out: MotorFault", "tx",
              (_P, Param("bits", 1, "bits", "bits flipped per frame", lo=1, hi=64)),
              expect_cmd_corrupt,
              reaction_odrive="no CRC: the drives apply every corrupted setpoint, undetected; "
              "what follows depends on the bit (a sign or exponent bit: the runaway or "
              "stuck-wheel monitor may trip; a low mantissa bit or the torque feed-forward: "
              "nothing): unjudged"),
    FaultSpec("cmd-reorder", "a tick's command frames arrive after the next tick's", "the "
              "older set is out of sequence, rejected and never applied; the motors follow "
              "the newer one, no fault", "tx",
              (Param("p", 1.0, "", "probability that a tick's frames are held back (1 = every "
                     "other tick)", lo=0.0, hi=1.0),),
              expect_cmd_reorder,
              reaction_odrive="no counter: the held set is applied after the newer one, a "
              "tick late; no fault"),
    FaultSpec("garbage", "a node sends random IDs (standard and extended, remote and error "
              "frames) and random payloads at a bus load", "every frame counted and ignored by "
              "the firmware and the motors; no fault. A random frame that happens to be E2E-"
              "valid on one of the firmware's own IDs (1 in 256 of those) is BadFrames", "node",
              (Param("load", 0.2, "", "fraction of the bitrate", lo=0.0, hi=1.0),),
              expect_garbage,
              reaction_odrive="a random frame in a drive's 32 IDs is a command to it (an "
              "Estop, a state request, a random speed; no CRC): chance decides what happens, "
              "unjudged. The firmware counts and ignores what reaches it"),
    FaultSpec("send-error", "send() raises as python-can does on ENOBUFS or bus-off",
              "SendError after monitor.send_error_ticks failing ticks; the disable cannot get "
              "out, so the motors stop by their own command timeout (or by the disable once "
              "the bus is back)", "tx", (_P,), expect_send_error,
              reaction_odrive="as on omr; the drives stop by their watchdog"),
    FaultSpec("bus-silent", "the firmware's link is dead both ways (a cut cable, a controller "
              "that is bus-off): sends succeed and go nowhere, nothing arrives", "the shorter "
              "freshness timeout trips (FeedbackTimeout at the defaults); the motors stop by "
              "their own command timeout", "rx/tx", (), expect_bus_silent,
              reaction_odrive="as on omr; the drives stop by their watchdog"),
    FaultSpec("motor-stuck", "a wheel jams: it stands still at once whatever it is told",
              "MotorFault once the measured speed has stayed below the commanded one by more "
              "than monitor.runaway_tolerance_rad_s for monitor.runaway_time_s (only while it "
              "is commanded faster than the tolerance): zero and disable", "plant", (_WHEEL,),
              expect_motor_stuck),
    FaultSpec("motor-runaway", "a wheel's speed loop runs away toward speed, whatever it is "
              "told; obey_disable=0: its enable input is broken too", "MotorRunaway from the "
              "feedback once it is faster than commanded by the tolerance for the runaway "
              "time: zero and disable; the drive brakes. A drive that ignores disable keeps "
              "turning: only a hardware safe-torque-off stops it", "plant",
              (_WHEEL, Param("speed", 30.0, "rad/s", "target of the runaway, at the wheel "
                             "(clamped to the plant's speed limit)", lo=-100.0, hi=100.0),
               Param("obey_disable", 1, "", "1 = disable still brakes it, 0 = it does not",
                     lo=0, hi=1)),
              expect_motor_runaway),
    FaultSpec("wheel-slip", "a wheel loses part of its grip (a wet patch)", "pose and wheel "
              "odometry disagree by more than monitor.slip_tolerance_m_s for "
              "monitor.slip_time_s: WheelSlip, zero and disable", "plant",
              (_WHEEL, Param("slip", 0.8, "", "fraction of the wheel's surface speed lost "
                             "(the disagreement is about half the surface speed lost: it must "
                             "exceed the tolerance)", lo=0.0, hi=0.95)),
              expect_wheel_slip, default_for_s=2.0),
    FaultSpec("overrun", "a tick takes longer than its period: the loop skips the ticks it "
              "missed and runs the row for now", "a jump up to the shorter freshness timeout "
              "is counted (Fw_Overruns) and tolerated; a longer one is Overrun: zero and "
              "disable (frames that waited during the stall would look fresh)", "loop",
              (Param("late", 0.06, "s", "how late each affected tick ends", lo=0.0, hi=10.0),),
              expect_overrun, default_for_s=0.0),
)

_ODRIVE = ("odrive",)
_ODRIVE_SPECS: tuple[FaultSpec, ...] = (
    FaultSpec("drive-refuses-closed-loop", "an ODrive axis fails its closed-loop entry (a failed "
              "check: calibration, encoder, DC bus) and stays IDLE without an error",
              "at the Start: the firmware arms, repeats the closed-loop request, and refuses "
              "the Start with MotorsNotEnabled after runtime.arming_timeout_s; the robot never "
              "moves. While driving: the axis is in closed loop already, nothing happens",
              "plant", (_WHEEL,), expect_refuse_closed_loop, default_for_s=3.0,
              protocols=_ODRIVE, default_at_s=0.0),
    FaultSpec("drive-error", "an ODrive axis latches an axis error (motor: 0.5 MOTOR_FAILED, "
              "0.6 DRV_FAULT; encoder: 0.5 ENCODER_FAILED, 0.6 MISSING_ESTIMATE) and drops to "
              "IDLE until Clear_Errors", "MotorFault from the drive's next heartbeat (the error "
              "bits named by wheel and node), or earlier from the stuck-wheel monitor: zero "
              "and disable; the erroring wheel brakes at once. The error stays latched after "
              "the fault ends", "plant",
              (_WHEEL, Param("error", "motor", "", "motor or encoder",
                             choices=("motor", "encoder"))),
              expect_drive_error, protocols=_ODRIVE),
    FaultSpec("drive-watchdog", "an ODrive axis's watchdog expires (a watchdog_timeout set too "
              "short for the loop's jitter): WATCHDOG_TIMER_EXPIRED latched, IDLE",
              "as drive-error: MotorFault from the next heartbeat, zero and disable (cmd-loss "
              "ends the same way, a watchdog_timeout after the last setpoint)",
              "plant", (_WHEEL,), expect_drive_error, default_for_s=0.0, protocols=_ODRIVE),
    FaultSpec("heartbeat-silent", "an ODrive stops sending its heartbeat (heartbeat rate 0, a "
              "drive firmware that hangs its CAN task); the encoder estimates go on",
              "MotorFault once that heartbeat lags the newest frame by more than three "
              "heartbeat cycles (the motors no longer count as enabled): zero and disable. "
              "The drive itself would go on following its setpoints", "plant", (_WHEEL,),
              expect_heartbeat_silent, protocols=_ODRIVE),
)

#: Every fault of :data:`_SPECS` applies to CiA 402 drives too (the roles are the drives'
#: COB-IDs: the commands are the RPDOs, SYNC, NMT and the firmware's heartbeat). CANopen PDOs
#: carry no CRC and no counter, so what is replayed, reordered or corrupted is applied.
_ALSO_CIA402 = frozenset(s.name for s in _SPECS)
_ON_CIA402 = {
    "cmd-loss": "the SYNC is lost with the RPDOs, so no TPDO comes: FeedbackTimeout one tick "
                "after the feedback timeout; the disable is lost too, and each drive stops by "
                "itself when its consumer of the firmware's heartbeat times out (EMCY 0x8130)",
    "cmd-delay": "the SYNC waits with the RPDOs, so the TPDOs pause as long: FeedbackTimeout "
                 "when the delay exceeds the feedback timeout",
    "cmd-replay": "no counter and no CRC: each drive applies the replayed RPDO after the "
                  "genuine one, undetected, and follows setpoints lag ticks old: no fault up "
                  "to 50 ms of lag (unjudged beyond); a replayed SYNC makes the drives send "
                  "their TPDOs again, a replayed heartbeat feeds their consumers. The "
                  "firmware ignores another node's frames on the drives' COB-IDs",
    "cmd-corrupt": "no CRC: the drives apply every corrupted RPDO, undetected. A flipped "
                   "controlword bit 0..3 takes the drive out of operation enabled, and its "
                   "next statusword is MotorFault; a flipped target bit alone trips nothing "
                   "for sure. Every frame corrupted for long enough that an enable bit has "
                   "flipped but for one chance in a million (40 ticks at bits=1): MotorFault; "
                   "shorter or intermittent: unjudged",
    "cmd-reorder": "no counter: the held RPDOs are applied after the newer ones, a tick late, "
                   "and the held SYNC's TPDOs arrive with the next ones; no fault",
    "garbage": "a random frame on a drive's RPDO with the mapped length is applied (a random "
               "controlword and target), one on a drive's TPDO, heartbeat or EMCY ID is taken "
               "by the firmware as that drive's (MotorFault, most likely), NMT and SDO "
               "requests act on the drives: chance decides, unjudged. The firmware counts "
               "and ignores every other frame",
}
_SPECS = tuple(dataclasses.replace(s, protocols=(*s.protocols, "cia402"),
                                   reaction_cia402=_ON_CIA402.get(s.name, ""))
               if s.name in _ALSO_CIA402 else s for s in _SPECS)

_CIA402 = ("cia402",)
#: Every motor backend (``[motors] protocol``) a fault may apply to.
BACKENDS = ("omr", "odrive", "cia402")
_CIA402_SPECS: tuple[FaultSpec, ...] = (
    FaultSpec("drive-not-enabled", "a CiA 402 axis never leaves switch on disabled (a failed "
              "enable check: no mains voltage, an open STO input), without a fault",
              "at the Start: the firmware arms, steps the controlword, and refuses the Start "
              "with MotorsNotEnabled after runtime.arming_timeout_s; the robot never moves. "
              "While driving: the axis is enabled already, nothing happens", "plant", (_WHEEL,),
              expect_refuse_closed_loop, default_for_s=3.0, protocols=_CIA402,
              default_at_s=0.0),
    FaultSpec("drive-fault", "a CiA 402 axis faults (fault reaction, then fault: no torque) and "
              "its drive sends an EMCY with the error code", "MotorFault at the next tick (the "
              "EMCY names the node and the code): zero and disable; the faulted wheel brakes "
              "at once. The fault stays latched until a fault reset", "plant",
              (_WHEEL, Param("code", 0x2310, "", "CiA 301 error code (0x2310: continuous "
                             "over-current)", lo=1, hi=0xFFFF)),
              expect_drive_emcy, default_for_s=0.0, protocols=_CIA402),
    FaultSpec("fw-heartbeat-loss", "the firmware's heartbeat does not reach the CiA 402 drives "
              "(its frames lost on the way; setpoints and SYNC go on)", "each drive's "
              "heartbeat consumer times out after cia402_heartbeat_timeout_ms and the drive "
              "faults by itself (0x6007 = 1): no torque, EMCY 0x8130, MotorFault", "tx", (),
              expect_master_heartbeat_lost, protocols=_CIA402),
    FaultSpec("drive-heartbeat-loss", "a CiA 402 drive stops sending its heartbeat (a hung CAN "
              "task); its TPDOs go on", "MotorFault once that heartbeat lags the newest frame "
              "by more than cia402_heartbeat_timeout_ms: zero and disable. The drive itself "
              "would go on following its setpoints", "plant", (_WHEEL,),
              expect_heartbeat_silent, protocols=_CIA402),
    FaultSpec("drive-reset", "a CiA 402 drive resets while running (a brown-out, a watchdog): "
              "boot-up message, pre-operational, its start-up configuration lost",
              "MotorFault at the next tick (the boot-up message), latched until the firmware "
              "restarts: zero and disable; the reset drive's wheels have no torque and brake",
              "plant", (_WHEEL,), expect_drive_reset, default_for_s=0.0, protocols=_CIA402),
)

#: Every fault that applies to both motor backends, by name, in ``--list-faults`` order.
REGISTRY: dict[str, FaultSpec] = {s.name: s for s in _SPECS}
#: Every fault by name: :data:`REGISTRY` and the ones of one backend only.
CATALOGUE: dict[str, FaultSpec] = {s.name: s for s in (*_SPECS, *_ODRIVE_SPECS,
                                                        *_CIA402_SPECS)}


def applicable(protocol: str) -> dict[str, FaultSpec]:
    """The faults that apply to motor backend ``protocol``, by name."""
    return {n: s for n, s in CATALOGUE.items() if protocol in s.protocols}


def format_value(v: Any) -> str:
    """A parameter value as ``--list-faults`` and :meth:`Injection.canonical` print it."""
    return f"{v:g}" if isinstance(v, float) else str(v)


def describe_faults() -> str:
    """The ``--list-faults`` text: every fault, its parameters and what should happen."""
    lines = [(f"faults for {FLAG} NAME[:at=S,for=S,KEY=VALUE,...] (repeatable; times in "
              f"simulated seconds from the start of the run; for=0 is one tick):"), ""]
    for spec in CATALOGUE.values():
        params = [f"at={spec.default_at_s:g} s", f"for={spec.default_for_s:g} s"]
        for p in spec.params:
            unit = f" {p.unit}" if p.unit else ""
            params.append(f"{p.name}={format_value(p.default)}{unit}")
        only = (f"  ({', '.join(spec.protocols)} only)" if len(spec.protocols) < len(BACKENDS)
                else "")
        lines.append(f"{spec.name}  [{spec.where}]  {'  '.join(params)}{only}")
        lines.append(f"    what:     {spec.summary}")
        lines.extend(f"    {p.name + ':':<9} {p.doc}" for p in spec.params)
        lines.append(f"    expected: {spec.reaction}")
        if spec.reaction_odrive:
            lines.append(f"    on odrive: {spec.reaction_odrive}")
        if spec.reaction_cia402:
            lines.append(f"    on cia402: {spec.reaction_cia402}")
        lines.append("")
    return "\n".join(lines)
