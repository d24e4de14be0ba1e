"""``omr-fw sim --record`` and ``--foxglove``: the run as an MCAP file or live, in simulated time.

:class:`SimRecorder` plugs into :func:`hil.sil.run_sil` through its public hooks, and nothing in
the firmware's tick changes: ``instrument(rig)`` adds one more node on the rig's virtual bus,
a listener that sends nothing (so the frames and their SHA-256 stay those of a run without it),
and ``observer(k, fw, emu)`` writes tick k after it ran. Tick k is stamped k × the loop period
from 0; the frames the listener heard during tick k carry the same stamp (the emulator's were
sampled at their due times within the tick, the firmware's were sent at it).

Beside the firmware's own topics (:class:`omr_fw.telemetry.recording.Recording`): the
emulator's ground-truth pose every tick, the tracking errors against the ground truth on the
running ticks (the figures the report's maxima are taken over), and every raw frame with its
sending node from the DBC.

Live (``--foxglove``), the same topics go to the SDK's WebSocket server. With ``realtime`` the
observer paces the run: tick k is written no earlier than k loop periods of wall time after
tick 0, so a viewer sees the robot move at its own speed; the firmware's tick and the frames are
those of an unpaced run (the pause falls between ticks, in simulated time nothing passes).
"""

from __future__ import annotations

import math
import time
from array import array
from pathlib import Path
from typing import Any

import can

from hil.angles import wrap_angle_rad
from omr_fw.runtime.firmware import Firmware
from omr_fw.runtime.states import State
from omr_fw.tables import Tables
from omr_fw.telemetry.recording import Recording, reference_of
from omr_fw.telemetry.scene import Footprint, scene_every


class SimRecorder:
    """Records one SIL run to ``path`` (pass :meth:`instrument` and :meth:`observe`)."""

    def __init__(self, path: str | Path | None, tables: Tables, period_ns: int, *,
                 footprint: Footprint, serve: tuple[str, int] | None = None,
                 realtime: bool = False) -> None:
        self._rec = Recording(path, reference_of(tables), truth=True, serve=serve,
                              footprint=footprint, scene_every=scene_every(1e9 / period_ns))
        self._period_ns = period_ns
        self._realtime = realtime
        self._wall0_ns: int | None = None
        cols = {name: tables.column(name).astype(float).tolist()
                for name in ("x_m", "y_m", "phi_rad", "speed_m_s", "omega_rad_s")}
        self._cols = cols
        self._listener: can.BusABC | None = None
        self._senders: dict[int, str] = {}
        self._row: array[float] | None = None

    def instrument(self, rig: Any) -> None:
        """Join the rig's virtual bus as a silent listener; learn the DBC's senders."""
        self._listener = can.Bus(interface="virtual", channel=rig.channel)
        self._senders = {msg.frame_id: ",".join(msg.senders) for msg in rig.db.messages}
        self._row = rig.fw.blackbox.new_row()

    def observe(self, k: int, fw: Firmware, emu: Any) -> None:
        """Write tick ``k``: the frames of the tick, the firmware's state, the truth."""
        t_ns = k * self._period_ns
        rec = self._rec
        listener = self._listener
        if listener is not None:
            senders = self._senders
            msg = listener.recv(0.0)
            while msg is not None:
                fid = msg.arbitration_id
                rec.frame(t_ns, fid, msg.is_extended_id, bytes(msg.data),
                          senders.get(fid, ""))
                msg = listener.recv(0.0)
        st = fw.status()
        row = self._row
        if row is not None and st.tick == k and fw.blackbox.latest_into(row):
            rec.tick(t_ns, row, st)
        x, y, phi, vx, vy, omega = emu.pose_and_velocity()
        errors = None
        if st.state == State.RUNNING:
            cols = self._cols
            r = st.row
            errors = (math.hypot(x - cols["x_m"][r], y - cols["y_m"][r]),
                      math.degrees(abs(wrap_angle_rad(cols["phi_rad"][r] - phi))),
                      abs(math.hypot(vx, vy) - cols["speed_m_s"][r]),
                      abs(omega - cols["omega_rad_s"][r]))
        rec.truth(t_ns, k, st.row, (x, y, phi), errors)
        if self._realtime:
            self._pace(t_ns)

    @property
    def url(self) -> str:
        """The live view's ``ws://`` address ("" without ``serve``)."""
        return self._rec.url

    def _pace(self, t_ns: int) -> None:
        """Wait until ``t_ns`` of simulated time has passed on the wall clock since tick 0."""
        now_ns = time.monotonic_ns()
        if self._wall0_ns is None:
            self._wall0_ns = now_ns - t_ns
        ahead_ns = self._wall0_ns + t_ns - now_ns
        if ahead_ns > 0:
            time.sleep(ahead_ns / 1e9)

    def close(self) -> None:
        """Finish the file and leave the bus."""
        try:
            self._rec.close()
        finally:
            if self._listener is not None:
                self._listener.shutdown()
                self._listener = None
