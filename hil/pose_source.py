"""The external pose source: one delayed, noisy sample each cycle as ``PoseA`` and ``PoseB``.

``PoseA`` carries x, y and the valid flag, ``PoseB`` φ and the sample's age.

Delay is exact, not interpolated: the sample for the frame due at ``t`` is taken when the plant
reaches ``t − pose_delay_s`` (the emulator schedules it as an event) and queued until the
frame is sent; before the start the robot stood at its initial pose, so frames sent earlier
than one delay after the start carry that pose. ``Pose_Age`` is the delay. Noise (σ
``pose_noise_m`` on x and y each, ``pose_noise_deg`` on φ) is drawn when the frame is sent;
φ is wrapped to [−π, π). Both halves carry the same alive counter, +1 per sample.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

from hil.codec import FrameCodec, choice_value
from hil.noise import NormalStream
from hil.plant_config import PlantConfig
from hil.robot import wrap_pi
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
        # The valid flag and the age never change: packed once.
        self._valid_bits = self.codec_a.bits(_VALID, self.valid_value)
        self._age_bits = self.codec_b.bits(_AGE, self.age_s)
        self.sigma_m = plant.pose_noise_m
        self.sigma_rad = math.radians(plant.pose_noise_deg)
        self.noise = noise
        self.counter = 0
        self._samples: deque[tuple[float, float, float]] = deque()
        #: Index of the frame whose sample is taken next.
        self._next_sample_k = 0
        #: When the next sample is due (a plain attribute: the emulator reads it every event).
        self.next_sample_ns = self._sample_due_ns(0)

    def _sample_due_ns(self, k: int) -> int:
        """When frame ``k``'s sample is taken: ``delay`` before the frame, never before 0."""
        return max(0, k * self.cycle_ns - self.delay_ns)

    def take_sample(self, x_m: float, y_m: float, phi_rad: float) -> None:
        """Record the truth for the next frame."""
        self._samples.append((x_m, y_m, phi_rad))
        self._next_sample_k += 1
        self.next_sample_ns = self._sample_due_ns(self._next_sample_k)

    def frames(self) -> tuple[bytearray, bytearray]:
        """The next ``PoseA``/``PoseB`` pair (its sample must have been taken)."""
        x, y, phi = self._samples.popleft()
        if self.sigma_m > 0.0:
            x += self.sigma_m * self.noise.next()
            y += self.sigma_m * self.noise.next()
        if self.sigma_rad > 0.0:
            phi += self.sigma_rad * self.noise.next()
        c = self.counter
        self.counter = (c + 1) & 0xF
        a, b = self.codec_a, self.codec_b
        return (a.seal(c, self._valid_bits | a.bits(_X, x) | a.bits(_Y, y)),
                b.seal(c, b.bits(_PHI, wrap_pi(phi)) | self._age_bits))
