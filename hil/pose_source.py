"""The external pose source: one delayed, noisy sample each cycle as ``PoseA`` and ``PoseB``.

``PoseA`` carries x, y and the valid flag, ``PoseB`` φ and the sample's age.

Delay is exact, not interpolated: the sample for the frame due at ``t`` is taken when the plant
reaches ``t − pose_delay_s`` (the emulator schedules it as an event) and queued until the
frame is sent; before the start the robot stood at its initial pose, so frames sent earlier
than one delay after the start carry that pose. ``Pose_Age`` is the delay. Noise (σ
``pose_noise_m`` on x and y each, ``pose_noise_deg`` on φ) is drawn when the frame is sent;
φ is wrapped to [−π, π). Both halves carry the same alive counter, +1 per sample.

Like :mod:`hil.wheel_feedback`, the pair is written byte-wise into two reused ``bytearray``
payloads (:attr:`PoseSource.data_a`, :attr:`PoseSource.data_b`) by an encoder built once for
the DBC layout, which is checked when it is built; :meth:`FrameCodec.bits` packs only the
constant valid flag and age, once.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any

from hil.angles import wrap_angle_rad
from hil.codec import FrameCodec, choice_value, crc8_frame8
from hil.noise import NormalStream
from hil.plant_config import PlantConfig
from omr_fw.errors import ProtocolError

# Indices of the signals in the two codecs.
_VALID, _X, _Y = 0, 1, 2
_PHI, _AGE = 0, 1


class PoseSource:
    """Samples the truth on schedule and packs the pose frame pair."""

    def __init__(self, db: Any, plant: PlantConfig, noise: NormalStream) -> None:
        msg_a = db.get_message_by_name("PoseA")
        msg_b = db.get_message_by_name("PoseB")
        if not msg_a.cycle_time or msg_a.cycle_time != msg_b.cycle_time:
            raise ProtocolError("PoseA and PoseB need the same non-zero GenMsgCycleTime",
                                "DBC: PoseA")
        self.codec_a = FrameCodec(msg_a, ("Pose_Valid", "Pose_X", "Pose_Y"))
        self.codec_b = FrameCodec(msg_b, ("Pose_Phi", "Pose_Age"))
        self.valid_value = choice_value(msg_a, "Pose_Valid", "Valid")
        self.cycle_ns = int(msg_a.cycle_time) * 1_000_000
        self.delay_ns = round(plant.pose_delay_s * 1e9)
        self.age_s = self.delay_ns * 1e-9
        self.sigma_m = plant.pose_noise_m
        self.sigma_rad = math.radians(plant.pose_noise_deg)
        self.noise = noise
        self.counter = 0
        self._samples: deque[tuple[float, float, float]] = deque()
        #: Index of the frame whose sample is taken next.
        self._next_sample_k = 0
        #: When the next sample is due (a plain attribute: the emulator reads it every event).
        self.next_sample_ns = self._sample_due_ns(0)
        self.data_a = bytearray(self.codec_a.length)
        self.data_b = bytearray(self.codec_b.length)
        #: Fill :attr:`data_a` and :attr:`data_b` with the next pair (its sample must have been
        #: taken; advances the alive counter).
        self.update: Callable[[], None] = self._build_encoder()

    def _sample_due_ns(self, k: int) -> int:
        """When frame ``k``'s sample is taken: ``delay`` before the frame, never before 0."""
        return max(0, k * self.cycle_ns - self.delay_ns)

    def take_sample(self, x_m: float, y_m: float, phi_rad: float) -> None:
        """Record the truth for the next frame."""
        self._samples.append((x_m, y_m, phi_rad))
        self._next_sample_k += 1
        self.next_sample_ns = self._sample_due_ns(self._next_sample_k)

    def _check_layout(self) -> None:
        """Refuse a DBC whose pose layout is not the one :meth:`update` writes."""
        a, b = self.codec_a, self.codec_b
        valid, age = a.fields[_VALID], b.fields[_AGE]
        if (a.length != 8 or b.length != 8 or a.counter_shift != 8 or b.counter_shift != 8
                or not (valid.shift >= 12 and valid.shift + valid.length <= 16)
                or a.byte_span(_X) != (2, 5) or a.byte_span(_Y) != (5, 8)
                or b.byte_span(_PHI) != (2, 5) or age.shift < 40):
            raise ProtocolError("layout differs from the one the emulator writes byte-wise "
                                "(CRC, counter + valid, 24-bit x, y and phi, age in bytes 5..7)",
                                "DBC: PoseA/PoseB")

    def _build_encoder(self) -> Callable[[], None]:
        """The straight-line encoder of the pair, its constants bound as closure cells.

        x, y and φ are rounded like cantools and saturated at their DBC ranges, as
        :meth:`FrameCodec.bits` does; the valid flag and the age never change, so their bytes
        are packed once by :meth:`FrameCodec.bits`.
        """
        self._check_layout()
        a, b = self.codec_a, self.codec_b
        valid_bits = a.bits(_VALID, self.valid_value) >> 8
        age_bits = b.bits(_AGE, self.age_s) >> 40
        age5, age6, age7 = age_bits & 0xFF, (age_bits >> 8) & 0xFF, age_bits >> 16
        fx, fy, fp = a.fields[_X], a.fields[_Y], b.fields[_PHI]
        x_off, x_scale, x_lo, x_hi, x_mask = fx.offset, fx.scale, fx.raw_min, fx.raw_max, fx.mask
        y_off, y_scale, y_lo, y_hi, y_mask = fy.offset, fy.scale, fy.raw_min, fy.raw_max, fy.mask
        p_off, p_scale, p_lo, p_hi, p_mask = fp.offset, fp.scale, fp.raw_min, fp.raw_max, fp.mask
        ids_a, ids_b = a.data_ids, b.data_ids
        data_a, data_b = self.data_a, self.data_b
        samples = self._samples
        noise = self.noise
        sigma_m, sigma_rad = self.sigma_m, self.sigma_rad
        counter = 0

        def update() -> None:
            nonlocal counter
            x, y, phi = samples.popleft()
            if sigma_m > 0.0:
                x += sigma_m * noise.next()
                y += sigma_m * noise.next()
            if sigma_rad > 0.0:
                phi += sigma_rad * noise.next()
            c = counter
            counter = (c + 1) & 0xF
            rx = round((x - x_off) / x_scale)
            if rx < x_lo:
                rx = x_lo
            elif rx > x_hi:
                rx = x_hi
            rx &= x_mask
            ry = round((y - y_off) / y_scale)
            if ry < y_lo:
                ry = y_lo
            elif ry > y_hi:
                ry = y_hi
            ry &= y_mask
            rp = round((wrap_angle_rad(phi) - p_off) / p_scale)
            if rp < p_lo:
                rp = p_lo
            elif rp > p_hi:
                rp = p_hi
            rp &= p_mask
            b1 = valid_bits | c
            b2, b3, b4 = rx & 0xFF, (rx >> 8) & 0xFF, rx >> 16
            b5, b6, b7 = ry & 0xFF, (ry >> 8) & 0xFF, ry >> 16
            data_a[:] = (crc8_frame8(b1, b2, b3, b4, b5, b6, b7, ids_a[c]),
                         b1, b2, b3, b4, b5, b6, b7)
            b2, b3, b4 = rp & 0xFF, (rp >> 8) & 0xFF, rp >> 16
            data_b[:] = (crc8_frame8(c, b2, b3, b4, age5, age6, age7, ids_b[c]),
                         c, b2, b3, b4, age5, age6, age7)
        return update
