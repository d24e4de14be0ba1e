"""The cia402 motor link: PDO frames, arming by controlword steps, heartbeats, EMCY, config."""

from __future__ import annotations

import dataclasses
import math
import struct
from pathlib import Path

import pytest

pytest.importorskip("canopen")          # the cia402 extra (CI's dev install has it)

from omr_fw.config import Config, load_config
from omr_fw.errors import ConfigError
from omr_fw.protocol.cia402.motors import Cia402MotorLink
from omr_fw.protocol.dbc import load_dbc
from omr_fw.protocol.e2e import RxStatus
from omr_fw.protocol.motor_link import open_motor_link

# Statuswords of the standard's states (bit 4 voltage enabled set where a drive would).
SOD, RTSO, SO, OE, QSA, FAULT = 0x0250, 0x0231, 0x0233, 0x0237, 0x0217, 0x0218
#: Controlword -> next statusword, for a drive that follows the state diagram.
NEXT = {(SOD, 0x06): RTSO, (RTSO, 0x07): SO, (SO, 0x0F): OE, (OE, 0x0F): OE,
        (OE, 0x00): SOD, (SO, 0x00): SOD, (RTSO, 0x00): SOD, (SOD, 0x00): SOD,
        (OE, 0x02): QSA, (QSA, 0x02): QSA, (QSA, 0x00): SOD, (FAULT, 0x00): FAULT,
        (FAULT, 0x80): SOD, (SOD, 0x80): SOD, (SOD, 0x02): SOD}
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


def _link(profiles: tuple[str, ...] = ("generic",) * 4, node_ids: tuple[int, ...] = (1, 2, 3, 4),
          unit: str = "rpm", gear: float = 1.0) -> Cia402MotorLink:
    return Cia402MotorLink(node_ids=node_ids, profiles=profiles, gear_ratios=[gear] * 4,
                           directions=[1, -1, 1, -1], period_s=0.01, velocity_unit=unit)


def _zlac() -> Cia402MotorLink:
    return _link(("zlac8015d",) * 4, (1, 1, 2, 2))


def _frames(link: Cia402MotorLink, frames: tuple[tuple[int, bytearray], ...]) -> dict[int, bytes]:
    return {fid: bytes(data) for fid, data in frames}


def _beats(link: Cia402MotorLink, tick: int, state: int = 0x05) -> None:
    for n in link.node_ids:
        assert link.accept(0x700 + n, bytes([state]), tick) == RxStatus.OK


def _feed_generic(link: Cia402MotorLink, sw: list[int], tick: int) -> None:
    for i, n in enumerate(link.node_ids):
        assert link.accept(0x180 + n, struct.pack("<Hi", sw[i], 0), tick) == RxStatus.OK


def test_setpoints_are_rpdo1_per_node_then_sync() -> None:
    link = _link(gear=10.0)
    frames = link.setpoint_frames([2.0 * math.pi, 2.0 * math.pi, -math.pi, 0.0])
    assert [fid for fid, _ in frames] == [0x201, 0x202, 0x203, 0x204, 0x080]
    assert link.frames_per_tick == 5
    data = _frames(link, frames)
    # Disarmed: controlword disable voltage; 600 rpm, mirrored wheel 2, -300 rpm, 0.
    assert [struct.unpack("<Hi", data[0x201 + i]) for i in range(4)] == [
        (0, 600), (0, -600), (0, -300), (0, 0)]
    assert data[0x080] == b""


def test_velocity_units_of_generic_drives() -> None:
    link = _link(unit="0.1rpm")
    data = _frames(link, link.setpoint_frames([1.0, 0.0, 0.0, 0.0]))
    assert struct.unpack("<Hi", data[0x201])[1] == round(10.0 * RPM_PER_RAD_S)
    assert link.accept(0x181, struct.pack("<Hi", OE, 100), 0) == RxStatus.OK
    assert link.speed_rad_s[0] == pytest.approx(10.0 / RPM_PER_RAD_S)


def test_zlac_two_targets_in_rpm_then_controlword_and_actual_in_tenths() -> None:
    link = _zlac()
    frames = link.setpoint_frames([1.0, 1.0, 2.0, 0.5])
    assert [fid for fid, _ in frames] == [0x201, 0x301, 0x202, 0x302, 0x080]
    data = _frames(link, frames)
    r = round(RPM_PER_RAD_S)
    assert struct.unpack("<ii", data[0x201]) == (r, -r)
    assert struct.unpack("<ii", data[0x202]) == (round(2 * RPM_PER_RAD_S),
                                                 -round(0.5 * RPM_PER_RAD_S))
    assert struct.unpack("<H", data[0x301]) == (0,)
    # Velocity actual in 0.1 r/min: 95.5 rpm left, -95.5 rpm right; statusword of both.
    assert link.accept(0x281, struct.pack("<ii", 955, -955), 3) == RxStatus.OK
    assert link.speed_rad_s[:2] == pytest.approx([95.5 / RPM_PER_RAD_S, 95.5 / RPM_PER_RAD_S])
    assert link.rx_tick[:2] == [3, 3]
    assert link.accept(0x181, struct.pack("<I", OE | FAULT << 16), 3) == RxStatus.OK
    assert link.status[:2] == [OE, FAULT]
    assert link.accept(0x381, struct.pack("<ii", 1 << 24 | 5, -7), 3) == RxStatus.OK
    assert link.position_counts[:2] == [5, -7]


def _targets(link: Cia402MotorLink, w_rad_s: list[float], ticks: int) -> list[list[int]]:
    """The four wheels' target velocities of ``ticks`` ticks at constant ``w_rad_s``."""
    out = []
    for _ in range(ticks):
        data = _frames(link, link.setpoint_frames(w_rad_s))
        if 0x301 in data:       # zlac8015d: two targets per node in RPDO1
            out.append([*struct.unpack("<ii", data[0x201]), *struct.unpack("<ii", data[0x202])])
        else:
            out.append([struct.unpack("<Hi", data[0x201 + i])[1] for i in range(4)])
    return out


@pytest.mark.parametrize("make", [_link, _zlac])
def test_a_coarse_unit_carries_its_rounding_error_so_the_mean_target_is_exact(
        make: object) -> None:
    """0.3 rpm in whole rpm: 0 every tick when rounded alone, 3 in every 10 ticks here."""
    link = make()  # type: ignore[operator]
    link.arm_frames()
    w = [0.3 / RPM_PER_RAD_S, 0.3 / RPM_PER_RAD_S, 2.5 / RPM_PER_RAD_S, math.nan]
    t = _targets(link, w, 10)
    assert [sum(col) for col in zip(*t, strict=True)] == [3, -3, 25, 0]
    assert {v for row in t for v in row[:2]} <= {-1, 0, 1}     # never more than one unit off
    assert {row[2] for row in t} <= {2, 3}
    link.arm_frames()                       # the heartbeat cycle's repeat: nothing restarts
    assert [sum(col) for col in zip(*_targets(link, w, 10), strict=True)] == [3, -3, 25, 0]
    link.disarm_frames()
    link.arm_frames()                       # a new enable carries nothing of the old one
    assert _targets(link, w, 1) == [[0, 0, 2, 0]]


def _arm(link: Cia402MotorLink, sw: list[int], ticks: int) -> tuple[int, list[list[int]]]:
    """Close the loop with drives that follow the diagram; the tick operation enabled."""
    cws: list[list[int]] = []
    link.arm_frames()
    for k in range(ticks):
        _beats(link, k)
        _feed_generic(link, sw, k)
        if link.motors_enabled():
            return k, cws
        data = _frames(link, link.setpoint_frames([0.0] * 4))
        cw = [struct.unpack("<Hi", data[0x201 + i])[0] for i in range(4)]
        cws.append(cw)
        sw[:] = [NEXT[(s, c)] for s, c in zip(sw, cw, strict=True)]
    return -1, cws


def test_arming_steps_every_drive_to_operation_enabled() -> None:
    link = _link()
    k, cws = _arm(link, [SOD, RTSO, SO, OE], 10)
    assert k == 3
    assert cws[0] == [0x06, 0x07, 0x0F, 0x0F]
    assert cws[-1] == [0x0F] * 4


def test_a_drive_in_fault_never_enables_and_is_named() -> None:
    link = _link()
    k, cws = _arm(link, [SOD, FAULT, SOD, SOD], 20)
    assert k == -1
    assert all(cw[1] == 0 for cw in cws)
    assert link.motors_faulted()
    assert "node 2: wheel 2 fault" in link.describe_not_enabled()
    assert "node 2 (wheel 2): wheel 2 fault" in link.describe_fault()


def test_fault_reset_is_a_rising_edge_of_bit_7() -> None:
    link = _link()
    link.arm_frames()
    _feed_generic(link, [FAULT] * 4, 0)
    before = _frames(link, link.setpoint_frames([0.0] * 4))
    reset = _frames(link, link.arm_frames(clear_fault=True))
    after = _frames(link, link.setpoint_frames([0.0] * 4))
    for i in range(4):
        assert not struct.unpack("<Hi", before[0x201 + i])[0] & 0x80
        assert struct.unpack("<Hi", reset[0x201 + i]) == (0x80, 0)
        assert not struct.unpack("<Hi", after[0x201 + i])[0] & 0x80
    assert reset[0x77F] == b"\x05"


def test_disarm_is_at_once_and_every_tick_after() -> None:
    link = _link()
    link.arm_frames()
    _feed_generic(link, [OE] * 4, 0)
    data = _frames(link, link.disarm_frames())
    assert [struct.unpack("<Hi", data[0x201 + i]) for i in range(4)] == [(0, 0)] * 4
    assert data[0x77F] == b"\x05"
    data = _frames(link, link.setpoint_frames([1.0] * 4))
    assert {struct.unpack("<Hi", data[0x201 + i])[0] for i in range(4)} == {0}
    estop = _frames(link, link.disarm_frames(estop=True))
    assert [struct.unpack("<Hi", estop[0x201 + i]) for i in range(4)] == [(2, 0)] * 4
    data = _frames(link, link.setpoint_frames([0.0] * 4))
    assert {struct.unpack("<Hi", data[0x201 + i])[0] for i in range(4)} == {2}


def test_zlac_disarm_zeroes_both_targets_and_sends_the_controlword() -> None:
    data = _frames(_zlac(), _zlac().disarm_frames(estop=True))
    assert struct.unpack("<ii", data[0x201]) == (0, 0)
    assert struct.unpack("<H", data[0x301]) == (2,)


def test_zlac_node_follows_its_less_advanced_axis() -> None:
    link = _zlac()
    link.arm_frames()
    assert link.accept(0x181, struct.pack("<I", OE | RTSO << 16), 0) == RxStatus.OK
    assert link.accept(0x182, struct.pack("<I", SOD | SOD << 16), 0) == RxStatus.OK
    data = _frames(link, link.setpoint_frames([0.0] * 4))
    assert struct.unpack("<H", data[0x301]) == (0x07,)
    assert struct.unpack("<H", data[0x302]) == (0x06,)
    assert link.accept(0x181, struct.pack("<I", OE | FAULT << 16), 1) == RxStatus.OK
    data = _frames(link, link.setpoint_frames([0.0] * 4))
    assert struct.unpack("<H", data[0x301]) == (0x00,)


def _enabled_link() -> Cia402MotorLink:
    link = _link()
    link.arm_frames()
    _beats(link, 0)
    _feed_generic(link, [OE] * 4, 0)
    assert link.motors_enabled()
    return link


def test_emcy_is_a_fault_naming_drive_and_code_until_its_reset() -> None:
    link = _enabled_link()
    assert link.accept(0x83, bytes([0x10, 0x23, 0x01, 0, 0, 0, 0, 0]), 1) == RxStatus.OK
    assert not link.motors_enabled()
    assert link.motors_faulted()
    assert "node 3 (wheel 3): EMCY error code 0x2310 (register 0x01)" in link.describe_fault()
    assert link.accept(0x83, bytes(8), 2) == RxStatus.OK      # error reset
    assert link.motors_enabled()
    assert link.accept(0x83, bytes([0x10, 0x23, 0x01, 0, 0, 0, 0, 0]), 3) == RxStatus.OK
    link.arm_frames(clear_fault=True)
    assert not link.motors_faulted()


def test_a_lost_drive_heartbeat_disables() -> None:
    link = _enabled_link()
    limit = link.heartbeat_limit_ticks
    assert limit == 30
    for k in range(1, limit + 2):
        for n in (1, 2, 3):
            link.accept(0x700 + n, b"\x05", k)
        _feed_generic(link, [OE] * 4, k)
        assert link.motors_enabled() == (k <= limit), k
    assert "node 4: heartbeat lost" in link.describe_not_enabled()


def test_a_drive_that_is_not_operational_or_resets_disables() -> None:
    link = _enabled_link()
    assert link.accept(0x702, b"\x7f", 1) == RxStatus.OK
    assert not link.motors_enabled()
    assert "node 2: NMT pre-operational" in link.describe_not_enabled()
    assert link.accept(0x702, b"\x00", 2) == RxStatus.OK     # boot-up while running
    assert link.accept(0x702, b"\x05", 3) == RxStatus.OK
    assert not link.motors_enabled()
    assert link.motors_faulted()
    assert "node 2 (wheel 2): reset (boot-up) while running" in link.describe_fault()


def test_bad_frames_are_rejected_without_a_change() -> None:
    link = _enabled_link()
    assert link.accept(0x181, b"\x27\x00\x00", 5) == RxStatus.BAD_LENGTH
    assert link.accept(0x083, bytes(7), 5) == RxStatus.BAD_LENGTH
    assert link.accept(0x701, b"", 5) == RxStatus.BAD_LENGTH
    assert link.accept(0x185, bytes(6), 5) == RxStatus.UNKNOWN_ID
    assert link.rx_tick == [0, 0, 0, 0]
    assert link.motors_enabled()


def test_bus_traffic_counts_every_frame() -> None:
    t = _link().bus_traffic()
    per_tick = [(x.name, x.data_bytes) for x in t if x.cycle_s is None for _ in range(x.count)]
    assert sorted(per_tick) == sorted([("SYNC", 0)] + [("RPDO1", 6), ("TPDO1", 6),
                                                      ("TPDO2", 4)] * 4)
    beats = [x for x in t if x.cycle_s is not None]
    assert [(b.count, b.cycle_s, b.data_bytes) for b in beats] == [(5, 0.1, 1)]
    z = [(x.name, x.data_bytes) for x in _zlac().bus_traffic() if x.cycle_s is None]
    assert sorted(z) == sorted([("SYNC", 0)] + [("RPDO1", 8), ("RPDO2", 2), ("TPDO1", 4),
                                               ("TPDO2", 8), ("TPDO3", 8)] * 2)


# -- configuration ---------------------------------------------------------------------------

def _load(tmp_path: Path, text: str) -> Config:
    path = tmp_path / "robot.toml"
    path.write_text(text, encoding="utf-8")
    return load_config(str(path))


def test_cia402_keys_load_and_build_the_link(tmp_path: Path) -> None:
    cfg = _load(tmp_path, '[motors]\nprotocol = "cia402"\ncia402_node_ids = [5, 5, 6, 6]\n'
                          'cia402_profiles = ["zlac8015d", "zlac8015d", "zlac8015d", '
                          '"zlac8015d"]\ncia402_heartbeat_ms = 50\n')
    link = open_motor_link("cia402", load_dbc(), cfg=cfg)
    assert isinstance(link, Cia402MotorLink)
    assert link.node_ids == (5, 6)
    assert link.arm_cycle_s == 0.05
    assert [s.node_id for s in link.setups] == [5, 6]


@pytest.mark.parametrize(("text", "message"), [
    ('cia402_profiles = ["generic", "generic", "generic", "epos"]', "unknown profile 'epos'"),
    ("cia402_node_ids = [1, 1, 3, 4]", "node 1 (generic) drives 1 wheel(s), got wheels 1, 2"),
    ('cia402_profiles = ["zlac8015d", "generic", "generic", "generic"]',
     "node 1 (zlac8015d) drives 2 wheel(s), got wheels 1"),
    (('cia402_node_ids = [1, 1, 3, 4]\ncia402_profiles = ["zlac8015d", "generic", "generic", '
     '"generic"]'), "node 1 drives wheels 1, 2 with different profiles"),
    ("cia402_master_node_id = 3", "the firmware's node ID 3 is a drive's too"),
    ("cia402_heartbeat_timeout_ms = 100", "must be longer than cia402_heartbeat_ms"),
    ("cia402_node_ids = [1, 2, 3, 128]", "motors.cia402_node_ids"),
    ('cia402_velocity_unit = "rps"', "motors.cia402_velocity_unit"),
])
def test_bad_cia402_keys_are_named_errors(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, f"[motors]\n{text}\n")
    assert message in str(err.value)


def test_a_cob_id_on_the_firmwares_own_frame_is_refused() -> None:
    cfg = Config()
    m = dataclasses.replace(cfg.motors, protocol="cia402", cia402_node_ids=(1, 1, 2, 2),
                            cia402_profiles=("zlac8015d",) * 4)
    with pytest.raises(ConfigError) as err:
        open_motor_link("cia402", load_dbc(), cfg=dataclasses.replace(cfg, motors=m))
    assert "0x301 is node 1's RPDO2 and this firmware's FwTelemetry" in str(err.value)
    m = dataclasses.replace(cfg.motors, protocol="cia402", cia402_node_ids=(0x11, 2, 3, 4))
    with pytest.raises(ConfigError) as err:
        open_motor_link("cia402", load_dbc(), cfg=dataclasses.replace(cfg, motors=m))
    assert "0x191 is node 17's TPDO1 and this firmware's PoseA" in str(err.value)


def test_a_fault_no_drive_reports_names_the_drive_that_left_operation_enabled() -> None:
    """The loop's own MotorFault (an axis out of operation enabled while driving)."""
    link = _link()
    _beats(link, 0)
    _feed_generic(link, [OE, OE, SO, OE], 0)
    assert link.describe_fault() == "no drive reports a fault (node 3: wheel 3 switched on)"


def test_the_start_up_waits_the_configured_time_for_each_sdo_answer(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``[motors] cia402_sdo_timeout_ms`` reaches canopen's SDO clients (default 0.3 s)."""
    import omr_fw.protocol.cia402.motors as motors_module

    waits: list[float] = []
    monkeypatch.setattr(motors_module, "configure_drives",
                        lambda _bus, _setups, *, response_timeout_s: waits.append(
                            response_timeout_s))
    for overrides in ([], ["motors.cia402_sdo_timeout_ms=5000"]):
        cfg = load_config(None, ["motors.protocol=cia402", *overrides])
        Cia402MotorLink.from_config(cfg).start_up(object())
    assert waits == [0.3, 5.0]
    with pytest.raises(ConfigError, match="cia402_sdo_timeout_ms"):
        load_config(None, ["motors.cia402_sdo_timeout_ms=0"])
