"""The motor side's one seam: what the loop needs from a motor-controller protocol, by name.

The loop shell (:mod:`omr_fw.runtime.firmware`) talks to the four motor controllers only through
a :class:`MotorLink`: it sends the setpoint frames every tick, an arm or disarm frame on change
and at its cycle, hands every frame on the link's feedback IDs to :meth:`MotorLink.accept`, and
reads four wheels' feedback (speed, position, status) with the tick each was received. Whether a
status means "enabled" or "faulted" is the backend's knowledge, not the loop's: status codes and
frame layouts differ from protocol to protocol.

A backend is a class in its own module, found by name in :data:`BACKENDS` and imported only when
chosen (``[motors] protocol`` in the configuration), as python-can finds its interfaces: an
unknown name, or a backend whose module does not import (a missing dependency), is a
:class:`MotorProtocolError` naming the protocol, the key and the known names. This module
depends on the standard library only, so the configuration can list the names without loading
any backend.

Frames are ``(arbitration_id, data)`` pairs whose buffers the backend preallocates and rewrites
on the next call of the same method: the loop sends them before asking again, and nothing here
allocates per tick.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from omr_fw.errors import ConfigError

Frame = tuple[int, bytearray]
Bytes = bytes | bytearray | memoryview

#: Motor protocols by name: (module, class). The first is the default.
BACKENDS: dict[str, tuple[str, str]] = {
    "omr": ("omr_fw.protocol.omr_motors", "OmrMotorLink"),
    "odrive": ("omr_fw.protocol.odrive.motors", "OdriveMotorLink"),
    "cia402": ("omr_fw.protocol.cia402.motors", "Cia402MotorLink"),
}
#: The names :data:`BACKENDS` knows, in order (the configuration's choices).
MOTOR_PROTOCOLS: tuple[str, ...] = tuple(BACKENDS)
#: The configuration key that selects the backend.
PROTOCOL_KEY = "motors.protocol"


@dataclass(frozen=True)
class Traffic:
    """One kind of frame a motor link puts on the bus, in either direction (for the bus load)."""

    name: str
    data_bytes: int
    #: Frames of this kind per tick (``cycle_s`` None) or per cycle.
    count: int
    #: Their cycle [s]; None: every tick.
    cycle_s: float | None


class MotorProtocolError(ConfigError):
    """The configured motor protocol is unknown, or its backend cannot be loaded."""


@dataclass(frozen=True)
class WheelReport:
    """One wheel's controller as the bring-up tools show it, in the protocol's own words."""

    #: Which controller: ``node 3`` (ODrive) or the feedback frame (``WheelFb3 0x183``).
    where: str
    #: Whether any frame of this controller was accepted.
    heard: bool
    #: Its state (``Enabled``, ``CLOSED_LOOP_CONTROL``; ``never heard`` before any frame).
    state: str
    #: Its latched error, "" when none.
    error: str


class MotorLink(Protocol):
    """What the loop needs from the motor controllers of the four wheels (index 0..3 = wheel 1..4).

    Feedback lists are updated only by accepted frames and read by the loop every tick:
    ``speed_rad_s`` (wheel speed as on the bus [rad/s]), ``position_counts``, ``status`` (the
    protocol's own status code, for the black box and diagnostics) and ``rx_tick`` (loop tick
    of the last accepted feedback frame, -1 = never; freshness is the loop's judgement).

    Optional, not a member: ``describe_fault() -> str``, the backend's own account of a
    MotorFault (which controller, which error), read once when the fault latches through
    :func:`describe_fault`, which falls back to :meth:`describe_wheel` without it; and
    ``describe_not_enabled() -> str``, why the motors do not report enabled (which drive, in
    which state, waiting for what), read once when the arming timeout refuses a Start through
    :func:`describe_not_enabled`.
    """

    #: Arbitration IDs whose frames :meth:`accept` consumes (the inbox routes them here).
    frame_ids: tuple[int, ...]
    #: Arbitration IDs this link sends (the loop watches them for another node's frames).
    tx_frame_ids: tuple[int, ...]
    #: Data length of each ID in :attr:`tx_frame_ids` (the loop builds one message per ID).
    tx_lengths: dict[int, int]
    #: DBC names of the frames sent every tick, whatever their cycle time (bus load).
    per_tick_messages: tuple[str, ...]
    #: Cycle [s] at which the loop repeats the last arm or disarm frames (None: every tick).
    arm_cycle_s: float | None
    #: Remote requests ``(arbitration_id, dlc)`` that make the controllers report at once (the
    #: bring-up scan asks with them); empty where the protocol has none.
    request_frames: tuple[tuple[int, int], ...]
    #: Whether :attr:`position_counts` counts the motor shaft while :attr:`speed_rad_s` is the
    #: controller's own wheel speed, so their ratio checks ``[wheels.wN] gear_ratio`` and
    #: ``direction``. False where this link derives both from one motor measurement through
    #: those keys (then a wrong key cannot show on the bus).
    counts_check_mounting: bool
    speed_rad_s: list[float]
    position_counts: list[int]
    status: list[int]
    rx_tick: list[int]

    @property
    def frames_per_tick(self) -> int:
        """Frames :meth:`setpoint_frames` returns (sent every tick)."""
        ...

    def setpoint_frames(self, w_rad_s: Sequence[float]) -> tuple[Frame, ...]:
        """The frames carrying one set of four wheel speeds [rad/s], in sending order."""
        ...

    def arm_frames(self, *, clear_fault: bool = False) -> tuple[Frame, ...]:
        """The frames that enable the motors; ``clear_fault`` also clears their latched faults."""
        ...

    def disarm_frames(self, *, clear_fault: bool = False,
                      estop: bool = False) -> tuple[Frame, ...]:
        """The frames that disable the motors (the safe state: no torque); ``clear_fault`` too.

        ``estop``: the disable of an emergency stop; a protocol with an E-stop command of its
        own sends it as well.
        """
        ...

    def accept(self, frame_id: int, data: Bytes, tick: int) -> int:
        """Take one feedback frame received at loop tick ``tick``; returns an RxStatus."""
        ...

    def motors_enabled(self) -> bool:
        """Every motor's last accepted status says it is enabled and driving."""
        ...

    def motors_faulted(self) -> bool:
        """Some motor's last accepted status reports a fault of its own (diagnostics)."""
        ...

    def describe_wheel(self, wheel: int) -> WheelReport:
        """Wheel index ``wheel``'s controller: where it is, whether heard, state and error."""
        ...

    def foreign_node(self, frame_id: int, length: int) -> int | None:
        """The node ID of a controller of this protocol that is not configured, or None.

        A frame of ``length`` bytes on ``frame_id`` that a controller of this protocol sends
        and that no configured wheel owns (a drive set to the wrong node ID); None for every
        other frame, and always where node IDs are fixed by the protocol.
        """
        ...

    def bus_traffic(self) -> tuple[Traffic, ...]:
        """Every frame of this protocol on the bus, both directions, with its rate (bus load)."""
        ...


def describe_fault(link: MotorLink) -> str:
    """Which controllers report an error, in the protocol's words, for a MotorFault's message.

    A backend may define ``describe_fault() -> str`` of its own (optional: not a member of
    :class:`MotorLink`); else every wheel whose :meth:`MotorLink.describe_wheel` names an error.
    When none does (the fault is the loop's own judgement: a motor not enabled while driving, a
    wheel that does not turn), every wheel's state is given instead, so the message still says
    which controller stopped.
    """
    own = getattr(link, "describe_fault", None)
    if callable(own):
        return str(own())
    reports = [link.describe_wheel(i) for i in range(4)]
    errors = [f"wheel {i + 1} ({r.where}): {r.error}" for i, r in enumerate(reports) if r.error]
    if errors:
        return "; ".join(errors)
    return f"no controller reports an error ({_wheel_states(reports)})"


def _wheel_states(reports: Sequence[WheelReport]) -> str:
    """Every wheel's controller and its state (and error, where it names one), in one line."""
    return ", ".join(f"wheel {i + 1} ({r.where}) {r.state}" + (f" ({r.error})" if r.error else "")
                     for i, r in enumerate(reports))


def describe_not_enabled(link: MotorLink) -> str:
    """Why the motors do not report enabled, for the arming timeout's named reason.

    A backend may define ``describe_not_enabled() -> str`` of its own (optional: not a member
    of :class:`MotorLink`; the CiA 402 one names each drive's state and what it lacks); else
    every wheel's controller and its state by :meth:`MotorLink.describe_wheel`, since the
    operator's next step is to look at the controller that did not get there.
    """
    own = getattr(link, "describe_not_enabled", None)
    if callable(own):
        return str(own())
    return _wheel_states([link.describe_wheel(i) for i in range(4)])


def motor_link_class(name: str) -> type[Any]:
    """The backend class of motor protocol ``name``, its module imported now.

    Raises :class:`MotorProtocolError` for a name :data:`BACKENDS` does not know and for a
    backend whose module or class cannot be loaded (the missing module named).
    """
    try:
        module_name, class_name = BACKENDS[name]
    except KeyError:
        raise MotorProtocolError(f"unknown motor protocol {name!r} (known: "
                                 f"{', '.join(MOTOR_PROTOCOLS)})", PROTOCOL_KEY) from None
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise MotorProtocolError(f"motor protocol {name!r} is not available: its module "
                                 f"{module_name} does not import ({exc})", PROTOCOL_KEY) from None
    cls = getattr(module, class_name, None)
    if not isinstance(cls, type):
        raise MotorProtocolError(f"motor protocol {name!r} is not available: {module_name} has "
                                 f"no class {class_name}", PROTOCOL_KEY)
    return cls


def open_motor_link(name: str, db: Any, codecs: Any = None, cfg: Any = None) -> MotorLink:
    """The motor link of protocol ``name`` on the frames of ``db`` (codecs shared when given).

    A backend whose frames are not in ``db`` (another protocol's DBC) is built from the
    configuration ``cfg`` by its ``from_config(cfg, db)``; ``db`` then names the firmware's own
    frames it shares the bus with.
    """
    cls = motor_link_class(name)
    link: MotorLink
    if hasattr(cls, "from_config"):
        if cfg is None:
            raise MotorProtocolError(f"motor protocol {name!r} is built from the "
                                     "configuration, and none was given", PROTOCOL_KEY)
        link = cls.from_config(cfg, db)
    else:
        link = cls(db, codecs)
    return link
