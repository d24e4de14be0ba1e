"""What a CiA 402 drive of each supported profile maps into its PDOs, and at which COB-IDs.

``generic``: one axis per node, CiA 402 objects at sub-index 0. RPDO1 carries the controlword
(0x6040, U16) and the target velocity (0x60FF, I32); TPDO1 the statusword (0x6041, U16) and the
velocity actual (0x606C, I32); TPDO2 the position actual (0x6064, I32).

``zlac8015d``: the ZLTECH ZLAC8015D drives two motors from one node, sub-index 1 the left and 2
the right motor, with one controlword for both. Its statusword reads as one 32-bit value (the
left axis in the low 16 bits). The target velocity is in motor r/min, the velocity actual in
0.1 r/min. The two targets fill RPDO1 (2 x I32), so the controlword goes in RPDO2; TPDO1 carries
the statusword (U32), TPDO2 the two velocities (2 x I32), TPDO3 the two positions (2 x I32).

A PDO is ``(number, format, objects)``: the ``struct`` format of its data (little-endian) and the
mapped objects as ``(index, sub, bits)``, in order.
"""

from __future__ import annotations

from dataclasses import dataclass

GENERIC = "generic"
ZLAC8015D = "zlac8015d"
PROFILES: tuple[str, ...] = (GENERIC, ZLAC8015D)

CONTROLWORD = 0x6040
STATUSWORD = 0x6041
MODES_OF_OPERATION = 0x6060
MODES_OF_OPERATION_DISPLAY = 0x6061
VELOCITY_ACTUAL = 0x606C
POSITION_ACTUAL = 0x6064
TARGET_VELOCITY = 0x60FF
PROFILE_ACCELERATION = 0x6083
PROFILE_DECELERATION = 0x6084
ABORT_CONNECTION_OPTION = 0x6007
ERROR_CODE = 0x603F
PROFILE_VELOCITY_MODE = 3
#: ZLAC8015D's own communication-loss timeout [ms] (vendor object).
ZLAC_COMM_LOSS_TIMEOUT = 0x2000

Mapped = tuple[int, int, int]


@dataclass(frozen=True)
class Pdo:
    """One PDO of a drive: its number (1..4), data format and mapped objects."""

    number: int
    fmt: str
    objects: tuple[Mapped, ...]

    @property
    def length(self) -> int:
        """Data bytes."""
        return sum(bits for _, _, bits in self.objects) // 8


@dataclass(frozen=True)
class Profile:
    """The PDO layout and units of one drive profile."""

    name: str
    axes: int
    #: RPDOs the master sends every tick: the targets' and the controlword's.
    target_rpdo: Pdo
    control_rpdo: Pdo
    #: TPDOs the drive sends on every SYNC.
    status_tpdo: Pdo
    velocity_tpdo: Pdo
    position_tpdo: Pdo
    #: Sub-index of each axis in the per-axis objects (0x60FF, 0x606C, 0x6064, 0x6083/4).
    axis_subs: tuple[int, ...]
    #: Fixed velocity units per motor r/min (target, actual); None: configured.
    fixed_units: tuple[float, float] | None

    @property
    def rpdos(self) -> tuple[Pdo, ...]:
        """The distinct RPDOs, in sending order."""
        return tuple(dict.fromkeys((self.target_rpdo, self.control_rpdo)))

    @property
    def tpdos(self) -> tuple[Pdo, ...]:
        """The distinct TPDOs, in number order."""
        return tuple(dict.fromkeys((self.status_tpdo, self.velocity_tpdo, self.position_tpdo)))


_G_RPDO1 = Pdo(1, "<Hi", ((CONTROLWORD, 0, 16), (TARGET_VELOCITY, 0, 32)))
_G_TPDO1 = Pdo(1, "<Hi", ((STATUSWORD, 0, 16), (VELOCITY_ACTUAL, 0, 32)))
_G_TPDO2 = Pdo(2, "<i", ((POSITION_ACTUAL, 0, 32),))
_Z_RPDO1 = Pdo(1, "<ii", ((TARGET_VELOCITY, 1, 32), (TARGET_VELOCITY, 2, 32)))
_Z_RPDO2 = Pdo(2, "<H", ((CONTROLWORD, 0, 16),))
_Z_TPDO1 = Pdo(1, "<I", ((STATUSWORD, 0, 32),))
_Z_TPDO2 = Pdo(2, "<ii", ((VELOCITY_ACTUAL, 1, 32), (VELOCITY_ACTUAL, 2, 32)))
_Z_TPDO3 = Pdo(3, "<ii", ((POSITION_ACTUAL, 1, 32), (POSITION_ACTUAL, 2, 32)))

PROFILE_OF: dict[str, Profile] = {
    GENERIC: Profile(GENERIC, 1, _G_RPDO1, _G_RPDO1, _G_TPDO1, _G_TPDO1, _G_TPDO2, (0,), None),
    ZLAC8015D: Profile(ZLAC8015D, 2, _Z_RPDO1, _Z_RPDO2, _Z_TPDO1, _Z_TPDO2, _Z_TPDO3, (1, 2),
                       (1.0, 10.0)),
}
