"""One emulated CiA 402 drive node: ``canopen``'s LocalNode for SDO and NMT, the rest here.

LocalNode serves SDO and NMT. It neither applies received RPDOs to its dictionary nor sends
TPDOs on SYNC, and it has no heartbeat consumer; its heartbeat producer runs on a wall-clock
thread. So this module reads the PDO configuration the master wrote (COB-IDs, transmission
types, mappings) and applies and sends PDOs itself, consumes the master's heartbeat and reacts
by the abort-connection option 0x6007 and error behaviour 0x1029, produces its own heartbeat and
the boot-up message on the simulated clock, and sends an EMCY on every fault (code 0 when a
fault reset clears it). PDOs are taken and sent only in NMT operational.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from hil.cia402.axis import EMCY_HEARTBEAT, ENABLED, Axis
from hil.cia402.dictionary import build_dictionary
from hil.motors import WheelDrive

NMT_BYTE = {"INITIALISING": 0x00, "PRE-OPERATIONAL": 0x7F, "OPERATIONAL": 0x05, "STOPPED": 0x04}
#: canopen's code of NMT operational (its ``NmtBase._state``), compared on every PDO and SYNC.
_OPERATIONAL = NMT_BYTE["OPERATIONAL"]
_SIGNED = {0x606C, 0x6064, 0x60FF, 0x6060, 0x6061, 0x6007}
NS_PER_MS = 1_000_000


@dataclass(frozen=True)
class DriveSpec:
    """What an emulated drive is: node, axes, units and ramp."""

    node_id: int
    #: 1 (generic) or 2 (ZLAC8015D layout).
    axes: int = 1
    #: Actual-velocity units per target-velocity unit (ZLAC8015D: 0.1 r/min per r/min = 10).
    actual_per_target: float = 1.0
    #: Position counts per target unit and second (counts per rev / 60 for r/min).
    counts_per_unit_s: float = 4096.0 / 60.0
    #: The ramp when the master writes none [target units/s].
    accel_units_s: float = 1.0e6


@dataclass(frozen=True)
class Wheel:
    """A plant wheel an axis drives (the SIL): the speed loop is the plant's wheel drive."""

    drive: WheelDrive
    #: Target velocity units per wheel rad/s (negative for a mirrored wheel).
    units_per_rad_s: float
    #: Position counts per wheel rad (same sign as :attr:`units_per_rad_s`).
    counts_per_rad: float
    #: The plant's own acceleration limit [rad/s²] (0: none), which a profile ramp only lowers.
    plant_accel_rad_s2: float


@dataclass(frozen=True)
class _Rpdo:
    """An RPDO mapping resolved once, so a received RPDO is written without a look-up."""

    #: Per mapped object: index, sub-index, its first and end byte in the payload, and its
    #: dictionary object (None: LocalNode would refuse the write, which then goes through it).
    fields: tuple[tuple[int, int, int, int, Any], ...]
    #: The mapped length [bits]: an RPDO of another length is ignored.
    bits: int
    #: When the mapping is target velocities, a controlword first at most: the payload's
    #: values in one call, and per field what its write does to the axes. The wheels are then
    #: driven once per RPDO, which ends as driving them after each field does (every field
    #: after the controlword leaves the axes' states as they are). None: each field is
    #: written as ``set_data`` writes it.
    unpack: Callable[[bytes | bytearray], tuple[int, ...]] | None = None
    apply: tuple[Callable[[int], None], ...] = ()


@dataclass(frozen=True)
class _Tpdo:
    """A TPDO sent on SYNC, resolved once: per mapped object how its value is read now."""

    cob_id: int
    ttype: int
    #: The payload now, from the mapped objects' values.
    payload: Callable[[], bytes]
    #: The frame each SYNC fills and sends: a bus copies or serialises what it is given (the
    #: virtual bus deep-copies per receiver), so one message serves every send, without
    #: building a ``can.Message`` per TPDO.
    message: can.Message


class EmulatedDrive:
    """A drive on ``network``: :class:`~hil.cia402.emulator.Cia402Drives`' counting network.

    Its ``send_raw`` and ``stamp_s`` (the simulated time) send the TPDOs.
    """

    def __init__(self, network: Any, spec: DriveSpec) -> None:
        self.spec = spec
        self.network = network
        import canopen  # noqa: PLC0415 (the cia402 extra: only where a drive is built)

        n = spec.node_id
        self.node = canopen.LocalNode(n, build_dictionary(n, spec.axes))
        network.add_node(self.node)
        # Heartbeats go on the simulated clock (run_until), not on LocalNode's thread.
        self.node._write_callbacks.remove(self.node.nmt.on_write)
        self.node.add_write_callback(self._on_write)  # type: ignore[no-untyped-call]
        #: The write callbacks :attr:`_Rpdo.apply` stands for: with any other, fields go the
        #: ``set_data`` way.
        self._own_callbacks: list[Callable[..., None]] = [self._on_write]
        self.axes = [Axis(spec.accel_units_s, spec.counts_per_unit_s) for _ in range(spec.axes)]
        #: The drive's heartbeat producer stays silent (a hung CAN task); its timing goes on.
        self.heartbeat_muted = False
        #: Per axis: the plant wheel it drives (None: the axis's own ramp, no plant).
        self.wheels: list[Wheel | None] = [None] * spec.axes
        network.subscribe(0x000, self._on_nmt)
        network.subscribe(0x080, self._on_sync)
        self._rpdo_ids: dict[int, int] = {}
        self._tpdo_cache: list[_Tpdo] | None = None
        self._rpdo_maps: dict[int, _Rpdo] = {}
        #: 0x1017 as written (kept by :meth:`_on_write`, read again at boot), read every tick.
        self._beat_period_ms = self.get(0x1017)
        self._sync_count = 0
        self._master_id = -1
        self._master_timeout_ns = 0
        self._master_seen_ns = -1
        self._next_beat_ns = -1
        self.now_ns = 0
        #: Counters: heartbeat losses reacted to, EMCYs sent, RPDOs applied, TPDOs sent.
        self.heartbeat_losses = 0
        self.emcy_sent = 0
        self.rpdos_applied = 0
        self.tpdos_sent = 0

    def bind(self, axis: int, wheel: Wheel) -> None:
        """Axis ``axis`` (0-based) drives ``wheel``: its velocity and position are the wheel's."""
        self.wheels[axis] = wheel
        self.axes[axis].external = True

    def _drive_wheels(self) -> None:
        """Hand each bound axis's state and target to its wheel drive (no torque: it brakes)."""
        for a, w in zip(self.axes, self.wheels, strict=True):
            if w is None:
                continue
            if a.state == ENABLED:
                w.drive.set_target(a.target / w.units_per_rad_s)
            else:
                w.drive.brake()

    def _sample_wheels(self) -> None:
        for a, w in zip(self.axes, self.wheels, strict=True):
            if w is not None:
                omega = w.drive.omega_rad_s
                a.velocity = 0.0 if abs(omega) < 1e-9 else omega * w.units_per_rad_s
                a.position = w.drive.angle_rad * w.counts_per_rad

    # -- dictionary --------------------------------------------------------------------

    def get(self, index: int, sub: int = 0) -> int:
        """An integer object as the master last wrote it (or its default)."""
        data = self.node.get_data(index, sub, check_readable=False)
        return int.from_bytes(data, "little", signed=index in _SIGNED)

    def _put(self, index: int, sub: int, value: int, size: int) -> None:
        self.node.set_data(index, sub, value.to_bytes(size, "little", signed=index in _SIGNED),
                           check_writable=False)

    def _on_write(self, index: int, subindex: int, od: Any,  # noqa: ARG002 (canopen's keywords)
                  data: bytes) -> None:
        value = int.from_bytes(data, "little", signed=index in _SIGNED)
        if 0x1400 <= index < 0x1C00:
            self._tpdo_cache = None
            self._rpdo_maps = {}
        if index == 0x6060:
            self._put(0x6061, 0, value, 1)
        elif index == 0x6040:
            self._controlword(value)
        elif index == 0x60FF:
            self.axes[max(0, subindex - 1)].target = value
        elif index == 0x6083:
            i = max(0, subindex - 1)
            self.axes[i].accel_units_s = self._accel(value)
            w = self.wheels[i]
            if w is not None and value:
                ramp = self.axes[i].accel_units_s / abs(w.units_per_rad_s)
                plant = w.plant_accel_rad_s2
                w.drive.accel_limit_rad_s2 = min(plant, ramp) if plant > 0.0 else ramp
        elif index == 0x1016 and subindex == 1:
            if self._master_id >= 0:
                self.network.unsubscribe(0x700 + self._master_id, self._on_master_beat)
            self._master_id = value >> 16 & 0x7F
            self._master_timeout_ns = (value & 0xFFFF) * NS_PER_MS
            self._master_seen_ns = -1
            if self._master_timeout_ns:
                self.network.subscribe(0x700 + self._master_id, self._on_master_beat)
        elif index == 0x1017:
            self._beat_period_ms = value
            self._next_beat_ns = self.now_ns + value * NS_PER_MS if value else -1
        self._drive_wheels()

    def _accel(self, value: int) -> float:
        """0x6083 as a ramp [target units/s]: generic units/s; ZLAC8015D ms per 1000 r/min.

        The ZLAC8015D's reading (the time of a 1000 r/min step) is this emulator's assumption:
        the public sources give the unit (ms) but not the speed step it refers to.
        """
        if not value:
            return self.spec.accel_units_s
        return 1000.0 / (value / 1000.0) if self.spec.axes == 2 else float(value)

    # -- NMT and heartbeats ------------------------------------------------------------

    @property
    def nmt_state(self) -> str:
        """The node's NMT state (canopen's name)."""
        return str(self.node.nmt.state)

    def boot(self) -> None:
        """Power-on or reset: defaults back, boot-up message, pre-operational."""
        self.node.data_store.clear()
        self._beat_period_ms = self.get(0x1017)
        self._tpdo_cache = None
        self._rpdo_maps = {}
        self.node.nmt._state = 0
        for a in self.axes:
            a.boot()
        for w in self.wheels:
            if w is not None:
                w.drive.accel_limit_rad_s2 = w.plant_accel_rad_s2
        self._drive_wheels()
        self._rpdo_ids = {}
        self._next_beat_ns = -1
        self._master_seen_ns = -1
        self.network.send_message(0x700 + self.spec.node_id, bytes([0x00]))
        self.node.nmt.state = "PRE-OPERATIONAL"

    def _on_nmt(self, _can_id: int, data: bytearray, _timestamp: float) -> None:
        if len(data) < 2 or data[1] not in (0, self.spec.node_id):
            return
        if data[0] in (0x81, 0x82):
            self.boot()
        elif data[0] == 0x01:
            self._read_rpdo_ids()

    def _on_master_beat(self, _can_id: int, _data: bytearray, _timestamp: float) -> None:
        self._master_seen_ns = self.now_ns

    def _read_rpdo_ids(self) -> None:
        for old in self._rpdo_ids:
            self.network.unsubscribe(old, self._on_rpdo)
        self._rpdo_ids = {}
        self._rpdo_maps = {}
        for i in range(4):
            cob = self.get(0x1400 + i, 1)
            if not cob >> 31:
                self._rpdo_ids[cob & 0x7FF] = i
                self.network.subscribe(cob & 0x7FF, self._on_rpdo)

    # -- PDOs --------------------------------------------------------------------------

    def _mapping(self, index: int) -> list[tuple[int, int, int]]:
        return [(e >> 16, e >> 8 & 0xFF, e & 0xFF)
                for e in (self.get(index, s) for s in range(1, self.get(index, 0) + 1))]

    def _rpdo(self, index: int) -> _Rpdo:
        """The RPDO mapped at ``index`` (0x1600..), each object looked up and checked once.

        An object LocalNode's ``set_data`` would refuse (absent, or mapped with another length
        than its type's) keeps None and is written through ``set_data``, which refuses it.
        """
        from canopen.objectdictionary import NUMBER_TYPES  # noqa: PLC0415 (the cia402 extra)
        from canopen.sdo.exceptions import SdoAbortedError  # noqa: PLC0415

        fields = []
        offset = 0
        bits_total = 0
        for obj_index, sub, bits in self._mapping(index):
            end = offset + bits // 8
            try:
                obj = self.node._find_object(obj_index, sub)  # type: ignore[no-untyped-call]
            except SdoAbortedError:
                obj = None
            if obj is not None and obj.data_type in NUMBER_TYPES and 8 * (end - offset) != len(obj):
                obj = None
            fields.append((obj_index, sub, offset, end, obj))
            offset = end
            bits_total += bits
        return self._direct(tuple(fields), bits_total)

    def _direct(self, fields: tuple[tuple[int, int, int, int, Any], ...], bits: int) -> _Rpdo:
        """``fields`` with the direct writes of :attr:`_Rpdo.apply` where the mapping allows."""
        codes = {(2, False): "H", (4, True): "i"}
        fmt = "<"
        apply: list[Callable[[int], None]] = []
        for k, (index, sub, start, end, obj) in enumerate(fields):
            code = codes.get((end - start, index in _SIGNED))
            if obj is None or code is None:
                return _Rpdo(fields, bits)
            if index == 0x6040 and k == 0:
                apply.append(self._controlword)
            elif index == 0x60FF and max(0, sub - 1) < len(self.axes):
                apply.append(self._target_setter(self.axes[max(0, sub - 1)]))
            else:
                return _Rpdo(fields, bits)
            fmt += code
        return _Rpdo(fields, bits, struct.Struct(fmt).unpack, tuple(apply))

    @staticmethod
    def _target_setter(axis: Axis) -> Callable[[int], None]:
        """What a write of 0x60FF does to ``axis`` (:meth:`_on_write`'s branch)."""
        def put(value: int) -> None:
            axis.target = value
        return put

    def _on_rpdo(self, can_id: int, data: bytearray, _timestamp: float) -> None:
        node = self.node
        if node.nmt._state != _OPERATIONAL or can_id not in self._rpdo_ids:
            return
        rpdo = self._rpdo_maps.get(can_id)
        if rpdo is None:
            rpdo = self._rpdo_maps[can_id] = self._rpdo(0x1600 + self._rpdo_ids[can_id])
        if rpdo.bits != 8 * len(data):
            return                      # a PDO of another length is ignored
        store = node.data_store
        if rpdo.unpack is not None and node._write_callbacks == self._own_callbacks:
            for (index, sub, start, end, _), apply, value in zip(
                    rpdo.fields, rpdo.apply, rpdo.unpack(data), strict=True):
                apply(value)
                store.setdefault(index, {})[sub] = bytes(data[start:end])
            self._drive_wheels()
            self.rpdos_applied += 1
            return
        for index, sub, start, end, obj in rpdo.fields:
            raw = bytes(data[start:end])
            if obj is None:
                node.set_data(index, sub, raw, check_writable=False)
                continue
            for callback in node._write_callbacks:      # what set_data does, found once
                callback(index=index, subindex=sub, od=obj, data=raw)
            store.setdefault(index, {})[sub] = raw
        self.rpdos_applied += 1

    def _value(self, index: int, sub: int) -> int:
        axis = self.axes[max(0, sub - 1)]
        if index == 0x6041:
            words = [a.statusword for a in self.axes]
            return words[0] | (words[1] << 16 if len(words) == 2 else 0)
        if index == 0x606C:
            return round(axis.velocity * self.spec.actual_per_target)
        if index == 0x6064:
            return round(axis.position)
        return self.get(index, sub)

    def _reader(self, index: int, sub: int) -> Callable[[], int]:
        """How a TPDO reads object ``index``:``sub`` at each SYNC (:meth:`_value`'s value)."""
        axes = self.axes
        if max(0, sub - 1) >= len(axes):
            return lambda: self._value(index, sub)      # raises as _value does
        axis = axes[max(0, sub - 1)]
        if index == 0x6041:
            if len(axes) == 2:
                left, right = axes
                return lambda: left.statusword | right.statusword << 16
            return lambda: axes[0].statusword
        if index == 0x606C:
            factor = self.spec.actual_per_target
            return lambda: round(axis.velocity * factor)
        if index == 0x6064:
            return lambda: round(axis.position)
        return lambda: self.get(index, sub)

    def _tpdos(self) -> list[_Tpdo]:
        """The TPDOs on SYNC as configured (COB-ID, transmission type, readers), cached.

        The cache is dropped by every write to a PDO object (:meth:`_on_write`), so what a
        drive sends is always what the dictionary says.
        """
        if self._tpdo_cache is None:
            self._tpdo_cache = []
            for i in range(4):
                cob = self.get(0x1800 + i, 1)
                ttype = self.get(0x1800 + i, 2)
                if not cob >> 31 and 1 <= ttype <= 240:
                    mapping = self._mapping(0x1A00 + i)
                    message = can.Message(arbitration_id=cob & 0x7FF, is_extended_id=False,
                                          data=bytearray(sum(b // 8 for _, _, b in mapping)))
                    self._tpdo_cache.append(_Tpdo(cob & 0x7FF, ttype, self._packer(mapping),
                                                  message))
        return self._tpdo_cache

    def _packer(self, mapping: list[tuple[int, int, int]]) -> Callable[[], bytes]:
        """The payload of a TPDO mapping ``mapping``: each value's mapped bits, little-endian.

        Mappings of whole 1-, 2- and 4-byte objects (every mapping the masters write) pack in
        one ``struct`` call; any other keeps each value's ``to_bytes`` (which raises, as a
        drive refuses it, when a value does not fit its byte count).
        """
        fields = [(self._reader(index, sub), (1 << bits) - 1, bits // 8)
                  for index, sub, bits in mapping]
        codes = {8: "B", 16: "H", 32: "I"}
        if not fields or any(bits not in codes for _, _, bits in mapping):
            return lambda: b"".join((read() & mask).to_bytes(size, "little")
                                    for read, mask, size in fields)
        pack = struct.Struct("<" + "".join(codes[bits] for _, _, bits in mapping)).pack
        if len(fields) == 1:
            ((r0, m0, _),) = fields
            return lambda: pack(r0() & m0)
        if len(fields) == 2:
            (r0, m0, _), (r1, m1, _) = fields
            return lambda: pack(r0() & m0, r1() & m1)
        return lambda: pack(*[read() & mask for read, mask, _ in fields])

    def _on_sync(self, _can_id: int, _data: bytearray, _timestamp: float) -> None:
        if self.node.nmt._state != _OPERATIONAL:
            return
        self._sync_count += 1
        count = self._sync_count
        self._sample_wheels()
        network = self.network
        for tpdo in self._tpdos():
            if count % tpdo.ttype:
                continue
            msg = tpdo.message
            msg.data[:] = tpdo.payload()
            msg.timestamp = network.stamp_s
            network.send_raw(msg)
            self.tpdos_sent += 1

    # -- the drive ---------------------------------------------------------------------

    def _controlword(self, cw: int) -> None:
        cleared = False
        for a in self.axes:
            cleared |= a.controlword(cw)
        if cleared and not any(a.fault_code for a in self.axes):
            self._put(0x603F, 0, 0, 2)
            self.emcy(0, 0)

    def emcy(self, code: int, register: int) -> None:
        """Send an EMCY (code 0: error reset) and keep the code in 0x603F."""
        self._put(0x603F, 0, code, 2)
        self.network.send_message(0x80 + self.spec.node_id,
                                  code.to_bytes(2, "little") + bytes([register]) + bytes(5))
        self.emcy_sent += 1

    def inject_fault(self, axis: int, code: int) -> None:
        """A drive fault on ``axis`` (0-based): fault reaction, EMCY with ``code``."""
        self.axes[axis].fault(code)
        self._drive_wheels()
        self.emcy(code, 0x01)

    def run_until(self, t_ns: int) -> None:
        """Advance to ``t_ns``: the axes, the heartbeat consumer, the heartbeat producer."""
        dt_s = (t_ns - self.now_ns) * 1e-9
        self.now_ns = t_ns
        if dt_s > 0.0:
            self._sample_wheels()
            for a in self.axes:
                a.step(dt_s)
            self._drive_wheels()
        seen = self._master_seen_ns
        if seen >= 0 and t_ns - seen > self._master_timeout_ns:
            self._master_seen_ns = -1           # reacted; armed again by the next heartbeat
            self._heartbeat_lost()
        period_ms = self._beat_period_ms
        while period_ms and 0 <= self._next_beat_ns <= t_ns:
            if not self.heartbeat_muted:
                self.network.send_message(0x700 + self.spec.node_id,
                                          bytes([NMT_BYTE.get(self.nmt_state, 0x7F)]))
            self._next_beat_ns += period_ms * NS_PER_MS

    def _heartbeat_lost(self) -> None:
        self.heartbeat_losses += 1
        option = self.get(0x6007)
        if option == 1:
            for a in self.axes:
                a.fault(EMCY_HEARTBEAT)
            self.emcy(EMCY_HEARTBEAT, 0x11)
        elif option == 2:
            for a in self.axes:
                a.controlword(0x00)
        elif option == 3:
            for a in self.axes:
                a.quick_stop()
        behaviour = self.get(0x1029, 1)
        if behaviour == 0 and self.nmt_state == "OPERATIONAL":
            self.node.nmt.state = "PRE-OPERATIONAL"
        elif behaviour == 2:
            self.node.nmt.state = "STOPPED"
        self._drive_wheels()
