"""CAN Simple as the emulated drives read and write it: command IDs and ``struct`` layouts.

Written from ODrive's protocol documentation on its own, not from the firmware's DBC or its
layouts derived from it (the firmware's odrive backend), so a mistake in either cannot hide on both
sides of the bus. IDs are ``node_id << 5 | cmd``, standard 11-bit; payloads little-endian.
"""

from __future__ import annotations

import struct

CMD_HEARTBEAT = 0x01
CMD_ESTOP = 0x02
CMD_SET_AXIS_STATE = 0x07
CMD_ENCODER_ESTIMATES = 0x09
CMD_SET_CONTROLLER_MODE = 0x0B
CMD_SET_INPUT_VEL = 0x0D
CMD_CLEAR_ERRORS = 0x18

STATE_IDLE = 1
STATE_CLOSED_LOOP = 8
CONTROL_VELOCITY = 2
INPUT_PASSTHROUGH = 1
INPUT_VEL_RAMP = 2

#: Axis error bits the emulator raises, per firmware line.
WATCHDOG_EXPIRED = {"0.5": 0x800, "0.6": 0x01000000}
ESTOP_REQUESTED = {"0.5": 0x4000, "0.6": 0x02000000}
#: A drive-side failure by kind, per firmware line: 0.5's axis errors MOTOR_FAILED and
#: ENCODER_FAILED, 0.6's DRV_FAULT (gate driver) and MISSING_ESTIMATE (encoder).
DRIVE_ERRORS = {"motor": {"0.5": 0x40, "0.6": 0x20}, "encoder": {"0.5": 0x100, "0.6": 0x08}}

#: Heartbeat: u32 axis error, u8 axis state, then (0.5) three flag bytes, (0.6) u8 procedure
#: result, u8 trajectory-done flag and a reserved byte.
HEARTBEAT = struct.Struct("<IBBBB")
ENCODER_ESTIMATES = struct.Struct("<ff")     # position [turns], velocity [turns/s]
INPUT_VEL = struct.Struct("<ff")             # velocity [turns/s], torque feed-forward [Nm]
AXIS_STATE = struct.Struct("<I")             # the first 4 of 8 bytes
CONTROLLER_MODE = {"0.5": struct.Struct("<ii"), "0.6": struct.Struct("<II")}
#: Length a command must have to be acted on (ODrive ignores the payload of Estop).
COMMAND_LENGTH = {
    "0.5": {CMD_SET_AXIS_STATE: 8, CMD_SET_CONTROLLER_MODE: 8, CMD_SET_INPUT_VEL: 8,
            CMD_CLEAR_ERRORS: 0},
    "0.6": {CMD_SET_AXIS_STATE: 8, CMD_SET_CONTROLLER_MODE: 8, CMD_SET_INPUT_VEL: 8,
            CMD_CLEAR_ERRORS: 1},
}


def node_of(frame_id: int) -> int:
    """The node ID of an 11-bit CAN Simple ID."""
    return frame_id >> 5


def cmd_of(frame_id: int) -> int:
    """The command ID of an 11-bit CAN Simple ID."""
    return frame_id & 0x1F


def frame_id(node_id: int, cmd: int) -> int:
    """The ID of command ``cmd`` of node ``node_id``."""
    return node_id << 5 | cmd
