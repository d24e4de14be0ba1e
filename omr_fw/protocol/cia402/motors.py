"""The CANopen CiA 402 backend of the motor link: profile velocity mode over PDOs.

This is the ``cia402`` backend of :class:`omr_fw.protocol.motor_link.MotorLink`. The drives are
configured once at start-up (:mod:`omr_fw.protocol.cia402.startup`); per tick this link sends
every drive's RPDOs (controlword and target velocity) and then one SYNC, on which every drive
sends its TPDOs (statusword, velocity actual, position actual), read at the next tick. The PDO
layouts per profile are in :mod:`omr_fw.protocol.cia402.profiles`; the frames are packed by
precompiled ``struct`` packers into preallocated buffers (``canopen``'s PDO objects cost far
more per tick: ``python bench/cia402_pdo.py``).

Arming: the controlword of every tick steps each drive one transition towards operation enabled
(:func:`~omr_fw.protocol.cia402.states.controlword_towards`), by the statusword last received;
the loop's arming timeout judges when a drive never gets there (:meth:`describe_not_enabled`
names it). Disarming sends disable voltage (an E-stop: quick stop) with velocity 0 at once, and
every tick after. Reset sends a fault reset (bit 7) in a frame of its own after the tick's
controlword without it: the rising edge the standard asks for.

Heartbeats: the firmware's own (0x700 + ``[motors] cia402_master_node_id``, state operational)
goes with every arm or disarm, which the loop repeats at :attr:`arm_cycle_s` = the heartbeat
period; each drive consumes it and faults when it stops. Each drive's heartbeat must say
operational and be no older than the heartbeat timeout behind the newest frame this link took;
a boot-up message (a drive that reset, and lost its start-up configuration) latches until this
firmware restarts. An EMCY with a non-zero error code is a fault of that drive until an EMCY
"error reset" (code 0) or Reset.

Units: per wheel one factor to drive velocity units and one back
(:mod:`omr_fw.protocol.cia402.units`): ``[motors] cia402_velocity_unit`` for generic drives,
r/min out and 0.1 r/min in for the ZLAC8015D. Positions (0x6064, the drive's counts) wrap to
24 bits as the own protocol's ``W<n>_Position``.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

try:    # the cia402 extra: without it the backend is unavailable, by name (motor_link_class)
    import canopen  # noqa: F401  (the drives' start-up configures them through it)
except ImportError as exc:
    raise ImportError(f"{exc}: pip install 'omr-fw[cia402]'") from None

from omr_fw.errors import ConfigError
from omr_fw.protocol.cia402 import cob
from omr_fw.protocol.cia402.profiles import GENERIC, PROFILE_OF, Pdo, Profile
from omr_fw.protocol.cia402.startup import DriveSetup, configure_drives
from omr_fw.protocol.cia402.states import (
    CW_DISABLE_VOLTAGE,
    CW_FAULT_RESET,
    CW_QUICK_STOP,
    TOWARDS_ENABLED,
    DriveState,
    state_of,
)
from omr_fw.protocol.cia402.units import to_units, units_per_rpm, wheel_factors
from omr_fw.protocol.e2e import RxStatus
from omr_fw.protocol.frame_buffer import FrameBuffer
from omr_fw.protocol.motor_link import Traffic

Frame = tuple[int, bytearray]

_RX_OK = RxStatus.OK
_RX_UNKNOWN_ID = RxStatus.UNKNOWN_ID
_RX_BAD_LENGTH = RxStatus.BAD_LENGTH
_POSITION_MOD = 1 << 24
_POSITION_HALF = 1 << 23
_OE = int(DriveState.OPERATION_ENABLED)
_FAULTS = frozenset((int(DriveState.FAULT), int(DriveState.FAULT_REACTION_ACTIVE)))
#: Progress towards operation enabled: the less advanced axis of a two-axis node leads.
_RANK = {int(DriveState.SWITCH_ON_DISABLED): 1, int(DriveState.READY_TO_SWITCH_ON): 2,
         int(DriveState.SWITCHED_ON): 3, int(DriveState.OPERATION_ENABLED): 4}
_ENABLE, _DISABLE, _QUICK_STOP = 0, 1, 2
_NO_RESIDUAL = (0.0, 0.0, 0.0, 0.0)
# Receive kinds.
_STATUS_VEL, _POSITION, _STATUS32, _VEL2, _POS2, _HEARTBEAT, _EMCY = range(7)
_EMCY_FMT = struct.Struct("<HB5x")
_STATE_NAMES = {s.value: s.name.lower().replace("_", " ") for s in DriveState}
_HB_NAMES = {cob.HB_BOOT_UP: "boot-up", cob.HB_STOPPED: "stopped",
             cob.HB_OPERATIONAL: "operational", cob.HB_PRE_OPERATIONAL: "pre-operational"}
#: The firmware's own frames that only the own motor protocol puts on the bus.
_OMR_MOTOR_FRAMES = ("MotorEnable", "MotorCmdA", "MotorCmdB", "WheelFb1", "WheelFb2",
                     "WheelFb3", "WheelFb4")


@dataclass(frozen=True)
class CobMessage:
    """One CANopen frame this link receives (the inbox checks IDs against :class:`CobTable`)."""

    name: str
    frame_id: int
    length: int
    is_extended_frame: bool = False


@dataclass(frozen=True)
class CobTable:
    """The frames of this link, in the shape of a DBC's message list."""

    messages: tuple[CobMessage, ...]


@dataclass
class _Drive:
    node_id: int
    profile: Profile
    wheels: tuple[int, ...]
    target: Frame
    control: Frame
    target_pack: Any
    control_pack: Any


def _pdo_frame(pdo: Pdo, cob_id: int) -> tuple[Frame, Any]:
    return (cob_id, FrameBuffer(pdo.length)), struct.Struct(pdo.fmt).pack_into


class Cia402MotorLink:
    """RPDOs and SYNC out, TPDOs, heartbeats and EMCY in, for the drives of four wheels.

    Feedback per wheel index: :attr:`speed_rad_s`, :attr:`position_counts`, :attr:`status`
    (the axis's statusword), :attr:`rx_tick` (the velocity's TPDO), -1 = never. Per drive
    (:attr:`node_ids` order): :attr:`nmt_state`, :attr:`heartbeat_tick`, :attr:`emcy_code`,
    :attr:`rebooted`.
    """

    def __init__(self, *, node_ids: Sequence[int], profiles: Sequence[str],
                 gear_ratios: Sequence[float], directions: Sequence[int], period_s: float,
                 velocity_unit: str = "rpm", user_units_per_rpm: float = 1.0,
                 master_node_id: int = 127, heartbeat_ms: int = 100,
                 heartbeat_timeout_ms: int = 300, profile_accel: int = 0,
                 sdo_timeout_ms: int = 300) -> None:
        """The drives of wheels 1..4 by node ID and profile (see ``[motors] cia402_*``)."""
        from omr_fw.config import check_cia402_drives  # noqa: PLC0415 (import cycle)

        if len(node_ids) != 4 or len(profiles) != 4:
            raise ConfigError(f"four wheels' node IDs and profiles needed, got "
                              f"{list(node_ids)} and {list(profiles)}", "motors.cia402_node_ids")
        check_cia402_drives(tuple(node_ids), tuple(profiles), master_node_id)
        configured = units_per_rpm(velocity_unit, user_units_per_rpm)
        fixed = [PROFILE_OF[p].fixed_units or (configured, configured) for p in profiles]
        out_per_rpm = [f[0] for f in fixed]
        in_per_rpm = [f[1] for f in fixed]
        self._out_scale = tuple(wheel_factors(u, [g], [d])[0] for u, g, d in
                                zip(out_per_rpm, gear_ratios, directions, strict=True))
        self._in_scale = tuple(1.0 / wheel_factors(u, [g], [d])[0] for u, g, d in
                               zip(in_per_rpm, gear_ratios, directions, strict=True))

        self._drives: list[_Drive] = []
        for n in dict.fromkeys(node_ids):
            profile = PROFILE_OF[profiles[list(node_ids).index(n)]]
            wheels = tuple(i for i, m in enumerate(node_ids) if m == n)
            target, tpack = _pdo_frame(profile.target_rpdo,
                                       cob.rpdo_id(profile.target_rpdo.number, n))
            if profile.control_rpdo == profile.target_rpdo:
                control, cpack = target, tpack
            else:
                control, cpack = _pdo_frame(profile.control_rpdo,
                                            cob.rpdo_id(profile.control_rpdo.number, n))
            self._drives.append(_Drive(n, profile, wheels, target, control, tpack, cpack))
        drives = self._drives
        self.node_ids: tuple[int, ...] = tuple(d.node_id for d in drives)
        self._wheel_node = tuple(node_ids)
        #: What :func:`~omr_fw.protocol.cia402.startup.configure_drives` writes at start-up.
        self.setups: tuple[DriveSetup, ...] = tuple(
            DriveSetup(node_id=d.node_id, profile=d.profile.name, profile_accel=profile_accel,
                       master_node_id=master_node_id, heartbeat_ms=heartbeat_ms,
                       heartbeat_timeout_ms=heartbeat_timeout_ms) for d in drives)

        sync: Frame = (cob.SYNC_ID, FrameBuffer(0))
        rpdos: list[Frame] = []
        for d in drives:
            rpdos.append(d.target)
            if d.control is not d.target:
                rpdos.append(d.control)
        self._tick_frames: tuple[Frame, ...] = (*rpdos, sync)
        self._heartbeat: Frame = (cob.HEARTBEAT_BASE + master_node_id,
                                  FrameBuffer([cob.HB_OPERATIONAL]))
        self._disarm = self._fixed_frames(CW_DISABLE_VOLTAGE)
        self._disarm_estop = self._fixed_frames(CW_QUICK_STOP)
        self._reset = self._fixed_frames(CW_FAULT_RESET)
        self._arm = (self._heartbeat,)
        self._mode = _DISABLE
        #: Per wheel: the rounding error of its last target [drive units] (:meth:`_target`).
        self._residual: list[float] = list(_NO_RESIDUAL)

        self.tx_frame_ids: tuple[int, ...] = tuple(f[0] for f in (*self._tick_frames,
                                                                   self._heartbeat))
        self.tx_lengths: dict[int, int] = {f[0]: len(f[1]) for f in (*self._tick_frames,
                                                                       self._heartbeat)}
        self.per_tick_messages: tuple[str, ...] = (
            *(f"RPDO{d.profile.target_rpdo.number}_{d.node_id}" for d in drives),
            *(f"RPDO{d.profile.control_rpdo.number}_{d.node_id}" for d in drives
              if d.control is not d.target), "SYNC")

        messages: list[CobMessage] = []
        self._route: dict[int, tuple[int, int, Any, int]] = {}
        kinds = {GENERIC: ((_STATUS_VEL, "status_tpdo"), (_POSITION, "position_tpdo")),
                 "zlac8015d": ((_STATUS32, "status_tpdo"), (_VEL2, "velocity_tpdo"),
                               (_POS2, "position_tpdo"))}
        for j, d in enumerate(drives):
            for kind, attr in kinds[d.profile.name]:
                pdo: Pdo = getattr(d.profile, attr)
                fid = cob.tpdo_id(pdo.number, d.node_id)
                self._route[fid] = (j, kind, struct.Struct(pdo.fmt).unpack_from, pdo.length)
                messages.append(CobMessage(f"TPDO{pdo.number}_{d.node_id}", fid, pdo.length))
            hb = cob.HEARTBEAT_BASE + d.node_id
            em = cob.EMCY_BASE + d.node_id
            self._route[hb] = (j, _HEARTBEAT, None, 1)
            self._route[em] = (j, _EMCY, _EMCY_FMT.unpack_from, 8)
            messages += [CobMessage(f"Heartbeat_{d.node_id}", hb, 1),
                         CobMessage(f"EMCY_{d.node_id}", em, 8)]
        #: The frames this link receives (the inbox checks the IDs against it).
        self.dbc = CobTable(tuple(messages))
        self.frame_ids: tuple[int, ...] = tuple(m.frame_id for m in messages)

        hb_s = heartbeat_ms / 1000.0
        per_tick = [Traffic("SYNC", 0, 1, None)]
        for d in drives:
            per_tick += [Traffic(f"RPDO{p.number}", p.length, 1, None) for p in d.profile.rpdos]
            per_tick += [Traffic(f"TPDO{p.number}", p.length, 1, None) for p in d.profile.tpdos]
        self._traffic = (*per_tick, Traffic("Heartbeat", 1, len(drives) + 1, hb_s))
        #: How long the start-up waits for each SDO answer [ms].
        self.sdo_timeout_ms = sdo_timeout_ms
        #: The loop repeats the last arm or disarm (with the heartbeat) at the heartbeat period.
        self.arm_cycle_s: float | None = hb_s
        #: Ticks a drive's heartbeat may lag the newest accepted frame before it is lost.
        self.heartbeat_limit_ticks = max(1, math.ceil(heartbeat_timeout_ms / 1000.0 / period_s
                                                      - 1e-9))

        self.speed_rad_s: list[float] = [0.0, 0.0, 0.0, 0.0]
        self.position_counts: list[int] = [0, 0, 0, 0]
        self.status: list[int] = [0, 0, 0, 0]
        self.rx_tick: list[int] = [-1, -1, -1, -1]
        self._state: list[int] = [int(DriveState.UNKNOWN)] * 4
        nd = len(drives)
        self.nmt_state: list[int] = [-1] * nd
        self.heartbeat_tick: list[int] = [-1] * nd
        self.emcy_code: list[int] = [0] * nd
        self.emcy_register: list[int] = [0] * nd
        self.rebooted: list[bool] = [False] * nd
        self._newest_tick = -1

    def _fixed_frames(self, cw: int) -> tuple[Frame, ...]:
        """Every drive's RPDOs with controlword ``cw`` and velocity 0, then the heartbeat."""
        frames: list[Frame] = []
        for d in self._drives:
            zero = FrameBuffer(d.profile.target_rpdo.length)
            if d.control is d.target:
                struct.pack_into(d.profile.target_rpdo.fmt, zero, 0, cw, 0)
                frames.append((d.target[0], zero))
                continue
            struct.pack_into(d.profile.target_rpdo.fmt, zero, 0, 0, 0)
            ctrl = FrameBuffer(d.profile.control_rpdo.length)
            struct.pack_into(d.profile.control_rpdo.fmt, ctrl, 0, cw)
            frames += [(d.target[0], zero), (d.control[0], ctrl)]
        return (*frames, self._heartbeat)

    @classmethod
    def from_config(cls, cfg: Any, own_db: Any = None) -> Cia402MotorLink:
        """The link ``cfg`` describes (``[motors] cia402_*``, ``[wheels]``, the loop rate).

        ``own_db``: the DBC of the firmware's own frames sharing the bus; a COB-ID of a drive
        or of this firmware's heartbeat on one of them is a ConfigError.
        """
        m = cfg.motors
        wheels = cfg.wheels.as_tuple()
        link = cls(node_ids=m.cia402_node_ids, profiles=m.cia402_profiles,
                   gear_ratios=[w.gear_ratio for w in wheels],
                   directions=[w.direction for w in wheels], period_s=cfg.period_s,
                   velocity_unit=m.cia402_velocity_unit,
                   user_units_per_rpm=m.cia402_units_per_rpm,
                   master_node_id=m.cia402_master_node_id, heartbeat_ms=m.cia402_heartbeat_ms,
                   heartbeat_timeout_ms=m.cia402_heartbeat_timeout_ms,
                   profile_accel=m.cia402_profile_accel, sdo_timeout_ms=m.cia402_sdo_timeout_ms)
        if own_db is not None:
            link.check_own_frames({msg.frame_id: msg.name for msg in own_db.messages
                                   if msg.name not in _OMR_MOTOR_FRAMES})
        return link

    def start_up(self, bus: Any) -> None:
        """Configure every drive on ``bus`` by SDO and start it (before the loop's first tick).

        Raises :class:`~omr_fw.protocol.cia402.startup.DriveSetupError` naming the drive.
        """
        configure_drives(bus, self.setups, response_timeout_s=self.sdo_timeout_ms / 1000.0)

    def check_own_frames(self, own_ids: dict[int, str]) -> None:
        """ConfigError when a COB-ID this link uses is one of the firmware's own frames.

        The IDs in use: NMT, SYNC, this firmware's heartbeat, and per drive its SDO pair, EMCY,
        heartbeat and the PDOs its profile maps. A drive's other PDOs are turned off at start-up
        before NMT start, and no PDO is processed in pre-operational (CiA 301), so their
        default IDs never reach a drive in operation.
        """
        taken = {cob.NMT_ID: "NMT", cob.SYNC_ID: "SYNC",
                 self._heartbeat[0]: "this firmware's heartbeat"}
        for d in self._drives:
            n = d.node_id
            used = {f"RPDO{p.number}" for p in d.profile.rpdos}
            used |= {f"TPDO{p.number}" for p in d.profile.tpdos}
            taken.update({fid: f"node {n}'s {name}" for fid, name in cob.node_cob_ids(n).items()
                          if name in used or "PDO" not in name})
        for fid, name in sorted(own_ids.items()):
            if fid in taken:
                raise ConfigError(f"0x{fid:03X} is {taken[fid]} and this firmware's {name}; "
                                  "choose other node IDs", "motors.cia402_node_ids")

    # -- tx -------------------------------------------------------------------------------

    @property
    def frames_per_tick(self) -> int:
        """Every drive's RPDOs and one SYNC."""
        return len(self._tick_frames)

    def _controlword(self, d: _Drive) -> int:
        mode = self._mode
        if mode == _QUICK_STOP:
            return CW_QUICK_STOP
        if mode == _DISABLE:
            return CW_DISABLE_VOLTAGE
        st = self._state
        w = d.wheels
        a = st[w[0]]
        if len(w) == 1:
            return TOWARDS_ENABLED[a]
        b = st[w[1]]
        if a == b or _RANK.get(b, 0) > _RANK.get(a, 0) > 0:
            return TOWARDS_ENABLED[a]
        if _RANK.get(a, 0) > _RANK.get(b, 0) > 0:
            return TOWARDS_ENABLED[b]
        return CW_DISABLE_VOLTAGE        # one axis in fault, quick stop or not ready

    def _target(self, i: int, w_rad_s: float) -> int:
        """Wheel ``i``'s target in drive units, its rounding error carried to the next tick.

        A drive unit can be coarse (the ZLAC8015D's whole r/min is 0.105 rad/s at a 1:1
        wheel), and a slowly changing speed rounds the same way for many ticks: the wheel
        then drifts by up to half a unit for as long, which the paper's path shows as heading
        error. Adding the last rounding error before rounding (first-order error feedback)
        keeps the sum of the targets within one unit of the sum of the exact speeds, so the
        wheel's angle follows the command; the drive's speed loop filters the one-unit
        alternation. A saturated or non-finite value carries nothing over.
        """
        x = w_rad_s * self._out_scale[i] + self._residual[i]
        q = to_units(x, 1.0)
        r = x - q
        self._residual[i] = r if -1.0 < r < 1.0 else 0.0
        return q

    def setpoint_frames(self, w_rad_s: Sequence[float]) -> tuple[Frame, ...]:
        """Every drive's RPDOs (controlword, target velocity in its units), then SYNC."""
        target = self._target
        for d in self._drives:
            w = d.wheels
            cw = self._controlword(d)
            if d.control is d.target:
                i = w[0]
                d.target_pack(d.target[1], 0, cw, target(i, w_rad_s[i]))
            else:
                i, j = w[0], w[1]
                d.target_pack(d.target[1], 0, target(i, w_rad_s[i]), target(j, w_rad_s[j]))
                d.control_pack(d.control[1], 0, cw)
        return self._tick_frames

    def arm_frames(self, *, clear_fault: bool = False) -> tuple[Frame, ...]:
        """The heartbeat; the tick's controlwords step the drives towards operation enabled.

        ``clear_fault``: a fault reset with velocity 0 to every drive first (the tick's
        controlword before it had bit 7 clear: a rising edge).
        """
        if self._mode != _ENABLE:
            self._residual[:] = _NO_RESIDUAL
        self._mode = _ENABLE
        if clear_fault:
            self._clear_latched()
            return self._reset
        return self._arm

    def disarm_frames(self, *, clear_fault: bool = False,
                      estop: bool = False) -> tuple[Frame, ...]:
        """Disable voltage (``estop``: quick stop) with velocity 0 to every drive, heartbeat.

        ``clear_fault`` sends the fault reset instead; the drives stay disabled after it.
        """
        self._mode = _QUICK_STOP if estop else _DISABLE
        self._residual[:] = _NO_RESIDUAL          # nothing to carry into the next enable
        if clear_fault:
            self._clear_latched()
            return self._reset
        return self._disarm_estop if estop else self._disarm

    def _clear_latched(self) -> None:
        for j in range(len(self._drives)):
            self.emcy_code[j] = 0
            self.emcy_register[j] = 0

    # -- rx -------------------------------------------------------------------------------

    def accept(self, frame_id: int, data: bytes | bytearray | memoryview, tick: int) -> int:
        """Take one TPDO, heartbeat or EMCY frame; returns an RxStatus (BAD_LENGTH on size)."""
        route = self._route.get(frame_id)
        if route is None:
            return _RX_UNKNOWN_ID
        j, kind, unpack, length = route
        if len(data) != length:
            return _RX_BAD_LENGTH
        wheels = self._drives[j].wheels
        if kind == _STATUS_VEL:
            sw, vel = unpack(data)
            w = wheels[0]
            self.status[w] = sw
            self._state[w] = state_of(sw)
            self.speed_rad_s[w] = vel * self._in_scale[w]
            self.rx_tick[w] = tick
        elif kind == _VEL2:
            v0, v1 = unpack(data)
            a, b = wheels
            self.speed_rad_s[a] = v0 * self._in_scale[a]
            self.speed_rad_s[b] = v1 * self._in_scale[b]
            self.rx_tick[a] = self.rx_tick[b] = tick
        elif kind == _STATUS32:
            (sw32,) = unpack(data)
            a, b = wheels
            self.status[a] = sw32 & 0xFFFF
            self.status[b] = sw32 >> 16
            self._state[a] = state_of(sw32)
            self._state[b] = state_of(sw32 >> 16)
        elif kind == _POSITION:
            (p,) = unpack(data)
            self.position_counts[wheels[0]] = _wrap24(p)
        elif kind == _POS2:
            p0, p1 = unpack(data)
            self.position_counts[wheels[0]] = _wrap24(p0)
            self.position_counts[wheels[1]] = _wrap24(p1)
        elif kind == _HEARTBEAT:
            state = data[0] & 0x7F          # bit 7 is the toggle bit of node guarding
            self.nmt_state[j] = state
            self.heartbeat_tick[j] = tick
            if state == cob.HB_BOOT_UP and self._newest_tick >= 0:
                self.rebooted[j] = True
        else:
            code, register = unpack(data)
            self.emcy_code[j] = code
            self.emcy_register[j] = register
        self._newest_tick = max(self._newest_tick, tick)
        return _RX_OK

    def heartbeats_fresh(self) -> bool:
        """Every drive's heartbeat arrived, none more than the limit behind the newest frame."""
        oldest = min(self.heartbeat_tick)
        return oldest >= 0 and self._newest_tick - oldest <= self.heartbeat_limit_ticks

    def motors_enabled(self) -> bool:
        """Every axis in operation enabled, every drive operational, fresh, without an EMCY."""
        st = self._state
        if not (st[0] == _OE and st[1] == _OE and st[2] == _OE and st[3] == _OE):
            return False
        op = cob.HB_OPERATIONAL
        for j in range(len(self._drives)):
            if self.nmt_state[j] != op or self.emcy_code[j] or self.rebooted[j]:
                return False
        return self.heartbeats_fresh()

    def motors_faulted(self) -> bool:
        """Some axis in fault (or its reaction), some drive with an EMCY or reset since."""
        return (any(s in _FAULTS for s in self._state) or any(self.emcy_code)
                or any(self.rebooted))

    def bus_traffic(self) -> tuple[Traffic, ...]:
        """SYNC, every drive's RPDOs and TPDOs each tick; the heartbeats at their period."""
        return self._traffic

    def _wheels_of(self, j: int) -> str:
        return ", ".join(str(w + 1) for w in self._drives[j].wheels)

    def describe_fault(self) -> str:
        """Which drives report a fault: node, wheels, EMCY error code, axis states.

        When none does, why the motors are not enabled (:meth:`describe_not_enabled`).
        """
        parts = []
        for j, d in enumerate(self._drives):
            why = []
            if self.emcy_code[j]:
                why.append(f"EMCY error code 0x{self.emcy_code[j]:04X} (register "
                           f"0x{self.emcy_register[j]:02X})")
            if self.rebooted[j]:
                why.append("reset (boot-up) while running: its start-up configuration is lost")
            why += [f"wheel {w + 1} {_STATE_NAMES[self._state[w]]}" for w in d.wheels
                    if self._state[w] in _FAULTS]
            if why:
                parts.append(f"node {d.node_id} (wheel {self._wheels_of(j)}): {', '.join(why)}")
        if parts:
            return "; ".join(parts)
        # The loop's own judgement (an axis that left operation enabled while driving, a drive
        # heartbeat that says it is not operational): say which drive is in which state.
        return f"no drive reports a fault ({self.describe_not_enabled()})"

    def describe_not_enabled(self) -> str:
        """Why the motors are not enabled, by drive: the arming timeout's named reason."""
        parts = []
        for j, d in enumerate(self._drives):
            why = [f"wheel {w + 1} {_STATE_NAMES[self._state[w]]}" for w in d.wheels
                   if self._state[w] != _OE]
            if self.heartbeat_tick[j] < 0:
                why.append("no heartbeat")
            elif self.nmt_state[j] != cob.HB_OPERATIONAL:
                why.append(f"NMT {_HB_NAMES.get(self.nmt_state[j], hex(self.nmt_state[j]))}")
            elif self._newest_tick - self.heartbeat_tick[j] > self.heartbeat_limit_ticks:
                why.append("heartbeat lost")
            if self.emcy_code[j] or self.rebooted[j]:
                why.append("faulted")
            if why:
                parts.append(f"node {d.node_id}: {', '.join(why)}")
        return "; ".join(parts) if parts else "every drive in operation enabled"


def _wrap24(p: int) -> int:
    c = p % _POSITION_MOD
    return c - _POSITION_MOD if c >= _POSITION_HALF else c
