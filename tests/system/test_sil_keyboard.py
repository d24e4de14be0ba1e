"""The keyboard drive in SIL: keys held as a terminal reports them move the emulator's ground
truth through the virtual bus, space and release stop it, q ends with a controlled stop.

The session runs on the simulated clock of the rig (one call per 10 ms tick); its frames go out
on the rig's third node, as a host on the bus would send them.
"""

from __future__ import annotations

import math

import can
import pytest

from hil.plant_config import load_plant
from hil.sil import Rig
from omr_fw.bake import bake
from omr_fw.commands._keyboard_drive import KeyboardSession
from omr_fw.commands._teleop import LEVELS, START_LEVEL, Teleop
from omr_fw.config import load_config
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.host_link import FirmwareStatusReceiver, HostCommandTransmitter
from omr_fw.protocol.host_velocity import HostVelocityTransmitter
from omr_fw.runtime.states import Fault, State

DB = load_dbc()


def held(start_s: float, end_s: float, key: bytes) -> list[tuple[float, bytes]]:
    """A key held as a terminal reports it: a press, then repeats every 40 ms after 0.5 s."""
    n = int((end_s - start_s - 0.5) / 0.04) + 1
    return [(start_s, key)] + [(start_s + 0.5 + i * 0.04, key) for i in range(n)]


def test_a_keyboard_session_drives_the_emulated_robot_and_q_stops_it() -> None:
    cfg = load_config(None, ["drive.velocity_mode=true"])
    rig = Rig(cfg, load_plant("default"), bake(cfg), with_node=True)
    d = cfg.drive
    session = KeyboardSession(Teleop(d.max_speed_m_s, d.max_omega_rad_s),
                              HostVelocityTransmitter(DB), HostCommandTransmitter(DB),
                              FirmwareStatusReceiver(DB), interval_s=0.05)
    speed_m_s = d.max_speed_m_s * START_LEVEL / LEVELS
    omega_rad_s = d.max_omega_rad_s * START_LEVEL / LEVELS
    keys = sorted([*held(0.5, 2.5, b"w"), *held(3.5, 4.99, b","), (5.0, b" "), (6.0, b"q")])
    stopped = False
    truth: list[tuple[float, float, float, float, float, float]] = []
    speeds: list[float] = []
    states: list[State] = []
    try:
        for k in range(800):
            now_s = k * cfg.period_s
            if k >= 20:                     # pose and feedback fresh before the host starts
                while keys and keys[0][0] <= now_s + 1e-9:
                    session.keys(keys.pop(0)[1], now_s)
                frames = session.due(now_s)
                if session.quit and not stopped:
                    frames, stopped = session.stop_frames(), True
                for (fid, data), _what in frames:
                    assert rig.bus_node is not None
                    rig.bus_node.send(can.Message(arbitration_id=fid, data=bytes(data),
                                                  is_extended_id=False))
            rig.step(k)
            tr = rig.emu.truth
            truth.append((tr.x_m, tr.y_m, tr.phi_rad, tr.vx_m_s, tr.vy_m_s, tr.omega_rad_s))
            speeds.append(rig.robot_speed_m_s())
            states.append(rig.fw.sm.state)
    finally:
        rig.shutdown()
    x0, y0, phi0 = truth[20][:3]
    assert truth[240][3:] == pytest.approx((speed_m_s, 0.0, 0.0), abs=0.005)   # W held 1.9 s
    # released at 2.5 s: the last repeat (2.46 s) + 0.3 s of hold, then the ramp at 0.5 m/s²
    assert speeds[340] < 1e-3
    assert states[340] == State.VELOCITY
    x1, y1, phi1 = truth[340][:3]
    assert math.hypot(x1 - x0, y1 - y0) == pytest.approx(speed_m_s * (2.76 - 0.5), abs=0.02)
    assert abs(math.remainder(math.atan2(y1 - y0, x1 - x0) - phi0, math.tau)) < 0.02
    assert truth[490][5] == pytest.approx(omega_rad_s, abs=0.01)               # , held 1.4 s
    # space at 5.0 s stops at once (before the hold ran out): only the yaw ramp at 2 rad/s²
    assert speeds[560] < 1e-3
    assert states[560] == State.VELOCITY
    assert truth[560][2] - phi1 == pytest.approx(omega_rad_s * (5.0 - 3.5), abs=0.02)
    assert State.STOPPING in states[600:]
    assert states[-1] == State.IDLE
    assert rig.fw.sm.fault == Fault.NONE
