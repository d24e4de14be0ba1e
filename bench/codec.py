"""Packer, unpacker and CRC against cantools on the same frames, bit-exactness asserted.

Why these pairs: they are what each side of the tick would call per frame.

* **pack**: the firmware's ``MessageCodec.encode_into`` (clamp, round, shift, counter, CRC) against
  cantools ``Message.encode(..., strict=True)`` followed by
  ``cantools.autosar.end_to_end.compute_profile2_crc`` into byte 0, the same frame from the same
  values. Also reported against ``Message.encode`` alone (cantools without its CRC: the
  conservative ratio, ours still computes the CRC).
* **unpack**: ``MessageCodec.unpack_into`` against ``Message.decode(decode_choices=False)``;
  and the receive path with the CRC check, ``decode_into`` against decode + cantools' CRC.
* **crc**: ``crc8_profile2`` against ``compute_profile2_crc`` on the same payloads.

Frames: the setpoint frames the firmware sent in the 100 Hz SIL (pack), the feedback and pose
frames the emulator sent (unpack), all of them (CRC). Each timing is the best of several passes
over the whole list (noise only adds time). Bit-exactness is asserted on those frames and on
random values over every signal's full range for every DBC message (a mismatch exits non-zero).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from cantools.autosar.end_to_end import compute_profile2_crc

from bench.common import Capture, Frame
from omr_fw.protocol.codec import MessageCodec, build_codecs
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.e2e import crc8_profile2

PACK_MESSAGES = ("MotorCmdA", "MotorCmdB")
UNPACK_MESSAGES = ("WheelFb1", "WheelFb2", "WheelFb3", "WheelFb4", "PoseA", "PoseB")


def _per_op_ns(fn: Callable[[], int], repeat: int) -> float:
    """Best-of-``repeat`` time of ``fn`` divided by the operation count it returns [ns]."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter_ns()
        n = fn()
        best = min(best, (time.perf_counter_ns() - t0) / n)
    return best


def cantools_frame(msg: Any, codec: MessageCodec, values: list[float], counter: int) -> bytes:
    """The frame cantools builds: encode the signals with counter and CRC 0, then its CRC."""
    sig: dict[str, float] = dict(zip(codec.signals, values, strict=True))
    sig[f"{codec.name}_Counter"] = counter
    sig[f"{codec.name}_CRC"] = 0
    payload = bytearray(msg.encode(sig, scaling=True, padding=False, strict=True))
    crc = compute_profile2_crc(bytes(payload), codec.data_ids[counter])
    assert crc is not None
    payload[0] = crc
    return bytes(payload)


def _random_values(codec: MessageCodec, msg: Any, rng: np.random.Generator, n: int
                   ) -> list[list[float]]:
    """``n`` value sets over each signal's full range: grid points, uniform floats, the ends."""
    sigs = {s.name: s for s in msg.signals}
    cols = []
    for name, lo, hi in zip(codec.signals, codec.minima, codec.maxima, strict=True):
        s = sigs[name]
        if s.choices:
            col = rng.choice(np.array(sorted(int(c) for c in s.choices), dtype=np.float64), n)
        else:
            raw_lo = round((lo - s.offset) / s.scale)
            raw_hi = round((hi - s.offset) / s.scale)
            grid = rng.integers(raw_lo, raw_hi, n, endpoint=True) * s.scale + s.offset
            uni = rng.uniform(lo, hi, n)
            col = np.where(rng.random(n) < 0.5, grid, uni)
            col[:2] = (lo, hi)
            col = np.clip(col, lo, hi)
        cols.append(col)
    return [[float(c[i]) for c in cols] for i in range(n)]


def check_all_messages(n_per_message: int, seed: int = 5) -> int:
    """Bit-exact pack, unpack and CRC against cantools for every DBC message; frames checked."""
    db = load_dbc()
    codecs = build_codecs(db)
    rng = np.random.default_rng(seed)
    checked = 0
    for msg in db.messages:
        codec = codecs[msg.name]
        out = bytearray(codec.length)
        vals = codec.new_values()
        for i, values in enumerate(_random_values(codec, msg, rng, n_per_message)):
            counter = i % 16
            codec.encode_into(values, counter, out)
            ref = cantools_frame(msg, codec, values, counter)
            assert bytes(out) == ref, f"{msg.name}: pack differs from cantools for {values}"
            assert crc8_profile2(ref, codec.data_ids[counter]) == compute_profile2_crc(
                ref, codec.data_ids[counter]), f"{msg.name}: CRC differs from cantools"
            codec.unpack_into(ref, vals)
            dec = msg.decode(ref, decode_choices=False, scaling=True)
            assert vals == [dec[s] for s in codec.signals], \
                f"{msg.name}: unpack differs from cantools for {ref.hex()}"
            checked += 1
    return checked


def bench_codec(cap: Capture, repeat: int, max_frames: int | None = None) -> dict[str, Any]:
    """Speed-ups over cantools on the SIL's frames, and the bit-exactness checks on them."""
    db = load_dbc()
    codecs = build_codecs(db)
    by_id = {c.frame_id: c for c in codecs.values()}
    msgs = {int(m.frame_id): m for m in db.messages}
    pack_ids = {codecs[n].frame_id for n in PACK_MESSAGES}
    unpack_ids = {codecs[n].frame_id for n in UNPACK_MESSAGES}
    tx: list[Frame] = [f for t in cap.ticks for f in t.tx if f[0] in pack_ids]
    rx: list[Frame] = [f for t in cap.ticks for f in t.rx if f[0] in unpack_ids]
    if max_frames is not None:
        tx, rx = tx[:max_frames], rx[:max_frames]
    every: list[Frame] = tx + rx

    # pack inputs: the values and counter of each setpoint frame the firmware sent
    pack_in: list[tuple[MessageCodec, Any, list[float], int, bytearray]] = []
    for fid, data in tx:
        codec = by_id[fid]
        vals = codec.new_values()
        codec.unpack_into(data, vals)
        pack_in.append((codec, msgs[fid], vals, data[1] & 0x0F, bytearray(codec.length)))
    for (codec, msg, vals, counter, out), (_, data) in zip(pack_in, tx, strict=True):
        codec.encode_into(vals, counter, out)
        assert bytes(out) == data, "re-packing a SIL frame changed it"
        assert cantools_frame(msg, codec, vals, counter) == data, "cantools packs it otherwise"
    pack_dicts = []
    for codec, _msg, vals, counter, _out in pack_in:
        d: dict[str, float] = dict(zip(codec.signals, vals, strict=True))
        d[f"{codec.name}_Counter"] = counter
        d[f"{codec.name}_CRC"] = 0
        pack_dicts.append((d, codec.data_ids[counter]))

    def ours_pack() -> int:
        for codec, _msg, vals, counter, out in pack_in:
            codec.encode_into(vals, counter, out)
        return len(pack_in)

    def cantools_pack() -> int:
        for (d, data_id), (_c, msg, _v, _n, _o) in zip(pack_dicts, pack_in, strict=True):
            payload = bytearray(msg.encode(d, scaling=True, padding=False, strict=True))
            payload[0] = compute_profile2_crc(bytes(payload), data_id)  # type: ignore[assignment]
        return len(pack_in)

    def cantools_encode_only() -> int:
        for (d, _id), (_c, msg, _v, _n, _o) in zip(pack_dicts, pack_in, strict=True):
            msg.encode(d, scaling=True, padding=False, strict=True)
        return len(pack_in)

    # unpack inputs
    unpack_in = [(by_id[fid], msgs[fid], data, by_id[fid].new_values()) for fid, data in rx]
    for codec, msg, data, vals in unpack_in:
        assert codec.decode_into(data, vals) == 0, f"{codec.name}: SIL frame rejected"
        dec = msg.decode(data, decode_choices=False, scaling=True)
        assert vals == [dec[s] for s in codec.signals], f"{codec.name}: unpack differs"

    def ours_unpack() -> int:
        for codec, _msg, data, vals in unpack_in:
            codec.unpack_into(data, vals)
        return len(unpack_in)

    def cantools_unpack() -> int:
        for _codec, msg, data, _vals in unpack_in:
            msg.decode(data, decode_choices=False, scaling=True)
        return len(unpack_in)

    def ours_rx() -> int:
        for codec, _msg, data, vals in unpack_in:
            codec.decode_into(data, vals)
        return len(unpack_in)

    rx_ids = [codec.data_ids[data[1] & 0x0F] for codec, _m, data, _v in unpack_in]

    def cantools_rx() -> int:
        for (_codec, msg, data, _vals), data_id in zip(unpack_in, rx_ids, strict=True):
            if compute_profile2_crc(data, data_id) == data[0]:
                msg.decode(data, decode_choices=False, scaling=True)
        return len(unpack_in)

    # CRC inputs: every frame with its data ID
    crc_in = [(data, by_id[fid].data_ids[data[1] & 0x0F]) for fid, data in every]
    for data, data_id in crc_in:
        ours = crc8_profile2(data, data_id)
        assert ours == compute_profile2_crc(data, data_id) == data[0], "CRC differs"

    def ours_crc() -> int:
        for data, data_id in crc_in:
            crc8_profile2(data, data_id)
        return len(crc_in)

    def cantools_crc() -> int:
        for data, data_id in crc_in:
            compute_profile2_crc(data, data_id)
        return len(crc_in)

    ns = {name: _per_op_ns(fn, repeat) for name, fn in (
        ("pack_ours", ours_pack), ("pack_cantools", cantools_pack),
        ("encode_cantools", cantools_encode_only),
        ("unpack_ours", ours_unpack), ("unpack_cantools", cantools_unpack),
        ("rx_ours", ours_rx), ("rx_cantools", cantools_rx),
        ("crc_ours", ours_crc), ("crc_cantools", cantools_crc))}
    return {
        "ns_per_frame": ns,
        "pack_speedup": ns["pack_cantools"] / ns["pack_ours"],
        "pack_speedup_vs_encode_only": ns["encode_cantools"] / ns["pack_ours"],
        "unpack_speedup": ns["unpack_cantools"] / ns["unpack_ours"],
        "rx_speedup": ns["rx_cantools"] / ns["rx_ours"],
        "crc_speedup": ns["crc_cantools"] / ns["crc_ours"],
        "frames": {"pack": len(pack_in), "unpack": len(unpack_in), "crc": len(crc_in)},
        "bit_exact": True,
    }
