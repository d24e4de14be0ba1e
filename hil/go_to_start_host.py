"""The host of a SIL go-to-start run (``omr-fw sim --go-to-start``): GoToStart, then Start.

On the rig's third node it sends GoToStart once pose and feedback let the firmware judge it
(again every :data:`RETRY_S` while the refusal is only NoPose/NoFeedback), and Start once the
firmware is back in IDLE after GOING_TO_START. It records what happened on the ground truth:
the distance it started from, the largest speed and yaw rate on the way, where it arrived.
"""

from __future__ import annotations

import math
from typing import Any

import can

from hil.angles import wrap_angle_rad
from omr_fw.protocol.host_link import HostCommandTransmitter
from omr_fw.runtime.states import Refusal, State

#: How often a GoToStart refused for a source not yet fresh is sent again [s].
RETRY_S = 0.5
#: Refusals that only say the firmware has not heard its sources yet.
_NOT_YET = (Refusal.NO_POSE, Refusal.NO_FEEDBACK, Refusal.TOO_SOON_AFTER_RESET)


class GoToStartHost:
    """Drives one rig (``rig``: a :class:`hil.sil.Rig` built with its third node)."""

    def __init__(self, rig: Any) -> None:
        """Nothing sent yet."""
        self.rig = rig
        self.tx = HostCommandTransmitter(rig.db)
        period_s = rig.cfg.period_s
        g = rig.cfg.go_to_start
        self._retry_ticks = max(1, round(RETRY_S / period_s))
        #: Ticks the whole way may take: the longest distance and a half turn at the limits,
        #: and a margin for the final approach.
        self.allowance_ticks = round((g.max_distance_m / g.speed_m_s + math.pi / g.omega_rad_s
                                      + 30.0) / period_s)
        self.phase = "idle"       # idle -> going -> start_sent -> done, or refused
        self._sent_tick = -self._retry_ticks
        self.from_m = self.from_deg = 0.0
        self.top_m_s = self.top_rad_s = 0.0
        self.sent_at_s: float | None = None
        self.arrived_at_s: float | None = None
        self.arrived_m: float | None = None
        self.arrived_deg: float | None = None
        self.refusal = ""
        #: The tick the host's part ended (refused, interrupted, Start sent).
        self.ended_tick = 0

    @property
    def busy(self) -> bool:
        """The host still has something to do (the run must not end for want of a Start)."""
        return self.phase in ("idle", "going")

    def _send(self, code: int) -> None:
        fid, data = self.tx.command_frame(code)
        self.rig.bus_node.send(can.Message(arbitration_id=fid, data=bytes(data),
                                           is_extended_id=False))

    def _off_start(self) -> tuple[float, float]:
        tr = self.rig.emu.truth
        x0, y0, phi0 = self.rig.start_pose
        return (math.hypot(tr.x_m - x0, tr.y_m - y0),
                abs(math.degrees(wrap_angle_rad(tr.phi_rad - phi0))))

    def step(self, k: int, state: State, refusal: Refusal) -> None:
        """After tick ``k``, with the firmware's state and refusal of that tick."""
        if self.phase == "idle":
            if state in (State.ARMED, State.GOING_TO_START):
                self.phase = "going"
            elif refusal != Refusal.NONE and refusal not in _NOT_YET \
                    and k > self._sent_tick:
                self.phase = "refused"
                self.refusal = refusal.name.lower()
                self.ended_tick = k
            elif k - self._sent_tick >= self._retry_ticks:
                self._sent_tick = k
                self.from_m, self.from_deg = self._off_start()
                self.sent_at_s = round((k + 1) * self.rig.cfg.period_s, 9)
                self._send(self.tx.codes.go_to_start)
        elif self.phase == "going":
            tr = self.rig.emu.truth
            self.top_m_s = max(self.top_m_s, math.hypot(tr.vx_m_s, tr.vy_m_s))
            self.top_rad_s = max(self.top_rad_s, abs(tr.omega_rad_s))
            if state == State.IDLE:
                self.arrived_m, self.arrived_deg = self._off_start()
                self.arrived_at_s = round(k * self.rig.cfg.period_s, 9)
                self.phase = "start_sent"
                self.ended_tick = k
                self._send(self.tx.codes.start)
            elif state not in (State.ARMED, State.GOING_TO_START, State.STOPPING):
                self.phase = "interrupted"
                self.refusal = state.name.lower()
                self.ended_tick = k
        elif self.phase == "start_sent" and state != State.IDLE:
            self.phase = "done"

    def entry(self) -> dict[str, Any]:
        """What happened, for the report (distances and angles from the ground truth)."""
        return {"outcome": self.phase, "refusal_or_state": self.refusal,
                "sent_at_s": self.sent_at_s, "from_m": self.from_m, "from_deg": self.from_deg,
                "arrived_at_s": self.arrived_at_s, "arrived_m": self.arrived_m,
                "arrived_deg": self.arrived_deg, "max_speed_m_s": self.top_m_s,
                "max_omega_rad_s": self.top_rad_s}


def describe(entry: dict[str, Any]) -> str:
    """One line of :meth:`GoToStartHost.entry` for the text report."""
    head = (f"go to start: from {entry['from_m']:.3f} m, {entry['from_deg']:.1f} deg off the "
            f"start")
    if entry["arrived_at_s"] is not None:
        return (f"{head}: arrived at {entry['arrived_at_s']:.2f} s within "
                f"{1000 * entry['arrived_m']:.1f} mm, {entry['arrived_deg']:.2f} deg (max speed "
                f"{entry['max_speed_m_s']:.3f} m/s, yaw rate {entry['max_omega_rad_s']:.3f} "
                f"rad/s), then Start")
    if entry["outcome"] == "refused":
        return f"{head}: refused {entry['refusal_or_state']}"
    if entry["outcome"] == "interrupted":
        return f"{head}: interrupted, firmware {entry['refusal_or_state']}"
    return f"{head}: never judged (no fresh pose and feedback)"
