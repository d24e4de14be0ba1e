"""Keys to a body velocity for ``omr-fw host drive`` from the keyboard: a pure state machine.

A terminal reports key presses only, never releases: a held key arrives as its first press,
then, after the keyboard's repeat delay, as a press every repeat interval. So an axis moves while
its key keeps arriving and falls back to zero by itself once it stops arriving:

- after a first press the axis holds for :data:`FIRST_HOLD_S`, which spans the longest common
  repeat delay (660 ms, the X server's default; desktops use 250 to 600 ms), so holding a key
  never stops the robot in the gap between the press and the first repeat;
- after each repeat it holds for :data:`REPEAT_HOLD_S`, several repeat intervals (typically
  30 to 100 ms) plus scheduling and SSH jitter, so a late repeat does not jerk the robot, while
  letting go stops it within 0.3 s (the firmware ramps down at its ``[drive]`` limits).

A tap therefore jogs the robot for :data:`FIRST_HOLD_S`. Space zeroes every axis at once. The
three axes (vx, vy, Ω) hold independently. The speed a key commands is a step of the configured
velocity-mode limits (``[drive] max_speed_m_s``, ``max_omega_rad_s``): level ``n`` of
:data:`LEVELS` is ``n / LEVELS`` of each limit; ``+`` and ``-`` move one level. A diagonal is
scaled back to ``max_speed_m_s`` with its direction kept.

Times are arguments (``now_s``), so tests drive it on a simulated clock.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

#: Seconds an axis holds after the first press of its key (spans the keyboard's repeat delay).
FIRST_HOLD_S = 0.7
#: Seconds an axis holds after a repeat of its key (spans a few repeat intervals and jitter).
REPEAT_HOLD_S = 0.3
#: Speed levels; level n commands n / LEVELS of the configured limits.
LEVELS = 10
#: The level a session starts at (a third of the limits: a careful first move).
START_LEVEL = 3


class Key(enum.Enum):
    """What a key means to the drive (the terminal bytes are decoded in :mod:`._keys`)."""

    FORWARD = "forward"
    BACK = "back"
    LEFT = "left"
    RIGHT = "right"
    TURN_LEFT = "turn_left"
    TURN_RIGHT = "turn_right"
    STOP = "stop"
    FASTER = "faster"
    SLOWER = "slower"
    QUIT = "quit"


#: Motion keys: (axis index 0 = vx, 1 = vy, 2 = Ω; sign). Left and counter-clockwise positive.
_MOTION = {Key.FORWARD: (0, 1), Key.BACK: (0, -1), Key.LEFT: (1, 1), Key.RIGHT: (1, -1),
           Key.TURN_LEFT: (2, 1), Key.TURN_RIGHT: (2, -1)}


@dataclass
class _Axis:
    """One axis' held key: its sign and the times of the first press and the last repeat."""

    sign: int = 0
    first_s: float = -math.inf
    last_s: float = -math.inf

    def until_s(self, first_hold_s: float, repeat_hold_s: float) -> float:
        """When the axis falls back to zero unless its key arrives again."""
        if self.sign == 0:
            return -math.inf
        return max(self.first_s + first_hold_s, self.last_s + repeat_hold_s)


class Teleop:
    """Key presses in, the commanded body velocity (vx, vy, Ω) out, on an injected clock."""

    def __init__(self, max_speed_m_s: float, max_omega_rad_s: float, *,
                 level: int = START_LEVEL, first_hold_s: float = FIRST_HOLD_S,
                 repeat_hold_s: float = REPEAT_HOLD_S) -> None:
        """``max_speed_m_s``, ``max_omega_rad_s``: the velocity-mode limits (level LEVELS)."""
        for name, value in (("max_speed_m_s", max_speed_m_s),
                            ("max_omega_rad_s", max_omega_rad_s),
                            ("first_hold_s", first_hold_s), ("repeat_hold_s", repeat_hold_s)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if not 1 <= level <= LEVELS:
            raise ValueError(f"level must be 1..{LEVELS}, got {level}")
        self.max_speed_m_s = max_speed_m_s
        self.max_omega_rad_s = max_omega_rad_s
        self.level = level
        self.first_hold_s = first_hold_s
        self.repeat_hold_s = repeat_hold_s
        self._axes = (_Axis(), _Axis(), _Axis())
        #: Set by :attr:`Key.QUIT`; the command is zero from then on.
        self.quit = False

    @property
    def speed_m_s(self) -> float:
        """Translational speed a key commands at the current level [m/s]."""
        return self.max_speed_m_s * self.level / LEVELS

    @property
    def omega_rad_s(self) -> float:
        """Yaw rate a rotation key commands at the current level [rad/s]."""
        return self.max_omega_rad_s * self.level / LEVELS

    def press(self, key: Key, now_s: float) -> None:
        """One key press (a first press or a terminal's repeat) at ``now_s``; none after QUIT."""
        if self.quit:
            return
        motion = _MOTION.get(key)
        if motion is not None:
            index, sign = motion
            axis = self._axes[index]
            held = now_s < axis.until_s(self.first_hold_s, self.repeat_hold_s)
            if held and axis.sign == sign:
                axis.last_s = now_s
            else:
                axis.sign, axis.first_s, axis.last_s = sign, now_s, now_s
        elif key is Key.STOP:
            self._clear()
        elif key is Key.FASTER:
            self.level = min(LEVELS, self.level + 1)
        elif key is Key.SLOWER:
            self.level = max(1, self.level - 1)
        elif key is Key.QUIT:
            self._clear()
            self.quit = True

    def _clear(self) -> None:
        for axis in self._axes:
            axis.sign = 0

    def signs(self, now_s: float) -> tuple[int, int, int]:
        """Each axis' held direction at ``now_s`` (0: not held, or held out)."""
        s = [0, 0, 0]
        for i, axis in enumerate(self._axes):
            if now_s < axis.until_s(self.first_hold_s, self.repeat_hold_s):
                s[i] = axis.sign
            else:
                axis.sign = 0
        return s[0], s[1], s[2]

    def command(self, now_s: float) -> tuple[float, float, float]:
        """The body velocity to send at ``now_s``: (vx [m/s], vy [m/s], Ω [rad/s])."""
        sx, sy, sw = self.signs(now_s)
        vx_m_s, vy_m_s = sx * self.speed_m_s, sy * self.speed_m_s
        speed_m_s = math.hypot(vx_m_s, vy_m_s)
        if speed_m_s > self.max_speed_m_s:
            scale = self.max_speed_m_s / speed_m_s
            vx_m_s, vy_m_s = vx_m_s * scale, vy_m_s * scale
        return vx_m_s, vy_m_s, sw * self.omega_rad_s
