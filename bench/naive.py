"""The naive baseline: the loop the way a user first writes it, without baked tables.

Why: the firmware's design (offline tables, precompiled codec, allocation-free step) has to pay
for itself. This first draft does per tick what the firmware does once offline or at start-up:

* receive every frame from python-can's virtual bus; check its E2E CRC with cantools'
  ``compute_profile2_crc`` and decode it with cantools ``decode_message``;
* evaluate the Bézier curve and its first two derivatives at ``u = t / T`` with numpy
  (Bernstein polynomials, binomials and derivative control points rebuilt every tick), then
  Vd, Ωd = V κ and the gains of eqs. 18-19 on the fly;
* the error, the rotation of eq. 4, the feedforward rotation Q(e_φ), the law of eq. 9 and the
  wheel Jacobian of eq. 1 as numpy arrays allocated per tick; saturation as the firmware does;
* encode every frame with cantools ``encode_message`` plus ``compute_profile2_crc`` and send a
  new ``can.Message`` per frame.

Same frames, same result: it runs on the running ticks of the 100 Hz SIL capture, fed the frames
the emulator sent in each tick, on the row the firmware used. Its setpoints are asserted to agree
with the firmware's (the replayed ``Firmware.cmd_rad_s``) to 1e-4 rad/s, and so are the decoded
setpoint frames; the other frames the firmware sent in the tick (enable, status, telemetry) are
re-encoded by the baseline with cantools from the firmware's values and asserted bit-identical.
The baseline has no state machine, estimator or black box, so the ratio flatters it.
"""

# The paper's symbols (P, V, Om for Ωd, K1..K3, R, Q, J) read better than pep8 names here.
# ruff: noqa: N803, N806
from __future__ import annotations

import gc
import math
import time
from typing import Any

import can
import numpy as np
from cantools.autosar.end_to_end import compute_profile2_crc

from bench.common import Capture, fresh_channel, messages_of, paper, us_stats
from bench.tick import Replay
from omr_fw.config import Config
from omr_fw.kinematics import MecanumKinematics
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.e2e import parse_data_ids

SETPOINTS = ("MotorCmdA", "MotorCmdB")
AGREE_RAD_S = 1e-4


class NaiveLoop:
    """A first-draft controller loop: online trajectory and gains, numpy and cantools per tick."""

    def __init__(self, cfg: Config, bus: can.BusABC, duration_s: float) -> None:
        """Set up once what a first draft would: the DBC, the control points, T, eq. 1's matrix.

        ``duration_s`` is T, from :func:`dense_duration_s` (the caller checks it equals the
        tables' T, so both loops run the same trajectory).
        """
        self.db = load_dbc()
        self.bus = bus
        self.cfg = cfg
        self.rate_hz = cfg.controller.rate_hz
        self.P = np.array(cfg.trajectory.control_points_m, dtype=float)
        self.T = duration_s
        self.zeta = cfg.controller.zeta
        self.g = cfg.controller.g
        r = cfg.robot.wheel_radius_m
        k = 0.5 * (cfg.robot.wheelbase_m + cfg.robot.track_width_m)
        # Paper eq. 1 written out (wheels 1..4 = rear-left, rear-right, front-right, front-left).
        self.J = np.array([[1, 1, -k], [1, -1, k], [1, 1, k], [1, -1, -k]]) / r
        assert np.allclose(self.J, MecanumKinematics.from_config(cfg).inverse_matrix()), \
            "the naive baseline writes eq. 1 for the paper's wheel corners only"
        assert cfg.limits.setpoint_accel_limit_rad_s2 == 0.0, "the baseline has no rate limit"
        self.limit = cfg.limits.wheel_speed_limit_rad_s
        self.data_ids = {m.name: parse_data_ids(m.dbc.attributes["E2E_DataIDs"].value, m.name)
                         for m in self.db.messages}
        self.names = {int(m.frame_id): m.name for m in self.db.messages}
        self.latest: dict[str, dict[str, Any]] = {}
        self.counter = 0
        self.crc_errors = 0

    @staticmethod
    def bezier(P: np.ndarray, u: float) -> np.ndarray:
        """B(u) by the Bernstein form, everything rebuilt on each call."""
        n = len(P) - 1
        i = np.arange(n + 1)
        binom = np.array([math.comb(n, j) for j in range(n + 1)], dtype=float)
        b = binom * u ** i * (1 - u) ** (n - i)
        return np.asarray(b @ P)

    def reference(self, t: float) -> tuple[float, float, float, float, float, float]:
        """x_d, y_d, φ_d, V_d, Ω_d at time t, and the parametric speed |B'|, from the curve."""
        u = min(max(t / self.T, 0.0), 1.0)
        P = self.P
        n = len(P) - 1
        D1 = n * np.diff(P, axis=0)
        D2 = (n - 1) * np.diff(D1, axis=0)
        pos = self.bezier(P, u)
        d1 = self.bezier(D1, u)
        d2 = self.bezier(D2, u)
        speed_u = np.linalg.norm(d1)
        V = speed_u / self.T
        kappa = (d1[0] * d2[1] - d1[1] * d2[0]) / speed_u ** 3
        phi_d = np.arctan2(d1[1], d1[0])
        return float(pos[0]), float(pos[1]), float(phi_d), float(V), float(V * kappa), \
            float(speed_u)

    def gains(self, V: float, Om: float) -> tuple[float, float, float]:
        """Eq. 19 on the fly."""
        z, g = self.zeta, self.g
        wn = np.sqrt(Om ** 2 + g * V ** 2)
        root = np.sqrt(z ** 2 * Om ** 2 + g * V ** 2 * (z ** 2 - 1))
        return float(z * wn + root), float(z * wn - root), float(2 * z * wn)

    def receive(self) -> None:
        """Drain the bus: cantools' CRC check and decode of every frame."""
        while True:
            msg = self.bus.recv(0.0)
            if msg is None:
                return
            name = self.names.get(msg.arbitration_id)
            if name is None:
                continue
            data = bytes(msg.data)
            if compute_profile2_crc(data, self.data_ids[name][data[1] & 0x0F]) != data[0]:
                self.crc_errors += 1
                continue
            self.latest[name] = self.db.decode_message(msg.arbitration_id, data,
                                                       decode_choices=False)

    def send(self, name: str, signals: dict[str, Any], counter: int) -> None:
        """Encode with cantools, protect with cantools' CRC, send a new ``can.Message``."""
        sig = dict(signals)
        sig[f"{name}_Counter"] = counter
        sig[f"{name}_CRC"] = 0
        data = bytearray(self.db.encode_message(name, sig))
        crc = compute_profile2_crc(bytes(data), self.data_ids[name][counter])
        assert crc is not None
        data[0] = crc
        frame_id = self.db.get_message_by_name(name).frame_id
        self.bus.send(can.Message(arbitration_id=frame_id, is_extended_id=False, data=data))

    def tick(self, row: int, others: list[tuple[str, dict[str, Any], int]]) -> np.ndarray:
        """One tick on table row ``row``; returns the wheel-speed setpoints [rad/s]."""
        self.receive()
        a, b = self.latest["PoseA"], self.latest["PoseB"]
        x, y, phi = a["Pose_X"], a["Pose_Y"], b["Pose_Phi"]
        xd, yd, phid, V, Om, _ = self.reference(row / self.rate_hz)
        K1, K2, K3 = self.gains(V, Om)
        R = np.array([[np.cos(phi), np.sin(phi)], [-np.sin(phi), np.cos(phi)]])
        e = R @ np.array([xd - x, yd - y])
        e_phi = np.arctan2(np.sin(phid - phi), np.cos(phid - phi))
        Q = np.array([[np.cos(e_phi), -np.sin(e_phi)], [np.sin(e_phi), np.cos(e_phi)]])
        ff = Q @ np.array([V, 0.0])
        body = np.array([ff[0] + K1 * e[0], ff[1] + K2 * e[1], Om + K3 * e_phi])
        w = self.J @ body
        peak = np.max(np.abs(w))
        if peak > self.limit:
            w = w * (self.limit / peak)
        self.send("MotorCmdA", {"W1_SpeedCmd": w[0], "W2_SpeedCmd": w[1]}, self.counter)
        self.send("MotorCmdB", {"W3_SpeedCmd": w[2], "W4_SpeedCmd": w[3]}, self.counter)
        self.counter = (self.counter + 1) % 16
        for name, signals, counter in others:
            self.send(name, signals, counter)
        return np.asarray(w)


def dense_duration_s(cfg: Config) -> float:
    """T as a first draft finds it: the largest |B'| on a dense grid over the speed limit.

    Rounded up to whole loop periods (the tables' rule, so both run the same trajectory).
    """
    P = np.array(cfg.trajectory.control_points_m, dtype=float)
    n = len(P) - 1
    D1 = n * np.diff(P, axis=0)
    top = max(float(np.linalg.norm(NaiveLoop.bezier(D1, float(u))))
              for u in np.linspace(0.0, 1.0, 8193))
    rate = cfg.controller.rate_hz
    return math.ceil(top / cfg.trajectory.speed_limit_m_s * rate * (1 - 1e-12)) / rate


def bench_naive(cap: Capture, rep: Replay, max_ticks: int | None) -> dict[str, Any]:
    """Per-tick time of the baseline on the running ticks, checked against the firmware."""
    cfg, tables = paper(cap.rate_hz)
    assert tables.header["heading_mode"] == "tangent", "the baseline knows the tangent heading"
    assert tables.header["time_scaling"] == "uniform", "the baseline knows u = t / T only"
    db = load_dbc()
    t_dense = dense_duration_s(cfg)
    running = [k for k, on in enumerate(rep.running) if on]
    start = running[0]
    assert all(rep.row[k] == k - start for k in running), "rows are not tick - start tick"
    if max_ticks is not None:
        running = running[:max_ticks]
    names = {int(m.frame_id): m.name for m in db.messages}
    codec_msgs = {m.name: m for m in db.messages}
    channel = fresh_channel("bench-naive")
    bus = can.Bus(interface="virtual", channel=channel)
    feeder = can.Bus(interface="virtual", channel=channel)
    ns: list[int] = []
    max_diff = 0.0
    max_frame_diff = 0.0
    identical = 0
    try:
        assert abs(t_dense - tables.duration_s) < 1e-9, (t_dense, tables.duration_s)
        loop = NaiveLoop(cfg, bus, t_dense)
        # Ticks before the first one measured: deliver the frames so "latest" holds a pose.
        for msg in messages_of(cap.ticks[running[0] - 1].rx):
            feeder.send(msg)
        loop.receive()
        loop.counter = cap.ticks[running[0]].tx[0][1][1] & 0x0F
        plan = []
        for k in running:
            t = cap.ticks[k]
            others = []
            for fid, data in t.tx[2:]:
                name = names[fid]
                dec = db.decode_message(fid, data, decode_choices=False)
                sig = {s: v for s, v in dec.items()
                       if s not in (f"{name}_CRC", f"{name}_Counter")}
                others.append((name, sig, data[1] & 0x0F))
            plan.append((k, messages_of(t.rx), others))
        pc = time.perf_counter_ns
        gc.collect()
        for k, rx, others in plan:
            for msg in rx:
                feeder.send(msg)
            t0 = pc()
            w = loop.tick(rep.row[k], others)
            ns.append(pc() - t0)
            sent = []
            while (m := feeder.recv(0.0)) is not None:
                sent.append((m.arbitration_id, bytes(m.data)))
            fw_tx = cap.ticks[k].tx
            assert len(sent) == len(fw_tx), f"tick {k}: {len(sent)} frames, firmware {len(fw_tx)}"
            assert sent[2:] == fw_tx[2:], f"tick {k}: cantools frames differ from the firmware's"
            max_diff = max(max_diff, float(np.max(np.abs(w - np.array(rep.cmd_rad_s[k])))))
            for (fid, ours), (_, theirs) in zip(sent[:2], fw_tx[:2], strict=True):
                name = names[fid]
                a = codec_msgs[name].decode(ours, decode_choices=False)
                b = codec_msgs[name].decode(theirs, decode_choices=False)
                assert a[f"{name}_Counter"] == b[f"{name}_Counter"], f"tick {k}: counter"
                max_frame_diff = max(max_frame_diff, *(abs(a[s] - b[s]) for s in a
                                                       if s.endswith("_SpeedCmd")))
                identical += ours == theirs
    finally:
        bus.shutdown()
        feeder.shutdown()
    assert loop.crc_errors == 0
    assert max_diff <= AGREE_RAD_S, f"naive setpoints differ from the firmware's by {max_diff}"
    assert max_frame_diff <= AGREE_RAD_S, f"naive frames differ by {max_frame_diff} rad/s"
    fw_ns = [rep.tick_ns[k] for k in running]
    naive = us_stats(ns)
    fw = us_stats(fw_ns)
    return {
        "naive": naive,
        "firmware_same_ticks": fw,
        "naive_ratio": naive["p50"] / fw["p50"],
        "naive_ratio_mean": naive["mean"] / fw["mean"],
        "ticks": len(running),
        "max_setpoint_diff_rad_s": max_diff,
        "max_frame_diff_rad_s": max_frame_diff,
        "setpoint_frames_identical": identical / (2 * len(running)),
        "duration_s_dense": t_dense,
        "duration_s_tables": tables.duration_s,
    }
