"""The motor controllers' feedback frames ``WheelFb1..4``: status, measured speed, encoder.

Measured speed is the motor-shaft speed ``direction × gear_ratio × ω`` plus Gaussian noise of
``speed_noise_rad_s``. The encoder counts the motor shaft: ``floor(angle × counts/rev / 2π)``
like an incremental encoder, or, with ``encoder_counts_per_rev = 0`` ("exact"), the config's
resolution rounded to the nearest count (the finest the integer signal can carry). The count
wraps modulo 2^24 into the signed 24-bit signal, as the DBC says.
"""

from __future__ import annotations

import math
from typing import Any

from hil.codec import FrameCodec, choice_value
from hil.controllers import MotorStatus
from hil.motors import WheelDrive
from hil.noise import NormalStream

# Indices of the frame's signals in its codec.
_STATUS, _SPEED, _POSITION = 0, 1, 2


class WheelFeedback:
    """Builds the feedback frame of wheel ``number`` (1..4) from its drive's state."""

    def __init__(self, db: Any, number: int, drive: WheelDrive, shaft_factor: float,
                 counts_per_rev: int, *, exact_encoder: bool, noise: NormalStream,
                 speed_noise_rad_s: float) -> None:
        message = db.get_message_by_name(f"WheelFb{number}")
        status_signal = f"W{number}_Status"
        self.codec = FrameCodec(message, (status_signal, f"W{number}_Speed",
                                          f"W{number}_Position"))
        self.status_values = {s: choice_value(message, status_signal, s.value)
                              for s in MotorStatus}
        self.drive = drive
        self.shaft_factor = shaft_factor
        self.counts_per_rad = counts_per_rev / (2.0 * math.pi)
        self.exact_encoder = exact_encoder
        self.noise = noise
        self.sigma = speed_noise_rad_s
        bits = self.codec.fields[_POSITION].length
        self._wrap = 1 << bits
        self._half = 1 << (bits - 1)
        self.counter = 0
        # The status rarely changes: its bits are packed again only when it does.
        self._status: MotorStatus | None = None
        self._status_bits = 0

    def frame(self, status: MotorStatus) -> bytearray:
        """The next frame (advances the alive counter).

        The encoder count is the motor shaft's angle in counts, wrapped into the signed signal.
        """
        codec = self.codec
        drive = self.drive
        factor = self.shaft_factor
        speed = factor * drive.omega_rad_s
        if self.sigma > 0.0:
            speed += self.sigma * self.noise.next()
        if status is not self._status:
            self._status = status
            self._status_bits = codec.bits(_STATUS, self.status_values[status])
        counts_f = factor * drive.angle_rad * self.counts_per_rad
        counts = round(counts_f) if self.exact_encoder else math.floor(counts_f)
        half = self._half
        data = codec.seal(self.counter, self._status_bits | codec.bits(_SPEED, speed)
                          | codec.bits(_POSITION, (counts + half) % self._wrap - half))
        self.counter = (self.counter + 1) & 0xF
        return data
