"""``motors scan``: which motor controllers answer, in what state, with what errors.

The scan only listens, and asks where the protocol allows: at its start and half-way it sends
the link's remote requests (ODrive: an RTR for every configured node's heartbeat and encoder
estimates); it sends no setpoint and no arm or disarm, so it disturbs neither a running
firmware nor a drive. It reports, per configured wheel, whether its controller was heard, its
state and error and the frames the link accepted or rejected (length, CRC, counter), and the
heartbeats of drives on node IDs no wheel is configured for (a drive set to the wrong ID).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from omr_fw.bringup.driver import Command, MotorDriver, RxCounts
from omr_fw.protocol.e2e import RxStatus
from omr_fw.protocol.motor_link import WheelReport

LISTEN = Command(drive=False)
ASK = Command(drive=False, request=True)


@dataclass(frozen=True)
class ScanResult:
    """Every wheel's report, what the driver counted, and how long it listened [s]."""

    wheels: tuple[WheelReport, ...]
    rx: RxCounts
    listened_s: float

    @property
    def missing(self) -> tuple[int, ...]:
        """Wheel numbers whose controller sent nothing the link accepted."""
        return tuple(i + 1 for i, w in enumerate(self.wheels) if not w.heard)


class Scan:
    """The procedure; :meth:`result` after it ends."""

    def __init__(self, driver: MotorDriver, duration_s: float) -> None:
        self.driver = driver
        self._ticks = max(1, math.ceil(duration_s / driver.period_s))
        self._t0 = -1

    def step(self, tick: int) -> Command | None:
        """Ask at the start and half-way, listen in between; None after the duration."""
        if self._t0 < 0:
            self._t0 = tick
        age = tick - self._t0
        if age >= self._ticks:
            return None
        return ASK if age in (0, self._ticks // 2) else LISTEN

    def result(self) -> ScanResult:
        """What was heard."""
        link = self.driver.link
        return ScanResult(tuple(link.describe_wheel(i) for i in range(4)), self.driver.rx,
                          self._ticks * self.driver.period_s)


def render(res: ScanResult) -> list[str]:
    """The scan as lines: one per wheel, then unconfigured nodes and rejected frames."""
    lines = []
    for i, w in enumerate(res.wheels):
        mark = "ok     " if w.heard and not w.error else ("ERROR  " if w.heard else "MISSING")
        lines.append(f"{mark} wheel {i + 1} ({w.where}): {w.state}"
                     + (f", {w.error}" if w.error else ""))
    for node, count in sorted(res.rx.foreign_nodes.items()):
        lines.append(f"other   node {node}: {count} heartbeats, but no wheel is configured for "
                     "it (motors.node_ids)")
    for (fid, status), count in sorted(res.rx.rejected.items()):
        lines.append(f"bad     frame 0x{fid:03X}: {count} rejected ({RxStatus(status).name})")
    for fid, count in sorted(res.rx.competing.items()):
        lines.append(f"note    frame 0x{fid:03X}: {count} from another sender of motor "
                     "commands (a running firmware?)")
    return lines
