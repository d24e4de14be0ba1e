"""omr-fw: firmware for a four-wheel mecanum robot tracking a Bézier path over CAN.

Conventions (written once, used everywhere):

* World frame: x/y in metres, heading φ counter-clockwise from +x, in radians.
* Robot frame: x forward, y left, yaw counter-clockwise positive.
* SI units everywhere; every name carries its unit (``_m``, ``_s``, ``_rad_s``, ``_m_s``).
* Wheels keep the paper's numbering 1..4. With mecanum rollers in the X arrangement the corners are
  1 = rear-left, 2 = rear-right, 3 = front-right, 4 = front-left; each wheel's corner, motor
  direction (+1/-1) and gear ratio live in the config, never in code. The bus carries wheel
  speeds; each motor controller applies its motor's direction and gear ratio.
"""

__version__ = "0.1.0"
