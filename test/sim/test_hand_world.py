"""HandWorld in simulated time: servos, palm kinematics, finger physics and fingertip forces.

No pty and no thread: the world and the servo bus are stepped by hand at 1 kHz, as the
SimCore loop does (world first, then the devices), so every run is deterministic.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import yaml

from bricard_hand_driver.feetech.control_table import STS
from bricard_hand_driver.feetech.units import rad_to_ticks
from bricard_hand_driver.grasp import GraspParams
from bricard_hand_driver.sim.core import SimCore
from bricard_hand_driver.sim.hand_physics import HandPhysicsConfig
from bricard_hand_driver.sim.hand_world import (
    BACKDRIVE_FRICTION_NM,
    FINGER_SERVO_IDS,
    PALM_SERVO_IDS,
    HandWorld,
    catalogue_table,
)
from bricard_hand_driver.sim.objects import OBJECTS, get_object
from bricard_hand_driver.sim.servo_bus_sim import SimulatedServoBus

REPO = Path(__file__).resolve().parents[2]
CLOSED = rad_to_ticks(2.6)  # the grasp's closed limit (GraspParams, config/sim.yaml)


@dataclass
class NullLink:
    """The servo bus only needs somewhere to put replies; no host talks here."""

    baud: int = 1_000_000
    path: Path = Path("/nonexistent/servo")

    def send(self, data: bytes, now: float, delay_s: float = 0.0) -> float:
        return now + delay_s


@dataclass
class Board:
    """Records what the world hands the sensor board."""

    forces: tuple[float, ...] = (0.0, 0.0, 0.0)
    writes: list[tuple[float, ...]] = field(default_factory=list)

    def set_forces(self, forces: Sequence[float]) -> None:
        self.forces = tuple(forces)
        self.writes.append(self.forces)


class Rig:
    """A bus of six servos (torque on), a recording board and the world, in simulated time."""

    def __init__(self, obj: str | None = None, ids: Sequence[int] = (1, 2, 3, 4, 5, 6),
                 **world_kwargs: object) -> None:
        self.bus = SimulatedServoBus(NullLink(), servo_ids=ids)  # type: ignore[arg-type]
        for servo in self.bus.servo_list:
            servo.set_register(STS.TORQUE_ENABLE.address, 1)
        self.board = Board()
        self.world = HandWorld(self.bus, self.board,  # type: ignore[arg-type]
                               obj=None if obj is None else get_object(obj), **world_kwargs)
        self.t = 100.0

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds * 1000)):
            self.t += 0.001
            self.world.step(self.t)
            self.bus.tick(self.t)

    def goals(self, ticks: int, ids: Sequence[int] = FINGER_SERVO_IDS) -> None:
        for sid in ids:
            self.bus.servo(sid).set_goal_register(ticks)

    def load(self, sid: int) -> int:
        return self.bus.servo(sid).get_register(STS.PRESENT_LOAD.address)

    def position(self, sid: int) -> int:
        return self.bus.servo(sid).present_position


def test_palm_height_comes_from_the_kinematics_package() -> None:
    rig = Rig()
    world = rig.world
    palm, transmission = world.palm, world.transmission
    at_rest = palm.height_from_l1(transmission.l1_at_zero)
    assert world.l3_m == pytest.approx(at_rest, abs=1e-12)
    rig.goals(rad_to_ticks(1.0), PALM_SERVO_IDS)  # wind out: L1 grows, the palm opens
    rig.run(0.6)
    angles = [rig.bus.present_position_rad(i) for i in PALM_SERVO_IDS]
    l1, spread = transmission.l1_from_servo_angles(angles)
    state = world.state()
    assert state["palm_l1_m"] == pytest.approx(l1, abs=1e-9) and spread < 1e-9
    assert state["palm_l3_m"] == pytest.approx(palm.height_from_l1(l1), abs=1e-9)
    assert state["palm_l3_m"] < at_rest - 0.02
    assert state["finger_base_radius_m"] == pytest.approx(palm.l2_from_l1(l1), abs=1e-9)


def test_palm_angles_beyond_the_limits_are_clamped_to_the_end_stops() -> None:
    rig = Rig()
    rig.goals(4095, PALM_SERVO_IDS)  # pi: past the transmission's 3 rad limit
    rig.run(1.0)
    top = rig.world.transmission.servos[0].max_angle
    l1, _ = rig.world.transmission.l1_from_servo_angles((top, top, top))
    assert rig.world.l1_m == pytest.approx(l1)
    assert 0.0 < rig.world.l3_m < 0.01


def test_empty_hand_closes_freely_and_feels_only_its_springs() -> None:
    rig = Rig()
    rig.goals(CLOSED)
    rig.run(1.0)
    state = rig.world.state()
    assert [rig.position(i) for i in FINGER_SERVO_IDS] == [CLOSED] * 3
    assert state["forces_n"] == [0.0, 0.0, 0.0] and state["contacts"] == [False] * 3
    assert all(2.5 < f < 2.6 for f in state["flexion_rad"])  # the tendon stretches a little
    assert all(0.0 < t < 0.1 for t in state["tendon_torques_nm"])  # springs only
    assert all(0 < rig.load(i) < 60 for i in FINGER_SERVO_IDS)  # < 6 % of full torque
    assert rig.board.writes == []  # nothing to tell the fingertips
    assert state["hold"]["holds"] is False and "no object" in state["hold"]["reason"]


def test_closing_on_an_object_raises_force_and_load_until_the_servo_stalls() -> None:
    rig = Rig("sphere_80")
    rig.goals(CLOSED)
    rig.run(0.1)  # 0.34 rad: before contact (about 1.1 rad)
    assert rig.world.state()["forces_n"] == [0.0, 0.0, 0.0]
    forces, loads = [], []
    for _ in range(12):
        rig.run(0.1)
        forces.append(rig.board.forces[0])
        loads.append(rig.load(4))
    assert max(forces) > 20.0 and loads[-1] > 950
    rising = [b >= a - 1e-6 for a, b in zip(forces, forces[1:], strict=False)]
    assert all(rising), forces  # the squeeze only grows while the servo pushes
    state = rig.world.state()
    assert state["object"] == "sphere_80" and all(state["tip_contacts"])
    # Stalled short of the goal at its torque limit: the tendon carries the stall torque.
    assert all(rig.position(i) < CLOSED - 200 for i in FINGER_SERVO_IDS)
    assert all(t == pytest.approx(1.9, rel=0.02) for t in state["tendon_torques_nm"])
    assert rig.bus.servo(4).external_torque_nm == pytest.approx(-state["tendon_torques_nm"][0])
    assert tuple(state["forces_n"]) == pytest.approx(rig.board.forces, abs=1e-3)
    assert state["hold"]["holds"] is True  # 60 g in a full-torque grip
    json.dumps(state)  # the control socket sends it as JSON


def test_a_lower_torque_limit_register_stalls_earlier() -> None:
    rig = Rig("sphere_80")
    for sid in FINGER_SERVO_IDS:
        rig.bus.servo(sid).set_register(STS.TORQUE_LIMIT.address, 300)  # 30 %
    rig.goals(CLOSED)
    rig.run(1.2)
    torques = rig.world.state()["tendon_torques_nm"]
    assert all(t == pytest.approx(0.3 * 1.9, rel=0.05) for t in torques)
    assert 5.0 < rig.board.forces[0] < 15.0


def test_removing_the_object_releases_the_fingers() -> None:
    rig = Rig("sphere_80")
    rig.goals(CLOSED)
    rig.run(1.2)
    assert rig.board.forces[0] > 20.0
    assert rig.world.remove_object() == "sphere_80"
    rig.run(0.002)
    assert rig.board.forces == (0.0, 0.0, 0.0)
    rig.run(0.5)
    state = rig.world.state()
    assert state["object"] is None and state["contacts"] == [False] * 3
    assert [rig.position(i) for i in FINGER_SERVO_IDS] == [CLOSED] * 3  # free to close
    assert all(rig.load(i) < 60 for i in FINGER_SERVO_IDS)


def test_a_slipping_object_loses_force_and_falls_out() -> None:
    rig = Rig("sphere_80")
    rig.goals(CLOSED)
    rig.run(1.2)
    held = rig.board.forces[0]
    assert held > 20.0
    for sid in FINGER_SERVO_IDS:  # hold the position reached, as the grasp machine does
        rig.bus.servo(sid).set_goal_register(rig.position(sid))
    rig.run(0.05)
    held = rig.board.forces[0]
    rig.world.slip_object(0.05)  # 50 mm/s: the object shrinks away from the held fingers
    rig.run(0.3)
    assert rig.world.state()["object_info"]["slip_rate_m_s"] == 0.05
    assert rig.board.forces[0] < 0.5 * held
    rig.world.slip_object(0.0)
    rig.run(0.1)
    assert rig.world.state()["object_info"]["effective_radius_m"] == pytest.approx(
        0.04 - 0.05 * 0.3, abs=1e-4)
    rig.world.slip_object(0.5)  # fast: out of the hand in 50 ms
    rig.run(0.2)
    state = rig.world.state()
    assert state["object"] is None and rig.board.forces == (0.0, 0.0, 0.0)
    assert state["object_info"] is None


def test_slip_needs_an_object_and_a_valid_rate() -> None:
    rig = Rig()
    with pytest.raises(ValueError, match="no object"):
        rig.world.slip_object(0.01)
    rig.world.place_object("apple")
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError):
            rig.world.slip_object(bad)


def test_the_physics_is_skipped_once_nothing_changes() -> None:
    rig = Rig("sphere_80")
    rig.run(0.1)
    idle = rig.world.physics_steps
    assert idle <= 3  # one step, one to settle the damping, one to confirm
    rig.goals(CLOSED)
    rig.run(1.5)  # closes, touches, creeps into the stall
    busy = rig.world.physics_steps
    rig.run(0.5)
    assert rig.world.physics_steps - busy <= 5  # held at the stall: nothing to compute
    stats = rig.world.state()["stats"]
    assert stats["steps"] == 2100 and stats["skipped_steps"] == 2100 - stats["physics_steps"]
    rig.world.place_object("sphere_120")  # a command wakes it
    rig.run(0.01)
    assert rig.world.physics_steps > busy + 1


def test_scripted_fingertip_forces_survive_while_the_fingertips_are_free() -> None:
    """sensor_set_forces scripts the board; the world only overrides forces that change."""
    rig = Rig()
    rig.board.set_forces((1.0, 2.0, 3.0))
    rig.goals(rad_to_ticks(0.5))
    rig.run(0.3)
    assert rig.board.forces == (1.0, 2.0, 3.0)


def test_a_finger_without_torque_is_not_back_driven_by_its_springs() -> None:
    rig = Rig()
    rig.goals(rad_to_ticks(2.0))
    rig.run(0.6)
    before = rig.position(4)
    rig.bus.servo(4).set_register(STS.TORQUE_ENABLE.address, 0)
    rig.run(0.3)
    assert rig.position(4) == before  # springs (< 0.1 N m) stay below the gear friction
    assert rig.world.state()["finger_torque_enabled"] == [False, True, True]


def test_a_squeezed_finger_springs_open_when_its_torque_goes_off() -> None:
    rig = Rig("sphere_80")
    rig.goals(CLOSED)
    rig.run(1.2)
    squeezed = rig.position(4), rig.board.forces[0]
    rig.bus.servo(4).set_register(STS.TORQUE_ENABLE.address, 0)
    rig.run(0.5)
    assert rig.position(4) < squeezed[0] - 50  # the object pushes the shaft back
    assert rig.board.forces[0] < 0.5 * squeezed[1]
    tendon = rig.world.state()["tendon_torques_nm"][0]
    assert rig.bus.servo(4).external_torque_nm == pytest.approx(-(tendon - BACKDRIVE_FRICTION_NM))


def test_missing_servos_rest_at_their_zero_and_open_angles() -> None:
    rig = Rig("sphere_80", ids=(1, 4))
    rig.goals(CLOSED, (4,))
    rig.run(1.2)
    state = rig.world.state()
    assert state["forces_n"][0] > 20.0 and state["forces_n"][1:] == [0.0, 0.0]
    assert state["finger_angles_rad"][1:] == [0.0, 0.0]
    assert state["finger_torque_enabled"] == [True, False, False]


def test_control_commands() -> None:
    rig = Rig()
    core = SimCore()
    rig.world.register_commands(core)
    placed = core.command({"cmd": "object_place", "name": "orange", "offset_xy_m": [0.005, 0]})
    assert placed["name"] == "orange" and placed["size_m"] == OBJECTS["orange"].size_m
    rig.run(0.01)
    assert core.command({"cmd": "world_state"})["object"] == "orange"
    assert core.command({"cmd": "object_slip", "rate_m_s": 0.001}) == 0.001
    assert core.command({"cmd": "object_slip", "stop": True}) == 0.0
    state = core.command({"cmd": "world_state", "accel_m_s2": 0.0, "reset_stats": True})
    assert state["hold"]["required_n"] == 0.0 or not state["hold"]["holds"]
    assert core.command({"cmd": "world_state"})["stats"]["steps"] == 0
    assert [o["name"] for o in core.command({"cmd": "object_list"})] == list(OBJECTS)
    assert core.command({"cmd": "object_remove"}) == "orange"
    assert core.command({"cmd": "object_remove"}) is None
    with pytest.raises(KeyError, match="known: sphere_160"):
        core.command({"cmd": "object_place", "name": "anvil"})
    with pytest.raises(ValueError, match="offset_xy_m"):
        core.command({"cmd": "object_place", "name": "apple", "offset_xy_m": [0.0]})


def test_catalogue_table_lists_every_object() -> None:
    lines = catalogue_table().splitlines()
    assert lines[0].split() == ["name", "shape", "size_mm", "mass_kg", "stiffness_N/m",
                                "friction"]
    assert [line.split()[0] for line in lines[1:]] == list(OBJECTS)
    assert lines[1].split() == ["sphere_160", "sphere", "160", "0.150", "8000", "0.60"]


def test_grasp_defaults_match_what_the_physics_and_the_sim_config_assume() -> None:
    """Open = the angle where the tendon goes taut, closing = winding it, closed < the stop."""
    grasp, physics = GraspParams(), HandPhysicsConfig()
    sim = yaml.safe_load((REPO / "config" / "sim.yaml").read_text())
    servos = sim["/**/driver"]["ros__parameters"]["servos"]
    limits = {n: (lo, hi) for n, lo, hi in
              zip(servos["names"], servos["min_angle"], servos["max_angle"], strict=True)}
    for i in range(3):
        assert servos["ids"][servos["names"].index(f"finger_{i + 1}")] == FINGER_SERVO_IDS[i]
        assert grasp.open_angles_rad[i] == physics.servo_open_angle_rad
        assert grasp.closing_signs[i] == physics.tendon_sign
        assert grasp.closed_angles_rad[i] < physics.closed_servo_angle_rad
        lo, hi = limits[f"finger_{i + 1}"]
        assert lo <= grasp.open_angles_rad[i] < grasp.closed_angles_rad[i] <= hi
    for i, sid in enumerate(PALM_SERVO_IDS):
        assert servos["ids"][servos["names"].index(f"palm_{i + 1}")] == sid
    assert sim["/**"]["ros__parameters"]["palm"] == HandWorld(
        SimulatedServoBus(NullLink())).transmission.to_dict()  # type: ignore[arg-type]
