"""The firmware's and the emulator's angle wraps: written apart, held to the same values."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path

import pytest

from hil.angles import wrap_angle_rad as hil_wrap
from omr_fw.angles import wrap_angle_rad as fw_wrap


def _grid() -> list[float]:
    """±π and its multiples, multiples of 2π, large values, each with its float neighbours."""
    centres = [k * math.pi for k in range(-64, 65)]
    centres += [k * 2.0 * math.pi for k in (-1000, -3, 1000, 10**6)]
    centres += [0.5, -0.5, 7.0, -7.0, 1e3, -1e3, 1e6, -1e6, 1e9, -1e9, 1e15, -1e15]
    grid = []
    for c in centres:
        grid += [c, math.nextafter(c, math.inf), math.nextafter(c, -math.inf)]
    return grid


@pytest.mark.parametrize("angle_rad", _grid())
def test_firmware_and_emulator_wrap_alike(angle_rad: float) -> None:
    fw, hil = fw_wrap(angle_rad), hil_wrap(angle_rad)
    assert fw == hil
    assert -math.pi <= fw < math.pi


@pytest.mark.parametrize("wrap", [fw_wrap, hil_wrap])
def test_wrap_is_the_same_angle(wrap: Callable[[float], float]) -> None:
    for a in (0.5, 7.0, -7.0, 3 * math.pi / 2, 1e6):
        w = wrap(a)
        assert math.remainder(a - w, 2.0 * math.pi) == pytest.approx(0.0, abs=1e-9)


_IMPORTS_FW_ANGLES = re.compile(
    r"^\s*(from omr_fw\.angles import|import omr_fw\.angles|from omr_fw import .*\bangles\b)",
    re.MULTILINE)


def test_the_emulator_wraps_angles_without_the_firmware() -> None:
    """hil's wrap stays its own: no emulator module takes the firmware's."""
    hil = Path(__file__).resolve().parents[2] / "hil"
    users = [str(p.relative_to(hil)) for p in sorted(hil.rglob("*.py"))
             if _IMPORTS_FW_ANGLES.search(p.read_text())]
    assert users == []
