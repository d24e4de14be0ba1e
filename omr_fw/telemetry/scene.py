"""The robot as Foxglove draws it in a 3D panel: a ``foxglove.SceneEntity`` of its footprint.

A pose arrow says where the robot is; an entity the size of the configured robot also shows
how far its corners swing, which is what matters near an obstacle. The entity is built in the
frame :data:`~omr_fw.telemetry.recording.FRAME` from the pose alone: a box the configured
wheelbase × track width, the four wheels as small boxes at the corners (2r long, tilted
with the body), and an arrow along the heading. Everything that does not depend on the pose
(sizes, colours, the wheels' offsets in the body frame) is made once in
:class:`RobotDrawing`'s constructor; a pose costs a few products and the message objects.

A 3D view needs no more than :data:`SCENE_RATE_HZ` (a robot at 1 m/s moves 4 cm between two
scenes; the pose topics keep every tick for plots): :func:`scene_every` gives the decimation,
which keeps the telemetry writer's work small at 100 Hz and above (a scene is some twenty
message objects, a pose three).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

#: Rate the scene and the gains are sent at, at most [Hz]: enough for a 3D view.
SCENE_RATE_HZ = 25.0
#: Height of the body's box [m] (drawing only: the configuration has no height).
BODY_HEIGHT_M = 0.05
#: Width of a wheel's box [m] (drawing only).
WHEEL_WIDTH_M = 0.04


def scene_every(rate_hz: float) -> int:
    """Ticks between two scene messages: 1 up to :data:`SCENE_RATE_HZ`, 4 at 100 Hz."""
    return max(1, math.ceil(rate_hz / SCENE_RATE_HZ - 1e-9))


@dataclass(frozen=True)
class Footprint:
    """The geometry the drawing needs, from ``[robot]`` of the configuration."""

    wheelbase_m: float
    track_width_m: float
    wheel_radius_m: float

    @classmethod
    def of(cls, cfg: Any) -> Footprint:
        """The footprint of a :class:`omr_fw.config.Config`."""
        r = cfg.robot
        return cls(float(r.wheelbase_m), float(r.track_width_m), float(r.wheel_radius_m))


@dataclass(frozen=True)
class Look:
    """Colours of one drawn robot: body, wheels and arrow as RGBA in [0, 1]."""

    body: tuple[float, float, float, float]
    wheels: tuple[float, float, float, float]
    arrow: tuple[float, float, float, float]


#: The firmware's estimate (orange, the colour of ``/firmware/pose`` in the layout).
ESTIMATE = Look((1.0, 0.6, 0.2, 0.8), (0.2, 0.2, 0.2, 0.9), (1.0, 0.4, 0.0, 1.0))
#: The reference robot: a translucent ghost in the path's blue.
GHOST = Look((0.2, 0.6, 1.0, 0.25), (0.2, 0.6, 1.0, 0.25), (0.2, 0.6, 1.0, 0.5))
#: The emulator's ground truth (green, the colour of ``/truth/pose``).
TRUTH = Look((0.2, 0.8, 0.4, 0.8), (0.2, 0.2, 0.2, 0.9), (0.1, 0.6, 0.2, 1.0))


class RobotDrawing:
    """Scene entities of one robot's footprint at a pose (module docstring).

    ``m``: the SDK's messages module; ``frame``: the frame the poses are in.
    """

    def __init__(self, m: Any, footprint: Footprint, frame: str) -> None:
        self._m = m
        self._frame = frame
        fp = footprint
        half_l, half_d, r = 0.5 * fp.wheelbase_m, 0.5 * fp.track_width_m, fp.wheel_radius_m
        #: Wheel centres in the body frame: front-left, front-right, rear-left, rear-right.
        self._wheels_xy = ((half_l, half_d), (half_l, -half_d), (-half_l, half_d),
                           (-half_l, -half_d))
        self._z_m = r
        self._body_size = m.Vector3(x=fp.wheelbase_m, y=fp.track_width_m, z=BODY_HEIGHT_M)
        self._wheel_size = m.Vector3(x=2.0 * r, y=WHEEL_WIDTH_M, z=2.0 * r)
        self._shaft_m = 0.6 * fp.wheelbase_m
        self._head_m = 0.25 * fp.wheelbase_m
        self._arrow_z_m = r + 0.5 * BODY_HEIGHT_M + 0.01
        self._colors: dict[Look, tuple[Any, Any, Any]] = {}

    def _palette(self, look: Look) -> tuple[Any, Any, Any]:
        made = self._colors.get(look)
        if made is None:
            c = self._m.Color
            made = tuple(c(r=v[0], g=v[1], b=v[2], a=v[3])
                         for v in (look.body, look.wheels, look.arrow))
            self._colors[look] = made
        return made

    def entity(self, stamp: Any, entity_id: str, pose_m_rad: tuple[float, float, float],
               look: Look) -> Any:
        """The entity ``entity_id`` at the pose x [m], y [m], heading [rad].

        ``stamp``: a ``foxglove.Timestamp``.
        """
        m = self._m
        x_m, y_m, phi_rad = pose_m_rad
        body_color, wheel_color, arrow_color = self._palette(look)
        half = 0.5 * phi_rad
        q = m.Quaternion(x=0.0, y=0.0, z=math.sin(half), w=math.cos(half))
        c, s = math.cos(phi_rad), math.sin(phi_rad)
        z = self._z_m
        cubes = [m.CubePrimitive(pose=m.Pose(position=m.Vector3(x=x_m, y=y_m, z=z),
                                             orientation=q),
                                 size=self._body_size, color=body_color)]
        for bx, by in self._wheels_xy:
            cubes.append(m.CubePrimitive(
                pose=m.Pose(position=m.Vector3(x=x_m + c * bx - s * by,
                                               y=y_m + s * bx + c * by, z=z),
                            orientation=q),
                size=self._wheel_size, color=wheel_color))
        arrow = m.ArrowPrimitive(
            pose=m.Pose(position=m.Vector3(x=x_m, y=y_m, z=self._arrow_z_m), orientation=q),
            shaft_length=self._shaft_m, shaft_diameter=0.02, head_length=self._head_m,
            head_diameter=0.06, color=arrow_color)
        return m.SceneEntity(timestamp=stamp, frame_id=self._frame, id=entity_id,
                             cubes=cubes, arrows=[arrow])
