"""Software in the loop with geared and mirrored motors: the same tracking as direct drive.

The paper's path on the default plant, with a 19.2:1 gearmotor on every wheel and with mixed
gears and mirrored motors, against the same run with gear 1. The frames the firmware sent and
heard are decoded with cantools from the run's log listener, not with the project's codec: the
setpoints are wheel speeds within the joint saturation (never clipped per wheel, whatever the
shaft speed), and the encoder counts follow each motor's gear and direction.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import can
import numpy as np
import pytest

from hil.emulator import Emulator
from hil.plant_config import load_plant
from hil.sil import run_sil
from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.protocol.dbc import load_dbc
from omr_fw.runtime.firmware import Firmware

GEAR_19_2 = (19.2, 19.2, 19.2, 19.2)
MIXED_GEARS = (1.0, 19.2, 51.0, 100.0)
MIRRORED = (1, -1, 1, -1)
#: The old bus range in motor-shaft units, which a 19.2:1 gear overran on this path.
SHAFT_RANGE_RAD_S = 83.88607


class FrameRecorder(can.Listener):
    """Every frame the firmware logs, as (ID, payload bytes), copied at once.

    The firmware refills its transmit messages in place, so a payload kept by reference would
    change under the recorder.
    """

    def __init__(self) -> None:
        self.frames: list[tuple[int, bytes]] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append((msg.arbitration_id, bytes(msg.data)))


def mounted(gears: tuple[float, ...], directions: tuple[int, ...] = (1, 1, 1, 1)) -> Config:
    return load_config(None, [f"wheels.w{n}.{key}={value}"
                              for n, g, d in zip((1, 2, 3, 4), gears, directions, strict=True)
                              for key, value in (("gear_ratio", g), ("direction", d))])


@cache
def run(gears: tuple[float, ...], directions: tuple[int, ...] = (1, 1, 1, 1)
        ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The report and the decoded signals (one array per signal, in frame order) of one run.

    ``"commanded"`` holds what the controller commanded at each tick (``Firmware.cmd_rad_s``,
    one row a tick, as the firmware sends one setpoint set a tick).
    """
    cfg = mounted(gears, directions)
    recorder = FrameRecorder()
    commanded: list[list[float]] = []

    def observe(_k: int, fw: Firmware, _emu: Emulator) -> None:
        commanded.append(list(fw.cmd_rad_s))

    report = run_sil(cfg, load_plant("default"), bake(cfg), plant_name="default",
                     logger=recorder, observer=observe).report
    db = load_dbc()
    wanted = {db.get_message_by_name(n).frame_id for n in
              ("MotorCmdA", "MotorCmdB", "WheelFb1", "WheelFb2", "WheelFb3", "WheelFb4")}
    signals: dict[str, list[float]] = {}
    for fid, data in recorder.frames:
        if fid in wanted:
            for name, value in db.decode_message(fid, data, decode_choices=False).items():
                signals.setdefault(name, []).append(float(value))
    decoded = {k: np.array(v) for k, v in signals.items()}
    decoded["commanded"] = np.array(commanded)
    return report, decoded


def setpoints(signals: dict[str, np.ndarray]) -> np.ndarray:
    return np.stack([signals[f"W{n}_SpeedCmd"] for n in (1, 2, 3, 4)], axis=1)


@pytest.mark.parametrize(("gears", "directions"), [(GEAR_19_2, (1, 1, 1, 1)),
                                                    (MIXED_GEARS, MIRRORED)])
def test_geared_and_mirrored_motors_track_as_direct_drive(gears: tuple[float, ...],
                                                          directions: tuple[int, ...]) -> None:
    base, _ = run((1.0, 1.0, 1.0, 1.0))
    r, _ = run(gears, directions)
    assert r["final_state"] == base["final_state"] == "finished"
    assert r["final_fault"] == "none"
    assert r["frames_rejected"] == 0
    for key in ("max_pos_err_m", "rms_pos_err_m", "max_heading_err_deg"):
        assert r[key] == pytest.approx(base[key], rel=0.10), key
    # what the motor monitor compares (measured against commanded wheel speed, one of each a
    # tick at 100 Hz) is as far apart as with direct drive: its tolerance is at the wheel
    _, base_sig = run((1.0, 1.0, 1.0, 1.0))
    _, sig = run(gears, directions)
    for n in (1, 2, 3, 4):
        gap = np.max(np.abs(sig[f"W{n}_Speed"] - sig[f"W{n}_SpeedCmd"]))
        base_gap = np.max(np.abs(base_sig[f"W{n}_Speed"] - base_sig[f"W{n}_SpeedCmd"]))
        assert 0.0 < gap == pytest.approx(base_gap, rel=0.10), n


@pytest.mark.parametrize(("gears", "directions"), [(GEAR_19_2, (1, 1, 1, 1)),
                                                    (MIXED_GEARS, MIRRORED)])
def test_setpoints_are_wheel_speeds_within_the_joint_saturation(
        gears: tuple[float, ...], directions: tuple[int, ...]) -> None:
    """The bus carries wheel speeds: never beyond the limit, though the shafts turn faster."""
    cfg = mounted(gears, directions)
    _, base = run((1.0, 1.0, 1.0, 1.0))
    _, sig = run(gears, directions)
    w = setpoints(sig)
    # the codec carries every wheel as the controller commanded it, to its 1e-5 rad/s step
    np.testing.assert_allclose(w, sig["commanded"], rtol=0.0, atol=0.5e-5 + 1e-9)
    limit = cfg.limits.wheel_speed_limit_rad_s
    assert np.max(np.abs(w)) <= limit + 1e-5
    shaft = w * np.array(gears) * np.array(directions)
    assert np.max(np.abs(shaft)) > SHAFT_RANGE_RAD_S      # what clipped in shaft units
    # the same wheel setpoints as direct drive, so every wheel keeps its share of the motion
    np.testing.assert_allclose(w, setpoints(base), atol=0.05 * limit)


@pytest.mark.parametrize(("gears", "directions"), [(GEAR_19_2, (1, 1, 1, 1)),
                                                    (MIXED_GEARS, MIRRORED)])
def test_feedback_is_the_wheel_speed_and_the_encoder_counts_the_shaft(
        gears: tuple[float, ...], directions: tuple[int, ...]) -> None:
    _, sig = run(gears, directions)
    w = setpoints(sig)
    for i, n in enumerate((1, 2, 3, 4)):
        speed = sig[f"W{n}_Speed"]
        moving = np.abs(speed) > 1.0
        assert np.mean(np.sign(speed[moving]) == np.sign(np.mean(w[:, i]))) > 0.9
        # counts per wheel radian = direction x gear x counts/rev / 2pi, over the whole run:
        # the wrapping 24-bit count's steps against the reported speeds' integral (10 ms cycle)
        steps = np.diff(sig[f"W{n}_Position"])
        steps = (steps + (1 << 23)) % (1 << 24) - (1 << 23)
        wheel_rad = np.sum(speed[1:]) * 0.01
        per_rad = np.sum(steps) / wheel_rad
        assert per_rad == pytest.approx(directions[i] * gears[i] * 4096 / (2 * np.pi),
                                        rel=0.02), n
