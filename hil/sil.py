"""Software in the loop: the firmware and the emulator in lockstep on one simulated clock.

Both sides talk over python-can's ``virtual`` bus, frames encoded and decoded for real. Within
tick k (paper-notes.md: one extra tick of delay triples the errors):

1. the emulator publishes what is due up to t_k, sampled at its due time (``run_until``);
2. the firmware reads it, uses table row k and sends (``Firmware.tick``);
3. the emulator takes the setpoints, which act over [t_k, t_k + Ts) (``receive``).

Errors are measured against the ground truth (not the firmware's belief) and against the table
row the firmware used, from the tick it starts running (time spent arming is not tracking
error). The same config, plant and seed give identical frames: the report carries a SHA-256 over
every frame on the bus, in order.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from hil.emulator import Emulator
from hil.plant_config import PlantConfig, validate_plant
from omr_fw.config import Config
from omr_fw.protocol.dbc import load_dbc
from omr_fw.runtime.firmware import Firmware
from omr_fw.runtime.states import State
from omr_fw.tables import Tables

#: Below this position error [m] a run counts as settled (``pos_err_settle_s``).
SETTLE_POS_ERR_M = 0.01
#: Ticks simulated after the mission ends, to see the robot stop.
TAIL_S = 1.0

_channels = itertools.count()


class _HashingBus(can.BusABC):
    """A pass-through wrapper that hashes every frame it sends, for the determinism check."""

    def __init__(self, inner: can.BusABC, digest: Any) -> None:
        super().__init__(channel=inner.channel_info)
        self._inner = inner
        self._digest = digest
        self.channel_info = inner.channel_info
        self.sent = 0

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self._inner.recv(timeout)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._digest.update(msg.arbitration_id.to_bytes(4, "little"))
        self._digest.update(bytes(msg.data))
        self.sent += 1
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self._inner.recv(timeout), False

    def shutdown(self) -> None:
        self._inner.shutdown()
        super().shutdown()


@dataclass
class Series:
    """Per-tick signals of the running phase, for plots (filled only when asked)."""

    t_s: list[float] = field(default_factory=list)
    x_m: list[float] = field(default_factory=list)
    y_m: list[float] = field(default_factory=list)
    phi_rad: list[float] = field(default_factory=list)
    xd_m: list[float] = field(default_factory=list)
    yd_m: list[float] = field(default_factory=list)
    phid_rad: list[float] = field(default_factory=list)
    speed_m_s: list[float] = field(default_factory=list)
    speed_d_m_s: list[float] = field(default_factory=list)
    omega_rad_s: list[float] = field(default_factory=list)
    omega_d_rad_s: list[float] = field(default_factory=list)
    pos_err_m: list[float] = field(default_factory=list)
    heading_err_deg: list[float] = field(default_factory=list)
    wheel_cmd_rad_s: list[tuple[float, float, float, float]] = field(default_factory=list)
    wheel_rad_s: list[tuple[float, float, float, float]] = field(default_factory=list)
    k_1_s: list[tuple[float, float, float]] = field(default_factory=list)


@dataclass
class SilResult:
    """The report (JSON-ready) and, when recorded, the series behind it."""

    report: dict[str, Any]
    series: Series | None = None


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def run_sil(cfg: Config, plant: PlantConfig, tables: Tables, *, seed: int = 0,
            plant_name: str = "custom", logger: Any = None, record_series: bool = False,
            progress: Callable[[float], None] | None = None) -> SilResult:
    """Run the whole mission through firmware and emulator; returns the report.

    The firmware starts itself (``--autostart``) as soon as pose and feedback are fresh; the
    run ends ``TAIL_S`` after the firmware leaves the running state, or when it never gets
    there within the arming allowance.
    """
    db = load_dbc()
    rate_hz = cfg.controller.rate_hz
    validate_plant(plant, rate_hz, cfg=cfg, db=db)
    period_ns = round(1e9 / rate_hz)
    channel = f"omr-sil-{next(_channels)}"
    digest = hashlib.sha256()
    bus_fw = _HashingBus(can.Bus(interface="virtual", channel=channel), digest)
    bus_emu = _HashingBus(can.Bus(interface="virtual", channel=channel), digest)
    cols = {name: tables.column(name).astype(np.float64) for name in (
        "x_m", "y_m", "phi_rad", "speed_m_s", "omega_rad_s", "k1_1_s", "k2_1_s", "k3_1_s")}
    start_pose = (float(cols["x_m"][0]), float(cols["y_m"][0]), float(cols["phi_rad"][0]))
    try:
        fw = Firmware(cfg, tables, bus_fw, db=db, logger=logger)
        fw.request_autostart()
        emu = Emulator(cfg, plant, bus_emu, rate_hz=rate_hz, initial_pose=start_pose,
                       seed=seed, db=db)
        series = Series() if record_series else None
        wall0 = time.perf_counter()
        stats = _Stats()
        arming_ticks = round((cfg.runtime.arming_timeout_s + 1.0) / cfg.period_s)
        max_ticks = arming_ticks + tables.n_rows + round(TAIL_S / cfg.period_s)
        tail_left = round(TAIL_S / cfg.period_s)
        was_running = False
        k = 0
        for k in range(max_ticks):
            emu.run_until(k * period_ns)
            fw.tick(k)
            emu.receive()
            state = fw.sm.state
            if state == State.RUNNING:
                if not was_running:
                    stats.start_tick = k
                was_running = True
                _measure(stats, series, fw, emu, cols)
            elif was_running:
                tail_left -= 1
                stats.measure_stop(emu)
                if tail_left <= 0:
                    break
            elif k > arming_ticks:
                break
            if progress is not None and k % 500 == 0:
                progress(min(1.0, k / max_ticks))
        wall_s = time.perf_counter() - wall0
        if progress is not None:
            progress(1.0)
        report = _report(cfg, fw, emu, stats, plant_name=plant_name, seed=seed, ticks=k + 1,
                         wall_s=wall_s, buses=(bus_fw, bus_emu), frames_sha256=digest.hexdigest())
    finally:
        bus_fw.shutdown()
        bus_emu.shutdown()
    return SilResult(report=report, series=series)


@dataclass
class _Stats:
    start_tick: int = -1
    n: int = 0
    max_pos: float = 0.0
    sum_pos2: float = 0.0
    max_head: float = 0.0
    sum_head2: float = 0.0
    max_speed: float = 0.0
    max_yaw: float = 0.0
    last_above_settle_s: float | None = None
    first_s: float | None = None
    final_speed_m_s: float = 0.0

    def measure_stop(self, emu: Emulator) -> None:
        """After the mission: how fast the robot still moves."""
        self.final_speed_m_s = _stop_speed(emu)


def _measure(st: _Stats, series: Series | None, fw: Firmware, emu: Emulator,
             cols: dict[str, Any]) -> None:
    row = fw.row
    tr = emu.truth
    xd, yd, phid = cols["x_m"][row], cols["y_m"][row], cols["phi_rad"][row]
    pos = math.hypot(tr.x_m - xd, tr.y_m - yd)
    head = abs(_wrap(phid - tr.phi_rad))
    speed = math.hypot(tr.vx_m_s, tr.vy_m_s)
    e_speed = abs(speed - cols["speed_m_s"][row])
    e_yaw = abs(tr.omega_rad_s - cols["omega_rad_s"][row])
    st.n += 1
    st.max_pos = max(st.max_pos, pos)
    st.sum_pos2 += pos * pos
    st.max_head = max(st.max_head, head)
    st.sum_head2 += head * head
    st.max_speed = max(st.max_speed, e_speed)
    st.max_yaw = max(st.max_yaw, e_yaw)
    run_t = row * fw.period_s
    if st.first_s is None:
        st.first_s = run_t
    if pos >= SETTLE_POS_ERR_M:
        st.last_above_settle_s = run_t
    if series is not None:
        series.t_s.append(run_t)
        series.x_m.append(tr.x_m)
        series.y_m.append(tr.y_m)
        series.phi_rad.append(tr.phi_rad)
        series.xd_m.append(float(xd))
        series.yd_m.append(float(yd))
        series.phid_rad.append(float(phid))
        series.speed_m_s.append(speed)
        series.speed_d_m_s.append(float(cols["speed_m_s"][row]))
        series.omega_rad_s.append(tr.omega_rad_s)
        series.omega_d_rad_s.append(float(cols["omega_rad_s"][row]))
        series.pos_err_m.append(pos)
        series.heading_err_deg.append(math.degrees(_wrap(phid - tr.phi_rad)))
        c = fw.cmd_rad_s
        series.wheel_cmd_rad_s.append((c[0], c[1], c[2], c[3]))
        series.wheel_rad_s.append(tr.wheel_rad_s)
        series.k_1_s.append((float(cols["k1_1_s"][row]), float(cols["k2_1_s"][row]),
                             float(cols["k3_1_s"][row])))


def _stop_speed(emu: Emulator) -> float:
    tr = emu.truth
    return math.hypot(tr.vx_m_s, tr.vy_m_s)


def _report(cfg: Config, fw: Firmware, emu: Emulator, st: _Stats, *, plant_name: str,
            seed: int, ticks: int, wall_s: float, buses: tuple[_HashingBus, _HashingBus],
            frames_sha256: str) -> dict[str, Any]:
    bus_fw, bus_emu = buses
    es = emu.stats
    sim_time_s = ticks * cfg.period_s
    emu_rejected = sum(es.rejected.values())
    settle: float | None
    if st.n == 0:
        settle = None
    elif st.last_above_settle_s is None:
        settle = 0.0
    else:
        settle = st.last_above_settle_s + fw.period_s
        if settle > (st.n - 1) * fw.period_s:
            settle = None
    return {
        "plant": plant_name,
        "seed": seed,
        "rate_hz": cfg.controller.rate_hz,
        "zeta": cfg.controller.zeta,
        "g": cfg.controller.g,
        "pose_source": cfg.pose.source,
        "ticks": ticks,
        "running_ticks": st.n,
        "sim_time_s": sim_time_s,
        "wall_s": wall_s,
        "realtime_factor": sim_time_s / wall_s if wall_s > 0 else math.inf,
        "max_pos_err_m": st.max_pos,
        "rms_pos_err_m": math.sqrt(st.sum_pos2 / st.n) if st.n else 0.0,
        "max_heading_err_deg": math.degrees(st.max_head),
        "rms_heading_err_deg": math.degrees(math.sqrt(st.sum_head2 / st.n)) if st.n else 0.0,
        "max_speed_err_m_s": st.max_speed,
        "max_yaw_rate_err_rad_s": st.max_yaw,
        "pos_err_settle_s": settle,
        "final_state": fw.sm.state.name.lower(),
        "final_fault": fw.sm.fault.name.lower(),
        "start_refusal": fw.sm.refusal.name.lower(),
        "final_speed_m_s": _stop_speed(emu),
        "frames_tx": bus_fw.sent + bus_emu.sent,
        "frames_rx": fw.inbox.accepted_total + fw.inbox.rejected_total + es.cmd_frames_received,
        "frames_rejected": fw.inbox.rejected_total + emu_rejected,
        "firmware_frames_tx": bus_fw.sent,
        "firmware_rejected": dict(fw.inbox.counters),
        "emulator_frames_tx": bus_emu.sent,
        "emulator_rejected": dict(es.rejected),
        "emulator_sets_applied": es.sets_applied,
        "motor_timeouts": es.timeouts,
        "frames_sha256": frames_sha256,
    }
