"""The ODrive CAN Simple backend of the motor link: four ODrive axes, one node ID per wheel.

This is the ``odrive`` backend of :class:`omr_fw.protocol.motor_link.MotorLink`. Per wheel n
(index n-1) it sends ``Set_Input_Vel`` to node ``[motors] node_ids[n-1]`` every tick and takes
that node's ``Heartbeat`` (axis error, axis state) and ``Get_Encoder_Estimates`` (position,
velocity) back; the layouts come from the shipped DBC of ``[motors] odrive_firmware``
(:mod:`omr_fw.protocol.odrive.layout`).

Units: an ODrive speaks the motor's turns and turns/s, this firmware the wheel's rad/s (positive
drives the robot forward), so the conversion through ``[wheels.wN] gear_ratio`` and
``direction`` happens here: ``turns/s = rad/s · gear · direction / 2π`` out, the inverse in.
Positions become motor-shaft encoder counts (``robot.encoder_counts_per_rev``), wrapped to 24 bits
as the own protocol's ``W<n>_Position``.

Arming is ``Set_Controller_Mode`` (velocity control, the configured input mode) and
``Set_Axis_State`` closed loop, once per change; the loop repeats the arm at :attr:`arm_cycle_s`,
and a repeat asks for closed loop only on the nodes whose heartbeat shows neither closed loop
nor an error (on firmware 0.5 a state request leaves the state the axis is in, so asking an axis
in closed loop again would drop it out for a moment). Disarming is ``Set_Input_Vel`` 0, then
``Set_Axis_State`` idle; ``clear_fault`` puts ``Clear_Errors`` first, an E-stop ``Estop``.
The motors are enabled when every heartbeat shows closed loop without an axis error and none
is older than :data:`HEARTBEAT_TIMEOUT_CYCLES` heartbeat cycles behind the newest frame this
link accepted (when every frame stops, the loop's feedback timeout judges, by :attr:`rx_tick`).

There is no CRC or counter on this protocol: a frame is checked for its length and for finite
values only. The loop's own monitors (feedback freshness, runaway, stuck wheel, slip) and the
drive's watchdog (``watchdog_timeout``, which latches an axis error and drops to idle) are what
remains; see SECURITY.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from omr_fw.errors import ConfigError, ProtocolError
from omr_fw.protocol.e2e import RxStatus
from omr_fw.protocol.frame_buffer import FrameBuffer
from omr_fw.protocol.motor_link import Traffic, WheelReport
from omr_fw.protocol.odrive.dbc_source import CMD_BITS
from omr_fw.protocol.odrive.layout import Layout, load_odrive_dbc, node_layout

Frame = tuple[int, bytearray]

#: Axis states and controller modes of CAN Simple (the same numbers on 0.5 and 0.6).
AXIS_STATE_IDLE = 1
AXIS_STATE_CLOSED_LOOP = 8
CONTROL_MODE_VELOCITY = 2
INPUT_MODES = {"passthrough": 1, "vel_ramp": 2}
#: A heartbeat older than this many of its DBC cycles (behind the newest frame) is stale.
HEARTBEAT_TIMEOUT_CYCLES = 3.0
_POSITION_MOD = 1 << 24
_POSITION_HALF = 1 << 23
_RX_OK = RxStatus.OK
_RX_UNKNOWN_ID = RxStatus.UNKNOWN_ID
_RX_BAD_LENGTH = RxStatus.BAD_LENGTH
_RX_OUT_OF_RANGE = RxStatus.OUT_OF_RANGE
_ISFINITE = math.isfinite
_HEARTBEAT = 0
_ENCODER = 1


def check_node_ids(node_ids: Sequence[int], own_ids: dict[int, str]) -> None:
    """ConfigError when a node's 32 IDs hold one of the firmware's own frames.

    ``own_ids``: arbitration ID -> message name. The drive would take such a frame for a command
    of its own (HostCommand, 0x010, is node 0's command 0x10).
    """
    for n in node_ids:
        for fid, name in sorted(own_ids.items()):
            if fid >> CMD_BITS == n:
                raise ConfigError(
                    f"node {n} owns IDs 0x{n << CMD_BITS:03X}..0x{(n << CMD_BITS) + 31:03X}, "
                    f"which hold this firmware's {name} (0x{fid:03X}): the drive would take it "
                    f"for command 0x{fid & 31:02X}; choose another node ID", "motors.node_ids")


class OdriveMotorLink:
    """Set_Input_Vel out, heartbeat and encoder estimates in, for four ODrive axes.

    Frames returned by the ``*_frames`` methods are preallocated and rewritten by the next call
    of the same method. Feedback per wheel index: :attr:`speed_rad_s` (wheel),
    :attr:`position_counts` (motor shaft), :attr:`status` (axis state from the heartbeat),
    :attr:`axis_error` (its axis error bits), :attr:`rx_tick` (encoder estimates) and
    :attr:`heartbeat_tick` (heartbeat), -1 = never.
    """

    #: Position and velocity are both the drive's motor estimates, turned into wheel units
    #: here through ``[wheels.wN]``: a wrong gear or direction cancels on the way back.
    counts_check_mounting = False

    def __init__(self, db: Any, *, node_ids: Sequence[int], gear_ratios: Sequence[float],
                 directions: Sequence[int], counts_per_rev: int, period_s: float,
                 input_mode: str = "passthrough") -> None:
        """Layouts of the four nodes from ``db`` (a CAN Simple DBC); ProtocolError when missing."""
        if len(node_ids) != 4 or len(set(node_ids)) != 4:
            raise ConfigError(f"four distinct node IDs needed, got {list(node_ids)}",
                              "motors.node_ids")
        if input_mode not in INPUT_MODES:
            raise ConfigError(f"unknown input mode {input_mode!r} (known: "
                              f"{', '.join(INPUT_MODES)})", "motors.odrive_input_mode")
        self.node_ids = tuple(node_ids)
        #: The CAN Simple database these frames come from (the inbox checks IDs against it).
        self.dbc = db
        vel = [node_layout(db, n, "Set_Input_Vel", pack=True) for n in node_ids]
        state = [node_layout(db, n, "Set_Axis_State", pack=True) for n in node_ids]
        mode = [node_layout(db, n, "Set_Controller_Mode", pack=True) for n in node_ids]
        clear = [node_layout(db, n, "Clear_Errors", pack=True) for n in node_ids]
        stop = [node_layout(db, n, "Estop", pack=True) for n in node_ids]
        beat = [node_layout(db, n, "Heartbeat") for n in node_ids]
        enc = [node_layout(db, n, "Get_Encoder_Estimates") for n in node_ids]
        _expect(vel[0], ("Input_Vel", "Input_Torque_FF"))
        _expect(state[0], ("Axis_Requested_State",))
        _expect(mode[0], ("Control_Mode", "Input_Mode"))
        _expect(enc[0], ("Pos_Estimate", "Vel_Estimate"))
        if beat[0].fields[:2] != ("Axis_Error", "Axis_State"):
            raise ProtocolError("Heartbeat must start with Axis_Error, Axis_State",
                                f"DBC message {beat[0].name}")

        self._vel_pack = vel[0].fmt.pack_into
        two_pi = 2.0 * math.pi
        #: Wheel rad/s -> motor turns/s, per wheel; and motor turns/s -> wheel rad/s.
        self._out_scale = tuple(g * d / two_pi for g, d in zip(gear_ratios, directions,
                                                                strict=True))
        self._in_scale = tuple(two_pi * d / g for g, d in zip(gear_ratios, directions,
                                                               strict=True))
        self._counts_per_rev = float(counts_per_rev)
        self._vel_frames: tuple[Frame, ...] = tuple((v.frame_id, FrameBuffer(v.length))
                                                    for v in vel)
        self._vel_bufs = tuple(f[1] for f in self._vel_frames)

        zero_vel = tuple(_packed(v, 0.0, 0.0) for v in vel)
        idle = tuple(_packed(s, AXIS_STATE_IDLE) for s in state)
        closed = tuple(_packed(s, AXIS_STATE_CLOSED_LOOP) for s in state)
        modes = tuple(_packed(m, CONTROL_MODE_VELOCITY, INPUT_MODES[input_mode]) for m in mode)
        clears = tuple(_packed(c, *([0] * len(c.fields))) for c in clear)
        estops = tuple(_packed(e) for e in stop)
        self._disarm = (*zero_vel, *idle)
        self._disarm_estop = (*estops, *zero_vel, *idle)
        self._disarm_clear = (*clears, *zero_vel, *idle)
        self._arm = (*modes, *closed)
        self._arm_clear = (*clears, *modes, *closed)
        #: Closed-loop requests for each subset of wheels (bit i = wheel index i): the repeats.
        self._rearm = tuple(tuple(closed[i] for i in range(4) if mask >> i & 1)
                            for mask in range(16))
        self._armed_sent = False

        self.per_tick_messages: tuple[str, ...] = tuple(v.name for v in vel)
        self.tx_frame_ids: tuple[int, ...] = tuple(dict.fromkeys(
            lay.frame_id for lay in (*vel, *state, *mode, *clear, *stop)))
        #: Data length of every transmitted ID (the loop's reusable messages).
        self.tx_lengths: dict[int, int] = {lay.frame_id: lay.length
                                           for lay in (*vel, *state, *mode, *clear, *stop)}
        self.frame_ids: tuple[int, ...] = (*(b.frame_id for b in beat),
                                           *(e.frame_id for e in enc))
        #: RTR requests for every node's heartbeat and encoder estimates (CAN Simple answers
        #: a remote frame of a Get message with that message).
        self.request_frames: tuple[tuple[int, int], ...] = (
            *((b.frame_id, b.length) for b in beat), *((e.frame_id, e.length) for e in enc))
        state_signal = db.get_message_by_name(beat[0].name).get_signal_by_name("Axis_State")
        self._state_names: dict[int, str] = {int(k): str(v) for k, v in
                                             (state_signal.choices or {}).items()}
        self._beat_length = beat[0].length
        self._beat_cmd = beat[0].frame_id & ((1 << CMD_BITS) - 1)
        #: Arbitration IDs of the firmware's own frames on this bus (never a drive's).
        self.own_ids: frozenset[int] = frozenset()
        self._route: dict[int, tuple[int, int, Any, int]] = {}
        for i, (b, e) in enumerate(zip(beat, enc, strict=True)):
            self._route[b.frame_id] = (i, _HEARTBEAT, b.fmt.unpack_from, b.length)
            self._route[e.frame_id] = (i, _ENCODER, e.fmt.unpack_from, e.length)
        beat_cycle_s = (beat[0].cycle_ms or 100) / 1000.0
        n = len(node_ids)
        self._traffic = (Traffic(vel[0].name, vel[0].length, n, None),
                         Traffic(beat[0].name, beat[0].length, n, beat_cycle_s),
                         Traffic(enc[0].name, enc[0].length, n,
                                 (enc[0].cycle_ms or 10) / 1000.0))
        #: Ticks a heartbeat may lag the newest accepted frame before it counts as stale.
        self.heartbeat_limit_ticks = max(1, math.ceil(
            HEARTBEAT_TIMEOUT_CYCLES * beat_cycle_s / period_s - 1e-9))
        #: The loop repeats the last arm or disarm at the heartbeat's cycle.
        self.arm_cycle_s: float | None = beat_cycle_s

        self.speed_rad_s: list[float] = [0.0, 0.0, 0.0, 0.0]
        self.position_counts: list[int] = [0, 0, 0, 0]
        self.status: list[int] = [0, 0, 0, 0]
        self.axis_error: list[int] = [0, 0, 0, 0]
        self.rx_tick: list[int] = [-1, -1, -1, -1]
        self.heartbeat_tick: list[int] = [-1, -1, -1, -1]
        self._newest_tick = -1

    @classmethod
    def from_config(cls, cfg: Any, own_db: Any = None) -> OdriveMotorLink:
        """The link ``cfg`` describes (``[motors]``, ``[wheels]``, the encoder, the loop rate).

        ``own_db``: the DBC of the firmware's own frames (host, pose, status) sharing the bus;
        a node ID whose IDs hold one of them is a ConfigError (:func:`check_node_ids`).
        """
        m = cfg.motors
        if own_db is not None:
            check_node_ids(m.node_ids, {msg.frame_id: msg.name for msg in own_db.messages})
        wheels = cfg.wheels.as_tuple()
        link = cls(load_odrive_dbc(m.odrive_firmware), node_ids=m.node_ids,
                   gear_ratios=[w.gear_ratio for w in wheels],
                   directions=[w.direction for w in wheels],
                   counts_per_rev=cfg.robot.encoder_counts_per_rev, period_s=cfg.period_s,
                   input_mode=m.odrive_input_mode)
        if own_db is not None:
            link.own_ids = frozenset(int(msg.frame_id) for msg in own_db.messages)
        return link

    # -- tx -------------------------------------------------------------------------------

    @property
    def frames_per_tick(self) -> int:
        """One Set_Input_Vel per node."""
        return len(self._vel_frames)

    def setpoint_frames(self, w_rad_s: Sequence[float]) -> tuple[Frame, ...]:
        """Set_Input_Vel of wheels 1..4 [rad/s] as motor turns/s, torque feed-forward 0."""
        pack = self._vel_pack
        s = self._out_scale
        b = self._vel_bufs
        pack(b[0], 0, w_rad_s[0] * s[0], 0.0)
        pack(b[1], 0, w_rad_s[1] * s[1], 0.0)
        pack(b[2], 0, w_rad_s[2] * s[2], 0.0)
        pack(b[3], 0, w_rad_s[3] * s[3], 0.0)
        return self._vel_frames

    def arm_frames(self, *, clear_fault: bool = False) -> tuple[Frame, ...]:
        """Velocity mode and closed loop for every node on a change.

        ``clear_fault`` puts Clear_Errors first. A repeat asks for closed loop only on the nodes
        that are neither in closed loop nor in error (see the module docstring).
        """
        if clear_fault:
            self._armed_sent = True
            return self._arm_clear
        if not self._armed_sent:
            self._armed_sent = True
            return self._arm
        st = self.status
        err = self.axis_error
        mask = 0
        for i in range(4):
            if st[i] != AXIS_STATE_CLOSED_LOOP and not err[i]:
                mask |= 1 << i
        return self._rearm[mask]

    def disarm_frames(self, *, clear_fault: bool = False,
                      estop: bool = False) -> tuple[Frame, ...]:
        """Velocity 0, then idle, for every node (Clear_Errors first with ``clear_fault``).

        ``estop`` puts an Estop frame to every node first instead: each latches
        ESTOP_REQUESTED and disarms at once, until Reset clears it.
        """
        self._armed_sent = False
        if estop:
            return self._disarm_estop
        return self._disarm_clear if clear_fault else self._disarm

    # -- rx -------------------------------------------------------------------------------

    def accept(self, frame_id: int, data: bytes | bytearray | memoryview, tick: int) -> int:
        """Take one heartbeat or encoder-estimates frame; returns an RxStatus.

        A frame of another length is BAD_LENGTH, a non-finite estimate OUT_OF_RANGE; the wheel's
        state changes only when the frame is accepted.
        """
        route = self._route.get(frame_id)
        if route is None:
            return _RX_UNKNOWN_ID
        wheel, kind, unpack, length = route
        if len(data) != length:
            return _RX_BAD_LENGTH
        if kind == _HEARTBEAT:
            values = unpack(data)
            self.axis_error[wheel] = values[0]
            self.status[wheel] = values[1]
            self.heartbeat_tick[wheel] = tick
        else:
            pos_turns, vel_turns_s = unpack(data)
            if not (_ISFINITE(pos_turns) and _ISFINITE(vel_turns_s)):
                return _RX_OUT_OF_RANGE
            self.speed_rad_s[wheel] = vel_turns_s * self._in_scale[wheel]
            counts = round(pos_turns * self._counts_per_rev) % _POSITION_MOD
            self.position_counts[wheel] = counts - _POSITION_MOD if counts >= _POSITION_HALF \
                else counts
            self.rx_tick[wheel] = tick
        self._newest_tick = max(self._newest_tick, tick)
        return _RX_OK

    def heartbeats_fresh(self) -> bool:
        """Every node's heartbeat arrived, none more than the limit behind the newest frame."""
        hb = self.heartbeat_tick
        oldest = min(hb)
        return oldest >= 0 and self._newest_tick - oldest <= self.heartbeat_limit_ticks

    def motors_enabled(self) -> bool:
        """Every heartbeat is fresh and shows closed loop without an axis error."""
        s = self.status
        e = self.axis_error
        cl = AXIS_STATE_CLOSED_LOOP
        return (s[0] == cl and s[1] == cl and s[2] == cl and s[3] == cl
                and not (e[0] or e[1] or e[2] or e[3]) and self.heartbeats_fresh())

    def motors_faulted(self) -> bool:
        """Some node's last heartbeat reports an axis error (latched until Clear_Errors)."""
        e = self.axis_error
        return bool(e[0] or e[1] or e[2] or e[3])

    def bus_traffic(self) -> tuple[Traffic, ...]:
        """Set_Input_Vel to every node each tick, heartbeats and encoder estimates at their cycles.

        The cycles are the drive settings the DBC documents; arm frames go only on change.
        """
        return self._traffic

    def describe_fault(self) -> str:
        """Which drives report an axis error: wheel, node, error bits (hex), state by name.

        When none does, the drives whose heartbeat is stale (:meth:`heartbeats_fresh`'s limit
        behind the newest frame), else every drive's heartbeat state (one that dropped out of
        closed loop without an error).
        """
        reports = [self.describe_wheel(i) for i in range(4)]
        parts = [f"wheel {i + 1} ({r.where}): {r.error}, state {r.state}"
                 for i, r in enumerate(reports) if r.error]
        if parts:
            return "; ".join(parts)
        hb = self.heartbeat_tick
        stale = [f"wheel {i + 1} ({r.where}): " + (
            f"heartbeat stale ({self._newest_tick - hb[i]} ticks behind the newest frame, "
            f"last state {r.state})" if hb[i] >= 0 else r.state)
            for i, r in enumerate(reports)
            if hb[i] < 0 or self._newest_tick - hb[i] > self.heartbeat_limit_ticks]
        if stale:
            return "; ".join(stale)
        return "no drive reports an axis error (" + ", ".join(
            f"wheel {i + 1} ({r.where}) {r.state}" for i, r in enumerate(reports)) + ")"

    def describe_wheel(self, wheel: int) -> WheelReport:
        """Wheel index ``wheel``: its node, its heartbeat's axis state by name, its axis error."""
        heard = self.heartbeat_tick[wheel] >= 0 or self.rx_tick[wheel] >= 0
        if self.heartbeat_tick[wheel] < 0:
            state = "no heartbeat" if heard else "never heard"
        else:
            code = self.status[wheel]
            state = self._state_names.get(code, f"state {code}")
        err = self.axis_error[wheel]
        return WheelReport(where=f"node {self.node_ids[wheel]}", heard=heard, state=state,
                           error=f"axis error 0x{err:08X}" if err else "")

    def foreign_node(self, frame_id: int, length: int) -> int | None:
        """The node of a heartbeat from a drive whose node ID is not in ``[motors] node_ids``."""
        if (frame_id & ((1 << CMD_BITS) - 1) != self._beat_cmd or length != self._beat_length
                or frame_id in self.own_ids or frame_id > 0x7FF):
            return None
        node = frame_id >> CMD_BITS
        return None if node in self.node_ids else node


def _expect(layout: Layout, fields: tuple[str, ...]) -> None:
    if layout.fields != fields:
        raise ProtocolError(f"expected the signals {', '.join(fields)}, got "
                            f"{', '.join(layout.fields) or 'none'}", f"DBC message {layout.name}")


def _packed(layout: Layout, *values: float) -> Frame:
    """A frame of ``layout`` packed once with ``values`` (the frames that never change)."""
    buf = FrameBuffer(layout.length)
    layout.fmt.pack_into(buf, 0, *values)
    return (layout.frame_id, buf)
