"""CANopen's predefined connection set: the COB-IDs of a node, and the NMT and SYNC frames.

CiA 301 gives every node ``n`` (1..127) its function codes: EMCY 0x080 + n, TPDO1..4 0x180 /
0x280 / 0x380 / 0x480 + n (drive to master), RPDO1..4 0x200 / 0x300 / 0x400 / 0x500 + n (master
to drive), SDO 0x580 + n (response) and 0x600 + n (request), heartbeat 0x700 + n. NMT commands
go on 0x000, SYNC on 0x080 (no data here: no SYNC counter).
"""

from __future__ import annotations

NMT_ID = 0x000
SYNC_ID = 0x080
EMCY_BASE = 0x080
TPDO_BASE = (0x180, 0x280, 0x380, 0x480)
RPDO_BASE = (0x200, 0x300, 0x400, 0x500)
SDO_TX_BASE = 0x580
SDO_RX_BASE = 0x600
HEARTBEAT_BASE = 0x700
#: NMT command specifiers.
NMT_START = 0x01
NMT_STOP = 0x02
NMT_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMMUNICATION = 0x82
#: Heartbeat states (the one data byte).
HB_BOOT_UP = 0x00
HB_STOPPED = 0x04
HB_OPERATIONAL = 0x05
HB_PRE_OPERATIONAL = 0x7F
#: A COB-ID with this bit set is not valid: the PDO is off.
COB_INVALID = 1 << 31
NODE_ID_MIN = 1
NODE_ID_MAX = 127


def tpdo_id(n: int, node_id: int) -> int:
    """COB-ID of TPDO ``n`` (1..4) of ``node_id``."""
    return TPDO_BASE[n - 1] + node_id


def rpdo_id(n: int, node_id: int) -> int:
    """COB-ID of RPDO ``n`` (1..4) of ``node_id``."""
    return RPDO_BASE[n - 1] + node_id


def node_cob_ids(node_id: int) -> dict[int, str]:
    """Every COB-ID of ``node_id``'s predefined set -> its name (for collision checks)."""
    ids = {EMCY_BASE + node_id: "EMCY", SDO_TX_BASE + node_id: "SDO response",
           SDO_RX_BASE + node_id: "SDO request", HEARTBEAT_BASE + node_id: "heartbeat"}
    for i in range(4):
        ids[TPDO_BASE[i] + node_id] = f"TPDO{i + 1}"
        ids[RPDO_BASE[i] + node_id] = f"RPDO{i + 1}"
    return ids
