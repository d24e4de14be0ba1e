"""A second SIGINT/SIGTERM anywhere in the safe stop does not cut it short.

``omr-fw run`` runs in this process (the real CLI and its signal handler) against the scripted
fake robot; its bus is wrapped so that the first signal comes mid-run and the second one at a
chosen point of :meth:`Firmware.shutdown`: before each of its sends, after the last, at its
entry, and while the black box is written. Every placement must end with zero setpoints and
Motor disable as the last frames, the black box written, and exit code 0 (not 130).
``omr-fw safe-stop`` gets the same treatment at each of its sends.
"""

from __future__ import annotations

import itertools
import signal
from pathlib import Path
from typing import Any

import can
import pytest

from omr_fw.runtime.blackbox import BlackBox
from omr_fw.runtime.firmware import Firmware
from tests.support.fake_nodes import FakeRobot
from tests.support.fw_process import assert_safe_stop

_channels = itertools.count()
#: Frames sent before the first signal: the robot is running by then (about 1 s at 100 Hz).
FIRST_SIGNAL_AT = 400
#: Sends of one shutdown: two rounds of MotorCmdA, MotorCmdB, MotorEnable.
SHUTDOWN_SENDS = 6
PLACEMENTS = ([("entry", 0)] + [("before send", n) for n in range(1, SHUTDOWN_SENDS + 1)]
              + [("after send", SHUTDOWN_SENDS), ("black box", 0)])


@pytest.fixture(scope="module")
def tables_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from omr_fw.cli import main
    path = tmp_path_factory.mktemp("tables") / "t.omrt"
    assert main(["bake-tables", "-o", str(path)]) == 0
    return path


class Plan:
    """Where the signals go: the first after FIRST_SIGNAL_AT sends, the second at ``where``."""

    def __init__(self, where: str, n: int, signum: int) -> None:
        self.where, self.n, self.signum = where, n, signum
        self.sent = 0
        self.shutdown_sent: int | None = None
        self.fired = 0

    def fire(self) -> None:
        self.fired += 1
        signal.raise_signal(self.signum)    # the handler runs here, synchronously


@pytest.mark.parametrize("placement",
                         [(w, n, signal.SIGINT) for w, n in PLACEMENTS]
                         + [("before send", 1, signal.SIGTERM), ("black box", 0, signal.SIGTERM)],
                         ids=lambda p: f"{p[0]}-{p[1]}-{signal.Signals(p[2]).name}")
def test_second_signal_anywhere_in_shutdown(cli: Any, tables_path: Path, tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch,
                                            placement: tuple[str, int, int]) -> None:
    where, n, signum = placement
    from omr_fw import busio

    plan = Plan(where, n, signum)
    real_open = busio.open_bus

    def open_bus(*args: Any, **kwargs: Any) -> can.BusABC:
        bus = real_open(*args, **kwargs)
        real_send = bus.send

        def send(msg: can.Message, timeout: float | None = None) -> None:
            plan.sent += 1
            if plan.shutdown_sent is None:
                if plan.sent == FIRST_SIGNAL_AT:
                    plan.fire()
            else:
                plan.shutdown_sent += 1
                if plan.where == "before send" and plan.shutdown_sent == plan.n:
                    plan.fire()
            real_send(msg, timeout)
            if (plan.where == "after send" and plan.shutdown_sent is not None
                    and plan.shutdown_sent == plan.n):
                plan.fire()

        bus.send = send  # type: ignore[method-assign]
        return bus

    real_shutdown = Firmware.shutdown

    def shutdown(self: Firmware) -> None:
        plan.shutdown_sent = 0
        if plan.where == "entry":
            plan.fire()
        real_shutdown(self)

    real_dump = BlackBox.dump

    def dump(self: BlackBox, path: str | Path, period_ns: int = 0) -> Path:
        if plan.where == "black box" and plan.shutdown_sent is not None:
            plan.fire()
        return real_dump(self, path, period_ns)

    monkeypatch.setattr(busio, "open_bus", open_bus)
    monkeypatch.setattr(Firmware, "shutdown", shutdown)
    monkeypatch.setattr(BlackBox, "dump", dump)
    channel = f"omr-shutdown-signal-{next(_channels)}"
    robot = FakeRobot(channel, pose=(0.0, 0.0, 0.0)).start()
    blackbox = tmp_path / "bb.csv"
    try:
        res = cli("run", "-i", "virtual", "-c", channel, "--tables", str(tables_path),
                  "--autostart", "--blackbox", str(blackbox), "--duration", "20",
                  "--set", "timeouts.pose_timeout_s=1.0",
                  "--set", "timeouts.feedback_timeout_s=1.0",
                  "--set", 'unsafe.allow=["monitor.slip_tolerance_m_s"]',
                  "--set", "monitor.slip_tolerance_m_s=100")
    finally:
        robot.stop()
    assert plan.fired == 2, (plan.fired, res.err)
    assert res.code == 0, res.err
    assert "stopped at tick" in res.err
    assert blackbox.exists(), res.err
    assert_safe_stop([(r.t_s, r.name, r.values) for r in robot.records])
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


@pytest.mark.parametrize("n", range(1, 16))
def test_a_signal_does_not_cut_safe_stop_short(cli: Any, monkeypatch: pytest.MonkeyPatch,
                                               n: int) -> None:
    from omr_fw import busio
    from omr_fw.commands.safe_stop import DEFAULT_REPEAT

    real_open = busio.open_bus
    count = [0]

    def open_bus(*args: Any, **kwargs: Any) -> can.BusABC:
        bus = real_open(*args, **kwargs)
        real_send = bus.send

        def send(msg: can.Message, timeout: float | None = None) -> None:
            count[0] += 1
            if count[0] == n:
                signal.raise_signal(signal.SIGINT)
            real_send(msg, timeout)

        bus.send = send  # type: ignore[method-assign]
        return bus

    monkeypatch.setattr(busio, "open_bus", open_bus)
    channel = f"omr-safe-stop-signal-{next(_channels)}"
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        res = cli("safe-stop", "-i", "virtual", "-c", channel)
        frames = []
        while (msg := listener.recv(timeout=0.1)) is not None:
            frames.append(msg)
    finally:
        listener.shutdown()
    assert res.code == 0, res.err
    assert "SIGINT arrived while sending" in res.err
    # every round of the last, complete sequence went out, ending with zero and disable
    assert len(frames) >= 3 * DEFAULT_REPEAT
    from omr_fw.protocol.dbc import load_dbc
    db = load_dbc()
    last = {db.get_message_by_frame_id(m.arbitration_id).name: db.decode_message(
        m.arbitration_id, m.data, decode_choices=False) for m in frames[-3:]}
    assert last["MotorCmdA"]["W1_SpeedCmd"] == 0
    assert last["MotorCmdA"]["W2_SpeedCmd"] == 0
    assert last["MotorCmdB"]["W3_SpeedCmd"] == 0
    assert last["MotorCmdB"]["W4_SpeedCmd"] == 0
    assert last["MotorEnable"]["Motor_Enable"] == 0


@pytest.mark.parametrize("gap_s", [0.0, 0.002, 0.02])
def test_two_quick_signals_from_outside(tables_path: Path, tmp_path: Path, gap_s: float) -> None:
    """Two Ctrl-C presses, as an operator gives them, to the real process: whenever the second
    comes, the safe stop and the black box are complete."""
    import time

    from tests.support.fw_process import records, start_child, wait_running

    out = tmp_path / "frames.json"
    child = start_child(tables_path, out)
    wait_running(child, 2.5)
    child.send_signal(signal.SIGINT)
    if gap_s:
        time.sleep(gap_s)
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=30)
    assert child.returncode == 0, err
    assert "stopped at tick" in err
    assert "Traceback" not in err
    assert_safe_stop(records(out))
    assert out.with_suffix(".csv").exists()


def test_a_signal_aborts_a_stuck_tick_and_the_stop_still_completes(
        cli: Any, tables_path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A tick stuck in Python: the first signal cannot end the loop, a later one aborts the
    tick (exit 130), and the shutdown still sends zero and disable and writes the black box."""
    import os
    import threading
    import time

    from omr_fw.reaction_times import STUCK_S

    real_tick = Firmware.tick
    stuck = threading.Event()

    def tick(self: Firmware, k: int) -> None:
        if k == 20:
            stuck.set()
            while True:             # a bug: never returns
                time.sleep(0.005)
        real_tick(self, k)

    monkeypatch.setattr(Firmware, "tick", tick)

    def press_twice() -> None:
        stuck.wait(30)
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(STUCK_S + 0.3)
        os.kill(os.getpid(), signal.SIGINT)

    channel = f"omr-stuck-{next(_channels)}"
    listener = can.Bus(interface="virtual", channel=channel)
    presser = threading.Thread(target=press_twice, daemon=True)
    presser.start()
    try:
        res = cli("run", "-i", "virtual", "-c", channel, "--tables", str(tables_path),
                  "--blackbox", str(tmp_path / "bb.csv"))
        frames = []
        while (msg := listener.recv(timeout=0.1)) is not None:
            frames.append(msg)
    finally:
        presser.join(timeout=10)
        listener.shutdown()
    assert res.code == 130, res.err
    assert "stopped at tick 19" in res.err
    assert (tmp_path / "bb.csv").exists()
    from omr_fw.protocol.dbc import load_dbc
    db = load_dbc()
    names = [db.get_message_by_frame_id(m.arbitration_id).name for m in frames[-3:]]
    assert names == ["MotorCmdA", "MotorCmdB", "MotorEnable"]
    last = db.decode_message(frames[-1].arbitration_id, frames[-1].data, decode_choices=False)
    assert last["Motor_Enable"] == 0
