"""The motor controllers' feedback frames ``WheelFb1..4``: status, measured speed, encoder.

Measured speed is the wheel speed ω (the DBC's units: the controller divides its shaft speed by
the motor's direction and gear ratio) plus Gaussian noise of ``speed_noise_rad_s``. The encoder
counts the motor shaft, ``direction × gear_ratio × wheel angle``: ``floor(shaft angle ×
counts/rev / 2π)`` like an incremental encoder, or, with an exact encoder, the same rounded to the
nearest count (the finest the integer signal can carry); counts/rev is the robot's
(``robot.encoder_counts_per_rev``). The count wraps modulo 2^24 into the signed 24-bit signal, as
the DBC says.

Why a byte-wise encoder instead of :meth:`FrameCodec.bits` / :meth:`FrameCodec.seal`: the SIL
sends four of these frames every tick, and the generic path ORs the signals into a 64-bit word
(multi-digit integer shifts are slow on CPython) and runs the CRC as a loop. Here each frame is
written straight into its reused ``bytearray`` as the bytes the DBC layout puts there, and the
CRC is computed from those same integers (:func:`~hil.codec.crc8_frame8`), so no byte is read
back. The layout is checked against the DBC when the encoder is built; packing the same values
through ``bits``/``seal`` gives the same bytes (a test checks it).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from hil.codec import FrameCodec, choice_value, crc8_frame8
from hil.controllers import MotorStatus
from hil.motors import WheelDrive
from hil.noise import NormalStream
from omr_fw.errors import ProtocolError

# Indices of the frame's signals in its codec.
_STATUS, _SPEED, _POSITION = 0, 1, 2


class WheelFeedback:
    """Builds the feedback frame of wheel ``number`` (1..4) from its drive's state.

    :attr:`data` is the frame's payload, refilled in place by :meth:`update` every cycle (the
    emulator's ``can.Message`` for the frame holds this very ``bytearray``).
    """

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
        self.data = bytearray(self.codec.length)
        #: Fill :attr:`data` with the next frame for this status (advances the alive counter).
        self.update: Callable[[MotorStatus], None] = self._build_encoder()

    def _check_layout(self) -> None:
        """Refuse a DBC whose ``WheelFb`` layout is not the one :meth:`update` writes."""
        codec = self.codec
        status = codec.fields[_STATUS]
        position = codec.fields[_POSITION]
        bits = position.length
        if (codec.length != 8 or codec.counter_shift != 8
                or not (status.shift >= 12 and status.shift + status.length <= 16)
                or codec.byte_span(_SPEED) != (2, 5) or codec.byte_span(_POSITION) != (5, 8)
                or not position.signed or position.scale != 1.0 or position.offset != 0.0
                or (position.raw_min, position.raw_max) != (-(1 << (bits - 1)),
                                                            (1 << (bits - 1)) - 1)):
            raise ProtocolError("layout differs from the one the emulator writes byte-wise "
                                "(CRC, counter + status, 24-bit speed, 24-bit signed count)",
                                f"DBC: {codec.name}")

    def _build_encoder(self) -> Callable[[MotorStatus], None]:
        """The straight-line encoder of this frame, its constants bound as closure cells.

        The position is the count modulo 2^24, which is the signed wrapped count in two's
        complement, so it needs neither scaling nor saturation (checked in the layout).
        """
        self._check_layout()
        codec = self.codec
        speed = codec.fields[_SPEED]
        sp_scale, sp_offset, sp_lo, sp_hi = speed.scale, speed.offset, speed.raw_min, speed.raw_max
        sp_mask = speed.mask
        wrap = 1 << codec.fields[_POSITION].length
        ids = codec.data_ids
        data = self.data
        drive = self.drive
        noise = self.noise
        sigma = self.sigma
        factor = self.shaft_factor
        counts_per_rad = self.counts_per_rad
        exact = self.exact_encoder
        floor = math.floor
        status_values = self.status_values
        counter = 0
        # The status rarely changes: its bits of byte 1 are packed again only when it does.
        last_status: MotorStatus | None = None
        status_bits = 0

        def update(status: MotorStatus) -> None:
            nonlocal counter, last_status, status_bits
            value = drive.omega_rad_s
            if sigma > 0.0:
                value += sigma * noise.next()
            if status is not last_status:
                last_status = status
                status_bits = codec.bits(_STATUS, status_values[status]) >> 8
            sp = round((value - sp_offset) / sp_scale)
            if sp < sp_lo:
                sp = sp_lo
            elif sp > sp_hi:
                sp = sp_hi
            sp &= sp_mask
            counts_f = factor * drive.angle_rad * counts_per_rad
            pos = (round(counts_f) if exact else floor(counts_f)) % wrap
            c = counter
            counter = (c + 1) & 0xF
            b1 = status_bits | c
            b2 = sp & 0xFF
            b3 = (sp >> 8) & 0xFF
            b4 = sp >> 16
            b5 = pos & 0xFF
            b6 = (pos >> 8) & 0xFF
            b7 = pos >> 16
            data[:] = (crc8_frame8(b1, b2, b3, b4, b5, b6, b7, ids[c]),
                       b1, b2, b3, b4, b5, b6, b7)
        return update
