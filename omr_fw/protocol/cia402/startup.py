"""The start-up configuration of CiA 402 drives: a plan of SDO writes, applied with ``canopen``.

This runs once, before the loop (an SDO round trip waits for the drive's answer, which no tick
may do). Per drive: NMT pre-operational, the writes of :func:`configuration_plan` in order, a
read-back of the modes of operation display (0x6061 must say profile velocity), NMT start.

Timing: the drives send their TPDOs on SYNC (transmission type 1) and the firmware is the SYNC
producer, one SYNC per tick after the tick's RPDOs. The drives then sample the statusword and the
velocity at the same moment every tick, one TPDO each per tick, and the feedback the loop reads at
the next tick is the answer to the command it just sent. With the drives' event timers instead,
each drive samples on its own clock, which drifts against the loop's: some ticks would see no new
frame and others two, and the sample age would wander across a whole tick (the stale-value
reports against periodic PDOs in ``canopen``'s tracker, issues 174 and 270, are this effect). The
RPDOs are event-driven (transmission type 255): a drive applies a target as it arrives, so a
disable takes effect at once rather than at the next SYNC.

The writes a drive needs once by hand (node ID, bitrate, saving to EEPROM) are not here: they
need the drive's own tool or a store command this firmware does not send.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from omr_fw.errors import ProtocolError
from omr_fw.protocol.cia402 import cob
from omr_fw.protocol.cia402.profiles import (
    ABORT_CONNECTION_OPTION,
    MODES_OF_OPERATION,
    MODES_OF_OPERATION_DISPLAY,
    PROFILE_ACCELERATION,
    PROFILE_DECELERATION,
    PROFILE_OF,
    PROFILE_VELOCITY_MODE,
    ZLAC8015D,
    ZLAC_COMM_LOSS_TIMEOUT,
    Pdo,
)

RPDO_COMM = 0x1400
RPDO_MAP = 0x1600
TPDO_COMM = 0x1800
TPDO_MAP = 0x1A00
HEARTBEAT_CONSUMER = 0x1016
HEARTBEAT_PRODUCER = 0x1017
ERROR_BEHAVIOUR = 0x1029
#: Transmission types: on every SYNC; event-driven (manufacturer specific: on arrival).
TRANSMISSION_SYNC = 1
TRANSMISSION_EVENT = 255
#: 0x6007 "fault signal": a lost heartbeat is a drive fault, latched until a fault reset.
ABORT_FAULT_SIGNAL = 1
#: 0x1029 sub 1 (communication error) "pre-operational": the drive stops taking PDOs.
ERROR_PRE_OPERATIONAL = 0
#: SDO abort code "object does not exist in the object dictionary" (CiA 301).
ABORT_NO_OBJECT = 0x06020000
#: The derived ZLAC8015D ramp 0x6083/0x6084 [ms] when none is configured.
ZLAC_DEFAULT_RAMP_MS = 100


@dataclass(frozen=True)
class SdoWrite:
    """One expedited SDO download: the object, its value and size, and why it is written."""

    index: int
    sub: int
    value: int
    size: int
    why: str
    signed: bool = False
    #: A drive without this object (abort 0x06020000) is configured without it.
    optional: bool = False

    @property
    def data(self) -> bytes:
        """The value as the drive stores it (little-endian, ``size`` bytes)."""
        return self.value.to_bytes(self.size, "little", signed=self.signed)


@dataclass(frozen=True)
class DriveSetup:
    """What the start-up writes to one drive (node)."""

    node_id: int
    profile: str
    #: 0x6083 / 0x6084 as written, in the drive's units (generic: velocity units/s, ZLAC: ms).
    profile_accel: int
    master_node_id: int
    heartbeat_ms: int
    heartbeat_timeout_ms: int


def _pdo_writes(comm: int, mapping: int, pdo: Pdo | None, number: int, *, cob_id: int,
                transmission: int, kind: str) -> list[SdoWrite]:
    """Off, mapped and on again (a mapping may change only while the PDO is off)."""
    off = SdoWrite(comm + number - 1, 1, cob.COB_INVALID | cob_id, 4, f"{kind}{number} off")
    if pdo is None:
        return [off]
    writes = [off, SdoWrite(comm + number - 1, 2, transmission, 1,
                            f"{kind}{number} transmission type"),
              SdoWrite(mapping + number - 1, 0, 0, 1, f"{kind}{number} mapping cleared")]
    for i, (index, sub, bits) in enumerate(pdo.objects, start=1):
        writes.append(SdoWrite(mapping + number - 1, i, index << 16 | sub << 8 | bits, 4,
                               f"{kind}{number} maps 0x{index:04X}.{sub}"))
    writes.append(SdoWrite(mapping + number - 1, 0, len(pdo.objects), 1,
                           f"{kind}{number} mapping count"))
    writes.append(SdoWrite(comm + number - 1, 1, cob_id, 4, f"{kind}{number} on"))
    return writes


def configuration_plan(drive: DriveSetup) -> tuple[SdoWrite, ...]:
    """The SDO writes that configure ``drive`` for this firmware, in order.

    Profile velocity mode; the profile ramps; the PDOs this firmware uses mapped and on, the
    others off (an unused PDO on its default COB-ID could take another node's frame for a
    command); the heartbeat consumer of the firmware's heartbeat and its reaction; last the
    drive's own heartbeat, so the firmware hears it only once the drive is configured.
    """
    profile = PROFILE_OF[drive.profile]
    n = drive.node_id
    zlac = drive.profile == ZLAC8015D
    accel = drive.profile_accel or (ZLAC_DEFAULT_RAMP_MS if zlac else 0)
    plan = [SdoWrite(MODES_OF_OPERATION, 0, PROFILE_VELOCITY_MODE, 1, "profile velocity mode",
                     signed=True)]
    if accel:
        for sub in profile.axis_subs:
            plan.append(SdoWrite(PROFILE_ACCELERATION, sub, accel, 4, "profile acceleration"))
            plan.append(SdoWrite(PROFILE_DECELERATION, sub, accel, 4, "profile deceleration"))
    rpdos = {p.number: p for p in profile.rpdos}
    tpdos = {p.number: p for p in profile.tpdos}
    for number in range(1, 5):
        plan += _pdo_writes(RPDO_COMM, RPDO_MAP, rpdos.get(number), number,
                            cob_id=cob.rpdo_id(number, n), transmission=TRANSMISSION_EVENT,
                            kind="RPDO")
    for number in range(1, 5):
        plan += _pdo_writes(TPDO_COMM, TPDO_MAP, tpdos.get(number), number,
                            cob_id=cob.tpdo_id(number, n), transmission=TRANSMISSION_SYNC,
                            kind="TPDO")
    plan.append(SdoWrite(HEARTBEAT_CONSUMER, 1,
                         drive.master_node_id << 16 | drive.heartbeat_timeout_ms, 4,
                         "consumes the firmware's heartbeat"))
    plan.append(SdoWrite(ABORT_CONNECTION_OPTION, 0, ABORT_FAULT_SIGNAL, 2,
                         "a lost heartbeat is a fault", signed=True, optional=zlac))
    plan.append(SdoWrite(ERROR_BEHAVIOUR, 1, ERROR_PRE_OPERATIONAL, 1,
                         "a communication error stops the PDOs", optional=True))
    if zlac:
        plan.append(SdoWrite(ZLAC_COMM_LOSS_TIMEOUT, 0, drive.heartbeat_timeout_ms, 2,
                             "ZLAC8015D communication-loss timeout"))
    plan.append(SdoWrite(HEARTBEAT_PRODUCER, 0, drive.heartbeat_ms, 2, "drive heartbeat"))
    return tuple(plan)


class DriveSetupError(ProtocolError):
    """A drive refused or did not answer its start-up configuration."""


def configure_drives(bus: Any, drives: Sequence[DriveSetup], *,
                     response_timeout_s: float = 0.3) -> None:
    """Configure every drive on ``bus`` with ``canopen`` (pre-operational, plan, check, start).

    Raises :class:`DriveSetupError` naming the node, the object and the abort code or the
    missing answer. The bus stays open; ``canopen``'s listener is stopped before returning.
    """
    import canopen  # noqa: PLC0415 (an optional dependency, needed only here)

    network = canopen.Network(bus)
    network.connect()
    try:
        for drive in drives:
            node = network.add_node(drive.node_id, canopen.ObjectDictionary())  # type: ignore[no-untyped-call]
            node.sdo.RESPONSE_TIMEOUT = response_timeout_s
            node.nmt.send_command(cob.NMT_PRE_OPERATIONAL)
            for w in configuration_plan(drive):
                _download(node, drive.node_id, w)
            mode = _upload(node, drive.node_id, MODES_OF_OPERATION_DISPLAY)
            if int.from_bytes(mode[:1], "little", signed=True) != PROFILE_VELOCITY_MODE:
                raise DriveSetupError(f"node {drive.node_id} shows mode {list(mode)} in "
                                      "0x6061 after 0x6060 = 3 (profile velocity)",
                                      f"node {drive.node_id}")
            node.nmt.send_command(cob.NMT_START)
    finally:
        if network.notifier is not None:
            network.notifier.stop(1.0)


def _download(node: Any, node_id: int, w: SdoWrite) -> None:
    import canopen  # noqa: PLC0415

    try:
        node.sdo.download(w.index, w.sub, w.data)
    except canopen.SdoAbortedError as exc:
        if w.optional and exc.code == ABORT_NO_OBJECT:
            return
        raise DriveSetupError(f"node {node_id} aborted the write of 0x{w.index:04X}.{w.sub} "
                              f"({w.why}) with 0x{exc.code:08X}", f"node {node_id}") from None
    except canopen.SdoCommunicationError as exc:
        raise DriveSetupError(f"node {node_id} did not answer the write of "
                              f"0x{w.index:04X}.{w.sub} ({w.why}): {exc}",
                              f"node {node_id}") from None


def _upload(node: Any, node_id: int, index: int) -> bytes:
    import canopen  # noqa: PLC0415

    try:
        return bytes(node.sdo.upload(index, 0))
    except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
        raise DriveSetupError(f"node {node_id} did not read back 0x{index:04X}: {exc}",
                              f"node {node_id}") from None
