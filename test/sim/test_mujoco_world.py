"""The MuJoCo world: its generated model, the servo shafts it drives, the palm, the fingers,
the pads, the arm's protocol and what it refuses.

Stepped on simulated time (``Rig.run``), not in real time: the servo bus ticks every 1 ms
and the world steps up to it (its 2 ms steps) however loaded the machine is, so these tests
judge the physics, not the host.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import fsolve

mujoco = pytest.importorskip("mujoco")

from bricard_hand_driver.feetech.control_table import STS  # noqa: E402
from bricard_hand_driver.feetech.units import rad_to_ticks  # noqa: E402
from bricard_hand_driver.sim.hardware_sim import main  # noqa: E402
from bricard_hand_driver.sim.mjcf import PAD_MASS_KG, build_model, default_spec  # noqa: E402
from bricard_hand_driver.sim.mujoco_world import (  # noqa: E402
    GeometryError,
    HandMotion,
    MujocoWorld,
    ProtocolSpec,
    compile_model,
)
from bricard_hand_driver.sim.objects import OBJECTS, get_object  # noqa: E402
from bricard_hand_driver.sim.pty_link import PtyLink  # noqa: E402
from bricard_hand_driver.sim.servo_bus_sim import SimulatedServo, SimulatedServoBus  # noqa: E402
from bricard_hand_kinematics import PalmTransmission  # noqa: E402
from bricard_hand_kinematics.config import DEFAULT_PALM  # noqa: E402
from bricard_hand_kinematics.joint_model import phalanx_angles  # noqa: E402

TRANSMISSION = PalmTransmission.from_dict(DEFAULT_PALM)


class Board:
    """Stands in for the sensor board: keeps what the world hands it."""

    def __init__(self) -> None:
        self.forces: list[tuple[float, ...]] = []

    def set_forces(self, forces: Sequence[float]) -> None:
        self.forces.append(tuple(forces))


class Rig:
    """Six simulated servos (torque on) and the MuJoCo world, stepped on simulated time."""

    def __init__(self, obj: str | None = None) -> None:
        self.bus = SimulatedServoBus(PtyLink(Path("/nonexistent/servo"), 1_000_000))
        for servo in self.bus.servo_list:
            servo.set_register(STS.TORQUE_ENABLE.address, 1)
        self.board = Board()
        self.world = MujocoWorld(self.bus, self.board)
        self.t = 0.0
        if obj is not None:
            self.world.place_object(obj)

    def goals(self, **angles: float) -> None:
        """Goal angles [rad] by servo name (palm_1..3, finger_1..3)."""
        ids = {f"palm_{i}": i for i in (1, 2, 3)} | {f"finger_{i}": i + 3 for i in (1, 2, 3)}
        for name, angle in angles.items():
            self.bus.servo(ids[name]).set_goal_register(rad_to_ticks(angle))

    def palm(self, height_m: float) -> None:
        a = TRANSMISSION.servo_angles_from_l1(float(TRANSMISSION.palm.l1_from_height(height_m)))
        self.goals(palm_1=a[0], palm_2=a[1], palm_3=a[2])

    def fingers(self, angle: float) -> None:
        self.goals(finger_1=angle, finger_2=angle, finger_3=angle)

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / 0.001)):
            self.t += 0.001
            self.bus.tick(self.t)
            self.world.step(self.t)


@pytest.mark.parametrize("name", list(OBJECTS))
def test_the_model_compiles_with_every_catalogue_object(name: str) -> None:
    hand = build_model(obj=get_object(name))
    model = compile_model(hand)
    for kind, element in ((mujoco.mjtObj.mjOBJ_BODY, "palm_base"),
                          (mujoco.mjtObj.mjOBJ_BODY, "object"),
                          (mujoco.mjtObj.mjOBJ_SENSOR, "finger_3_pad_force"),
                          (mujoco.mjtObj.mjOBJ_EQUALITY, "palm_link_m1_n2_closure")):
        assert mujoco.mj_name2id(model, kind, element) >= 0, element
    assert model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "arm")] >= 0
    assert hand.coupling_error_m < 2e-4  # the fitted L1 -> L2 coupling, against Eq. 12


def test_the_palm_follows_its_servos_as_the_bricard_kinematics_say() -> None:
    rig = Rig()
    for height in (0.110, 0.030):  # closed, then the whole way to the open preset
        rig.palm(height)
        rig.run(1.5)
        l1, l2, l3 = rig.world.palm_shape()
        expected_l1 = float(TRANSMISSION.palm.l1_from_height(height))
        assert l1 == pytest.approx(expected_l1, abs=1.5e-3)
        assert l3 == pytest.approx(height, abs=3e-3)
        assert l2 == pytest.approx(float(TRANSMISSION.palm.l2_from_l1(l1)), abs=1.5e-3)
    # The linkage's weight reaches the palm servos through their cables: they hold it.
    loads = [abs(t) for t in rig.world.state()["servo_torques_nm"][:3]]
    assert all(t > 1e-3 for t in loads)


def test_present_position_speed_and_load_come_from_the_models_shaft() -> None:
    rig = Rig()
    rig.fingers(1.0)
    rig.run(0.05)
    servo = rig.bus.servo(4)
    moving_speed = servo.get_register(STS.PRESENT_SPEED.address)
    assert moving_speed > 0  # the shaft turns towards the goal
    rig.run(1.5)
    shaft = rig.world.data.qpos[rig.world._shaft_qpos[3]]  # noqa: SLF001 - the model itself
    assert servo.present_position == round(2048 + shaft / (2 * math.pi / 4096))
    assert servo.present_position == pytest.approx(rad_to_ticks(1.0), abs=3)
    # The springs pull the tendon back: the servo holds against them with a small load.
    assert 0 < servo.get_register(STS.PRESENT_LOAD.address) < 100


def _hanging_finger_statics(take_up_m: float) -> np.ndarray:
    """Joint angles of a free finger hanging under gravity whose tendon is shortened by
    ``take_up_m``: each joint's spring and the weight of the phalanges beyond it against the
    tendon's torque ``T r_i``, solved with the tendon's length (independent of MuJoCo)."""
    f = default_spec().geometry.finger
    lengths, k, rest, r = (np.asarray(v, dtype=float) for v in (
        f.phalanx_lengths, f.spring_stiffness, f.spring_rest_angles, f.pulley_radii))
    # Each phalanx's mass at its middle; the tip's pad (1 g, the model's) at the pad.
    masses = np.asarray(f.phalanx_masses, dtype=float) + (0.0, 0.0, PAD_MASS_KG)
    centres = 0.5 * lengths
    centres[2] = (f.phalanx_masses[2] * 0.5 * lengths[2] + PAD_MASS_KG * f.pad_position) \
        / masses[2]

    def residual(x: np.ndarray) -> list[float]:
        q, tension = x[:3], x[3]
        heading = np.cumsum(q)  # from the palm axis, which points down
        joint_x = np.concatenate(([0.0], np.cumsum(lengths * np.sin(heading))))[:3]
        mass_x = joint_x + centres * np.sin(heading)
        weight = [sum(masses[j] * 9.81 * (mass_x[j] - joint_x[i]) for j in range(i, 3))
                  for i in range(3)]
        return [*(k * (q - rest) + weight - tension * r), float(r @ q) - take_up_m]

    return fsolve(residual, [take_up_m / r.sum()] * 3 + [1.0])[:3]


def test_a_free_finger_settles_where_its_springs_and_weight_balance_the_tendon() -> None:
    # The hand hangs fingers down: the weight of the phalanges beyond a joint adds to its
    # spring, most at the base (it carries all three), so the hanging finger shares its
    # flexion about 40 / 37 / 23 % where the springs alone would give 57 / 29 / 14 %.
    rig = Rig()
    f = default_spec().geometry.finger
    r = np.asarray(f.pulley_radii)
    for angle in (0.4, 0.9):
        rig.fingers(angle)
        rig.run(2.5)
        for q_model in rig.world.state()["finger_joint_angles_rad"]:
            q_model = np.asarray(q_model)
            expected = _hanging_finger_statics(float(r @ q_model))
            assert q_model == pytest.approx(expected, abs=0.01)
            springs_only = phalanx_angles(f, float(r @ q_model))
            assert q_model[0] < springs_only[0] - 0.1  # the estimate in joint_states ignores it


def test_fingers_close_on_an_object_wrap_around_it_and_the_pads_feel_it() -> None:
    rig = Rig()
    free = Rig()  # the same closing with nothing in the way
    for r in (rig, free):
        r.palm(0.110)
        r.run(1.5)
    rig.world.place_object("orange")
    rig.run(0.2)
    for r in (rig, free):
        r.fingers(2.0)
        r.run(1.0)
    state, free_state = rig.world.state(), free.world.state()
    assert all(state["contacts"]), state["normal_forces_n"]
    assert not any(free_state["contacts"])
    assert all(f > 0.5 for f in state["forces_n"]), state["forces_n"]
    # The object holds a phalanx back; the tendon goes on flexing the joints beyond it: the
    # finger wraps (the free finger at the same tendon travel is a straighter curl).
    for held, loose in zip(state["finger_joint_angles_rad"],
                           free_state["finger_joint_angles_rad"], strict=True):
        assert min(h - f for h, f in zip(held, loose, strict=True)) < -0.3
        assert held[2] > loose[2] + 0.3
    # The fingertip forces the world computes are what the sensor board was handed last.
    assert rig.board.forces and tuple(state["forces_n"]) == rig.board.forces[-1]


def test_the_protocol_lifts_holds_moves_and_lowers_the_hand() -> None:
    motion = HandMotion((0.0, 0.0, 0.5))
    spec = ProtocolSpec(lift_m=0.3, hold_s=3.0, move_m=0.2, lift_s=1.0, move_s=1.0)
    motion.run(spec.segments(), 0.0)
    seen = []
    t = 0.0
    while motion.busy:
        t += 0.01
        motion.update(t)
        seen.append((motion.phase, *motion.position))
    phases = [p for p, *_ in seen]
    assert phases.index("hold") < phases.index("move") < phases.index("lower")
    assert max(z for *_, z in seen) == pytest.approx(0.8, abs=1e-9)
    assert motion.position.tolist() == pytest.approx([0.2, 0.0, 0.5])
    assert 6.0 <= t < 6.0 + 0.01 + 1e-9  # the segments follow each other without a gap


def test_the_lifts_peak_acceleration_is_its_paths() -> None:
    """The closed form against the second difference of the arm's own path in the lift."""
    spec = ProtocolSpec(lift_m=0.3, hold_s=3.0, move_m=0.2, lift_s=2.0, move_s=1.5)
    motion = HandMotion((0.0, 0.0, 0.0))
    motion.run(spec.segments(), 0.0)
    dt, heights = 1e-3, []
    for k in range(1, 2000):
        motion.update(k * dt)
        heights.append(float(motion.position[2]))
    accel = max((heights[i - 1] - 2 * heights[i] + heights[i + 1]) / dt ** 2
                for i in range(1, len(heights) - 1))
    assert spec.peak_lift_accel_m_s2 == pytest.approx(accel, rel=1e-3)


def test_dropped_time_does_not_move_the_arm() -> None:
    """Simulated time the world drops (a stalled host) pauses the arm's path: after the
    pause the hand is where it was, then goes on along the same path."""
    motion = HandMotion((0.0, 0.0, 0.5))
    spec = ProtocolSpec(lift_m=0.3, hold_s=3.0, move_m=0.2, lift_s=1.0, move_s=1.0)
    motion.run(spec.segments(), 0.0)
    motion.update(0.4)
    before = motion.position.copy()
    motion.pause(0.25)
    motion.update(0.65)
    assert motion.position.tolist() == pytest.approx(before.tolist(), abs=1e-12)
    motion.update(0.75)
    reference = HandMotion((0.0, 0.0, 0.5))
    reference.run(spec.segments(), 0.0)
    reference.update(0.5)
    assert motion.position.tolist() == pytest.approx(reference.position.tolist(), abs=1e-12)


def test_an_unheld_object_counts_as_dropped_once_the_hand_lifts() -> None:
    rig = Rig()
    rig.world.place_object("sphere_40")
    rig.run(0.2)
    rig.world.start_protocol(ProtocolSpec(lift_s=0.6, hold_s=0.2, move_s=0.4))
    rig.run(2.5)
    protocol = rig.world.protocol_state()
    assert protocol["done"] and protocol["dropped"] and protocol["dropped_phase"] == "lift"



def test_an_object_drawn_towards_the_palm_is_held_one_that_leaves_the_hand_is_dropped() -> None:
    rig = Rig()
    rig.world.place_object("orange")
    rig.run(0.1)
    world = rig.world
    world.start_protocol()
    joint = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_JOINT, "object_free")
    z_adr = int(world.model.jnt_qposadr[joint]) + 2

    def move_object(dz_world: float) -> dict:
        world.data.qpos[z_adr] += dz_world
        mujoco.mj_forward(world.model, world.data)
        world._track_protocol()  # noqa: SLF001 - the judge alone, without stepping
        return world.protocol_state()

    # The hand hangs upside down: world +z is towards its palm.
    deeper = move_object(+0.045)
    assert not deeper["dropped"] and deeper["max_shift_m"] == pytest.approx(0.045, abs=1e-3)
    assert deeper["max_out_m"] < 1e-3
    out = move_object(-0.045 - 0.035)  # back, and 35 mm out of the hand
    assert out["dropped"] and out["max_out_m"] == pytest.approx(0.035, abs=1e-3)

def test_a_geometry_mujoco_cannot_compile_names_the_parameter() -> None:
    spec = default_spec().with_params({"finger.phalanx_masses": [1e-13, 1e-13, 1e-13]})
    with pytest.raises(GeometryError) as err:
        compile_model(build_model(spec))
    assert "finger.phalanx_masses" in err.value.parameters
    assert "mass" in err.value.mujoco_message.lower()


def test_hardware_sim_refuses_what_it_cannot_build(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--physics", "mujoco", "--object", "teapot"]) == 2
    assert "sphere_160" in capsys.readouterr().err  # it lists the catalogue
    assert main(["--physics", "mujoco", "--geometry-param",
                 "finger.phalanx_masses=1e-13,1e-13,1e-13"]) == 2
    err = capsys.readouterr().err
    assert "MuJoCo cannot compile" in err and "finger.phalanx_masses" in err
    assert main(["--physics", "mujoco", "--geometry-param", "finger.bogus=1"]) == 2
    assert "unknown geometry parameter" in capsys.readouterr().err
    assert main(["--geometry-param", "finger.spool_radius=0.01"]) == 2
    assert "--physics mujoco" in capsys.readouterr().err


def test_a_shaft_driven_servo_is_a_torque_limited_position_loop() -> None:
    servo = SimulatedServo(4)
    servo.set_register(STS.TORQUE_ENABLE.address, 1)
    servo.attach_shaft(2048.0)
    servo.set_goal_register(2148)
    stall = servo.model.stall_torque_nm
    torques = [servo.drive_shaft(0.001 * k, 2048.0, 0.0) for k in range(1, 400)]
    assert torques[-1] == pytest.approx(stall)  # blocked: it pushes at its limit
    assert all(t >= 0.0 for t in torques)
    servo.set_register(STS.TORQUE_LIMIT.address, 500)
    assert servo.drive_shaft(0.5, 2048.0, 0.0) == pytest.approx(0.5 * stall)
    servo.set_register(STS.TORQUE_ENABLE.address, 0)
    assert servo.drive_shaft(0.6, 2048.0, 0.0) == 0.0
    assert servo.present_position == 2048
