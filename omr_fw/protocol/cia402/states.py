"""The CiA 402 drive state machine as the master sees it: statusword in, controlword out.

A drive reports its state in the statusword (0x6041) and is driven by the controlword (0x6040).
The state is a bit pattern under a mask (CiA 402, "device control"): bits 0..3 (ready to switch
on, switched on, operation enabled, fault), bit 5 (quick stop, active low) and bit 6 (switch on
disabled); bit 4 (voltage enabled) and the upper bits carry no state. A pattern the standard does
not define is :attr:`DriveState.UNKNOWN`, which the master treats like a drive that is not ready.

The master steps a drive one transition per statusword it sees: it sends the command of the next
transition towards operation enabled, reads the new statusword (the drive's answer) and sends the
next. Fault reset is the rising edge of bit 7, so its controlword must follow one without bit 7;
:func:`controlword_towards` never sets bit 7, and the link sends :data:`CW_FAULT_RESET` only in a
frame of its own after one of those.
"""

from __future__ import annotations

from enum import IntEnum


class DriveState(IntEnum):
    """The states of the CiA 402 power drive system (their numbers are this firmware's own)."""

    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7
    #: A statusword whose state bits match no pattern of the standard.
    UNKNOWN = 8


#: (mask, value, state) of the statusword, as CiA 402 defines them.
STATUSWORD_PATTERNS: tuple[tuple[int, int, DriveState], ...] = (
    (0x4F, 0x00, DriveState.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, DriveState.SWITCH_ON_DISABLED),
    (0x6F, 0x21, DriveState.READY_TO_SWITCH_ON),
    (0x6F, 0x23, DriveState.SWITCHED_ON),
    (0x6F, 0x27, DriveState.OPERATION_ENABLED),
    (0x6F, 0x07, DriveState.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, DriveState.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, DriveState.FAULT),
)

#: Controlword commands (bits 0 switch on, 1 enable voltage, 2 quick stop (active low),
#: 3 enable operation, 7 fault reset).
CW_DISABLE_VOLTAGE = 0x00
CW_QUICK_STOP = 0x02
CW_SHUTDOWN = 0x06
CW_SWITCH_ON = 0x07
CW_ENABLE_OPERATION = 0x0F
CW_FAULT_RESET = 0x80

#: The statusword's state bits (0..3, 5, 6): 128 combinations, looked up in a table.
_STATE_BITS = 0x6F


def _classify(bits: int) -> DriveState:
    for mask, value, state in STATUSWORD_PATTERNS:
        if bits & mask == value:
            return state
    return DriveState.UNKNOWN


#: The state of every value of the state bits, indexed by ``statusword & 0x6F`` (0..0x6F).
_STATE_OF = tuple(_classify(b) for b in range(_STATE_BITS + 1))


def state_of(statusword: int) -> DriveState:
    """The drive state a statusword reports (one table lookup)."""
    return _STATE_OF[statusword & _STATE_BITS]


#: The command of the next transition towards operation enabled, per state (bit 7 never set).
#: Quick stop active goes through switch on disabled (transition 12): whether a drive may go
#: back to operation enabled from it directly depends on its quick stop option code.
_TOWARDS_ENABLED: dict[DriveState, int] = {
    DriveState.NOT_READY_TO_SWITCH_ON: CW_DISABLE_VOLTAGE,   # the drive moves on by itself
    DriveState.SWITCH_ON_DISABLED: CW_SHUTDOWN,               # transition 2
    DriveState.READY_TO_SWITCH_ON: CW_SWITCH_ON,              # transition 3
    DriveState.SWITCHED_ON: CW_ENABLE_OPERATION,              # transition 4
    DriveState.OPERATION_ENABLED: CW_ENABLE_OPERATION,        # stay
    DriveState.QUICK_STOP_ACTIVE: CW_DISABLE_VOLTAGE,         # transition 12
    DriveState.FAULT_REACTION_ACTIVE: CW_DISABLE_VOLTAGE,     # the drive moves on by itself
    DriveState.FAULT: CW_DISABLE_VOLTAGE,                     # only a fault reset leaves it
    DriveState.UNKNOWN: CW_DISABLE_VOLTAGE,
}
#: Indexed by state number: the hot path's lookup.
TOWARDS_ENABLED: tuple[int, ...] = tuple(_TOWARDS_ENABLED[s] for s in DriveState)


def controlword_towards(state: DriveState, *, enable: bool, quick_stop: bool = False) -> int:
    """The controlword that moves a drive in ``state`` one step towards what the loop wants.

    ``enable``: towards operation enabled. Otherwise disable voltage (transitions 7, 9, 10, 12:
    no torque at once), or quick stop (transition 11: the drive brakes at its quick stop
    deceleration first) with ``quick_stop``.
    """
    if enable:
        return TOWARDS_ENABLED[state]
    return CW_QUICK_STOP if quick_stop else CW_DISABLE_VOLTAGE
