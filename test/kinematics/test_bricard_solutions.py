"""Forward and inverse solutions, the Jacobian, and the behaviour at the singular ends."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bricard_hand_kinematics import BricardPalm

L = 0.12
PALM = BricardPalm(L)
LO, HI = PALM.l1_range
SQRT3 = math.sqrt(3.0)

l1_values = st.floats(min_value=0.0, max_value=HI, exclude_min=True, exclude_max=True)
heights = st.floats(min_value=0.0, max_value=L, exclude_min=True, exclude_max=True)


def _spanning_heights(n: int) -> np.ndarray:
    """``n`` heights spanning (0, L): uniform, plus points packed towards both ends."""
    k = n // 4
    ends = np.geomspace(1e-300, 0.5 * L, k)
    uniform = np.linspace(0.0, L, n - 2 * k + 2)[1:-1]
    return np.concatenate([ends, L - np.geomspace(1e-16, 0.5 * L, k), uniform])


# --- round trips -----------------------------------------------------------------------------


def test_round_trip_height_l1_height_over_1e5_points_batched() -> None:
    h = _spanning_heights(100_000)
    assert h.size == 100_000 and np.all((h > 0) & (h < L))
    l1 = PALM.l1_from_height(h)
    assert np.all((l1 > LO) & (l1 < HI))
    assert np.max(np.abs(PALM.height_from_l1(l1) - h)) <= 1e-12
    assert np.max(np.abs(PALM.height_from_l1(l1) - h)) <= 1e-16  # in fact: a few ulps of L


def test_round_trip_scalar_path_matches_the_batched_path() -> None:
    h = _spanning_heights(20_000)
    scalar = np.array([PALM.l1_from_height(float(v)) for v in h])
    assert np.array_equal(scalar, PALM.l1_from_height(h))  # same formula, same bits
    back = np.array([PALM.height_from_l1(float(v)) for v in scalar])
    assert np.max(np.abs(back - h)) <= 1e-12
    assert np.array_equal(back, PALM.height_from_l1(scalar))  # same formula, same bits


@settings(max_examples=300, deadline=None)
@given(heights)
def test_inverse_then_forward_returns_the_height(h: float) -> None:
    l1 = PALM.l1_from_height(h)
    assert isinstance(l1, float) and LO < l1 < HI
    assert abs(PALM.height_from_l1(l1) - h) <= 1e-12


@settings(max_examples=300, deadline=None)
@given(l1_values)
def test_forward_then_inverse_returns_l1_to_its_conditioning(l1: float) -> None:
    """dL1/dL3 = 1/J is unbounded at the closed end, so the tolerance follows 1/|J|."""
    h = PALM.height_from_l1(l1)
    assert 0.0 < h <= L
    if h == L:  # L1 below ~2e-9 m: the height rounds to L, the inverse cannot tell
        assert l1 < 1e-8
        return
    back = PALM.l1_from_height(h)
    tol = 8 * np.finfo(float).eps * (L / abs(PALM.jacobian(l1)) + l1)
    assert abs(back - l1) <= tol


@settings(max_examples=300, deadline=None)
@given(l1_values, l1_values)
def test_monotonic_height_falls_and_l2_grows_with_l1(a: float, b: float) -> None:
    a, b = min(a, b), max(a, b)
    assert PALM.height_from_l1(a) >= PALM.height_from_l1(b)
    assert PALM.l2_from_l1(a) <= PALM.l2_from_l1(b)
    if b - a > 1e-9:
        assert PALM.height_from_l1(a) > PALM.height_from_l1(b)


@settings(max_examples=300, deadline=None)
@given(heights, heights)
def test_monotonic_inverse(a: float, b: float) -> None:
    a, b = min(a, b), max(a, b)
    assert PALM.l1_from_height(a) >= PALM.l1_from_height(b)


@settings(max_examples=100, deadline=None)
@given(st.lists(l1_values, min_size=1, max_size=20))
def test_array_input_equals_elementwise_scalar_calls(values: list[float]) -> None:
    arr = np.array(values)
    for method in (PALM.l2_from_l1, PALM.height_from_l1, PALM.jacobian):
        assert np.allclose(method(arr), [method(v) for v in values], rtol=1e-15, atol=0)
    zeta, sigma, kappa = PALM.transmission_indices(arr)
    for i, v in enumerate(values):
        assert (zeta[i], sigma[i], kappa[i]) == pytest.approx(
            PALM.transmission_indices(v), rel=1e-15
        )
        assert np.allclose(PALM.screw_system(arr)[i], PALM.screw_system(v), rtol=0, atol=1e-16)


def test_results_scale_with_the_link_length() -> None:
    big = BricardPalm(1.0)
    x = np.linspace(0.01, 0.57, 50)
    assert np.allclose(big.height_from_l1(x) * L, PALM.height_from_l1(x * L), rtol=1e-14)
    assert np.allclose(big.jacobian(x), PALM.jacobian(x * L), rtol=1e-14)


# --- the Jacobian against differences --------------------------------------------------------


def test_jacobian_against_central_differences() -> None:
    l1 = HI * np.linspace(0.01, 0.99, 99)
    h = 1e-6 * L
    fd = (PALM.height_from_l1(l1 + h) - PALM.height_from_l1(l1 - h)) / (2 * h)
    assert np.allclose(PALM.jacobian(l1), fd, rtol=2e-8, atol=0)


@settings(max_examples=200, deadline=None)
@given(st.floats(min_value=1e-3, max_value=1 - 1e-3))
def test_jacobian_against_richardson_differences(f: float) -> None:
    l1 = f * HI
    h = 1e-2 * min(l1, HI - l1)

    def d(step: float) -> float:
        return (PALM.height_from_l1(l1 + step) - PALM.height_from_l1(l1 - step)) / (2 * step)

    richardson = (4 * d(h / 2) - d(h)) / 3
    assert PALM.jacobian(l1) == pytest.approx(richardson, rel=1e-7, abs=1e-9)


def test_jacobian_is_negative_and_output_stiffness_positive_inside() -> None:
    l1 = HI * np.linspace(1e-9, 1 - 1e-9, 1001)
    assert np.all(PALM.jacobian(l1) < 0)
    assert np.all(PALM.output_stiffness(l1, 1.0) > 0)


# --- singular configurations -----------------------------------------------------------------


@pytest.mark.parametrize(
    "method",
    [
        "l2_from_l1",
        "height_from_l1",
        "jacobian",
        "joint_positions",
        "screw_system",
        "transmission_indices",
        "beta_gamma_from_l1",
    ],
)
@pytest.mark.parametrize("end", [0.0, HI])
def test_the_singular_ends_themselves_are_refused(method: str, end: float) -> None:
    with pytest.raises(ValueError, match="open interval"):
        getattr(PALM, method)(end)


@pytest.mark.parametrize("end", [0.0, L])
def test_the_height_ends_are_refused(end: float) -> None:
    with pytest.raises(ValueError, match="open interval"):
        PALM.l1_from_height(end)


@pytest.mark.parametrize("l1", [1e-12, 1e-9, 1e-6])
def test_near_closed_palm(l1: float) -> None:
    """L1 -> 0: links bundle vertically, L2 ~ (2 + sqrt3) L1, J ~ -3 (2 + sqrt3) L1 / L -> 0,
    K_L3 ~ 1/L1^2 -> inf, beta, gamma -> pi, zeta -> 0, sigma -> 1, finite screws."""
    assert PALM.l2_from_l1(l1) / l1 == pytest.approx(2 + SQRT3, rel=1e-6)
    # L - L3 ~ 5.6 L1^2 / L, below an ulp of L for the smallest L1 (height rounds to L).
    assert 0 <= L - PALM.height_from_l1(l1) <= 6 * l1**2 / L + 16 * math.ulp(L)
    assert PALM.jacobian(l1) / l1 == pytest.approx(-3 * (2 + SQRT3) / L, rel=1e-5)
    k = PALM.output_stiffness(l1, 1.0)
    assert math.isfinite(k) and k * l1**2 == pytest.approx((L / (3 * (2 + SQRT3))) ** 2, rel=1e-5)
    beta, gamma = PALM.beta_gamma_from_l1(l1)
    # From Eq. 9: pi - gamma ~ sqrt3 L1 / L and pi - beta ~ sqrt3 L2 / L.
    assert (math.pi - gamma) * L / l1 == pytest.approx(SQRT3, rel=1e-4)
    assert (math.pi - beta) * L / l1 == pytest.approx(SQRT3 * (2 + SQRT3), rel=1e-4)
    zeta, sigma, _ = PALM.transmission_indices(l1)
    assert zeta * L / l1 == pytest.approx(SQRT3 / 2, rel=1e-4)  # (L2/2 - L1)/L
    assert sigma == pytest.approx(1.0, abs=1e-9)
    s = PALM.screw_system(l1)[:, :3]
    assert np.all(np.isfinite(s))
    # Limit axes: horizontal and radial through O_m; N_i's axis parallel to M_i's.
    tilt = 8 * l1 / L  # the axes tilt out of the base plane in proportion to L1
    assert np.allclose(s[:3], s[3:], atol=tilt)
    assert np.allclose(s[0], [1, 0, 0], atol=tilt)
    assert s[0, 2] * L / l1 == pytest.approx(-SQRT3 / 2, rel=1e-4)  # -(L2/2 - L1)/L3


@pytest.mark.parametrize("l1", [1e-6, 1e-4])
def test_height_deficit_near_closed_palm_follows_eq13(l1: float) -> None:
    """From Eq. 13 with L2 ~ (2 + sqrt3) L1: L - L3 ~ (6 + 3 sqrt3) L1^2 / (2 L)."""
    deficit = L - PALM.height_from_l1(l1)
    assert deficit * 2 * L / l1**2 == pytest.approx(6 + 3 * SQRT3, rel=1e-3)


def test_closed_limit_of_stiffness_overflows_to_inf_not_an_exception() -> None:
    assert PALM.output_stiffness(1e-200, 1.0) == math.inf
    assert PALM.output_stiffness(np.array([1e-200, 0.03]), 1.0)[0] == math.inf


@pytest.mark.parametrize("gap", [1e-12, 1e-9, 1e-6])
def test_near_flat_palm(gap: float) -> None:
    """L1 -> L/sqrt3: the palm goes flat with M_i at the midpoints of the N triangle's sides.
    L3 ~ sqrt3 (L/sqrt3 - L1), J -> -sqrt3, K_L3 -> K_L1/3, beta -> 0, gamma -> 2pi/3,
    zeta, sigma -> 0; the N axes -> z, the M axes -> 30 deg below the radial direction."""
    l1 = HI * (1 - gap)
    delta = L / SQRT3 - l1
    assert PALM.height_from_l1(l1) == pytest.approx(SQRT3 * delta, rel=max(1e-9, 10 * gap))
    assert PALM.l2_from_l1(l1) == pytest.approx(2 * L / SQRT3, rel=1e-6)
    assert PALM.jacobian(l1) == pytest.approx(-SQRT3, rel=1e-5)
    assert PALM.output_stiffness(l1, 3.0) == pytest.approx(1.0, rel=1e-5)
    beta, gamma = PALM.beta_gamma_from_l1(l1)
    assert 0 < beta < 1e-2 and gamma == pytest.approx(2 * math.pi / 3, abs=1e-5)
    zeta, sigma, kappa = PALM.transmission_indices(l1)
    assert 0 < zeta < 1e-5 and 0 < sigma < 1e-5 and kappa == min(zeta, sigma)
    s = PALM.screw_system(l1)[:, :3]
    assert np.allclose(s[3:], [0, 0, 1], atol=1e-5)
    assert np.allclose(s[0], [SQRT3 / 2, 0, -0.5], atol=1e-5)


def test_largest_l1_below_the_flat_end_is_valid_and_finite() -> None:
    l1 = math.nextafter(HI, 0.0)
    assert PALM.height_from_l1(l1) > 0.0
    for value in (PALM.jacobian(l1), *PALM.transmission_indices(l1), *PALM.beta_gamma_from_l1(l1)):
        assert math.isfinite(value)
    assert np.all(np.isfinite(PALM.screw_system(l1)))


def test_inverse_of_extreme_heights_stays_strictly_inside() -> None:
    assert LO < PALM.l1_from_height(5e-324) < HI
    assert LO < PALM.l1_from_height(math.nextafter(L, 0.0)) < HI
    arr = PALM.l1_from_height(np.array([5e-324, 1e-20, math.nextafter(L, 0.0)]))
    assert np.all((arr > LO) & (arr < HI))
    PALM.height_from_l1(arr)  # valid input again
