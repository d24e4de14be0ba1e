"""Reading Foxglove's protobuf messages back without protobuf: the fields the tests check.

The recordings' well-known schemas (``foxglove.SceneUpdate``, ``foxglove.PoseInFrame``) are
protobuf; the tests decode the wire format directly (field numbers from the schemas the SDK
embeds in each file), so that no protobuf runtime is needed to check what was written.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any


def varint(buf: bytes, i: int) -> tuple[int, int]:
    """The varint at ``buf[i:]`` and the index after it."""
    value = shift = 0
    while True:
        b = buf[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, i


def fields(buf: bytes) -> dict[int, list[Any]]:
    """Every field of one message by number, repeated ones in order (varints, doubles, bytes)."""
    out: dict[int, list[Any]] = {}
    i = 0
    while i < len(buf):
        key, i = varint(buf, i)
        number, wire = key >> 3, key & 7
        value: Any
        if wire == 0:
            value, i = varint(buf, i)
        elif wire == 1:
            value = struct.unpack_from("<d", buf, i)[0]
            i += 8
        elif wire == 2:
            n, i = varint(buf, i)
            value = bytes(buf[i:i + n])
            i += n
        elif wire == 5:
            value = struct.unpack_from("<I", buf, i)[0]
            i += 4
        else:
            raise AssertionError(f"wire type {wire}")
        out.setdefault(number, []).append(value)
    return out


def _one(f: dict[int, list[Any]], number: int, default: Any) -> Any:
    return f[number][-1] if number in f else default


def vector3(buf: bytes) -> tuple[float, float, float]:
    """x, y, z of a ``foxglove.Vector3`` (absent fields are 0)."""
    f = fields(buf)
    return _one(f, 1, 0.0), _one(f, 2, 0.0), _one(f, 3, 0.0)


def planar_pose(buf: bytes) -> tuple[float, float, float]:
    """x [m], y [m] and yaw [rad] of a ``foxglove.Pose`` whose rotation is about z."""
    f = fields(buf)
    x, y, _ = vector3(_one(f, 1, b""))
    q = fields(_one(f, 2, b""))
    return x, y, 2.0 * math.atan2(_one(q, 3, 0.0), _one(q, 4, 0.0))


@dataclass(frozen=True)
class Entity:
    """What the tests read of a ``foxglove.SceneEntity``."""

    id: str
    frame_id: str
    stamp_ns: int
    #: (pose, size) of each cube: pose as x, y, yaw; size as x, y, z.
    cubes: list[tuple[tuple[float, float, float], tuple[float, float, float]]]
    #: Alpha of each cube's colour.
    cube_alphas: list[float]
    #: Pose of each arrow's tail, x, y, yaw.
    arrows: list[tuple[float, float, float]]


def scene_entities(data: bytes) -> dict[str, Entity]:
    """The entities of one ``foxglove.SceneUpdate`` by id."""
    out: dict[str, Entity] = {}
    for raw in fields(data).get(2, []):
        f = fields(raw)
        ts = fields(_one(f, 1, b""))
        cubes = [fields(c) for c in f.get(8, [])]
        out[_one(f, 3, b"").decode()] = Entity(
            id=_one(f, 3, b"").decode(), frame_id=_one(f, 2, b"").decode(),
            stamp_ns=_one(ts, 1, 0) * 1_000_000_000 + _one(ts, 2, 0),
            cubes=[(planar_pose(_one(c, 1, b"")), vector3(_one(c, 2, b""))) for c in cubes],
            cube_alphas=[_one(fields(_one(c, 3, b"")), 4, 0.0) for c in cubes],
            arrows=[planar_pose(_one(fields(a), 1, b"")) for a in f.get(7, [])])
    return out


def pose_in_frame(data: bytes) -> tuple[float, float, float]:
    """x [m], y [m] and yaw [rad] of a ``foxglove.PoseInFrame``."""
    return planar_pose(_one(fields(data), 3, b""))
