"""Independent geometric checks of the Bricard core: nothing here reuses the core's formulas.

The core derives L2 and L3 from the paper's closure equations; these tests rebuild the
linkage from the returned joint positions alone (loop closure, joint axes as normals to the
links, twist angles, the Denavit-Hartenberg loop product) and check it is the Bricard
linkage of paper Eq. 6.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bricard_hand_kinematics import LINKS, LOOP_ORDER, OMEGA, BricardPalm

L = 0.12
PALM = BricardPalm(L)
HI = PALM.l1_range[1]
# Interior sample, including points close to both singular ends.
L1S = np.concatenate([HI * np.geomspace(1e-6, 0.5, 40), HI * (1.0 - np.geomspace(1e-6, 0.5, 40))])


def _axes_from_positions(pts: np.ndarray) -> np.ndarray:
    """Joint axis at each loop vertex as the normal of its two links (links = common normals)."""
    loop = pts[list(LOOP_ORDER)]
    axes = np.empty_like(loop)
    for i in range(6):
        s = np.cross(loop[i - 1] - loop[i], loop[(i + 1) % 6] - loop[i])
        axes[i] = s / np.linalg.norm(s)
    return axes


def _signed_angle(a: np.ndarray, b: np.ndarray, about: np.ndarray) -> float:
    return math.atan2(float(np.dot(np.cross(a, b), about)), float(np.dot(a, b)))


@pytest.mark.parametrize("l1", L1S)
def test_loop_closure_every_link_has_the_link_length(l1: float) -> None:
    pts = PALM.joint_positions(float(l1))
    for a, b in LINKS:
        assert np.linalg.norm(pts[a] - pts[b]) == pytest.approx(L, rel=1e-12)


def test_links_join_each_m_joint_to_the_two_n_joints_not_opposite_it() -> None:
    pairs = {frozenset(p) for p in LINKS}
    for i in range(3):
        assert frozenset((i, 3 + i)) not in pairs  # M_i - N_i are not linked
        assert sum(1 for p in pairs if i in p) == 2


@pytest.mark.parametrize("l1", [0.01, 0.03, 0.05, 0.065])
def test_triangles_are_the_documented_ones(l1: float) -> None:
    pts = PALM.joint_positions(l1)
    m, n = pts[:3], pts[3:]
    l2, l3 = PALM.l2_from_l1(l1), PALM.height_from_l1(l1)
    assert np.allclose(m[:, 2], 0.0) and np.allclose(n[:, 2], l3, rtol=0, atol=1e-15)
    assert np.allclose(np.linalg.norm(m[:, :2], axis=1), l1, rtol=1e-14)
    assert np.allclose(np.linalg.norm(n[:, :2], axis=1), l2, rtol=1e-14)
    assert m[0, 0] > 0 and abs(m[0, 1]) < 1e-18  # x axis through M1
    assert n[0, 0] < 0 and abs(n[0, 1]) < 1e-18  # N1 opposite M1, as in Eq. 22
    assert np.allclose(m.mean(axis=0), 0.0, atol=1e-16)  # O_m at the centroid


@pytest.mark.parametrize("l1", L1S[::3])
def test_twist_between_adjacent_axes_alternates_omega_and_2pi_minus_omega(l1: float) -> None:
    """The geometric check of Eq. 12: only on its curve are the twists exactly 2 pi / 3."""
    pts = PALM.joint_positions(float(l1))
    loop = pts[list(LOOP_ORDER)]
    axes = _axes_from_positions(pts)
    for i in range(6):
        link = loop[(i + 1) % 6] - loop[i]
        twist = _signed_angle(axes[i], axes[(i + 1) % 6], link / np.linalg.norm(link))
        expected = OMEGA if i % 2 == 0 else -OMEGA  # 2 pi - omega, wrapped to (-pi, pi]
        assert twist == pytest.approx(expected, abs=1e-7)


def test_twist_check_detects_a_wrong_l2() -> None:
    """Same construction with L2 off the Eq. 12 curve: the twist is no longer 2 pi / 3."""
    l1 = 0.03
    l2 = 0.98 * PALM.l2_from_l1(l1)
    l3 = math.sqrt(L * L - l1 * l1 - l2 * l2 + l1 * l2)
    m = [
        np.array([l1 * math.cos(t), l1 * math.sin(t), 0.0])
        for t in (0, 2 * math.pi / 3, 4 * math.pi / 3)
    ]
    n = [
        np.array([l2 * math.cos(t), l2 * math.sin(t), l3])
        for t in (math.pi, 5 * math.pi / 3, math.pi / 3)
    ]
    axes = _axes_from_positions(np.array(m + n))
    assert abs(math.acos(float(np.dot(axes[0], axes[1]))) - OMEGA) > 1e-3


@pytest.mark.parametrize("l1", L1S[::4])
def test_joint_angles_from_geometry_equal_beta_and_gamma(l1: float) -> None:
    """Interior link angle phi at M (resp. N) gives beta = pi - phi (resp. gamma), Eq. 9."""
    pts = PALM.joint_positions(float(l1))
    beta, gamma = PALM.beta_gamma_from_l1(float(l1))
    loop = pts[list(LOOP_ORDER)]
    for i in range(6):
        u, v = loop[i - 1] - loop[i], loop[(i + 1) % 6] - loop[i]
        phi = math.atan2(float(np.linalg.norm(np.cross(u, v))), float(np.dot(u, v)))
        assert math.pi - phi == pytest.approx(beta if i % 2 == 0 else gamma, abs=1e-7)


def _dh(theta: float, a: float, alpha: float) -> np.ndarray:
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0, sa, ca, 0],
            [0, 0, 0, 1],
        ]
    )


@pytest.mark.parametrize("l1", L1S[::4])
def test_denavit_hartenberg_loop_closes_with_eq6_parameters(l1: float) -> None:
    """Eq. 5 with Eq. 6 (a = L, alpha = omega / 2 pi - omega, theta = beta / gamma) is I."""
    beta, gamma = PALM.beta_gamma_from_l1(float(l1))
    t = np.eye(4)
    for i in range(6):
        t = t @ _dh(beta if i % 2 == 0 else gamma, L, OMEGA if i % 2 == 0 else 2 * math.pi - OMEGA)
    assert np.allclose(t, np.eye(4), atol=1e-12)


@pytest.mark.parametrize("l1", L1S[::2])
def test_screw_directions_are_unit_and_normal_to_both_adjacent_links(l1: float) -> None:
    pts = PALM.joint_positions(float(l1))
    screws = PALM.screw_system(float(l1))
    s = screws[:, :3]
    assert np.allclose(np.linalg.norm(s, axis=1), 1.0, rtol=0, atol=1e-14)
    for a, b in LINKS:
        link = (pts[b] - pts[a]) / L
        assert abs(float(np.dot(s[a], link))) < 1e-12
        assert abs(float(np.dot(s[b], link))) < 1e-12


@pytest.mark.parametrize("l1", L1S[::5])
def test_screw_moments_are_r_cross_s(l1: float) -> None:
    pts = PALM.joint_positions(float(l1))
    screws = PALM.screw_system(float(l1))
    assert np.allclose(screws[:, 3:], np.cross(pts, screws[:, :3]), rtol=0, atol=1e-15)


@pytest.mark.parametrize("l1", [0.005, 0.03, 0.06])
def test_screw_axes_agree_with_axes_rebuilt_from_positions(l1: float) -> None:
    pts = PALM.joint_positions(l1)
    rebuilt = _axes_from_positions(pts)
    mine = PALM.screw_system(l1)[list(LOOP_ORDER), :3]
    # Same lines; orientation as in Eq. 22 (M outwards and down, N inwards and up).
    assert np.allclose(np.abs(np.sum(rebuilt * mine, axis=1)), 1.0, atol=1e-12)
    m_dirs, n_dirs = PALM.screw_system(l1)[:3, :3], PALM.screw_system(l1)[3:, :3]
    assert np.all(m_dirs[:, 2] < 0) and np.all(n_dirs[:, 2] > 0)
    assert np.all(np.sum(m_dirs[:, :2] * pts[:3, :2], axis=1) > 0)  # outwards
    assert np.all(np.sum(n_dirs[:, :2] * pts[3:, :2], axis=1) < 0)  # inwards


@pytest.mark.parametrize("l1", [0.005, 0.03, 0.06])
def test_non_adjacent_axes_meet_on_the_z_axis(l1: float) -> None:
    """Paper section III: the M axes meet at one point, the N axes at another, both on z."""
    screws = PALM.screw_system(l1)
    pts = PALM.joint_positions(l1)
    for rows in ((0, 1, 2), (3, 4, 5)):
        meets = []
        for r in rows:
            s, p = screws[r, :3], pts[r]
            lam = -float(np.dot(p[:2], s[:2])) / float(np.dot(s[:2], s[:2]))  # closest to z
            q = p + lam * s
            assert np.hypot(q[0], q[1]) < 1e-14
            meets.append(q[2])
        assert np.ptp(meets) < 1e-14


def test_transmission_indices_from_an_explicit_transmission_wrench() -> None:
    """Eqs. 19-20 with the adopted screws, built here from positions and reciprocal products."""

    def reciprocal(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.dot(a[:3], b[3:]) + np.dot(a[3:], b[:3]))

    for l1 in L1S[::3]:
        pts = PALM.joint_positions(float(l1))
        screws = PALM.screw_system(float(l1))
        u = (pts[4] - pts[0]) / np.linalg.norm(pts[4] - pts[0])  # link M1 -> N2
        wrench = np.concatenate([u, np.cross(pts[0], u)])  # pure force along the link
        assert abs(reciprocal(wrench, screws[0])) < 1e-14  # M1 passive w.r.t. the rail
        assert abs(reciprocal(wrench, screws[4])) < 1e-14  # N2 passive
        s_in = np.array([0, 0, 0, 1.0, 0, 0])  # M1 slides along x
        s_out = np.array([0, 0, 0, 0, 0, 1.0])  # the palm rises along z
        zeta, sigma, kappa = PALM.transmission_indices(float(l1))
        assert zeta == pytest.approx(abs(reciprocal(wrench, s_in)), abs=1e-13)
        assert sigma == pytest.approx(abs(reciprocal(wrench, s_out)), abs=1e-13)
        assert kappa == min(zeta, sigma)
        assert 0.0 <= kappa <= 1.0


def test_branch_m1n3_mirrors_m1n2() -> None:
    pts = PALM.joint_positions(0.04)
    u2 = pts[4] - pts[0]
    u3 = pts[5] - pts[0]
    assert np.allclose(u2 * [1, -1, 1], u3, atol=1e-16)
