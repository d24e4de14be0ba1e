"""Fault injection for the SIL: named knobs, as in ArduPilot SITL and PX4.

ArduPilot SITL's ``SIM_*`` parameters and PX4's failure injection name the ways a part fails
(off, stuck, garbage, wrong, slow, delayed, intermittent); these are the same for this robot.

``omr-fw sim --inject NAME[:at=S,for=S,KEY=VALUE,...]``: every fault starts ``at`` simulated
seconds after the start of the run and lasts ``for`` seconds (0 = one tick); every parameter
has a default (:data:`REGISTRY`, printed by ``omr-fw sim --list-faults``). Where each acts:

* **rx** — between the bus and the firmware (:class:`FaultBus`, receive side): frames lost,
  frozen, replaced by wrong values. The firmware's own E2E and freshness checks must catch it.
* **tx** — between the firmware and the bus (:class:`FaultBus`, send side): frames lost,
  delayed, corrupted, reordered, replayed by the channel, or ``send()`` raising as python-can
  does on ENOBUFS or bus-off. The firmware does not see its own frames, so only the motor
  controllers' E2E check and their command timeout stand between such a fault and the wheels.
* **node** — a third node on the bus (:class:`InjectorNode`): garbage at a bus load, or a node
  replaying the firmware's frames (seen by everyone, the firmware included).
* **plant** — the emulator's hooks (:meth:`hil.emulator.Emulator.jam_wheel`, ``run_away``,
  ``set_slip``): motors and wheels that do not do what they are told; on the ODrive backend
  also the drives' own failures (a refused closed loop, a latched axis error, a watchdog
  expiry, a silent heartbeat: :class:`hil.odrive.emulator.OdriveEmulator`'s hooks).

Bus-side faults name roles (the pose, a wheel's feedback, the motor commands), and the IDs of
each role come from the motor backend on the bus (:mod:`hil.faults.roles`): the same
``cmd-loss`` drops the own protocol's MotorCmd frames or an ODrive's CAN Simple commands. A
fault that cannot act on the configured backend is refused by name (:data:`CATALOGUE`,
:func:`applicable`); where a backend reacts otherwise (no CRC or counter on CAN Simple), the
catalogue entry says so and the expected reaction follows it.
* **loop** — the SIL skips firmware ticks as a late real-time loop does (:class:`FaultRunner`).

Each fault also says what should happen (:meth:`FaultSpec.expectation`), from the firmware's
timeouts and monitors in force (:class:`Context`): the SIL report compares it with what did.
The SIL's virtual bus has no arbitration: a garbage flood does not delay the genuine frames as
it would on a real bus (where high-priority garbage starves everyone: that is ``bus-silent``).
"""

from hil.faults.bus import FaultBus, InjectorNode
from hil.faults.catalogue import (
    CATALOGUE,
    DEFAULT_AT_S,
    DEFAULT_FOR_S,
    FLAG,
    MAX_FAULT_TIME_S,
    MAX_JUMP_M,
    REGISTRY,
    FaultSpec,
    Param,
    applicable,
    describe_faults,
)
from hil.faults.effects import Effect, Env, make_effect
from hil.faults.expect import (
    STOP_MARGIN_S,
    Context,
    Expectation,
    ExpectFn,
    replay_outcome,
)
from hil.faults.parse import Injection, check_within, parse_injection
from hil.faults.runner import FaultRunner

__all__ = [
    "CATALOGUE",
    "DEFAULT_AT_S",
    "DEFAULT_FOR_S",
    "FLAG",
    "MAX_FAULT_TIME_S",
    "MAX_JUMP_M",
    "REGISTRY",
    "STOP_MARGIN_S",
    "Context",
    "Effect",
    "Env",
    "ExpectFn",
    "Expectation",
    "FaultBus",
    "FaultRunner",
    "FaultSpec",
    "Injection",
    "InjectorNode",
    "Param",
    "applicable",
    "check_within",
    "describe_faults",
    "make_effect",
    "parse_injection",
    "replay_outcome",
]
