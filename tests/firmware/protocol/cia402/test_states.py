"""CiA 402 statusword decoding and controlword stepping against the standard's bit patterns."""

from __future__ import annotations

import itertools
import math

import pytest

from omr_fw.errors import ConfigError
from omr_fw.protocol.cia402 import states, units
from omr_fw.protocol.cia402.states import DriveState, controlword_towards, state_of

S = DriveState


def _by_bits(sw: int) -> DriveState:
    """The state table of CiA 402 written out bit by bit (x = don't care), independently."""
    rtso, so, oe, f, qs, sod = (sw >> 0 & 1, sw >> 1 & 1, sw >> 2 & 1, sw >> 3 & 1,
                                sw >> 5 & 1, sw >> 6 & 1)
    low = (f, oe, so, rtso)
    if sod == 0 and low == (0, 0, 0, 0):
        return S.NOT_READY_TO_SWITCH_ON              # xxxx xxxx x0xx 0000
    if sod == 1 and low == (0, 0, 0, 0):
        return S.SWITCH_ON_DISABLED                  # xxxx xxxx x1xx 0000
    if sod == 0 and qs == 1 and low == (0, 0, 0, 1):
        return S.READY_TO_SWITCH_ON                  # xxxx xxxx x01x 0001
    if sod == 0 and qs == 1 and low == (0, 0, 1, 1):
        return S.SWITCHED_ON                         # xxxx xxxx x01x 0011
    if sod == 0 and qs == 1 and low == (0, 1, 1, 1):
        return S.OPERATION_ENABLED                   # xxxx xxxx x01x 0111
    if sod == 0 and qs == 0 and low == (0, 1, 1, 1):
        return S.QUICK_STOP_ACTIVE                   # xxxx xxxx x00x 0111
    if sod == 0 and low == (1, 1, 1, 1):
        return S.FAULT_REACTION_ACTIVE               # xxxx xxxx x0xx 1111
    if sod == 0 and low == (1, 0, 0, 0):
        return S.FAULT                               # xxxx xxxx x0xx 1000
    return S.UNKNOWN


@pytest.mark.parametrize(("statusword", "state"), [
    (0x0000, S.NOT_READY_TO_SWITCH_ON), (0x0040, S.SWITCH_ON_DISABLED),
    (0x0250, S.SWITCH_ON_DISABLED), (0x0021, S.READY_TO_SWITCH_ON),
    (0x0231, S.READY_TO_SWITCH_ON), (0x0023, S.SWITCHED_ON), (0x0233, S.SWITCHED_ON),
    (0x0027, S.OPERATION_ENABLED), (0x1637, S.OPERATION_ENABLED), (0x0007, S.QUICK_STOP_ACTIVE),
    (0x0017, S.QUICK_STOP_ACTIVE), (0x000F, S.FAULT_REACTION_ACTIVE),
    (0x002F, S.FAULT_REACTION_ACTIVE), (0x0008, S.FAULT), (0x0218, S.FAULT),
    (0x0028, S.FAULT), (0x0041, S.UNKNOWN), (0x0048, S.UNKNOWN), (0x0003, S.UNKNOWN),
])
def test_typical_statuswords(statusword: int, state: DriveState) -> None:
    assert state_of(statusword) is state


def test_every_statusword_decodes_as_the_standard_says() -> None:
    """All 2^16 statuswords: the state bits decide, the other bits never do."""
    for sw in range(1 << 16):
        assert state_of(sw) is _by_bits(sw), hex(sw)


def test_every_defined_state_has_a_pattern() -> None:
    found = {state_of(sw) for sw in range(1 << 8)}
    assert found == set(DriveState)


# The transitions of the standard's state diagram the master commands: (from, command, to).
_TRANSITIONS = {
    (S.SWITCH_ON_DISABLED, states.CW_SHUTDOWN): S.READY_TO_SWITCH_ON,            # 2
    (S.READY_TO_SWITCH_ON, states.CW_SWITCH_ON): S.SWITCHED_ON,                  # 3
    (S.SWITCHED_ON, states.CW_ENABLE_OPERATION): S.OPERATION_ENABLED,            # 4
    (S.OPERATION_ENABLED, states.CW_ENABLE_OPERATION): S.OPERATION_ENABLED,
    (S.QUICK_STOP_ACTIVE, states.CW_DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,      # 12
    (S.FAULT, states.CW_DISABLE_VOLTAGE): S.FAULT,
    (S.NOT_READY_TO_SWITCH_ON, states.CW_DISABLE_VOLTAGE): S.NOT_READY_TO_SWITCH_ON,
    (S.FAULT_REACTION_ACTIVE, states.CW_DISABLE_VOLTAGE): S.FAULT_REACTION_ACTIVE,
    (S.UNKNOWN, states.CW_DISABLE_VOLTAGE): S.UNKNOWN,
}


@pytest.mark.parametrize("start", [S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON, S.SWITCHED_ON,
                                   S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE])
def test_stepping_reaches_operation_enabled_in_at_most_four_steps(start: DriveState) -> None:
    state = start
    for _ in range(4):
        cw = controlword_towards(state, enable=True)
        assert not cw & states.CW_FAULT_RESET        # never a fault reset edge by itself
        state = _TRANSITIONS[(state, cw)]
    assert state is S.OPERATION_ENABLED


def test_the_commands_have_the_standards_bits() -> None:
    """Shutdown, switch on, enable operation, quick stop, disable voltage, fault reset."""
    assert (states.CW_SHUTDOWN, states.CW_SWITCH_ON, states.CW_ENABLE_OPERATION) == (
        0b0110, 0b0111, 0b1111)
    assert (states.CW_QUICK_STOP, states.CW_DISABLE_VOLTAGE, states.CW_FAULT_RESET) == (
        0b0010, 0b0000, 0b1000_0000)


@pytest.mark.parametrize("state", list(DriveState))
def test_a_drive_in_fault_or_unknown_gets_no_enable(state: DriveState) -> None:
    cw = controlword_towards(state, enable=True)
    if state in (S.FAULT, S.FAULT_REACTION_ACTIVE, S.UNKNOWN, S.NOT_READY_TO_SWITCH_ON,
                 S.QUICK_STOP_ACTIVE):
        assert cw == states.CW_DISABLE_VOLTAGE
    assert controlword_towards(state, enable=False) == states.CW_DISABLE_VOLTAGE
    assert controlword_towards(state, enable=False, quick_stop=True) == states.CW_QUICK_STOP


# -- units ---------------------------------------------------------------------------------

@pytest.mark.parametrize(("unit", "factor", "per_rpm"), [
    ("rpm", 0.0, 1.0), ("0.1rpm", 0.0, 10.0), ("user", 4096.0 / 60.0, 4096.0 / 60.0)])
def test_velocity_units_per_rpm(unit: str, factor: float, per_rpm: float) -> None:
    assert units.units_per_rpm(unit, factor) == per_rpm


@pytest.mark.parametrize(("unit", "factor", "key"), [
    ("rps", 1.0, "motors.cia402_velocity_unit"), ("user", 0.0, "motors.cia402_units_per_rpm"),
    ("user", math.nan, "motors.cia402_units_per_rpm")])
def test_bad_velocity_units_are_named(unit: str, factor: float, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        units.units_per_rpm(unit, factor)
    assert err.value.where == key


def test_one_wheel_turn_per_second_through_a_gear() -> None:
    """2π rad/s at the wheel through 10:1 is 600 motor r/min: 600 rpm, 6000 in 0.1 rpm."""
    for unit, expect in (("rpm", 600), ("0.1rpm", 6000)):
        f = units.wheel_factors(units.units_per_rpm(unit, 0.0), [10.0, 10.0], [1, -1])
        assert [units.to_units(2.0 * math.pi, x) for x in f] == [expect, -expect]


def test_to_units_rounds_and_holds_int32() -> None:
    assert units.to_units(1.26, 1.0) == 1
    assert units.to_units(-1.6, 1.0) == -2
    assert units.to_units(1e12, 1.0) == units.I32_MAX
    assert units.to_units(-math.inf, 1.0) == units.I32_MIN
    assert units.to_units(math.nan, 1.0) == 0


def test_factor_and_inverse_round_trip() -> None:
    for gear, direction in itertools.product((1.0, 3.7, 19.2), (1, -1)):
        f = units.units_per_rad_s(10.0, gear, direction)
        assert units.to_units(12.5, f) / f == pytest.approx(12.5, abs=1.0 / abs(f))
