"""The frame IDs bus-side faults act on, by role, from the motor backend on the emulator's side.

A fault such as ``cmd-loss`` or ``wheel-feedback-loss`` names a role (the firmware's motor
commands, one wheel's feedback), not an ID: the own protocol's roles are its DBC's messages, an
ODrive's are the CAN Simple commands of each emulated node. The IDs come from the emulator's
side (its DBC, its node IDs and its own command table), not from the firmware's motor link, so
a wrong ID in the firmware cannot move a fault along with it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hil.cia402.plant_side import Cia402Emulator
from hil.odrive import frames as odf
from hil.odrive.emulator import AnyEmulator, OdriveEmulator

POSE_MESSAGES = ("PoseA", "PoseB")
FEEDBACK_MESSAGES = ("WheelFb1", "WheelFb2", "WheelFb3", "WheelFb4")
COMMAND_MESSAGES = ("MotorCmdA", "MotorCmdB", "MotorEnable")
#: What the firmware sends an ODrive node (CAN Simple commands).
ODRIVE_COMMANDS = (odf.CMD_ESTOP, odf.CMD_SET_AXIS_STATE, odf.CMD_SET_CONTROLLER_MODE,
                   odf.CMD_SET_INPUT_VEL, odf.CMD_CLEAR_ERRORS)
#: What an ODrive node sends the firmware: heartbeat, then encoder estimates.
ODRIVE_FEEDBACK = (odf.CMD_HEARTBEAT, odf.CMD_ENCODER_ESTIMATES)


@dataclass(frozen=True)
class FrameRoles:
    """IDs by role: the pose, each wheel's feedback, the firmware's motor commands."""

    #: ``"omr"``, ``"odrive"`` or ``"cia402"``: the motor backend these IDs belong to.
    protocol: str
    pose_ids: frozenset[int]
    #: Per wheel 1..4 (index 0..3): every frame its motor controller sends the firmware.
    feedback_ids: tuple[frozenset[int], ...]
    #: Every frame the firmware sends the motor controllers.
    command_ids: frozenset[int]
    #: Per wheel: its drive's heartbeat ID (ODrive and CiA 402; empty on the own protocol).
    heartbeat_ids: tuple[int, ...] = ()
    #: CiA 402: the firmware's own heartbeat, which the drives consume (-1: none).
    firmware_heartbeat_id: int = -1


#: CiA 301 predefined connection set, what a drive sends: TPDO1..4, EMCY, heartbeat (+ node).
CIA402_FEEDBACK_BASES = (0x180, 0x280, 0x380, 0x480, 0x080, 0x700)
#: What a master sends a drive: RPDO1..4 (+ node); and to all: NMT 0x000, SYNC 0x080.
CIA402_COMMAND_BASES = (0x200, 0x300, 0x400, 0x500)
CIA402_BROADCAST = (0x000, 0x080)


def roles_of(emulator: AnyEmulator, db: Any) -> FrameRoles:
    """The roles on the bus of ``emulator`` (``db``: the own DBC: host, pose, status frames)."""
    ids = {m.name: int(m.frame_id) for m in db.messages}
    pose = frozenset(ids[n] for n in POSE_MESSAGES)
    if isinstance(emulator, OdriveEmulator):
        nodes = [a.node_id for a in emulator.axes.axes]
        return FrameRoles(
            "odrive", pose,
            tuple(frozenset(odf.frame_id(n, c) for c in ODRIVE_FEEDBACK) for n in nodes),
            frozenset(odf.frame_id(n, c) for n in nodes for c in ODRIVE_COMMANDS),
            tuple(odf.frame_id(n, odf.CMD_HEARTBEAT) for n in nodes))
    if isinstance(emulator, Cia402Emulator):
        nodes = [d.spec.node_id for d, _ in emulator.wheel_axes]
        master = 0x700 + emulator.cfg.motors.cia402_master_node_id
        # A drive's RPDO whose default COB-ID is one of the firmware's own frames is one it
        # does not use (the configuration refuses a used one there): that ID is the
        # firmware's frame, not a command to the drive.
        own = set(ids.values())
        return FrameRoles(
            "cia402", pose,
            tuple(frozenset(b + n for b in CIA402_FEEDBACK_BASES) for n in nodes),
            frozenset((*CIA402_BROADCAST, master,
                       *(b + n for n in nodes for b in CIA402_COMMAND_BASES
                         if b + n not in own))),
            tuple(0x700 + n for n in nodes), master)
    return FrameRoles("omr", pose, tuple(frozenset({ids[n]}) for n in FEEDBACK_MESSAGES),
                      frozenset(ids[n] for n in COMMAND_MESSAGES))
