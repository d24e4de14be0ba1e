"""One emulated CiA 402 axis: the drive's side of the state machine, its ramp and its faults.

Written from the standard's state diagram, not from the firmware: the controlword is decoded by
its command bits (enable voltage, quick stop active low, switch on, enable operation, fault reset
on a rising edge of bit 7) and the statusword is built from the state's bits. In operation
enabled the velocity ramps towards the target at the profile acceleration; a quick stop ramps it
to zero and then switches on disabled; a disabled axis has no torque (its velocity is dropped to
zero here: the plant's coasting is the SIL's business).
"""

from __future__ import annotations

from dataclasses import dataclass

# The drive's states (this emulator's numbering).
NOT_READY, SWITCH_ON_DISABLED, READY, SWITCHED_ON, ENABLED, QUICK_STOP, FAULT_REACTION, FAULT = (
    range(8))
#: Statusword bits of each state: ready to switch on 0, switched on 1, operation enabled 2,
#: fault 3, voltage enabled 4, quick stop 5 (set = not active), switch on disabled 6.
STATUSWORD = {NOT_READY: 0x0000, SWITCH_ON_DISABLED: 0x0040, READY: 0x0031,
              SWITCHED_ON: 0x0033, ENABLED: 0x0037, QUICK_STOP: 0x0017,
              FAULT_REACTION: 0x001F, FAULT: 0x0008}
#: CiA 301 emergency error codes this emulator raises.
EMCY_HEARTBEAT = 0x8130
EMCY_OVERCURRENT = 0x2310


@dataclass
class Axis:
    """State, target and actual velocity [drive units], position [counts] of one axis."""

    accel_units_s: float
    #: Position counts per drive velocity unit and second.
    counts_per_unit_s: float = 1.0
    state: int = NOT_READY
    target: int = 0
    velocity: float = 0.0
    position: float = 0.0
    fault_code: int = 0
    #: The velocity is the plant's (its wheel drive's speed loop, set by the owner), not this
    #: axis's own ramp.
    external: bool = False
    #: The axis stays in switch on disabled whatever it is told (a failed enable check: no
    #: mains voltage, an STO input open); one past it goes on as it is.
    refusing: bool = False
    _cw: int = 0

    @property
    def statusword(self) -> int:
        """The statusword of the current state."""
        return STATUSWORD[self.state]

    def boot(self) -> None:
        """Initialisation done: switch on disabled, nothing latched."""
        self.state = SWITCH_ON_DISABLED
        self.velocity = 0.0
        self.target = 0
        self.fault_code = 0
        self._cw = 0

    def controlword(self, cw: int) -> bool:
        """Apply a controlword; True when it was a fault reset that cleared a fault."""
        rising_reset = bool(cw & 0x80) and not self._cw & 0x80
        self._cw = cw
        s = self.state
        if s == FAULT:
            if rising_reset:
                self.state = SWITCH_ON_DISABLED
                self.fault_code = 0
                return True
            return False
        if s in (NOT_READY, FAULT_REACTION) or (self.refusing and s == SWITCH_ON_DISABLED):
            return False
        voltage, quick_ok, on, op = cw & 2, cw & 4, cw & 1, cw & 8
        if not voltage:
            self._disable()
        elif not quick_ok:
            if s == ENABLED:
                self.state = QUICK_STOP
            elif s != QUICK_STOP:
                self._disable()
        elif s == QUICK_STOP:
            pass                       # leaves by disable voltage or at standstill
        elif not on:                   # shutdown
            self.state = READY
            self.velocity = 0.0 if s == ENABLED else self.velocity
        elif not op:                   # switch on / disable operation
            if s in (READY, SWITCHED_ON, ENABLED):
                self.state = SWITCHED_ON
        elif s in (READY, SWITCHED_ON, ENABLED):    # enable operation (3 + 4 from ready)
            self.state = ENABLED
        if self.state not in (ENABLED, QUICK_STOP):
            self.velocity = 0.0
        return False

    def _disable(self) -> None:
        self.state = SWITCH_ON_DISABLED
        self.velocity = 0.0

    def fault(self, code: int) -> None:
        """A fault: fault reaction now (no torque), fault at the next step."""
        if self.state not in (FAULT_REACTION, FAULT):
            self.state = FAULT_REACTION
            self.fault_code = code
            self.velocity = 0.0

    def quick_stop(self) -> None:
        """The quick stop an abort-connection option asks for."""
        if self.state == ENABLED:
            self.state = QUICK_STOP
        elif self.state in (READY, SWITCHED_ON):
            self._disable()

    def step(self, dt_s: float) -> None:
        """Advance ``dt_s``: the ramp, the quick stop, the end of a fault reaction."""
        if self.state == FAULT_REACTION:
            self.state = FAULT
            return
        if self.external:
            if self.state == QUICK_STOP and self.velocity == 0.0:
                self.state = SWITCH_ON_DISABLED
            return
        goal = float(self.target) if self.state == ENABLED else 0.0
        if self.state in (ENABLED, QUICK_STOP):
            dv = self.accel_units_s * dt_s
            v = self.velocity
            self.velocity = min(goal, v + dv) if goal > v else max(goal, v - dv)
            if self.state == QUICK_STOP and self.velocity == 0.0:
                self.state = SWITCH_ON_DISABLED
        self.position += self.velocity * dt_s * self.counts_per_unit_s
