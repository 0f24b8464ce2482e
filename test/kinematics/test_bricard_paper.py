"""Paper conformance: each printed formula of sections III-IV, transcribed here on its own.

Where a printed formula and the geometry disagree, a ``test_paper_*_disagrees_*`` test
asserts that the disagreement exists (so a "fix" that silently follows the paper fails),
and ``docs/kinematics.md`` says why the code follows the geometry.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bricard_hand_kinematics import OMEGA, BricardPalm, eq8_beta_branches

L = 0.12
PALM = BricardPalm(L)
HI = PALM.l1_range[1]
L1S = HI * np.linspace(0.001, 0.999, 199)
INNER = HI * np.linspace(0.02, 0.98, 97)  # away from the singular ends


def eq7(beta: np.ndarray, gamma: np.ndarray, omega: float) -> np.ndarray:
    so, co = math.sin(omega), math.cos(omega)
    cb, cg, sb, sg = np.cos(beta), np.cos(gamma), np.sin(beta), np.sin(gamma)
    return so**2 * (cb + cg) + (1 + co**2) * cb * cg + co**2 - 2 * co * sb * sg


def eq8(beta: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    cb, cg, sb, sg = np.cos(beta), np.cos(gamma), np.sin(beta), np.sin(gamma)
    return 5 * cb * cg + 4 * sb * sg + 3 * cb + 3 * cg + 1


def eq10(l1: np.ndarray, l2: np.ndarray) -> np.ndarray:
    a = 1 - 3 * l1**2 / (4 * L**2)
    b = 1 - 3 * l2**2 / (4 * L**2)
    return (
        45 * l1**2 * l2**2
        - 12 * L**2 * (l1**2 + l2**2)
        + 48 * L**2 * l1 * l2 * np.sqrt(a) * np.sqrt(b)
    )


def eq12(l1: np.ndarray) -> np.ndarray:
    num = 112 * l1**2 * L**2 - 36 * l1**4 + 32 * l1**2 * L * np.sqrt(12 * L**2 - 9 * l1**2)
    return L * np.sqrt(num / (16 * L**4 + 72 * l1**2 * L**2 + 81 * l1**4))


def eq13(l1: np.ndarray, l2: np.ndarray) -> np.ndarray:
    return np.sqrt(L**2 - (l1**2 + l2**2) + l1 * l2)


def eq23(l1: float, l2: float, l3: float, m1_as_printed: bool) -> tuple[complex, ...]:
    lead = L if m1_as_printed else l1  # the printed m1 has "3 L L2^3"
    m1 = np.sqrt(3 * l1**2 * l2**2 + 3 * l2**2 * l3**2 - 3 * lead * l2**3 + 3 * l2**4 / 4 + 0j)
    m2 = np.sqrt(3 * l1**2 * l2**2 + 3 * l1**2 * l3**2 - 3 * l1**3 * l2 + 3 * l1**4 / 4)
    m3 = math.sqrt(3) * l1 * l2 / m1 - math.sqrt(3) * l2**2 / (2 * m1)
    m4 = math.sqrt(3) * l1 * l2 / m2 - math.sqrt(3) * l1**2 / (2 * m2)
    m5 = l1 * m3 / 2
    m6 = -l2 * m4 / 2 - math.sqrt(3) * l1 * l3**2 / (2 * m2)
    return m1, m2, m3, m4, m5, m6


def eq22(l1: float, l2: float, l3: float, m1_as_printed: bool = False) -> np.ndarray:
    m1, m2, m3, m4, m5, m6 = eq23(l1, l2, l3, m1_as_printed)
    r3 = math.sqrt(3)
    return np.array(
        [
            [r3 * l2 * l3 / m1, 0, m3, 0, -2 * m5, 0],
            [-r3 * l2 * l3 / (2 * m1), 3 * l2 * l3 / (2 * m1), m3, r3 * m5, m5, 0],
            [-r3 * l2 * l3 / (2 * m1), -3 * l2 * l3 / (2 * m1), m3, -r3 * m5, m5, 0],
            [r3 * l1 * l3 / m2, 0, m4, 0, -2 * m6, 0],
            [-r3 * l1 * l3 / (2 * m2), 3 * l1 * l3 / (2 * m2), m4, r3 * m6, m6, 0],
            [-r3 * l1 * l3 / (2 * m2), -3 * l1 * l3 / (2 * m2), m4, -r3 * m6, m6, 0],
        ],
        dtype=complex,
    )


# --- formulas that agree with the geometry ---------------------------------------------------


def test_eq7_with_omega_2pi_over_3_is_eq8() -> None:
    rng = np.random.default_rng(1)
    beta, gamma = rng.uniform(-math.pi, math.pi, (2, 1000))
    # Eq. 7 at omega = 2 pi/3 is Eq. 8 divided by 4.
    assert np.allclose(4 * eq7(beta, gamma, OMEGA), eq8(beta, gamma), atol=1e-12)


def test_eq8_holds_for_the_returned_angles() -> None:
    beta, gamma = PALM.beta_gamma_from_l1(L1S)
    assert np.max(np.abs(eq8(beta, gamma))) < 1e-13
    assert np.max(np.abs(eq7(beta, gamma, OMEGA))) < 1e-13


def test_returned_angles_lie_in_the_papers_box() -> None:
    beta, gamma = PALM.beta_gamma_from_l1(L1S)
    assert np.all((beta > 0) & (beta < math.pi))
    assert np.all((gamma > 2 * math.pi / 3) & (gamma < math.pi))
    assert np.all(np.diff(beta) < 0) and np.all(np.diff(gamma) < 0)


def test_eq9_maps_the_angles_to_the_lengths() -> None:
    beta, gamma = PALM.beta_gamma_from_l1(L1S)
    k = 2 * math.sqrt(3) / 3 * L
    assert np.allclose(k * np.cos(gamma / 2), L1S, rtol=1e-13)
    assert np.allclose(k * np.cos(beta / 2), PALM.l2_from_l1(L1S), rtol=1e-13)
    c, d = np.cos(gamma / 2), np.cos(beta / 2)
    l3 = L * np.sqrt(1 - 4 / 3 * c**2 - 4 / 3 * d**2 + 4 / 3 * c * d)
    inner = slice(2, -2)
    assert np.allclose(l3[inner], PALM.height_from_l1(L1S)[inner], rtol=1e-9)


def test_eq10_holds_for_l1_and_l2() -> None:
    l2 = PALM.l2_from_l1(L1S)
    # sqrt(B) -> 0 at the flat palm makes Eq. 10 itself sensitive there (~sqrt(eps)).
    assert np.max(np.abs(eq10(INNER, PALM.l2_from_l1(INNER)))) / L**4 < 1e-12  # terms ~ 20
    assert np.max(np.abs(eq10(L1S, l2))) / L**4 < 1e-10


def test_eq11_holds_as_a_quadratic_in_v_and_by_symmetry_in_u() -> None:
    l2 = PALM.l2_from_l1(L1S)
    u, v = (l2 / L) ** 2, (L1S / L) ** 2
    a, b, c = 16 + 72 * u + 81 * u**2, -224 * u + 72 * u**2, 16 * u**2
    assert np.max(np.abs(a * v**2 + b * v + c)) < 1e-12
    a, b, c = 16 + 72 * v + 81 * v**2, -224 * v + 72 * v**2, 16 * v**2
    assert np.max(np.abs(a * u**2 + b * u + c)) < 1e-12


def test_eq12_as_printed_equals_l2_from_l1() -> None:
    assert np.allclose(eq12(L1S), PALM.l2_from_l1(L1S), rtol=1e-13)


def test_eq12_gives_l2_greater_than_l1_and_the_table_ii_limits() -> None:
    l2 = PALM.l2_from_l1(L1S)
    assert np.all(l2 > L1S)
    assert PALM.l2_from_l1(HI * (1 - 1e-12)) == pytest.approx(2 * L / math.sqrt(3), rel=1e-9)
    assert PALM.l2_from_l1(1e-9) == pytest.approx((2 + math.sqrt(3)) * 1e-9, rel=1e-6)


def test_eq13_as_printed_equals_height_from_l1_where_it_is_well_conditioned() -> None:
    assert np.allclose(eq13(INNER, PALM.l2_from_l1(INNER)), PALM.height_from_l1(INNER), rtol=1e-12)


def test_eq13_as_printed_loses_digits_near_the_flat_palm_and_the_core_does_not() -> None:
    """Same quantity; Eq. 13's L^2 - L1^2 - L2^2 + L1 L2 cancels as L3 -> 0."""
    l1 = HI * (1 - 1e-7)
    l3 = PALM.height_from_l1(l1)
    asymptote = math.sqrt(3) * (L / math.sqrt(3) - l1)  # L3 ~ sqrt3 (L/sqrt3 - L1)
    assert l3 == pytest.approx(asymptote, rel=1e-6)
    assert abs(float(eq13(l1, PALM.l2_from_l1(l1))) / l3 - 1) > 1e-6


def test_eq14_and_eq15_recover_l2_from_l1_and_the_height() -> None:
    l2, l3 = PALM.l2_from_l1(INNER), PALM.height_from_l1(INNER)
    assert np.max(np.abs(l2**2 - INNER * l2 + (INNER**2 + l3**2 - L**2))) < 1e-15
    eq15 = (INNER + np.sqrt(4 * L**2 - 3 * INNER**2 - 4 * l3**2)) / 2  # the + root
    assert np.allclose(eq15, l2, rtol=1e-10)


def test_eq17_as_printed_equals_the_jacobian_in_the_interior() -> None:
    l2, l3 = PALM.l2_from_l1(INNER), PALM.height_from_l1(INNER)
    s1 = np.sqrt(1 - 3 * INNER**2 / (4 * L**2))
    s2 = np.sqrt(1 - 3 * l2**2 / (4 * L**2))
    n1 = (
        90 * INNER * l2**2
        - 24 * L**2 * INNER
        + 48 * L**2 * l2 * s1 * s2
        - 36 * INNER**2 * l2 * s2 / s1
    )
    d1 = (
        90 * l2 * INNER**2
        - 24 * L**2 * l2
        + 48 * L**2 * INNER * s1 * s2
        - 36 * l2**2 * INNER * s1 / s2
    )
    j = (-2 * INNER + l2) / (2 * l3) - (-2 * l2 + INNER) / (2 * l3) * n1 / d1
    assert np.allclose(j, PALM.jacobian(INNER), rtol=1e-9)
    assert np.allclose(PALM.jacobian_paper_eq17(INNER), PALM.jacobian(INNER), rtol=1e-9)


def test_eq17_as_printed_is_ill_conditioned_at_the_flat_palm() -> None:
    """Correct formula, but 0/0 as L1 -> L/sqrt3: the core uses a closed form instead."""
    near = HI * (1 - 1e-6)
    assert abs(PALM.jacobian_paper_eq17(near) / PALM.jacobian(near) - 1) > 1e-6
    assert PALM.jacobian(near) == pytest.approx(-math.sqrt(3), rel=1e-5)
    assert abs(PALM.jacobian_paper_eq17(HI * (1 - 1e-12))) > 1e4  # wrong by 4 orders
    assert math.isnan(PALM.jacobian_paper_eq17(HI * (1 - 1e-15)))  # S2 rounds to 0: 0/0


def test_eq18_stiffness_is_input_over_j_squared_and_positive() -> None:
    k = PALM.output_stiffness(L1S, 5000.0)
    assert np.allclose(k * PALM.jacobian(L1S) ** 2, 5000.0, rtol=1e-13)
    assert np.all(k > 0)


def test_eq22_with_the_corrected_m1_equals_the_screw_system() -> None:
    for l1 in INNER[::6]:
        l2, l3 = PALM.l2_from_l1(float(l1)), PALM.height_from_l1(float(l1))
        paper = eq22(float(l1), l2, l3, m1_as_printed=False)
        assert np.allclose(paper.imag, 0) and np.allclose(
            paper.real, PALM.screw_system(float(l1)), atol=1e-12
        )


def test_eq22_rows_are_the_120_degree_rotations_of_rows_m1_and_n1() -> None:
    screws = PALM.screw_system(0.04)
    c, s = -0.5, math.sqrt(3) / 2
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    for first in (0, 3):
        for k in (1, 2):
            r = np.linalg.matrix_power(rot, k)
            assert np.allclose(screws[first + k, :3], r @ screws[first, :3], atol=1e-15)
            assert np.allclose(screws[first + k, 3:], r @ screws[first, 3:], atol=1e-15)


def test_workspace_intervals_of_table_ii() -> None:
    assert PALM.l1_range[0] == 0 and PALM.l1_range[1] == pytest.approx(L / math.sqrt(3), rel=1e-15)
    assert PALM.l2_range == pytest.approx((0, 2 * L / math.sqrt(3)), rel=1e-15)
    assert PALM.height_range == (0.0, L)
    assert PALM.beta_range == (0.0, math.pi) and PALM.gamma_range == (OMEGA, math.pi)


# --- where the paper and the geometry disagree -------------------------------------------------


def test_paper_eq23_m1_disagrees_with_geometry() -> None:
    """Printed m1 has ``-3 L L2^3``; the norm of S_M1's direction needs ``-3 L1 L2^3``."""
    l1 = 0.02
    l2, l3 = PALM.l2_from_l1(l1), PALM.height_from_l1(l1)
    printed = eq22(l1, l2, l3, m1_as_printed=True)
    corrected = eq22(l1, l2, l3, m1_as_printed=False)
    assert abs(np.linalg.norm(corrected[0, :3]) - 1) < 1e-12
    assert np.linalg.norm(printed[0, :3]) > 1.05  # not a unit screw
    # and beyond L1 = 0.2256 L the printed radicand is negative: m1 is imaginary.
    l1 = 0.3 * L
    l2, l3 = PALM.l2_from_l1(l1), PALM.height_from_l1(l1)
    m1_printed = eq23(l1, l2, l3, m1_as_printed=True)[0]
    assert m1_printed.real == pytest.approx(0, abs=1e-15) and m1_printed.imag > 0


def test_paper_branch_box_disagrees_with_geometry_second_branch_inside() -> None:
    """Section III: beta in (0, pi), gamma in (2pi/3, pi) should leave one branch.  It does
    not: the other root of Eq. 11 (the L1 <-> L2 mirror) is a valid Bricard assembly with
    both angles inside the box, for beta in (2 atan(4 sqrt3), pi)."""
    gamma = np.linspace(OMEGA, math.pi, 50)[1:-1]
    b_sel, b_other = eq8_beta_branches(gamma)
    assert np.all((b_other > 2 * math.atan(4 * math.sqrt(3)) - 1e-12) & (b_other < math.pi))
    assert np.max(np.abs(eq8(b_other, gamma))) < 1e-12
    assert np.all(b_sel < b_other)
    # Build that assembly and check loop closure and the twist of Eq. 6.
    l1 = 0.03
    l2 = PALM.l2_other_branch_from_l1(l1)
    assert l2 < l1 and abs(float(eq10(l1, l2))) / L**4 < 1e-14
    l3 = math.sqrt(L * L - l1 * l1 - l2 * l2 + l1 * l2)
    m = np.array(
        [[l1 * math.cos(t), l1 * math.sin(t), 0] for t in (0, 2 * math.pi / 3, 4 * math.pi / 3)]
    )
    n = np.array(
        [[l2 * math.cos(t), l2 * math.sin(t), l3] for t in (math.pi, 5 * math.pi / 3, math.pi / 3)]
    )
    loop = [m[0], n[1], m[2], n[0], m[1], n[2]]
    axes = [np.cross(loop[i - 1] - loop[i], loop[(i + 1) % 6] - loop[i]) for i in range(6)]
    axes = [a / np.linalg.norm(a) for a in axes]
    for i in range(6):
        assert np.linalg.norm(loop[(i + 1) % 6] - loop[i]) == pytest.approx(L, rel=1e-12)
        assert math.acos(float(np.dot(axes[i], axes[(i + 1) % 6]))) == pytest.approx(
            OMEGA, abs=1e-9
        )
    # Its joint angles: inside the paper's box too.
    gamma_o = 2 * math.acos(math.sqrt(3) * l1 / (2 * L))
    beta_o = 2 * math.acos(math.sqrt(3) * l2 / (2 * L))
    assert 0 < beta_o < math.pi and OMEGA < gamma_o < math.pi


def test_paper_literal_twists_disagree_with_geometry_zeta_vanishes() -> None:
    """Section IV-D writes S_i = (L1 0 0; 0 0 0).  In Eq. 21's [s; r x s] order that is a
    rotation about the x axis, which every force through M1 (on that axis) is reciprocal
    to: zeta would be 0 everywhere.  The code reads it as the slide (0; x)."""
    for l1 in INNER[::10]:
        pts = PALM.joint_positions(float(l1))
        u = (pts[4] - pts[0]) / L
        wrench = np.concatenate([u, np.cross(pts[0], u)])
        literal = np.array([float(l1), 0, 0, 0, 0, 0])
        product = float(np.dot(wrench[:3], literal[3:]) + np.dot(wrench[3:], literal[:3]))
        assert abs(product) < 1e-16
        assert PALM.transmission_indices(float(l1))[0] > 1e-3


def test_paper_table_ii_bounds_disagree_with_geometry_rounded_up() -> None:
    """Table II gives L1 in (0, 70) mm and L2 in (0, 140) mm; the geometry gives
    (0, 69.28) and (0, 138.56): 70 mm is not a reachable L1."""
    assert PALM.l1_range[1] * 1e3 == pytest.approx(69.282, abs=1e-3)
    assert PALM.l2_range[1] * 1e3 == pytest.approx(138.564, abs=1e-3)
    assert PALM.l1_range[1] < 0.070 and PALM.l2_range[1] < 0.140
    with pytest.raises(ValueError, match="open interval"):
        PALM.height_from_l1(0.0695)
