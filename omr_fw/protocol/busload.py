"""CAN bus load of the firmware's frame set: its own DBC's frames and the motor link's.

The bus is the physical limit of the loop rate. The firmware's own frames (host, pose, status,
telemetry) go at their DBC cycle times; the motor side is whatever the configured backend puts
on the bus in both directions (:class:`Traffic`, from its ``bus_traffic()``): the own
protocol's setpoints every tick and feedback at its cycle, an ODrive's Set_Input_Vel every tick
and its heartbeats and encoder estimates at theirs. The own protocol's motor frames in the DBC
(:data:`~omr_fw.protocol.omr_motors.MOTOR_MESSAGES`) count only through its backend.

Worst-case bit stuffing of a classic frame with an 11-bit ID is
``(34 + 8·n) + 10 + floor((34 + 8·n − 1) / 4)`` bits plus 3 bits of interframe space: 135 bits for
8 data bytes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from omr_fw.protocol.motor_link import Traffic
from omr_fw.protocol.omr_motors import MOTOR_MESSAGES, omr_bus_traffic


def frame_bits_worst_case(data_bytes: int) -> int:
    """Bits on the wire of one classic standard-ID frame with worst-case stuffing."""
    payload_bits = 8 * data_bytes
    stuffable = 34 + payload_bits
    # 34 + 8n stuffable bits (SOF..CRC), 10 fixed (delimiters, ACK, EOF), 3 interframe space.
    return stuffable + 13 + (stuffable - 1) // 4


@dataclass(frozen=True)
class BusLoad:
    """Bus load at one loop rate and bitrate."""

    rate_hz: float
    bitrate: int
    bits_per_s: float
    frames_per_s: float

    @property
    def fraction(self) -> float:
        """Load as a fraction of the bitrate (1.0 = saturated)."""
        return self.bits_per_s / self.bitrate


def _per_s(t: Traffic, rate_hz: float) -> float:
    return t.count * (rate_hz if t.cycle_s is None else 1.0 / t.cycle_s)


def _frame_set(db: Any, traffic: Sequence[Traffic] | None) -> tuple[Traffic, ...]:
    """The firmware's own cyclic frames of ``db`` and the motor side (default: the own one's)."""
    own = tuple(Traffic(m.name, m.length, 1, m.cycle_time / 1000.0) for m in db.messages
                if m.name not in MOTOR_MESSAGES and m.cycle_time)
    return own + tuple(omr_bus_traffic(db) if traffic is None else traffic)


def bus_load(db: Any, rate_hz: float, bitrate: int,
             traffic: Sequence[Traffic] | None = None) -> BusLoad:
    """Load of the firmware's cyclic frames in ``db`` plus the motor link's ``traffic``.

    ``traffic`` is the configured backend's ``bus_traffic()`` (:func:`motor_traffic`); None
    stands for the own motor protocol's frames in ``db``.
    """
    bits = 0.0
    frames = 0.0
    for t in _frame_set(db, traffic):
        per_s = _per_s(t, rate_hz)
        frames += per_s
        bits += per_s * frame_bits_worst_case(t.data_bytes)
    return BusLoad(rate_hz=rate_hz, bitrate=bitrate, bits_per_s=bits, frames_per_s=frames)


def max_rate_hz(db: Any, bitrate: int, fraction: float = 1.0,
                traffic: Sequence[Traffic] | None = None) -> float:
    """Highest loop rate whose load stays at or below ``fraction`` of the bitrate."""
    frame_set = _frame_set(db, traffic)
    base = bus_load(db, 0.0, bitrate, traffic).bits_per_s
    per_tick = sum(t.count * frame_bits_worst_case(t.data_bytes) for t in frame_set
                   if t.cycle_s is None)
    return max(0.0, (fraction * bitrate - base) / per_tick)


def motor_traffic(cfg: Any, db: Any) -> tuple[Traffic, ...]:
    """What the motor link ``cfg`` configures puts on the bus (its backend built once).

    Raises the backend's ConfigError (an unknown protocol, a node ID on the firmware's frames).
    """
    from omr_fw.protocol.motor_link import open_motor_link  # noqa: PLC0415 (import cycle)

    return tuple(open_motor_link(cfg.motors.protocol, db, cfg=cfg).bus_traffic())
