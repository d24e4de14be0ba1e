"""CAN bus load of the firmware's frame set, from the DBC's cycle times.

The bus is the physical limit of the loop rate: the motor link's setpoint frames go every tick
(its backend's ``per_tick_messages``, :mod:`omr_fw.protocol.motor_link`), everything else at its
DBC cycle time. Worst-case bit stuffing of a classic frame with an 11-bit ID is
``(34 + 8·n) + 10 + floor((34 + 8·n − 1) / 4)`` bits plus 3 bits of interframe space: 135 bits for
8 data bytes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from omr_fw.protocol.motor_link import MOTOR_PROTOCOLS, motor_link_class


def per_tick_messages(protocol: str) -> tuple[str, ...]:
    """DBC names of the frames motor protocol ``protocol`` sends every tick (its backend's)."""
    return tuple(motor_link_class(protocol).per_tick_messages)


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


def bus_load(db: Any, rate_hz: float, bitrate: int,
             protocol: str = MOTOR_PROTOCOLS[0]) -> BusLoad:
    """Load of every cyclic DBC message plus motor protocol ``protocol``'s per-tick frames."""
    per_tick = per_tick_messages(protocol)
    bits = 0.0
    frames = 0.0
    for msg in db.messages:
        if msg.name in per_tick:
            per_s = rate_hz
        elif msg.cycle_time:
            per_s = 1000.0 / msg.cycle_time
        else:
            continue
        frames += per_s
        bits += per_s * frame_bits_worst_case(msg.length)
    return BusLoad(rate_hz=rate_hz, bitrate=bitrate, bits_per_s=bits, frames_per_s=frames)


def max_rate_hz(db: Any, bitrate: int, fraction: float = 1.0,
                protocol: str = MOTOR_PROTOCOLS[0]) -> float:
    """Highest loop rate whose load stays at or below ``fraction`` of the bitrate."""
    base = bus_load(db, 0.0, bitrate, protocol).bits_per_s
    names = per_tick_messages(protocol)
    per_tick = sum(frame_bits_worst_case(m.length) for m in db.messages if m.name in names)
    return max(0.0, (fraction * bitrate - base) / per_tick)
