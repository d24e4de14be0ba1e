"""Gains (eqs. 18-20): pole placement identities, Hurwitz, the bound, the fallback, V = 0."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from omr_fw.errors import DesignError
from omr_fw.gains import Gains, check_design, g_bound, ltv_gains


def _a_matrix(vx: float, vy: float, om: float) -> np.ndarray:
    return np.array([[0.0, om, -vy], [-om, 0.0, vx], [0.0, 0.0, 0.0]])


def _row(gains: Gains) -> tuple[float, float, float]:
    return float(gains.k1_1_s[0]), float(gains.k2_1_s[0]), float(gains.k3_1_s[0])


@st.composite
def admissible_rows(draw: st.DrawFn) -> tuple[float, float, float, float]:
    """(V, Ωd, ζ, g) with a non-negative radicand: any Ωd for ζ >= 1, else |Ωd| from eq. 20."""
    v = draw(st.floats(0.01, 5.0))
    zeta = draw(st.floats(0.05, 3.0))
    g = draw(st.floats(1e-4, 10.0))
    sign = draw(st.sampled_from([1.0, -1.0]))
    if zeta >= 1.0:
        om = sign * draw(st.floats(0.0, 3.0))
    else:
        om = sign * v * math.sqrt(g * (1 - zeta**2)) / zeta * draw(st.floats(1.0, 10.0))
    return v, om, zeta, g


@given(admissible_rows())
def test_pole_placement_identities_and_hurwitz(row: tuple[float, float, float, float]) -> None:
    v, om, zeta, g = row
    k1, k2, k3 = _row(ltv_gains(np.array([v]), np.array([om]), zeta=zeta, g=g))
    wn = math.sqrt(om**2 + g * v**2)
    assert k1 + k2 == pytest.approx(2 * zeta * wn, rel=1e-12)
    assert k1 * k2 == pytest.approx(g * v**2, rel=1e-12)
    assert k3 == pytest.approx(2 * zeta * wn, rel=1e-15)
    closed = _a_matrix(v, 0.0, om) - np.diag([k1, k2, k3])
    assert float(np.max(np.linalg.eigvals(closed).real)) < 0.0
    # The characteristic polynomial is the one eq. 18 asks for.
    want = np.polymul([1.0, 2 * zeta * wn], [1.0, 2 * zeta * wn, wn**2])
    np.testing.assert_allclose(np.poly(closed), want, rtol=1e-9, atol=1e-12 * (1 + wn**3))


@given(st.floats(0.01, 5.0), st.floats(-3.0, 3.0), st.floats(0.05, 0.99),
       st.floats(1e-4, 10.0))
def test_critical_fallback_is_stable_and_counted(v: float, om: float, zeta: float,
                                                 g: float) -> None:
    # No sqrt of a negative number (invalid), no division by zero, anywhere.
    with np.errstate(invalid="raise", divide="raise", over="raise"):
        gains = ltv_gains(np.array([v]), np.array([om]), zeta=zeta, g=g, fallback="critical")
    k1, k2, k3 = _row(gains)
    wn = math.sqrt(om**2 + g * v**2)
    radicand = zeta**2 * om**2 + g * v**2 * (zeta**2 - 1)
    if radicand < -1e-9 * (zeta**2 * om**2 + g * v**2):
        assert gains.fallback_rows == 1
        assert k1 == k2 == pytest.approx(zeta * wn)
    elif radicand > 1e-9 * (zeta**2 * om**2 + g * v**2):
        assert gains.fallback_rows == 0
    closed = _a_matrix(v, 0.0, om) - np.diag([k1, k2, k3])
    assert float(np.max(np.linalg.eigvals(closed).real)) < 0.0


def test_body_velocity_with_vy() -> None:
    """V = |(Vxd, Vyd)| (other heading modes): the product is g (Vxd² + Vyd²)."""
    vx, vy, om = 0.3, 0.4, 0.2
    k1, k2, k3 = _row(ltv_gains(np.array([math.hypot(vx, vy)]), np.array([om]), zeta=1.0,
                                g=1.0))
    assert k1 * k2 == pytest.approx(0.25)
    closed = _a_matrix(vx, vy, om) - np.diag([k1, k2, k3])
    assert float(np.max(np.linalg.eigvals(closed).real)) < 0.0


def test_standstill_rows_have_zero_gains() -> None:
    with np.errstate(invalid="raise", divide="raise", over="raise"):
        gains = ltv_gains(np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, 0.1]), zeta=0.19,
                          g=3e-5)
    assert gains.k1_1_s[:2].tolist() == [0.0, 0.0]
    assert gains.k2_1_s[:2].tolist() == [0.0, 0.0]
    assert gains.k3_1_s[:2].tolist() == [0.0, 0.0]
    assert gains.k1_1_s[2] > 0.0


def test_negative_radicand_without_fallback_is_refused() -> None:
    with pytest.raises(DesignError, match="radicand is negative on row 1") as info:
        ltv_gains(np.array([0.5, 0.5]), np.array([0.1, 0.0]), zeta=0.19, g=3e-5)
    assert "gain_fallback" in info.value.what


def test_g_bound_formula() -> None:
    assert f"{g_bound(0.19, 14.645):.4g}" == "0.0001746"
    assert f"{g_bound(0.19, 33.82):.3g}" == "3.27e-05"  # the paper's ρmax: hence its g
    assert math.isinf(g_bound(1.0, 10.0))
    assert math.isinf(g_bound(1.5, math.inf))
    assert g_bound(0.5, math.inf) == 0.0


def test_bound_check_names_the_largest_admissible_g() -> None:
    with pytest.raises(DesignError) as info:
        check_design(zeta=0.19, g=3e-4, rho_max_m=14.645, fallback="none", inflection=None,
                     where_g="--g", where_zeta="--zeta")
    assert "largest admissible g is 0.0001746" in info.value.what
    assert info.value.where == "--g"
    bound = check_design(zeta=0.19, g=3e-5, rho_max_m=14.645, fallback="none",
                         inflection=None, where_g="g", where_zeta="z")
    assert bound == pytest.approx(1.746e-4, rel=1e-3)


def test_inflection_check_offers_the_ways_out() -> None:
    with pytest.raises(DesignError) as info:
        check_design(zeta=0.19, g=3e-5, rho_max_m=math.inf, fallback="none",
                     inflection="near t = 3 s", where_g="g", where_zeta="cfg: controller.zeta")
    what = info.value.what
    assert "straight segment or an inflection" in what
    assert "near t = 3 s" in what
    assert "ζ >= 1" in what
    assert 'gain_fallback = "critical"' in what
    assert info.value.where == "cfg: controller.zeta"
    for zeta, fallback in ((1.0, "none"), (0.19, "critical")):
        check_design(zeta=zeta, g=3e-5, rho_max_m=math.inf, fallback=fallback,
                     inflection="x", where_g="g", where_zeta="z")


def test_unknown_fallback_is_refused() -> None:
    with pytest.raises(DesignError, match="unknown gain fallback"):
        ltv_gains(np.array([1.0]), np.array([1.0]), zeta=0.5, g=1.0, fallback="magic")


# --------------------------------------------------------------------------- floor on ωn
@given(st.floats(0.0, 3.0), st.floats(-1.0, 1.0), st.floats(1.0, 3.0), st.floats(1e-6, 1.0),
       st.floats(0.1, 8.0))
def test_floored_gains_place_the_poles_of_eq18(v: float, om: float, zeta: float, g: float,
                                               floor: float) -> None:
    """ωn = max(floor, sqrt(Ωd² + gV²)): the characteristic polynomial is still
    (s + 2ζωn)(s² + 2ζωn s + ωn²), at standstill and with Ωd = 0 too."""
    with np.errstate(invalid="raise", divide="raise"):
        gains = ltv_gains(np.array([v]), np.array([om]), zeta=zeta, g=g,
                          omega_n_floor_1_s=floor)
    k1, k2, k3 = _row(gains)
    wn = max(floor, math.sqrt(om**2 + g * v**2))
    assert gains.fallback_rows == 0
    assert k1 + k2 == pytest.approx(2 * zeta * wn, rel=1e-12)
    assert k1 * k2 == pytest.approx(wn**2 - om**2, rel=1e-9, abs=1e-12)
    assert k3 == pytest.approx(2 * zeta * wn, rel=1e-15)
    closed = _a_matrix(v, 0.0, om) - np.diag([k1, k2, k3])
    want = np.polymul([1.0, 2 * zeta * wn], [1.0, 2 * zeta * wn, wn**2])
    np.testing.assert_allclose(np.poly(closed), want, rtol=1e-9, atol=1e-9 * (1 + wn**3))
    assert float(np.max(np.linalg.eigvals(closed).real)) < 0.0


def test_floor_at_zeta_one_is_omega_n_plus_minus_omega_d() -> None:
    gains = ltv_gains(np.array([0.0, 0.6, 0.6]), np.array([0.0, 0.0, 0.2]), zeta=1.0, g=3e-5,
                      omega_n_floor_1_s=4.0)
    np.testing.assert_allclose(gains.k1_1_s, [4.0, 4.0, 4.2])
    np.testing.assert_allclose(gains.k2_1_s, [4.0, 4.0, 3.8])
    np.testing.assert_allclose(gains.k3_1_s, [8.0, 8.0, 8.0])


def test_a_floor_below_the_paper_omega_n_changes_nothing() -> None:
    """Where sqrt(Ωd² + gV²) is above the floor, the floored form is eq. 19."""
    v, om = np.array([0.5, 0.3]), np.array([0.1, -0.05])
    plain = ltv_gains(v, om, zeta=1.2, g=0.5)
    floored = ltv_gains(v, om, zeta=1.2, g=0.5, omega_n_floor_1_s=1e-3)
    for a, b in ((plain.k1_1_s, floored.k1_1_s), (plain.k2_1_s, floored.k2_1_s),
                 (plain.k3_1_s, floored.k3_1_s)):
        np.testing.assert_allclose(a, b, rtol=1e-12)


def test_a_floor_with_zeta_below_one_is_refused_or_falls_back() -> None:
    with pytest.raises(DesignError, match="floor on ωn") as info:
        check_design(zeta=0.7, g=3e-5, rho_max_m=14.6, fallback="none", inflection=None,
                     where_g="g", where_zeta="cfg: controller.zeta", omega_n_floor_1_s=2.0)
    assert info.value.where == "cfg: controller.zeta"
    assert "ζ >= 1" in info.value.what
    gains = ltv_gains(np.array([0.0, 0.5]), np.array([0.0, 0.0]), zeta=0.7, g=3e-5,
                      fallback="critical", omega_n_floor_1_s=2.0)
    assert gains.fallback_rows == 2
    np.testing.assert_allclose(gains.k1_1_s, [1.4, 1.4])


def test_a_still_heading_with_zeta_below_one_is_refused() -> None:
    with pytest.raises(DesignError, match="Ωd = 0 while V > 0") as info:
        check_design(zeta=0.19, g=3e-5, rho_max_m=14.6, fallback="none", inflection=None,
                     where_g="g", where_zeta="z", still_heading="the constant heading holds")
    assert "improved design" in info.value.what
    assert check_design(zeta=1.0, g=3e-5, rho_max_m=14.6, fallback="none", inflection=None,
                        where_g="g", where_zeta="z", still_heading="x") == math.inf
