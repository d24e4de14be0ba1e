"""The firmware tick and the SIL/floor ratio on the ODrive backend, measured as the own protocol's.

The same paper trajectory at 100 Hz on the default plant with ``[motors] protocol = "odrive"``:
the firmware sends four ``Set_Input_Vel`` a tick instead of MotorCmdA/B, and hears four encoder
estimates every 10 ms and four heartbeats every 100 ms instead of four WheelFb (the SIL's other
side is :class:`hil.odrive.emulator.OdriveEmulator`). The method is :mod:`bench.tick`'s and
:mod:`bench.sil`'s:

* **tick** — the SIL's frames captured per tick (by the simulated time the SIL stamps on the
  firmware's traffic), replayed into a fresh firmware on
  python-can's virtual bus, only ``Firmware.tick`` timed, its frames checked bit-exact against
  the SIL's; the figure is over the running ticks.
* **floor** — exactly the captured frames through two bare virtual buses, no work, with the
  firmware's frames of the type it sends (:class:`~omr_fw.protocol.frame_buffer.TxMessage`) and
  the emulator's as ``can.Message``; each timed SIL run is followed by a floor run and the
  ratio is the median of the pairs.
"""

from __future__ import annotations

import functools
from typing import Any

import can

from bench import backend, sil
from bench.common import (
    Capture,
    Frame,
    TickFrames,
    firmware_tx_ids,
    messages_of,
)
from omr_fw.config import Config, load_config
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.odrive.motors import OdriveMotorLink
from omr_fw.tables import Tables

PLANT = backend.PLANT


@functools.cache
def setup(rate_hz: float) -> tuple[Config, Tables]:
    """The paper's configuration at ``rate_hz`` on the ODrive backend, and its tables."""
    from omr_fw.bake import bake  # noqa: PLC0415  (offline maths: only where tables are needed)

    cfg = load_config(None, [f"controller.rate_hz={rate_hz}", "motors.protocol=odrive"])
    return cfg, bake(cfg)


@functools.cache
def _fw_ids(rate_hz: float) -> frozenset[int]:
    """Every ID the firmware sends on the ODrive backend (its own frames and CAN Simple's)."""
    cfg, _ = setup(rate_hz)
    db = load_dbc()
    return firmware_tx_ids(db) | frozenset(OdriveMotorLink.from_config(cfg, db).tx_frame_ids)


class _Recorder:
    """The firmware's traffic log cut into ticks by its simulated-time stamps.

    The SIL stamps every frame the firmware reads or sends with the tick's time; a tick's
    disarm repeats wheel 1's Set_Input_Vel, so the ID alone cannot open a tick here.
    """

    def __init__(self, rate_hz: float, fw_ids: frozenset[int]) -> None:
        self.rate_hz = rate_hz
        self.fw_ids = fw_ids
        self.ticks: list[TickFrames] = []

    def on_message_received(self, msg: can.Message) -> None:
        k = round(msg.timestamp * self.rate_hz)
        while len(self.ticks) <= k:
            self.ticks.append(TickFrames())
        frame = (msg.arbitration_id, bytes(msg.data))   # the firmware reuses its tx buffers
        tick = self.ticks[k]
        (tick.tx if msg.arbitration_id in self.fw_ids and not msg.is_rx else tick.rx).append(frame)


def capture(rate_hz: float = 100.0) -> Capture:
    """One SIL run on the ODrive backend with every frame recorded, proven equal by SHA-256."""
    from hil.plant_config import load_plant  # noqa: PLC0415
    from hil.sil import run_sil  # noqa: PLC0415

    cfg, tables = setup(rate_hz)
    rec = _Recorder(rate_hz, _fw_ids(rate_hz))
    report = run_sil(cfg, load_plant(PLANT), tables, plant_name=PLANT, logger=rec).report
    cap = Capture(rate_hz, rec.ticks, report)
    assert len(cap.ticks) == report["ticks"], (len(cap.ticks), report["ticks"])
    assert cap.n_frames == report["frames_tx"], (cap.n_frames, report["frames_tx"])
    assert cap.sha256() == report["frames_sha256"], "the capture differs from the SIL's frames"
    return cap


def messages(frames: list[Frame], rate_hz: float) -> list[can.Message]:
    """``can.Message`` objects of the type, and with the payload type, their sender uses."""
    return messages_of(frames, _fw_ids(rate_hz))


def replay_running_ns(cap: Capture, max_ticks: int | None = None) -> list[int]:
    """:func:`bench.backend.replay_running_ns` on this backend's configuration and IDs."""
    return backend.replay_running_ns(cap, setup(cap.rate_hz), _fw_ids(cap.rate_hz), max_ticks)


def floor_s(cap: Capture) -> float:
    """:func:`bench.sil.floor_s` with this backend's firmware IDs."""
    return sil.floor_s(cap, _fw_ids(cap.rate_hz))


def bench_odrive(*, runs: int, passes: int, rate_hz: float = 100.0) -> dict[str, Any]:
    """Tick over ``passes`` replays, and ``runs`` SIL runs each followed by a floor run."""
    cap = capture(rate_hz)
    return backend.bench_backend(cap, setup(rate_hz), _fw_ids(rate_hz), runs=runs, passes=passes)
