"""Fuzzing every decoder on both sides of the bus: no exception escapes, every frame counted.

Hypothesis draws the *shape* of a frame stream (its seed, how many frames carry DBC IDs, how
many a right CRC and a next counter, how many are extended, remote, error or CAN FD frames);
numpy then generates the stream's frames fast. Each stream goes straight into the decoders,
not through the SIL, so the test run pushes well over 100 000 frames in a few seconds:

* the firmware's :class:`~omr_fw.protocol.inbox.Inbox` (motor feedback, pose, host command);
* the host tool's :class:`~omr_fw.protocol.host_link.FirmwareStatusReceiver`;
* every :class:`~omr_fw.protocol.codec.MessageCodec` (``decode_into``, ``decode_checked_into``);
* the emulator's command side (:meth:`hil.emulator.Emulator.receive`) and its codecs.

Counters: the inbox's accepted + rejected is every frame fed, and its per-reason counts add up
to its rejections; the emulator's command frames are accepted or rejected per reason, the rest
counted as other frames. A kernel receive filter would drop foreign IDs before any of these
counters sees them (SECURITY.md).
"""

from __future__ import annotations

from typing import Any

import can
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.codec import FrameCodec
from hil.e2e import crc8_profile2 as hil_crc
from hil.emulator import Emulator
from hil.plant_config import load_plant
from omr_fw.config import Config
from omr_fw.protocol.codec import build_codecs
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.e2e import CounterCheck, RxStatus, data_ids_of
from omr_fw.protocol.host_link import FirmwareStatusReceiver, HostCommandReceiver
from omr_fw.protocol.inbox import Inbox
from omr_fw.protocol.omr_motors import OmrMotorLink
from omr_fw.protocol.pose_rx import PoseReceiver

DB = load_dbc()
CODECS = build_codecs(DB)
BY_ID = {c.frame_id: c for c in CODECS.values()}
DBC_IDS = np.array(sorted(BY_ID), dtype=np.int64)
DATA_IDS = {c.frame_id: data_ids_of(c.message) for c in CODECS.values()}
HIL_CODECS = {int(m.frame_id): FrameCodec(m, tuple(
    s.name for s in m.signals if not s.name.endswith(("_CRC", "_Counter"))))
    for m in DB.messages}
EXAMPLES = 100
FRAMES_PER_STREAM = 1024


class ListBus(can.BusABC):
    """A bus that hands out a list of frames and swallows what is sent."""

    def __init__(self) -> None:
        super().__init__(channel="fuzz")
        self.frames: list[can.Message] = []
        self._i = 0

    def load(self, frames: list[can.Message]) -> None:
        self.frames = frames
        self._i = 0

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._i >= len(self.frames):
            return None, False
        self._i += 1
        return self.frames[self._i - 1], False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self._recv_internal(timeout)[0]

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass


def generate(spec: dict[str, Any]) -> list[can.Message]:
    """One stream of frames as ``spec`` shapes it (numpy, so 1024 frames cost little)."""
    rng = np.random.default_rng(spec["seed"])
    n = FRAMES_PER_STREAM
    u = rng.random((n, 6))
    ids = np.where(u[:, 0] < spec["dbc_share"], rng.choice(DBC_IDS, size=n),
                   rng.integers(0, 0x800, size=n))
    extended = u[:, 1] < spec["ext_share"]
    ids = np.where(extended, rng.integers(0, 1 << 29, size=n), ids)
    lengths = rng.integers(0, 9, size=n)
    lengths = np.where(u[:, 2] < 0.5, 8, lengths)            # most frames are 8 bytes long
    fd = u[:, 3] < spec["fd_share"]
    lengths = np.where(fd, rng.choice([12, 16, 20, 24, 32, 48, 64], size=n), lengths)
    payload = rng.integers(0, 256, size=(n, 64), dtype=np.uint8)
    counters: dict[int, int] = {}
    frames = []
    for i in range(n):
        fid = int(ids[i])
        length = int(lengths[i])
        data = bytearray(payload[i, :length].tobytes())
        if not extended[i] and fid in BY_ID and length == BY_ID[fid].length \
                and u[i, 4] < spec["valid_share"]:
            if u[i, 5] < spec["sequence_share"]:                # the next counter of its ID
                c = (counters.get(fid, -1) + 1) & 0xF
                data[1] = (data[1] & 0xF0) | c
            counters[fid] = data[1] & 0xF
            data[0] = hil_crc(data, DATA_IDS[fid][data[1] & 0xF])
        kind = float(u[i, 5])
        frames.append(can.Message(
            arbitration_id=fid, data=data, is_extended_id=bool(extended[i]),
            is_fd=bool(fd[i]), is_remote_frame=kind > 0.985 and not fd[i],
            is_error_frame=0.97 < kind <= 0.985, check=False))
    return frames


streams = st.fixed_dictionaries({
    "seed": st.integers(0, 2**63 - 1),
    "dbc_share": st.floats(0.0, 1.0),
    "ext_share": st.sampled_from([0.0, 0.01, 0.1, 0.5]),
    "fd_share": st.sampled_from([0.0, 0.01, 0.1]),
    "valid_share": st.floats(0.0, 1.0),
    "sequence_share": st.floats(0.0, 1.0),
})


class Decoders:
    """Every decoder, fresh for one stream."""

    def __init__(self) -> None:
        self.motors = OmrMotorLink(DB, CODECS)
        self.pose = PoseReceiver(DB, CODECS)
        self.host = HostCommandReceiver(DB, CODECS, min_interval_s=0.1)
        self.inbox = Inbox(DB, self.motors, self.pose, self.host)
        self.status = FirmwareStatusReceiver(DB, CODECS)
        self.checks = {fid: CounterCheck() for fid in BY_ID}
        self.scratch = {fid: c.new_values() for fid, c in BY_ID.items()}
        self.bus = ListBus()
        self.emu = Emulator(Config(), load_plant("default"), self.bus, rate_hz=100.0,
                            initial_pose=(0.0, 0.0, 0.0), db=DB)

    def feed(self, frames: list[can.Message]) -> None:
        statuses = set(RxStatus)
        for tick, msg in enumerate(frames):
            assert self.inbox.feed(msg, tick) in statuses
            fid = msg.arbitration_id
            if fid in self.status.frame_ids:
                assert self.status.accept(fid, msg.data, tick) in statuses
            codec = BY_ID.get(fid) or BY_ID[int(DBC_IDS[tick % len(DBC_IDS)])]
            assert codec.decode_into(msg.data, self.scratch[codec.frame_id]) in statuses
            assert codec.decode_checked_into(msg.data, self.checks[codec.frame_id],
                                             self.scratch[codec.frame_id]) in statuses
            hil = HIL_CODECS[codec.frame_id]
            if len(msg.data) == hil.length and hil.crc_ok(msg.data):
                assert len(hil.decode(msg.data)) == len(hil.fields)
        self.bus.load(frames)
        self.emu.receive()


@settings(max_examples=EXAMPLES, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(spec=streams)
def fuzz_one_stream(spec: dict[str, Any]) -> None:
    frames = generate(spec)
    d = Decoders()
    try:
        d.feed(frames)
    finally:
        d.bus.shutdown()
    inbox = d.inbox
    assert inbox.accepted_total + inbox.rejected_total == len(frames)
    reasons = {k: v for k, v in inbox.counters.items() if k != "incomplete_pair"}
    assert sum(reasons.values()) == inbox.rejected_total
    assert inbox.count(RxStatus.INTERNAL_ERROR) == 0, inbox.last_error
    es = d.emu.stats
    assert es.cmd_frames_received + es.other_frames == len(frames)
    assert es.cmd_frames_accepted + sum(es.rejected.values()) == es.cmd_frames_received
    TALLY["frames"] += len(frames)
    TALLY["accepted"] += inbox.accepted_total
    TALLY["emulator_accepted"] += es.cmd_frames_accepted


TALLY = {"frames": 0, "accepted": 0, "emulator_accepted": 0}


def test_fuzz_every_decoder_with_over_100k_frames() -> None:
    for key in TALLY:
        TALLY[key] = 0
    fuzz_one_stream()
    assert TALLY["frames"] >= 100_000
    # the streams were not all noise: frames got through the E2E and range checks too
    assert TALLY["accepted"] > 200
    assert TALLY["emulator_accepted"] > 100


def test_an_in_sequence_valid_stream_is_accepted() -> None:
    """The generator's valid frames are really valid (else the fuzz would prove little)."""
    frames = generate({"seed": 1, "dbc_share": 1.0, "ext_share": 0.0, "fd_share": 0.0,
                       "valid_share": 1.0, "sequence_share": 1.0})
    feedback = [m for m in frames if m.arbitration_id == 0x181 and len(m.data) == 8
                and not m.is_remote_frame and not m.is_error_frame]
    link = OmrMotorLink(DB, CODECS)
    results = [link.accept(m.arbitration_id, m.data, i) for i, m in enumerate(feedback)]
    assert results.count(RxStatus.OK) + results.count(RxStatus.OUT_OF_RANGE) == len(results)
    assert results.count(RxStatus.OK) > 0
