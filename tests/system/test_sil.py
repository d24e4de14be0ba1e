"""Software in the loop: the paper's figures on the ideal plant, determinism, a killed firmware,
and a real-time run with firmware and emulator each on its own thread."""

from __future__ import annotations

import itertools
import json
import math
import threading
import time
from functools import cache

import can
import pytest

from hil.emulator import Emulator
from hil.plant_config import IDEAL, load_plant
from hil.realtime import run_realtime
from hil.sil import run_sil
from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.runtime.clock import RealTimeClock
from omr_fw.runtime.firmware import Firmware
from omr_fw.runtime.states import State
from omr_fw.tables import Tables

_chan = itertools.count()


@cache
def paper(rate_hz: float) -> tuple[Config, Tables]:
    cfg = load_config(None, [f"controller.rate_hz={rate_hz}"])
    return cfg, bake(cfg)


@cache
def ideal_report(rate_hz: float) -> dict[str, object]:
    cfg, tables = paper(rate_hz)
    return run_sil(cfg, IDEAL, tables, plant_name="ideal").report


# docs/derivation.md, "What the paper reports": exact integration, ZOH at Ts, paper gains.
@pytest.mark.parametrize(("key", "expected"), [
    ("max_pos_err_m", 0.01464), ("max_heading_err_deg", 0.152),
    ("max_speed_err_m_s", 0.000395), ("max_yaw_rate_err_rad_s", 0.0000565)])
def test_ideal_plant_10hz_reproduces_the_paper(key: str, expected: float) -> None:
    r = ideal_report(10.0)
    assert r["final_state"] == "finished"
    assert r[key] == pytest.approx(expected, rel=0.10)


def test_ideal_plant_100hz_position_error() -> None:
    r = ideal_report(100.0)
    assert r["final_state"] == "finished"
    assert r["max_pos_err_m"] == pytest.approx(0.00146, rel=0.10)
    assert r["frames_rejected"] == 0
    assert r["running_ticks"] == paper(100.0)[1].n_rows


def test_same_seed_same_frames_and_report() -> None:
    cfg, tables = paper(10.0)
    plant = load_plant("default")
    a = run_sil(cfg, plant, tables, seed=7).report
    b = run_sil(cfg, plant, tables, seed=7).report
    wall = {"wall_s", "realtime_factor"}
    assert {k: v for k, v in a.items() if k not in wall} == \
        {k: v for k, v in b.items() if k not in wall}
    c = run_sil(cfg, plant, tables, seed=8).report
    assert c["frames_sha256"] != a["frames_sha256"]       # the seed reaches the noise


def test_sim_json_reports_every_key(cli) -> None:
    res = cli("sim", "--plant", "ideal", "--rate", "10", "--json")
    assert res.code == 0, res.err
    lines = res.out.strip().splitlines()
    assert len(lines) == 1
    r = json.loads(lines[0])
    for key in ("ticks", "rate_hz", "sim_time_s", "wall_s", "realtime_factor", "max_pos_err_m",
                "rms_pos_err_m", "max_heading_err_deg", "max_speed_err_m_s",
                "max_yaw_rate_err_rad_s", "final_state", "frames_tx", "frames_rx",
                "frames_rejected", "pos_err_settle_s"):
        assert key in r
    assert r["rate_hz"] == 10.0
    assert r["max_pos_err_m"] == pytest.approx(0.01464, rel=0.1)


def test_sim_refuses_tables_of_another_rate(cli, tmp_path) -> None:
    path = tmp_path / "t.omrt"
    assert cli("bake-tables", "--rate", "20", "-o", str(path)).code == 0
    res = cli("sim", "--rate", "10", "--tables", str(path))
    assert res.code != 0
    assert "20 Hz" in res.err
    assert "10 Hz" in res.err


def test_sim_plot_without_matplotlib_says_how_to_install(cli, monkeypatch) -> None:
    import sys
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    res = cli("sim", "--plant", "ideal", "--rate", "10", "--plot", "out")
    assert res.code == 2
    assert "pip install 'omr-fw[plot]'" in res.err


def test_sim_plots_write_pngs(cli, tmp_path) -> None:
    pytest.importorskip("matplotlib")
    res = cli("sim", "--plant", "ideal", "--rate", "10", "--plot", str(tmp_path))
    assert res.code == 0, res.err
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert names == ["errors.png", "gains.png", "path.png", "velocities.png", "wheels.png"]
    assert all(p.stat().st_size > 10_000 for p in tmp_path.glob("*.png"))


def test_killed_firmware_robot_stops_by_the_motor_timeout() -> None:
    """The firmware stops mid-run without a word (SIGKILL): its frames stop, the motors'
    command timeout ramps the wheels down and disables them."""
    cfg, tables = paper(100.0)
    plant = load_plant("default")
    ch = f"kill-{next(_chan)}"
    bus_fw = can.Bus(interface="virtual", channel=ch)
    bus_emu = can.Bus(interface="virtual", channel=ch)
    try:
        fw = Firmware(cfg, tables, bus_fw)
        fw.request_autostart()
        x0, y0, p0 = (float(tables.column(c)[0]) for c in ("x_m", "y_m", "phi_rad"))
        emu = Emulator(cfg, plant, bus_emu, rate_hz=100.0, initial_pose=(x0, y0, p0))
        period_ns = 10_000_000
        k = 0
        while fw.sm.state != State.RUNNING or fw.row < 1000:   # 10 s into the mission
            emu.run_until(k * period_ns)
            fw.tick(k)
            emu.receive()
            k += 1
        assert math.hypot(emu.truth.vx_m_s, emu.truth.vy_m_s) > 0.2
        w_max = max(abs(w) for w in emu.truth.wheel_rad_s)
        killed_ns = k * period_ns
        stopped_ns = None
        for j in range(k, k + 200):                            # 2 s, firmware silent
            emu.run_until(j * period_ns)
            emu.receive()
            if stopped_ns is None and max(abs(w) for w in emu.truth.wheel_rad_s) < 1e-9:
                stopped_ns = j * period_ns
        assert stopped_ns is not None
        # the 100 ms command timeout, then the ramp down at 60 rad/s², within a step
        assert (stopped_ns - killed_ns) / 1e9 <= 0.1 + w_max / 60.0 + 0.02
        assert not emu.enabled
        assert emu.stats.timeouts == 1
        assert all(s.name == "CMD_TIMEOUT" for s in emu.motor_status)
    finally:
        bus_fw.shutdown()
        bus_emu.shutdown()


def test_realtime_two_threads_on_the_real_clock() -> None:
    """Firmware and emulator each on its own thread, real clock, 1.5 s: it arms, runs and
    follows the path; stopping leaves zero setpoints and a disable as the last commands.

    Watchdogs get a second: on a shared machine a thread can stall for tens of milliseconds,
    and their timing is tested on the simulated clock, not here.
    """
    cfg = load_config(None, ["controller.rate_hz=50", "timeouts.pose_timeout_s=1.0",
                             "timeouts.feedback_timeout_s=1.0",
                             "timeouts.motor_cmd_timeout_s=1.0"])
    tables = paper(50.0)[1]
    ch = f"rt-{next(_chan)}"
    bus_fw = can.Bus(interface="virtual", channel=ch)
    bus_emu = can.Bus(interface="virtual", channel=ch)
    spy = can.Bus(interface="virtual", channel=ch)
    x0, y0, p0 = (float(tables.column(c)[0]) for c in ("x_m", "y_m", "phi_rad"))
    emu = Emulator(cfg, load_plant("default"), bus_emu, rate_hz=50.0, initial_pose=(x0, y0, p0))
    stop = threading.Event()
    emu_thread = threading.Thread(target=run_realtime, args=(emu,), kwargs={"stop": stop},
                                  daemon=True)
    fw = Firmware(cfg, tables, bus_fw)
    fw.request_autostart()
    try:
        emu_thread.start()
        clock = RealTimeClock(cfg.period_s)
        clock.start()
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:
            fw.tick(clock.wait_next())
        assert fw.sm.state == State.RUNNING, (fw.sm.state, fw.sm.fault, fw.sm.refusal)
        assert fw.row > 30
        tr = emu.truth
        assert math.hypot(tr.x_m - x0, tr.y_m - y0) > 0.2      # it moved along the path
        fw.shutdown()
        time.sleep(0.05)
    finally:
        stop.set()
        emu_thread.join(timeout=5)
        bus_fw.shutdown()
        bus_emu.shutdown()
    cmds = []
    while (m := spy.recv(timeout=0)) is not None:
        if m.arbitration_id in (0x100, 0x101, 0x102):
            cmds.append(m)
    spy.shutdown()
    last = {m.arbitration_id: bytes(m.data) for m in cmds}
    assert last[0x101][2:] == bytes(6)
    assert last[0x102][2:] == bytes(6)
    assert last[0x100][1] & 0x10 == 0                                   # Motor_Enable = 0


def test_sim_design_flag_and_compare(cli) -> None:
    res = cli("sim", "--plant", "ideal", "--rate", "10", "--design", "improved",
              "--set", "controller.lag_compensation_s=0", "--set", "controller.pose_delay_s=0",
              "--json")
    assert res.code == 0, res.err
    improved = json.loads(res.out)
    assert improved["max_pos_err_m"] < 0.005      # the paper's design gives 1.46 cm here
    assert "bus load at 10 Hz" in res.err
    res = cli("sim", "--plant", "ideal", "--rate", "10", "--compare")
    assert res.code == 0, res.err
    assert "paper design" in res.out
    assert "improved design" in res.out
    assert "1.464" in res.out                      # paper design, 10 Hz (docs/derivation.md)
    res = cli("sim", "--compare", "--plot", "x")
    assert res.code == 2
    assert "--compare" in res.err
