"""``omr-fw motors`` against the emulators of hil, in lockstep on the virtual bus, both backends.

The tool's configuration and the emulated robot's may differ (:mod:`tests.support.motors_rig`): a
mirrored wheel or a wrong gear in the tool's configuration is what a user gets wrong first.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import pytest

from hil.odrive.axes import OdriveSettings
from hil.plant_config import load_plant
from omr_fw.bringup.driver import Command, MotorDriver, StopRequestedError
from omr_fw.bringup.identify import Identify, config_lines
from omr_fw.bringup.scan import Scan, render
from omr_fw.bringup.spin import SpinResult, SpinTest, ask_seen, judge_seen
from omr_fw.errors import MotorCheckError
from tests.support.motors_rig import Rig, config, rig

PROTOCOLS = ("omr", "odrive", "odrive-0.5")


@pytest.fixture
def rigs() -> Iterator[list[Rig]]:
    made: list[Rig] = []
    yield made
    for r in made:
        r.close()


def spin(rigs: list[Rig], protocol: str, *tool_sets: str, true_sets: tuple[str, ...] = (),
         wheel: int = 2, speed_rad_s: float = 2.0) -> tuple[SpinTest, Rig]:
    tool_cfg = config(protocol, *tool_sets)
    r = rig(tool_cfg, config(protocol, *true_sets))
    rigs.append(r)
    test = SpinTest(r.driver, tool_cfg, wheel, speed_rad_s, 2.0)
    r.driver.run(test)
    return test, r


# -- scan -----------------------------------------------------------------------------------

@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_scan_lists_every_configured_wheel(rigs: list[Rig], protocol: str) -> None:
    r = rig(config(protocol))
    rigs.append(r)
    scan = Scan(r.driver, 0.5)
    r.driver.run(scan)
    res = scan.result()
    assert res.missing == ()
    lines = render(res)
    assert len(lines) == 4
    assert all(line.split()[0] in ("ok", "ERROR") for line in lines)
    state = "Disabled" if protocol == "omr" else "IDLE"
    assert all(state in line for line in lines)
    assert not r.driver.rx.rejected


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_scan_sends_nothing_that_drives(rigs: list[Rig], protocol: str) -> None:
    """A scan on a running robot must not disarm or command it: no setpoint, no state frame."""
    r = rig(config(protocol))
    rigs.append(r)
    r.driver.run(Scan(r.driver, 0.5))
    r.emu.receive()
    if protocol == "omr":
        assert r.emu.frames_received == 0
    else:
        stats = [a.stats for a in r.emu.axes.axes]
        assert sum(s.frames for s in stats) == sum(s.rtr_answers for s in stats) == 16


def test_scan_on_odrive_asks_silent_drives_by_rtr(rigs: list[Rig]) -> None:
    """Drives with heartbeat and encoder messages off still answer the scan's requests."""
    cfg = config("odrive")
    silent = OdriveSettings(node_ids=cfg.motors.node_ids, heartbeat_ms=0, encoder_ms=0)
    r = rig(cfg, settings=silent)
    rigs.append(r)
    scan = Scan(r.driver, 0.5)
    r.driver.run(scan)
    res = scan.result()
    assert res.missing == ()
    # 4 nodes x (heartbeat, encoder estimates) x 2 asks; a real 0.5 drive answers only the
    # encoder request (docs/bring-up.md), which is enough to be heard.
    assert r.emu.rtr_answered == 16


def test_scan_names_a_drive_on_the_wrong_node_id(rigs: list[Rig]) -> None:
    cfg = config("odrive")
    wrong = OdriveSettings(node_ids=(1, 2, 3, 5))
    r = rig(cfg, settings=wrong)
    rigs.append(r)
    scan = Scan(r.driver, 0.5)
    r.driver.run(scan)
    res = scan.result()
    assert res.missing == (4,)
    lines = render(res)
    assert lines[3].startswith("MISSING wheel 4 (node 4): never heard")
    assert any(line.startswith("other   node 5:") and "motors.node_ids" in line
               for line in lines)


def test_scan_reports_a_silent_omr_controller_missing(rigs: list[Rig]) -> None:
    cfg = config("omr")
    r = rig(cfg, drop=frozenset({0x183}))
    rigs.append(r)
    scan = Scan(r.driver, 0.5)
    r.driver.run(scan)
    assert scan.result().missing == (3,)


# -- test (spin) ------------------------------------------------------------------------------

@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_spin_with_the_right_config_passes_and_stops(rigs: list[Rig], protocol: str) -> None:
    test, r = spin(rigs, protocol)
    res = test.result
    assert res is not None
    assert res.ok
    assert res.measured_rad_s == pytest.approx(2.0, rel=0.02)
    # Only wheel 2 turned, forward, as far as the tool believes; then it was disarmed at rest.
    assert r.clock.angle_rad[1] == pytest.approx(res.turned_rad, rel=0.02)
    assert res.turned_rad > 3.0
    assert [abs(a) for i, a in enumerate(r.clock.angle_rad) if i != 1] == [0.0, 0.0, 0.0]
    assert not r.emu.enabled
    assert r.emu.setpoints_rad_s == (0.0, 0.0, 0.0, 0.0)


def test_spin_on_omr_detects_a_mirrored_wheel(rigs: list[Rig]) -> None:
    test, _ = spin(rigs, "omr", "wheels.w2.direction=-1")
    res = test.result
    assert res is not None
    assert not res.ok
    wrong = [f for f in res.findings if not f.ok]
    assert [(f.key, f.value) for f in wrong] == [("wheels.w2.direction", "1")]


def test_spin_on_omr_detects_a_wrong_gear_and_gives_the_right_one(rigs: list[Rig]) -> None:
    test, _ = spin(rigs, "omr", "wheels.w2.gear_ratio=5", true_sets=("wheels.w2.gear_ratio=19.2",))
    res = test.result
    assert res is not None
    assert not res.ok
    (wrong,) = [f for f in res.findings if not f.ok]
    assert wrong.key == "wheels.w2.gear_ratio"
    assert float(wrong.value) == pytest.approx(19.2, rel=0.01)


def test_spin_on_omr_passes_a_mirrored_geared_wheel_configured_so(rigs: list[Rig]) -> None:
    sets = ("wheels.w2.direction=-1", "wheels.w2.gear_ratio=19.2")
    test, _ = spin(rigs, "omr", *sets, true_sets=sets)
    assert test.result is not None
    assert test.result.ok


def test_spin_on_odrive_says_what_to_watch_where_the_bus_cannot_tell(rigs: list[Rig]) -> None:
    """A mirrored wheel on an ODrive reads back as configured (the drive measures its motor):
    the tool must not call it right, and the turns it tells the user to see are the truth of a
    right configuration and the opposite of a mirrored one."""
    right, r_right = spin(rigs, "odrive")
    mirrored, r_mirrored = spin(rigs, "odrive", "wheels.w2.direction=-1")
    for res in (right.result, mirrored.result):
        assert res is not None
        (watch,) = [f for f in res.findings if not f.checked]
        turns = res.turned_rad / (2.0 * math.pi)
        assert f"should have turned {turns:.2f} turns forward" in watch.text
        assert "wheels.w2.direction" in watch.text
        assert not any("match" in f.text for f in res.findings)
    assert right.result is not None
    assert mirrored.result is not None
    assert r_right.clock.angle_rad[1] == pytest.approx(right.result.turned_rad, rel=0.02)
    assert r_mirrored.clock.angle_rad[1] == pytest.approx(-mirrored.result.turned_rad, rel=0.02)


@pytest.mark.parametrize(("tool_sets", "key", "value"), [
    ((), "", ""),
    (("wheels.w2.direction=-1",), "wheels.w2.direction", "1"),
    (("wheels.w2.gear_ratio=2",), "wheels.w2.gear_ratio", "1"),
    (("wheels.w2.gear_ratio=0.5",), "wheels.w2.gear_ratio", "1"),
])
def test_spin_on_odrive_names_the_key_from_what_the_user_saw(
        rigs: list[Rig], tool_sets: tuple[str, ...], key: str, value: str) -> None:
    """The user answers with the turns they counted: here the emulated wheel's true turns."""
    test, r = spin(rigs, "odrive", *tool_sets)
    assert test.result is not None
    true_turns = r.clock.angle_rad[1] / (2.0 * math.pi)
    asked: list[str] = []

    def user(question: str) -> str:
        asked.append(question)
        return "what?" if len(asked) == 1 else f"{true_turns:.3f}"

    wheel = config("odrive", *tool_sets).wheels.w2
    finding = ask_seen(test.result, wheel, user)
    assert finding is not None
    assert len(asked) == 2
    assert f"about {abs(test.result.expected_turns):.2f} turns forward" in asked[0]
    assert finding.ok == (key == "")
    assert finding.key == key
    if value:
        assert float(finding.value) == pytest.approx(float(value), rel=0.01)


def test_judge_seen_reads_yes_backward_and_counts() -> None:
    from omr_fw.config import WheelConfig

    wheel = WheelConfig(gear_ratio=10.0)
    ok = judge_seen("Y", 0.64, wheel, 3)
    assert ok is not None
    assert ok.ok
    back = judge_seen("backward", 0.64, wheel, 3)
    assert back is not None
    assert (back.key, back.value) == ("wheels.w3.direction", "-1")
    far = judge_seen("1.28", 0.64, wheel, 3)
    assert far is not None
    assert (far.key, far.value) == ("wheels.w3.gear_ratio", "5")
    still = judge_seen("0", 0.64, wheel, 3)
    assert still is not None
    assert not still.ok
    assert not still.key
    assert judge_seen("nan", 0.64, wheel, 3) is None
    assert judge_seen("a bit", 0.64, wheel, 3) is None
    assert ask_seen(SpinResult(3, 2.0, 2.0, 4.0, ()), wheel, lambda _q: "?") is None


def test_spin_on_odrive_with_a_gear_too_large_is_a_wheel_that_does_not_follow(
        rigs: list[Rig]) -> None:
    """Gear 19.2 configured on a direct drive: the drive is asked 19.2 times too fast and
    stops at the plant's speed limit, which the feedback shows."""
    test, _ = spin(rigs, "odrive", "wheels.w2.gear_ratio=19.2")
    res = test.result
    assert res is not None
    assert not res.ok
    assert "does not follow its setpoint" in next(f.text for f in res.findings if not f.ok)


def test_arming_failure_names_the_drive_and_stops(rigs: list[Rig]) -> None:
    cfg = config("odrive")
    r = rig(cfg, settings=OdriveSettings(node_ids=cfg.motors.node_ids, refuse_closed_loop=(3,)))
    rigs.append(r)
    with pytest.raises(MotorCheckError, match=r"did not arm within 2 s: .*wheel 3 \(node 3\): "
                                              r"IDLE"):
        r.driver.run(SpinTest(r.driver, cfg, 1, 2.0, 1.0))
    assert not r.emu.enabled
    assert r.emu.setpoints_rad_s == (0.0, 0.0, 0.0, 0.0)


def test_a_latched_drive_error_is_cleared_and_reported(rigs: list[Rig]) -> None:
    """The drives' watchdogs expire while nothing commands them (as after power-up)."""
    cfg = config("odrive")
    r = rig(cfg, settings=OdriveSettings(node_ids=cfg.motors.node_ids, watchdog_timeout_s=0.05))
    rigs.append(r)
    r.driver.run(Scan(r.driver, 0.3))
    test = SpinTest(r.driver, cfg, 1, 2.0, 1.0)
    r.driver.run(test)
    assert test.result is not None
    assert test.result.ok
    assert len(test.arming.cleared) == 4
    assert "wheel 1 (node 1): axis error 0x" in test.arming.cleared[0]


def test_another_sender_of_motor_commands_is_refused(rigs: list[Rig]) -> None:
    import can

    cfg = config("omr")
    r = rig(cfg)
    rigs.append(r)
    other = can.Bus(interface="virtual", channel=r.channel)
    try:
        fid = r.driver.link.tx_frame_ids[0]
        r.clock.on_tick = lambda k: other.send(can.Message(arbitration_id=fid, data=bytes(8),
                                                           is_extended_id=False))
        with pytest.raises(MotorCheckError, match=f"another node sends frame 0x{fid:03X}"):
            r.driver.run(SpinTest(r.driver, cfg, 1, 2.0, 1.0))
    finally:
        other.shutdown()


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_own_frames_echoed_by_the_bus_are_not_another_sender(rigs: list[Rig],
                                                             protocol: str) -> None:
    """On udp_multicast the tool hears its own frames: they must not refuse the run."""
    cfg = config(protocol)
    r = rig(cfg, echo=True)
    rigs.append(r)
    test = SpinTest(r.driver, cfg, 1, 2.0, 1.0)
    r.driver.run(test)
    assert test.result is not None
    assert test.result.ok
    assert not r.driver.rx.competing


# -- zero and disarm on any exit ------------------------------------------------------------

class _Failing:
    """A procedure that arms and drives wheel 1, then raises (or asks to stop) at tick 60."""

    def __init__(self, driver: MotorDriver, *, signal: bool) -> None:
        self.driver = driver
        self.signal = signal

    def step(self, tick: int) -> Command | None:
        if tick == 60:
            if self.signal:
                self.driver.stop_requested = 15
            else:
                raise RuntimeError("a bug in a procedure")
        if tick < 20:
            return Command()
        return Command(wheel_rad_s=(3.0, 0.0, 0.0, 0.0), armed=True, clear_fault=True)


@pytest.mark.parametrize("protocol", PROTOCOLS)
@pytest.mark.parametrize("by_signal", [False, True])
def test_any_exit_zeroes_and_disarms(rigs: list[Rig], protocol: str, by_signal: bool) -> None:
    r = rig(config(protocol))
    rigs.append(r)
    seen: dict[str, object] = {}

    def watch(k: int) -> None:
        if k == 59:
            seen["enabled"] = r.emu.enabled
            seen["setpoints"] = r.emu.setpoints_rad_s

    r.clock.on_tick = watch
    expected = StopRequestedError if by_signal else RuntimeError
    with pytest.raises(expected):
        r.driver.run(_Failing(r.driver, signal=by_signal))
    assert seen["enabled"] is True
    assert seen["setpoints"] == pytest.approx((3.0, 0.0, 0.0, 0.0))
    r.emu.receive()
    assert not r.emu.enabled
    assert r.emu.setpoints_rad_s == (0.0, 0.0, 0.0, 0.0)


def test_a_bus_that_stops_receiving_is_a_bus_error_after_the_stop(rigs: list[Rig]) -> None:
    from omr_fw.errors import BusError
    from tests.support.motors_rig import FailingBus

    cfg = config("omr")
    r = rig(cfg, fail_at=400)
    rigs.append(r)
    with pytest.raises(BusError, match="receiving failed"):
        r.driver.run(SpinTest(r.driver, cfg, 1, 2.0, 2.0))
    bus = r.driver.bus
    assert isinstance(bus, FailingBus)
    # the safe stop after the failure: MotorCmdA, MotorCmdB (zero), MotorEnable (off), 3 times
    assert [m.arbitration_id for m in bus.sent[-9:]] == [0x101, 0x102, 0x100] * 3
    r.emu.receive()
    assert not r.emu.enabled
    assert r.emu.setpoints_rad_s == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("protocol", PROTOCOLS)
@pytest.mark.parametrize("tool", ["test", "identify"])
def test_a_stall_that_trips_the_controllers_is_an_error(rigs: list[Rig], protocol: str,
                                                        tool: str) -> None:
    """The host stops for 0.5 s mid-run: the controllers' timeout (the ODrive watchdog) drops
    them out, and the tool says so instead of measuring a braking wheel."""
    cfg = config(protocol)
    settings = None
    if protocol != "omr":
        settings = OdriveSettings(firmware=cfg.motors.odrive_firmware,
                                  node_ids=cfg.motors.node_ids, watchdog_timeout_s=0.1)
    r = rig(cfg, settings=settings)
    rigs.append(r)
    r.clock.on_tick = lambda k: r.clock.stall(0.5) if k == 80 else None
    proc: Any = (SpinTest(r.driver, cfg, 1, 2.0, 2.0) if tool == "test"
                 else Identify(r.driver, (1,), 10.0, 1.0))
    with pytest.raises(MotorCheckError, match="the motors dropped out while driving: wheel 1"):
        r.driver.run(proc)
    assert not r.emu.enabled


# -- identify -------------------------------------------------------------------------------

#: A plant whose motors are not the configuration's defaults (0.05 s, 60 rad/s^2).
LAG_S = 0.08
ACCEL_RAD_S2 = 35.0
#: What identify must recover: within 10 % of the plant's lag and acceleration limit.
TOLERANCE = 0.10


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_identify_recovers_the_plants_lag_and_acceleration(rigs: list[Rig],
                                                           protocol: str) -> None:
    plant = load_plant("default", [f"plant.motor_lag_s={LAG_S}",
                                   f"plant.wheel_accel_limit_rad_s2={ACCEL_RAD_S2}"])
    r = rig(config(protocol), plant=plant)
    rigs.append(r)
    ident = Identify(r.driver, (1, 2, 3, 4), 10.0, 1.0)
    r.driver.run(ident)
    assert [f.wheel for f in ident.fits] == [1, 2, 3, 4]
    for f in ident.fits:
        assert f.fit.tau_s == pytest.approx(LAG_S, rel=TOLERANCE)
        assert f.fit.accel_rad_s2 == pytest.approx(ACCEL_RAD_S2, rel=TOLERANCE)
        assert f.fit.ramp_seen
    lines, notes = config_lines(ident.fits)
    assert notes == []
    assert lines[0] == "[controller]"
    assert lines[2] == "[limits]"
    tau = float(lines[1].split("=")[1].split("#")[0])
    accel = float(lines[3].split("=")[1].split("#")[0])
    assert lines[1].startswith("lag_compensation_s = ")
    assert lines[3].startswith("wheel_accel_limit_rad_s2 = ")
    assert tau == pytest.approx(LAG_S, rel=TOLERANCE)
    assert accel == pytest.approx(ACCEL_RAD_S2, rel=TOLERANCE)
    assert not r.emu.enabled


def test_identify_notes_a_speed_limit_and_a_step_too_small(rigs: list[Rig]) -> None:
    plant = load_plant("default", ["plant.wheel_speed_limit_rad_s=8"])
    r = rig(config("omr"), plant=plant)
    rigs.append(r)
    ident = Identify(r.driver, (1,), 10.0, 1.0)
    r.driver.run(ident)
    (fit,) = ident.fits
    assert fit.plateau_rad_s == pytest.approx(8.0, rel=0.02)
    _, notes = config_lines(ident.fits)
    assert any("reached +8 of +10 rad/s" in n for n in notes)

    small = rig(config("omr"))
    rigs.append(small)
    ident = Identify(small.driver, (1,), 1.0, 1.0)      # 1 rad/s < a·τ = 3 rad/s
    small.driver.run(ident)
    lines, notes = config_lines(ident.fits)
    assert not any(line.startswith("wheel_accel_limit") for line in lines)
    assert any("never reached the acceleration limit" in n for n in notes)


def test_identify_separates_a_command_latency_from_the_lag(rigs: list[Rig]) -> None:
    """Commands that act 20 ms late: the dead time, not the lag, takes the 20 ms."""
    plant = load_plant("default", [f"plant.motor_lag_s={LAG_S}", "plant.cmd_latency_s=0.02"])
    r = rig(config("omr"), plant=plant)
    rigs.append(r)
    ident = Identify(r.driver, (2,), 10.0, 1.0)
    r.driver.run(ident)
    (fit,) = ident.fits
    assert fit.fit.tau_s == pytest.approx(LAG_S, rel=TOLERANCE)
    assert fit.fit.dead_time_s == pytest.approx(0.02, abs=0.006)
