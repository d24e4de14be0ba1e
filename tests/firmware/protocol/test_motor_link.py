"""The motor side's seam: backends by name, the configuration key, the loop through the seam only.

A motor protocol other than ``omr`` must be a backend module and nothing else: these tests
register a backend the loop has never heard of and check that the firmware uses it for every
motor frame and every enabled/faulted judgement, and that a name the table does not know is
refused with the known names.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import pytest

from omr_fw.config import Config, load_config, replace
from omr_fw.protocol import motor_link
from omr_fw.protocol.busload import bus_load, frame_bits_worst_case, max_rate_hz, motor_traffic
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.motor_link import (
    MOTOR_PROTOCOLS,
    MotorLink,
    MotorProtocolError,
    motor_link_class,
    open_motor_link,
)
from omr_fw.protocol.omr_motors import OmrMotorLink

DB = load_dbc()


class SpyLink(OmrMotorLink):
    """The OMR frames, with every call the loop makes through the seam counted."""

    instances: ClassVar[list[SpyLink]] = []

    def __init__(self, db: Any, codecs: Any = None) -> None:
        super().__init__(db, codecs)
        self.calls: dict[str, int] = {}
        SpyLink.instances.append(self)

    def _count(self, name: str) -> None:
        self.calls[name] = self.calls.get(name, 0) + 1

    def setpoint_frames(self, w_rad_s: Sequence[float]) -> Any:
        self._count("setpoint_frames")
        return super().setpoint_frames(w_rad_s)

    def arm_frames(self, *, clear_fault: bool = False) -> Any:
        self._count("arm_frames")
        return super().arm_frames(clear_fault=clear_fault)

    def disarm_frames(self, *, clear_fault: bool = False, estop: bool = False) -> Any:
        self._count("disarm_frames")
        return super().disarm_frames(clear_fault=clear_fault, estop=estop)

    def accept(self, frame_id: int, data: Any, tick: int) -> int:
        self._count("accept")
        return super().accept(frame_id, data, tick)

    def motors_enabled(self) -> bool:
        self._count("motors_enabled")
        return super().motors_enabled()


def test_the_backend_table_knows_omr_and_loads_it_lazily() -> None:
    assert MOTOR_PROTOCOLS[0] == "omr"
    assert motor_link_class("omr") is OmrMotorLink
    link: MotorLink = open_motor_link("omr", DB)
    assert isinstance(link, OmrMotorLink)
    assert link.frames_per_tick == len(link.per_tick_messages) == 2


def test_an_unknown_protocol_is_a_named_error_with_the_known_ones() -> None:
    with pytest.raises(MotorProtocolError) as err:
        motor_link_class("ethercat")
    assert str(err.value) == ("unknown motor protocol 'ethercat' (known: omr, odrive, cia402), "
                              "motors.protocol")


def test_a_backend_that_does_not_import_is_a_named_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(motor_link.BACKENDS, "cia402", ("omr_fw.protocol.no_such_backend", "X"))
    with pytest.raises(MotorProtocolError, match=r"motor protocol 'cia402' is not available: "
                       r"its module omr_fw\.protocol\.no_such_backend does not import"):
        open_motor_link("cia402", DB)
    monkeypatch.setitem(motor_link.BACKENDS, "vesc", ("omr_fw.protocol.omr_motors", "Nope"))
    with pytest.raises(MotorProtocolError, match="has no class Nope"):
        open_motor_link("vesc", DB)


def test_the_loop_speaks_to_the_motors_only_through_the_configured_backend(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from bench.common import paper
    from hil.plant_config import load_plant
    from hil.sil import run_sil

    monkeypatch.setitem(motor_link.BACKENDS, "spy", (__name__, "SpyLink"))
    SpyLink.instances.clear()
    cfg, tables = paper(100.0)
    spy_cfg: Config = replace(cfg, "motors", protocol="spy")
    seen: list[Any] = []
    report = run_sil(spy_cfg, load_plant("default"), tables, stop_after_s=1.0,
                     observer=lambda _k, fw, _emu: seen.append(fw) if not seen else None).report
    assert report["final_state"] == "running"
    (link,) = SpyLink.instances
    assert seen[0].motors is link
    ticks = 101                                          # 0 .. 1.0 s at 100 Hz
    assert link.calls["setpoint_frames"] == ticks        # every tick
    assert link.calls["motors_enabled"] == ticks         # the enabled judgement is the link's
    assert link.calls["accept"] >= 4 * (ticks - 1)       # feedback reaches it through the inbox
    assert link.calls["arm_frames"] >= 1
    seen[0].shutdown()                                   # the exit path: zero and disarm, twice
    assert link.calls["setpoint_frames"] == ticks + 2
    assert link.calls["disarm_frames"] == 2


def test_config_check_refuses_an_unknown_motor_protocol(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text('[motors]\nprotocol = "ethercat"\n')
    res = subprocess.run([sys.executable, "-m", "omr_fw.cli", "config", "check", str(path)],
                         capture_output=True, text=True, check=False)
    assert res.returncode == 2
    assert res.stderr.strip() == ("error: must be one of omr, odrive, cia402, got 'ethercat', "
                                  f"{path}: motors.protocol")
    assert load_config(None, ["motors.protocol=omr"]).motors.protocol == "omr"


def test_the_bus_load_counts_the_configured_backends_frames() -> None:
    """The own frames (pose 2 x 100/s; FwStatus, FwTelemetry, FwPose and FwVelocity 10/s
    each; HostVelocity 20/s, counted whether or not velocity mode is on) plus the motor side:
    the own protocol's two setpoints per tick, MotorEnable 10/s and four WheelFb 100/s each; an
    ODrive's four Set_Input_Vel per tick, four encoder estimates 100/s and four heartbeats 10/s,
    and none of the own motor frames."""
    rate_hz, bitrate = 100.0, 250_000
    own = 2 * 100 + 4 * 10 + 20
    omr = bus_load(DB, rate_hz, bitrate, motor_traffic(load_config(None, []), DB))
    assert omr.frames_per_s == own + 2 * rate_hz + 10 + 4 * 100
    assert omr == bus_load(DB, rate_hz, bitrate)            # None: the own protocol's frames
    odrive_cfg = load_config(None, ["motors.protocol=odrive"])
    odrive = bus_load(DB, rate_hz, bitrate, motor_traffic(odrive_cfg, DB))
    assert odrive.frames_per_s == own + 4 * rate_hz + 4 * 100 + 4 * 10
    assert odrive.bits_per_s == odrive.frames_per_s * frame_bits_worst_case(8)
    per_tick_bits = 4 * frame_bits_worst_case(8)
    fits = max_rate_hz(DB, bitrate, traffic=motor_traffic(odrive_cfg, DB))
    assert fits == pytest.approx((bitrate - (own + 440) * frame_bits_worst_case(8))
                                 / per_tick_bits)


def test_a_backend_without_its_extra_is_a_named_error_and_the_sil_still_imports() -> None:
    """Without canopen (the cia402 extra) the cia402 backend is unavailable by name, and the
    emulator side (SIL, faults, ``omr-fw sim`` on the other backends) imports all the same."""
    code = (
        "import sys; sys.modules['canopen'] = None\n"
        "import hil.sil, hil.faults, hil.fw_commands.sim\n"
        "from omr_fw.protocol.motor_link import MotorProtocolError, motor_link_class\n"
        "try:\n"
        "    motor_link_class('cia402')\n"
        "except MotorProtocolError as exc:\n"
        "    print(exc)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=False)
    assert res.returncode == 0, res.stderr
    assert "motor protocol 'cia402' is not available" in res.stdout
    assert "pip install 'omr-fw[cia402]'" in res.stdout


class _Wheels:
    """A link with only describe_wheel: the fallbacks of describe_fault/describe_not_enabled."""

    def __init__(self, errors: Sequence[str]) -> None:
        self.errors = errors

    def describe_wheel(self, i: int) -> motor_link.WheelReport:
        return motor_link.WheelReport(where=f"node {i + 1}", heard=True,
                                      state="IDLE" if i == 1 else "CLOSED_LOOP_CONTROL",
                                      error=self.errors[i])


def test_without_their_own_hooks_both_accounts_name_every_wheels_controller_and_state() -> None:
    none = _Wheels(["", "", "", ""])
    states = ("wheel 1 (node 1) CLOSED_LOOP_CONTROL, wheel 2 (node 2) IDLE, "
              "wheel 3 (node 3) CLOSED_LOOP_CONTROL, wheel 4 (node 4) CLOSED_LOOP_CONTROL")
    assert motor_link.describe_not_enabled(none) == states  # type: ignore[arg-type]
    assert motor_link.describe_fault(none) == (  # type: ignore[arg-type]
        f"no controller reports an error ({states})")
    one = _Wheels(["", "0x01000000", "", ""])
    why = motor_link.describe_not_enabled(one)  # type: ignore[arg-type]
    assert "wheel 2 (node 2) IDLE (0x01000000)" in why
    assert motor_link.describe_fault(one) == "wheel 2 (node 2): 0x01000000"  # type: ignore[arg-type]
