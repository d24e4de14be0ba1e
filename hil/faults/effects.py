"""The run-time effects of the faults: what each one does to frames, the node or the plant."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from hil.angles import wrap_angle_rad
from hil.cia402.plant_side import Cia402Emulator
from hil.codec import FrameCodec
from hil.emulator import NS_PER_S
from hil.faults.bus import FaultBus, InjectorNode
from hil.faults.parse import Injection
from hil.faults.roles import FrameRoles, roles_of
from hil.odrive.emulator import AnyEmulator, OdriveEmulator
from hil.odrive.frames import DRIVE_ERRORS
from omr_fw.protocol.busload import frame_bits_worst_case


@dataclass
class Env:
    """What effects act on: the emulator, the DBC, the frame IDs by role (its backend's), timing."""

    emulator: AnyEmulator
    db: Any
    period_ns: int
    bitrate: int
    seed: int
    fault_bus: FaultBus
    node: InjectorNode | None = None
    roles: FrameRoles = field(init=False)
    pose_ids: frozenset[int] = field(init=False)
    feedback_ids: tuple[frozenset[int], ...] = field(init=False)
    command_ids: frozenset[int] = field(init=False)

    def __post_init__(self) -> None:
        """IDs by role from the emulator's backend (:func:`hil.faults.roles.roles_of`)."""
        self.roles = roles = roles_of(self.emulator, self.db)
        self.pose_ids = roles.pose_ids
        self.feedback_ids = roles.feedback_ids
        self.command_ids = roles.command_ids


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
        if nbits == 0:
            return msg          # nothing to flip (0.5's Clear_Errors has no payload)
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


class _Odrive(Effect):
    """A fault of an ODrive drive itself: acts through the ODrive emulator's hooks."""

    def __init__(self, inj: Injection, env: Env, index: int) -> None:
        super().__init__(inj, env, index)
        emu = env.emulator
        if not isinstance(emu, OdriveEmulator):
            raise TypeError(f"{inj.name} acts on ODrive drives only")
        self.odrive = emu
        self.wheel = int(inj.params["wheel"])


class _RefuseClosedLoop(_Odrive):
    def start(self) -> None:
        self.odrive.refuse_closed_loop(self.wheel, refuse=True)

    def stop(self) -> None:
        self.odrive.refuse_closed_loop(self.wheel, refuse=False)


class _DriveError(_Odrive):
    def start(self) -> None:
        firmware = self.odrive.settings.firmware
        self.odrive.latch_error(self.wheel, DRIVE_ERRORS[str(self.inj.params["error"])][firmware])


class _WatchdogExpiry(_Odrive):
    def start(self) -> None:
        self.odrive.expire_watchdog(self.wheel)


class _HeartbeatSilent(_Odrive):
    def start(self) -> None:
        self.odrive.mute_heartbeat(self.wheel, muted=True)

    def stop(self) -> None:
        self.odrive.mute_heartbeat(self.wheel, muted=False)


class _Cia402(Effect):
    """A fault of a CiA 402 drive itself: acts through the CiA 402 emulator's hooks."""

    def __init__(self, inj: Injection, env: Env, index: int) -> None:
        super().__init__(inj, env, index)
        emu = env.emulator
        if not isinstance(emu, Cia402Emulator):
            raise TypeError(f"{inj.name} acts on CiA 402 drives only")
        self.cia402 = emu
        self.wheel = int(inj.params["wheel"])


class _NotEnabled(_Cia402):
    def start(self) -> None:
        self.cia402.refuse_enable(self.wheel, refuse=True)

    def stop(self) -> None:
        self.cia402.refuse_enable(self.wheel, refuse=False)


class _Cia402Fault(_Cia402):
    def start(self) -> None:
        self.cia402.drive_fault(self.wheel, int(self.inj.params["code"]))


class _Cia402HeartbeatLoss(_Cia402):
    def start(self) -> None:
        self.cia402.mute_heartbeat(self.wheel, muted=True)

    def stop(self) -> None:
        self.cia402.mute_heartbeat(self.wheel, muted=False)


class _Cia402Reset(_Cia402):
    def start(self) -> None:
        self.cia402.reset_drive(self.wheel)


class _DropFirmwareHeartbeat(Effect):
    """The firmware's CiA 402 heartbeat is lost on the way to the drives."""

    tx = True

    def on_tx(self, msg: can.Message) -> can.Message | None:
        if msg.arbitration_id == self.env.roles.firmware_heartbeat_id and self.hit():
            self.fb.tx_dropped += 1
            return None
        return msg


def make_effect(inj: Injection, env: Env, index: int) -> Effect:
    """The run-time effect of one injection."""
    name = inj.name
    if name == "feedback-loss":
        return _DropRx(inj, env, index, frozenset().union(*env.feedback_ids))
    if name == "wheel-feedback-loss":
        return _DropRx(inj, env, index, env.feedback_ids[int(inj.params["wheel"]) - 1])
    if name == "pose-loss":
        return _DropRx(inj, env, index, env.pose_ids)
    simple: dict[str, type[Effect]] = {
        "pose-stuck": _PoseStuck, "pose-jump": _PoseJump, "cmd-loss": _DropTx,
        "cmd-delay": _DelayTx, "cmd-replay": _Replay, "cmd-corrupt": _CorruptTx,
        "cmd-reorder": _ReorderTx, "garbage": _Garbage, "send-error": _SendError,
        "bus-silent": _BusSilent, "motor-stuck": _MotorStuck, "motor-runaway": _MotorRunaway,
        "wheel-slip": _WheelSlip, "overrun": _Overrun,
        "drive-refuses-closed-loop": _RefuseClosedLoop, "drive-error": _DriveError,
        "drive-watchdog": _WatchdogExpiry, "heartbeat-silent": _HeartbeatSilent,
        "drive-not-enabled": _NotEnabled, "drive-fault": _Cia402Fault,
        "fw-heartbeat-loss": _DropFirmwareHeartbeat, "drive-heartbeat-loss": _Cia402HeartbeatLoss,
        "drive-reset": _Cia402Reset}
    return simple[name](inj, env, index)
