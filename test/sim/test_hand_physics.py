"""Hand physics: geometry against an independent computation, forces, slip, the hold rule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bricard_hand_driver.grasp import GraspParams
from bricard_hand_driver.sim.hand_physics import (
    G,
    HandPhysics,
    HandPhysicsConfig,
    check_hold,
    check_hold_output,
    check_lift_hold_move,
    finger_circle_radius,
)
from bricard_hand_driver.sim.objects import Shape, SimObject, get_object

CFG = HandPhysicsConfig()
L = CFG.palm_link_length_m
PALM_L3 = {"closed": 0.110, "half": 0.070, "open": 0.030}  # kinematics node presets [m]


# -- the palm: finger circle radius L2 from the palm height L3 ---------------------------------
def test_finger_circle_radius_ends_of_the_range() -> None:
    assert finger_circle_radius(0.0) == pytest.approx(2 * L / math.sqrt(3), abs=1e-6)
    assert finger_circle_radius(L) == pytest.approx(0.0, abs=1e-5)


@pytest.mark.parametrize("l3", [0.01, 0.03, 0.07, 0.11])
def test_finger_circle_radius_satisfies_the_papers_loop_closure(l3: float) -> None:
    """Invert Eq. (13) for L1 (Eq. 14), then the pair must satisfy Eq. (10)."""
    l2 = finger_circle_radius(l3)
    c = l2 * l2 + l3 * l3 - L * L
    l1 = (l2 - math.sqrt(l2 * l2 - 4 * c)) / 2
    assert 0 < l1 < L / math.sqrt(3)
    a = math.sqrt(1 - 3 * l1**2 / (4 * L * L))
    b = math.sqrt(1 - 3 * l2**2 / (4 * L * L))
    eq10 = 45 * l1**2 * l2**2 - 12 * L * L * (l1**2 + l2**2) + 48 * L * L * l1 * l2 * a * b
    assert eq10 == pytest.approx(0.0, abs=1e-12)


def test_finger_circle_shrinks_as_the_palm_closes() -> None:
    radii = [finger_circle_radius(h) for h in np.linspace(0.0, L, 25)]
    assert all(a > b for a, b in zip(radii, radii[1:], strict=False))


# -- an independent model of one finger (sampled points, numpy) --------------------------------
def finger_points(theta: float, r_b: float, n: int = 400) -> np.ndarray:
    """Points along the three phalanx axes of a finger flexed by ``theta`` (x radial, z up)."""
    w = np.array(CFG.flexion_weights)
    alphas = np.cumsum(w * theta)
    pts = []
    joint = np.array([r_b, 0.0])
    for alpha, length in zip(alphas, CFG.phalanx_lengths_m, strict=True):
        u = np.array([-math.sin(alpha), math.cos(alpha)])
        s = np.linspace(0.0, length, n)[:, None]
        pts.append(joint + s * u)
        joint = joint + length * u
    return np.vstack(pts)


def penetration(theta: float, r_b: float, radius: float, z_c: float) -> float:
    pts = finger_points(theta, r_b)
    d = np.hypot(pts[:, 0], pts[:, 1] - z_c).min()
    return radius + CFG.phalanx_radius_m - float(d)


def contact_flexion(r_b: float, radius: float, z_c: float) -> float:
    """First flexion at which the sampled finger touches the circle (scan, then bisect)."""
    thetas = np.arange(0.0, CFG.max_flexion_rad, 0.01)
    hi = float(next(t for t in thetas if penetration(t, r_b, radius, z_c) > 0))
    lo = hi - 0.01
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if penetration(mid, r_b, radius, z_c) > 0:
            hi = mid
        else:
            lo = mid
    return hi


def test_contact_angle_of_a_sphere_matches_an_independent_geometry() -> None:
    ball = get_object("sphere_80")
    l3 = PALM_L3["half"]
    r_b = finger_circle_radius(l3)
    z_c = max(CFG.object_standoff_m + ball.radius_m, CFG.grasp_depth_m)
    theta = contact_flexion(r_b, ball.radius_m, z_c)
    # the tendon stretches under the spring load carried until contact
    k_t = CFG.tendon_stiffness_n_per_m * CFG.joint_pulley_radius_m**2
    stretch = CFG.equivalent_spring_nm_per_rad * (theta + CFG.spring_preload_rad) / k_t
    expected = CFG.servo_for_flexion(theta + stretch)
    physics = HandPhysics(CFG, ball)
    assert physics.first_contact_servo_angle(l3) == pytest.approx(expected, abs=0.004)
    before = physics.step(1e-3, (expected - 0.01,) * 3, l3)
    assert not any(before.finger_contact)
    touching = physics.step(1e-3, (expected + 0.01,) * 3, l3)
    assert all(touching.tip_contact) and all(f > 0 for f in touching.fingertip_forces_n)


@pytest.mark.parametrize("name", ["sphere_160", "sphere_120", "sphere_80", "sphere_40"])
def test_paper_spheres_touch_well_inside_the_servo_range_in_their_palm_mode(name: str) -> None:
    ball = get_object(name)
    mode = GraspParams(object_size_m=ball.size_m).resolved_palm_mode()
    angle = HandPhysics(CFG, ball).first_contact_servo_angle(PALM_L3[mode])
    assert angle is not None
    assert 0.3 < angle < 2.0 < GraspParams().closed_angles_rad[0] < CFG.closed_servo_angle_rad


def test_force_is_object_stiffness_times_penetration_when_the_rest_is_rigid() -> None:
    rigid = HandPhysicsConfig(
        tendon_stiffness_n_per_m=1e10, pad_stiffness_n_per_m=1e10, contact_damping_s=0.0
    )
    ball = get_object("orange")
    l3 = PALM_L3["half"]
    r_b = finger_circle_radius(l3)
    z_c = max(rigid.object_standoff_m + ball.radius_m, rigid.grasp_depth_m)
    physics = HandPhysics(rigid, ball)
    contact = physics.first_contact_servo_angle(l3)
    assert contact is not None
    for extra in (0.002, 0.004, 0.008):
        out = physics.step(1e-3, (contact + extra,) * 3, l3)
        pen = penetration(out.finger_flexion_rad[0], r_b, ball.radius_m, z_c)
        assert out.finger_flexion_rad[0] == pytest.approx(rigid.flexion_for_servo(contact + extra))
        assert out.fingertip_forces_n[0] == pytest.approx(ball.stiffness_n_per_m * pen, rel=0.03)


def test_force_grows_with_angle_and_with_stiffness() -> None:
    l3 = PALM_L3["half"]
    soft = SimObject("soft", Shape.SPHERE, 0.08, 0.05, 500.0, 0.6)
    hard = SimObject("hard", Shape.SPHERE, 0.08, 0.05, 20000.0, 0.6)
    forces: dict[str, list[float]] = {}
    for obj in (soft, hard):
        physics = HandPhysics(CFG, obj)
        contact = physics.first_contact_servo_angle(l3)
        assert contact is not None
        forces[obj.name] = [
            physics.step(1e-3, (contact + d,) * 3, l3).fingertip_forces_n[0]
            for d in np.linspace(0.0, 0.2, 41)
        ]
    for f in forces.values():
        assert all(b > a for a, b in zip(f[1:], f[2:], strict=False))
    assert forces["hard"][-1] > 2 * forces["soft"][-1]


def test_empty_hand_closes_to_its_limit_without_contact() -> None:
    physics = HandPhysics(CFG)
    for angle in np.linspace(0.0, CFG.closed_servo_angle_rad + 0.1, 200):
        out = physics.step(1e-3, (angle,) * 3, PALM_L3["closed"])
        assert not any(out.finger_contact) and out.fingertip_forces_n == (0.0, 0.0, 0.0)
    assert out.finger_flexion_rad[0] == pytest.approx(CFG.max_flexion_rad)
    # below the hard stop the servo only feels the springs (three in series, preloaded)
    out = physics.step(1e-3, (1.0,) * 3, PALM_L3["closed"])
    theta = out.finger_flexion_rad[0]
    spring = CFG.gear * CFG.equivalent_spring_nm_per_rad * (theta + CFG.spring_preload_rad)
    assert out.finger_external_torques_nm[0] == pytest.approx(spring)


def test_slack_tendon_leaves_the_finger_open_and_the_servo_unloaded() -> None:
    out = HandPhysics(CFG).step(1e-3, (-0.3, -0.3, -0.3), PALM_L3["open"])
    assert out.finger_flexion_rad == (0.0, 0.0, 0.0)
    assert out.finger_external_torques_nm == (0.0, 0.0, 0.0)


def test_servo_torque_limit_caps_the_force() -> None:
    ball = get_object("mouse")
    l3 = PALM_L3["closed"]
    physics = HandPhysics(CFG, ball)
    contact = physics.first_contact_servo_angle(l3)
    assert contact is not None
    out = None
    for angle in np.linspace(contact, contact + 2.0, 400):
        out = physics.step(1e-3, (angle,) * 3, l3)
        assert max(out.finger_external_torques_nm) <= CFG.servo_torque_limit_nm + 1e-9
    assert out is not None and all(out.stalled)


def test_reversed_tendon_mirrors_the_servo_angle() -> None:
    ball = get_object("apple")
    mirrored = HandPhysicsConfig(servo_open_angle_rad=3.0, tendon_sign=-1)
    a = HandPhysics(CFG, ball).step(1e-3, (1.4, 1.4, 1.4), PALM_L3["half"])
    b = HandPhysics(mirrored, ball).step(1e-3, (1.6, 1.6, 1.6), PALM_L3["half"])
    assert b.fingertip_forces_n == pytest.approx(a.fingertip_forces_n)
    assert b.finger_external_torques_nm == pytest.approx(a.finger_external_torques_nm)


def test_slip_makes_the_forces_fall_and_removal_ends_them() -> None:
    ball = get_object("sphere_80")
    l3 = PALM_L3["half"]
    physics = HandPhysics(CFG, ball)
    contact = physics.first_contact_servo_angle(l3)
    assert contact is not None
    hold = (contact + 0.08,) * 3
    start = physics.step(1e-3, hold, l3).fingertip_forces_n[0]
    assert start > 1.0
    physics.start_slip(0.01)  # 10 mm/s
    forces = [physics.step(1e-3, hold, l3).fingertip_forces_n[0] for _ in range(600)]
    assert all(b <= a + 1e-9 for a, b in zip(forces, forces[1:], strict=False))
    assert forces[-1] == 0.0 and physics.effective_radius_m < ball.radius_m
    physics.place_object(ball)
    assert physics.step(1e-3, hold, l3).fingertip_forces_n[0] > 1.0
    physics.remove_object()
    out = physics.step(1e-3, hold, l3)
    assert not out.object_present and out.fingertip_forces_n == (0.0, 0.0, 0.0)


def test_off_centre_object_touches_the_nearer_finger_first() -> None:
    physics = HandPhysics(CFG, get_object("orange"), offset_xy_m=(0.01, 0.0))
    first = physics.first_contact_servo_angle(PALM_L3["half"], finger=0)
    other = physics.first_contact_servo_angle(PALM_L3["half"], finger=1)
    assert first is not None and other is not None and first < other


def test_object_too_big_for_the_palm_rests_on_the_fingertips_and_is_not_held() -> None:
    ball = get_object("sphere_160")
    physics = HandPhysics(CFG, ball)
    outs = [physics.step(1e-3, (a,) * 3, PALM_L3["closed"]) for a in np.linspace(0, 2.6, 300)]
    assert not any(check_hold_output(o, ball).holds for o in outs)


@settings(max_examples=30, deadline=None)
@given(
    angles=st.lists(st.floats(-0.5, 4.0), min_size=20, max_size=20),
    l3=st.floats(0.0, 0.12),
    name=st.sampled_from(["plush_toy", "sphere_40", "plate", "bottle_large"]),
)
def test_outputs_stay_physical_for_any_servo_motion(
    angles: list[float], l3: float, name: str
) -> None:
    physics = HandPhysics(CFG, get_object(name))
    for a in angles:
        out = physics.step(1e-3, (a, a + 0.1, a - 0.1), l3)
        assert all(0.0 <= f < 1e4 for f in out.fingertip_forces_n)
        assert all(0.0 <= t <= CFG.servo_torque_limit_nm + 1e-9
                   for t in out.finger_external_torques_nm)
        assert all(0.0 <= th <= CFG.max_flexion_rad + 1e-12 for th in out.finger_flexion_rad)


def test_config_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="spool_radius_m"):
        HandPhysicsConfig(spool_radius_m=0.0)
    with pytest.raises(ValueError, match="phalanx_lengths_m"):
        HandPhysicsConfig(phalanx_lengths_m=(0.05, 0.04))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="tendon_sign"):
        HandPhysicsConfig(tendon_sign=0)


# -- the lift-hold-move rule -------------------------------------------------------------------
BOTTLE = get_object("bottle_medium")  # 0.53 kg, friction 0.5


def test_hold_rule_friction_against_weight_plus_move_acceleration() -> None:
    need = BOTTLE.mass_kg * (G + 2.0) / BOTTLE.friction  # total normal force needed
    assert check_hold((need / 3 * 1.01,) * 3, BOTTLE).holds
    weak = check_hold((need / 3 * 0.99,) * 3, BOTTLE)
    assert not weak.holds and weak.margin_n < 0 and "friction" in weak.reason
    # with no acceleration (a static hold) less force is enough
    assert check_hold((need / 3 * 0.9,) * 3, BOTTLE, accel_m_s2=0.0).holds
    assert not check_hold((need / 3 * 1.01,) * 3, BOTTLE, safety_factor=1.5).holds


def test_hold_rule_needs_all_three_fingers_and_counts_pushing_out() -> None:
    result = check_hold((20.0, 20.0, 0.0), BOTTLE)
    assert not result.holds and "only 2 finger" in result.reason
    assert check_hold((5.0, 5.0, 5.0), BOTTLE).holds
    pushed = check_hold((5.0, 5.0, 5.0), BOTTLE, axial_forces_n=(1.0, 1.0, 1.0))
    assert not pushed.holds and "pushing it out" in pushed.reason
    supported = check_hold((5.0, 5.0, 5.0), BOTTLE, axial_forces_n=(-1.0, -1.0, -1.0))
    assert supported.required_n == pytest.approx(BOTTLE.mass_kg * (G + 2.0))


def test_lift_hold_move_takes_the_worst_sample() -> None:
    ball = get_object("sphere_80")
    l3 = PALM_L3["half"]
    physics = HandPhysics(CFG, ball)
    contact = physics.first_contact_servo_angle(l3)
    assert contact is not None
    samples = [physics.step(1e-3, (contact + 0.05,) * 3, l3) for _ in range(50)]
    assert check_lift_hold_move(samples, ball).holds
    physics.remove_object()
    samples.append(physics.step(1e-3, (contact + 0.05,) * 3, l3))
    verdict = check_lift_hold_move(samples, ball)
    assert not verdict.holds and "no object" in verdict.reason
    with pytest.raises(ValueError, match="at least one"):
        check_lift_hold_move([], ball)
