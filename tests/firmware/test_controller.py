"""The control law: float64 reference, limits, non-finite input, and no allocation per step."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from omr_fw.angles import wrap_angle_rad
from omr_fw.config import Config
from omr_fw.controller import REQUIRED_COLUMNS, LtvController
from omr_fw.errors import TablesError
from omr_fw.kinematics import MecanumKinematics
from omr_fw.tables import DELAYED_POSE_COLUMNS, FEEDFORWARD_COLUMNS

KIN = MecanumKinematics.from_config(Config())
#: The base columns, then the improved design's compensation columns (delayed pose, feedforward).
COMPENSATED_COLUMNS = (*REQUIRED_COLUMNS, *(c[0] for c in DELAYED_POSE_COLUMNS),
                       *(c[0] for c in FEEDFORWARD_COLUMNS))


def random_table(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 20, n)
    cols = [
        3 * np.cos(0.1 * t), 2 * np.sin(0.13 * t), 0.4 * t,                 # x, y, phi (unwrapped)
        0.5 + 0.1 * np.sin(t), 0.05 * np.cos(t), 0.08 * np.sin(0.3 * t),   # vx, vy, omega
        rng.uniform(0, 2, n), rng.uniform(0, 2, n), rng.uniform(0, 2, n),  # K1..K3
    ]
    return np.stack(cols, axis=1)


def compensated_table(n: int, seed: int = 2) -> np.ndarray:
    """Base columns, then a delayed pose and a feedforward that differ from them (so a
    controller that read the wrong ones would fail the float64 reference)."""
    base = random_table(n, seed)
    rng = np.random.default_rng(seed + 100)
    delayed = base[:, 0:3] + rng.normal(0.0, 0.05, (n, 3))
    ff = base[:, 3:6] + rng.normal(0.0, 0.05, (n, 3))
    return np.concatenate((base, delayed, ff), axis=1)


def make(table64: np.ndarray, feedforward: str = "rotated", **kw: float) -> LtvController:
    opts = {"wheel_speed_limit_rad_s": 1e9, "setpoint_accel_limit_rad_s2": 0.0,
            "period_s": 0.01}
    opts.update(kw)
    columns = REQUIRED_COLUMNS if table64.shape[1] == len(REQUIRED_COLUMNS) \
        else COMPENSATED_COLUMNS
    return LtvController(table64.astype(np.float32), columns, KIN,
                         feedforward=feedforward, **opts)


def reference_step(row: np.ndarray, x: float, y: float, phi: float,
                   feedforward: str) -> np.ndarray:
    """Eqs. 4, 6, 8, 9 of docs/derivation.md in float64 numpy, written independently.

    A compensated row (15 values) takes its error against the delayed pose (columns 9-11) and
    its feedforward from columns 12-14; the gains are the row's.
    """
    xd, yd, phid, vxd, vyd, omd, k1, k2, k3 = row[:9]
    if row.size == 15:
        xd, yd, phid = row[9:12]
        vxd, vyd, omd = row[12:15]
    rot_t = np.array([[np.cos(phi), np.sin(phi)], [-np.sin(phi), np.cos(phi)]])
    exr, eyr = rot_t @ np.array([xd - x, yd - y])
    eph = math.remainder(phid - phi, 2 * math.pi)
    q = np.array([[np.cos(eph), -np.sin(eph)], [np.sin(eph), np.cos(eph)]])
    ff = q @ np.array([vxd, vyd]) if feedforward == "rotated" else np.array([vxd, vyd])
    body = np.array([ff[0] + k1 * exr, ff[1] + k2 * eyr, omd + k3 * eph])
    r, k = 0.030, 0.293
    jac = (1 / r) * np.array([[1, 1, -k], [1, -1, k], [1, 1, k], [1, -1, -k]])
    out: np.ndarray = jac @ body
    return out


@pytest.mark.parametrize("feedforward", ["rotated", "linear"])
@settings(max_examples=300, deadline=None)
@given(st.integers(0, 199), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3),
       st.floats(-3.1, 3.1))  # at exactly ±π the error's sign is a tie: both are right
def test_matches_float64_reference(feedforward: str, k: int, dx: float, dy: float,
                                   dphi: float) -> None:
    table = random_table(200)
    ctrl = make(table, feedforward)
    x, y, phi = table[k, 0] + dx, table[k, 1] + dy, table[k, 2] + dphi
    out = ctrl.step(k, x, y, phi)
    np.testing.assert_allclose(out, reference_step(table[k], x, y, phi, feedforward),
                               atol=1e-4, rtol=0)


@pytest.mark.parametrize("feedforward", ["rotated", "linear"])
@settings(max_examples=200, deadline=None)
@given(st.integers(0, 199), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3),
       st.floats(-3.1, 3.1))
def test_compensated_step_matches_float64_reference(feedforward: str, k: int, dx: float,
                                                    dy: float, dphi: float) -> None:
    """The improved design's columns: error against the delayed pose, compensated feedforward."""
    table = compensated_table(200)
    ctrl = make(table, feedforward)
    assert ctrl.compensation == ("pose delay", "feedforward")
    x, y, phi = table[k, 9] + dx, table[k, 10] + dy, table[k, 11] + dphi
    out = ctrl.step(k, x, y, phi)
    np.testing.assert_allclose(out, reference_step(table[k], x, y, phi, feedforward),
                               atol=1e-4, rtol=0)


def test_a_partial_compensation_group_is_refused() -> None:
    table = compensated_table(5).astype(np.float32)
    with pytest.raises(TablesError, match="lack y_delayed_m, phi_delayed_rad"):
        LtvController(table[:, :10], COMPENSATED_COLUMNS[:10], KIN,
                      wheel_speed_limit_rad_s=30, setpoint_accel_limit_rad_s2=0,
                      period_s=0.01)
    ctrl = LtvController(table[:, [*range(9), 12, 13, 14]],
                         (*REQUIRED_COLUMNS, *COMPENSATED_COLUMNS[12:]), KIN,
                         wheel_speed_limit_rad_s=30, setpoint_accel_limit_rad_s2=0,
                         period_s=0.01)
    assert ctrl.compensation == ("feedforward",)


def test_on_the_path_it_is_pure_feedforward() -> None:
    table = random_table(50)
    ctrl = make(table)
    k = 17
    row = table.astype(np.float32)[k].astype(np.float64)
    out = ctrl.step(k, row[0], row[1], row[2])
    expected = KIN.inverse_matrix() @ row[3:6]
    np.testing.assert_allclose(out, expected, rtol=1e-6)
    assert ctrl.e_xr_m == 0.0
    assert ctrl.e_phi_rad == pytest.approx(0.0, abs=1e-12)


def test_error_signs_push_towards_the_path() -> None:
    """Robot 10 cm behind the reference (in its own frame): it must speed up, not slow down."""
    table = np.zeros((1, 9))
    table[0, 3] = 0.5                    # Vxd = 0.5 m/s along +x, heading 0
    table[0, 6:9] = 1.0                  # K1 = K2 = K3 = 1
    ctrl = make(table)
    out = list(ctrl.step(0, -0.1, 0.0, 0.0))
    assert ctrl.body[0] == pytest.approx(0.6)
    assert all(w > 0.5 / 0.030 for w in out)
    ctrl.step(0, 0.0, -0.1, 0.0)         # 10 cm to the right: move left (+Vy)
    assert ctrl.body[1] == pytest.approx(0.1)
    ctrl.step(0, 0.0, 0.0, -0.2)         # heading 0.2 rad clockwise of the reference: turn CCW
    assert ctrl.body[2] == pytest.approx(0.2)


@pytest.mark.parametrize(("raw", "wrapped"), [
    (math.pi, -math.pi), (-math.pi, -math.pi), (3 * math.pi / 2, -math.pi / 2),
    (7.0, 7.0 - 2 * math.pi), (0.1, 0.1)])
def test_heading_error_wraps_to_minus_pi_pi(raw: float, wrapped: float) -> None:
    assert wrap_angle_rad(raw) == pytest.approx(wrapped)


def test_continuous_reference_heading_many_turns_away() -> None:
    table = np.zeros((1, 9))
    table[0, 2] = 4 * math.pi + 0.1      # phi_d after two full turns
    table[0, 8] = 1.0
    ctrl = make(table)
    ctrl.step(0, 0.0, 0.0, 0.0)
    assert ctrl.e_phi_rad == pytest.approx(0.1, abs=1e-6)


def test_saturation_scales_all_four_and_keeps_direction() -> None:
    table = np.zeros((1, 9))
    table[0, 3:6] = (1.2, 0.3, 0.5)      # asks for ~60 rad/s
    ctrl = make(table, wheel_speed_limit_rad_s=30.0)
    free = KIN.inverse_matrix() @ np.array([1.2, 0.3, 0.5])
    out = np.array(ctrl.step(0, 0.0, 0.0, 0.0))
    assert ctrl.saturated
    assert np.max(np.abs(out)) == pytest.approx(30.0)
    np.testing.assert_allclose(out / np.linalg.norm(out), free / np.linalg.norm(free))


def test_rate_limit_scales_the_change_of_all_four() -> None:
    table = np.zeros((1, 9))
    table[0, 3:6] = (0.6, 0.1, 0.0)
    ctrl = make(table, setpoint_accel_limit_rad_s2=100.0, period_s=0.01)
    target = KIN.inverse_matrix() @ np.array([0.6, 0.1, 0.0])
    first = np.array(ctrl.step(0, 0.0, 0.0, 0.0))
    assert np.max(np.abs(first)) == pytest.approx(1.0)       # 100 rad/s² × 10 ms
    np.testing.assert_allclose(first / np.max(np.abs(first)), target / np.max(np.abs(target)))
    for _ in range(100):
        last = np.array(ctrl.step(0, 0.0, 0.0, 0.0))
    np.testing.assert_allclose(last, target, rtol=1e-6)  # float32 table


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("which", [0, 1, 2])
def test_non_finite_input_gives_zero_and_flags(bad: float, which: int) -> None:
    table = random_table(5)
    ctrl = make(table)
    ctrl.step(1, 0.0, 0.0, 0.0)
    pose = [0.0, 0.0, 0.0]
    pose[which] = bad
    out = ctrl.step(2, *pose)
    assert out == [0.0, 0.0, 0.0, 0.0]
    assert ctrl.nonfinite
    ctrl.step(2, 0.0, 0.0, 0.0)
    assert not ctrl.nonfinite


def test_rejects_tables_with_missing_columns_or_nan() -> None:
    t = random_table(3).astype(np.float32)
    with pytest.raises(TablesError, match="lack column"):
        LtvController(t[:, :8], REQUIRED_COLUMNS[:8], KIN, wheel_speed_limit_rad_s=30,
                      setpoint_accel_limit_rad_s2=0, period_s=0.01)
    t[1, 4] = np.nan
    with pytest.raises(TablesError, match="non-finite"):
        LtvController(t, REQUIRED_COLUMNS, KIN, wheel_speed_limit_rad_s=30,
                      setpoint_accel_limit_rad_s2=0, period_s=0.01)


# --------------------------------------------------------------------------- allocation
class AllocatingController(LtvController):
    """The deliberately allocating twin: one list per step, as a first draft would do."""

    __slots__ = ()

    def step(self, k: int, x_m: float, y_m: float, phi_rad: float) -> list[float]:
        out = super().step(k, x_m, y_m, phi_rad)
        return [out[0], out[1], out[2], out[3]]


def allocation_profile(ctrl: LtvController, n_steps: int) -> tuple[int, int]:
    """Largest transient allocation of one step, and net growth in omr_fw/ over n steps."""
    table_rows = ctrl.n_rows
    poses = [(0.01 * (i % 7), -0.02 * (i % 5), 0.001 * (i % 11)) for i in range(64)]
    for i in range(200):                 # warm up: caches, free lists
        x, y, p = poses[i % 64]
        ctrl.step(i % table_rows, x, y, p)
    tracemalloc.start()
    try:
        before = tracemalloc.take_snapshot()
        worst = 0
        for i in range(n_steps + 10):
            x, y, p = poses[i % 64]
            k = i % table_rows
            base = tracemalloc.get_traced_memory()[0]
            tracemalloc.reset_peak()
            ctrl.step(k, x, y, p)
            peak = tracemalloc.get_traced_memory()[1] - base
            if i >= 10:                  # the first calls after a snapshot pay tracemalloc's own
                worst = max(worst, peak)
        after = tracemalloc.take_snapshot()
    finally:
        tracemalloc.stop()
    filt = [tracemalloc.Filter(inclusive=True, filename_pattern="*omr_fw/*")]
    growth = sum(stat.size_diff for stat in after.filter_traces(filt).compare_to(
        before.filter_traces(filt), "filename"))
    return worst, growth


def test_step_allocates_nothing() -> None:
    table = random_table(20000, seed=3)  # row indices above 256: no small-int cache help
    worst, growth = allocation_profile(make(table, wheel_speed_limit_rad_s=30.0,
                                            setpoint_accel_limit_rad_s2=50.0), 10_000)
    assert worst <= 64, f"a step allocated {worst} bytes transiently"
    assert growth <= 0, f"omr_fw/ grew by {growth} bytes over 10,000 steps"


def test_compensated_step_allocates_nothing() -> None:
    table = compensated_table(20000, seed=3)
    worst, growth = allocation_profile(make(table, wheel_speed_limit_rad_s=30.0,
                                            setpoint_accel_limit_rad_s2=50.0), 10_000)
    assert worst <= 64, f"a step allocated {worst} bytes transiently"
    assert growth <= 0, f"omr_fw/ grew by {growth} bytes over 10,000 steps"


def test_allocating_twin_fails_the_same_check() -> None:
    table = random_table(20000, seed=3)
    ctrl = AllocatingController(table.astype(np.float32), REQUIRED_COLUMNS, KIN,
                                wheel_speed_limit_rad_s=30.0, setpoint_accel_limit_rad_s2=0.0,
                                period_s=0.01)
    worst, _ = allocation_profile(ctrl, 2_000)
    assert worst > 64
