"""A send that fails (``can.CanOperationError``: a full queue, ENOBUFS; or a bare ``OSError``)
never raises out of the tick: it is counted, a transient one is ridden out, and failures on
``monitor.send_error_ticks`` consecutive ticks latch a SendError fault with zero setpoints.

The injected-fault bus of ``hil`` covers the full fault catalogue; this pins down the firmware's
own contract with the smallest wrapper that can fail a send.
"""

from __future__ import annotations

import errno
import uuid
from functools import cache

import can
import pytest

from hil.emulator import Emulator
from hil.plant_config import load_plant
from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.runtime.firmware import Firmware
from omr_fw.runtime.states import Fault, State
from omr_fw.tables import Tables

PERIOD_NS = 100_000_000   # 10 Hz


@cache
def paper_10hz() -> tuple[Config, Tables]:
    cfg = load_config(None, ["controller.rate_hz=10"])
    return cfg, bake(cfg)


class FailingSends(can.BusABC):
    """Passes everything to ``inner``; while ``failure`` is set every send raises it."""

    def __init__(self, inner: can.BusABC) -> None:
        super().__init__(channel=inner.channel_info)
        self.inner = inner
        self.failure: BaseException | None = None
        self.failed = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.failure is not None:
            self.failed += 1
            raise self.failure
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


class Rig:
    """Firmware and emulator in lockstep on a virtual bus, the firmware's sends failable."""

    def __init__(self) -> None:
        self.cfg, tables = paper_10hz()
        channel = f"send-err-{uuid.uuid4().hex}"
        self.emu_bus = can.Bus(interface="virtual", channel=channel)
        self.fw_bus = FailingSends(can.Bus(interface="virtual", channel=channel))
        self.fw = Firmware(self.cfg, tables, self.fw_bus)
        self.fw.request_autostart()
        x0, y0, p0 = (float(tables.column(c)[0]) for c in ("x_m", "y_m", "phi_rad"))
        self.emu = Emulator(self.cfg, load_plant("ideal"), self.emu_bus, rate_hz=10.0,
                            initial_pose=(x0, y0, p0))
        self.k = 0

    def tick(self) -> None:
        self.emu.run_until(self.k * PERIOD_NS)
        self.fw.tick(self.k)
        self.emu.receive()
        self.k += 1

    def run_until_moving(self) -> None:
        while self.fw.sm.state != State.RUNNING or self.fw.row < 20:
            self.tick()
            assert self.k < 200, f"never started: {self.fw.sm.state.name}"

    def close(self) -> None:
        self.fw_bus.shutdown()
        self.emu_bus.shutdown()


FAILURES = [
    pytest.param(can.CanOperationError("Failed to transmit: No buffer space available",
                                       errno.ENOBUFS), id="CanOperationError-ENOBUFS"),
    pytest.param(OSError(errno.ENETDOWN, "Network is down"), id="OSError-ENETDOWN"),
]


@pytest.mark.parametrize("failure", FAILURES)
def test_a_transient_send_failure_is_counted_and_ridden_out(failure: BaseException) -> None:
    rig = Rig()
    try:
        rig.run_until_moving()
        sent_before = rig.fw.frames_tx
        rig.fw_bus.failure = failure
        rig.tick()                                   # one tick: both setpoint halves fail
        rig.fw_bus.failure = None
        for _ in range(5):
            rig.tick()
        assert rig.fw.send_errors == rig.fw_bus.failed >= 2
        assert rig.fw.sm.state == State.RUNNING
        assert rig.fw.sm.fault == Fault.NONE
        assert rig.fw.frames_tx > sent_before
    finally:
        rig.close()


@pytest.mark.parametrize("failure", FAILURES)
def test_consecutive_send_failures_latch_a_send_error_fault(failure: BaseException) -> None:
    rig = Rig()
    try:
        rig.run_until_moving()
        limit = rig.cfg.monitor.send_error_ticks
        rig.fw_bus.failure = failure
        for _ in range(limit):
            rig.tick()
            assert rig.fw.sm.state == State.RUNNING   # not yet: fewer failing ticks than limit
        rig.tick()                                    # the tick that sees `limit` failed ticks
        assert rig.fw.sm.state == State.FAULT
        assert rig.fw.sm.fault == Fault.SEND_ERROR
        assert rig.fw.cmd_rad_s == [0.0, 0.0, 0.0, 0.0]
        rig.fw_bus.failure = None                     # the bus recovers: the safe stop goes out
        rig.fw.shutdown()
        rig.emu.receive()
        assert not rig.emu.enabled
        assert rig.emu.setpoints_rad_s == (0.0, 0.0, 0.0, 0.0)
    finally:
        rig.close()


def test_shutdown_on_a_dead_bus_does_not_raise() -> None:
    """The exit path tries and counts; the motors' own command timeout is the backstop."""
    rig = Rig()
    try:
        rig.run_until_moving()
        rig.fw_bus.failure = can.CanOperationError("Transmit buffer full", errno.ENOBUFS)
        errors = rig.fw.send_errors
        rig.fw.shutdown()
        assert rig.fw.send_errors > errors            # every frame of the safe stop was tried
    finally:
        rig.close()
