"""Closed loop, no ROS: the grasp machine against the hand physics with a simple servo model.

The rig: physics at 1 kHz; each finger servo follows its goal with a P law (40 1/s) under a
4.7 rad/s speed limit (STS3215 at 7.4 V), does not advance once the tendon torque reaches
its limit, and reports its position in 4096-step ticks and its load as a fraction of 1.9 N m.
The fingertip sensors are sampled at 100 Hz with 0.02 N of noise and reach the machine one
sample late; the machine steps at 100 Hz.  The palm height follows the commanded mode at
once (the kinematics node's presets).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

import pytest

from bricard_hand_driver.grasp import (
    FingerInput,
    GraspCommands,
    GraspController,
    GraspInputs,
    GraspParams,
)
from bricard_hand_driver.sim.hand_physics import (
    HandPhysics,
    HandPhysicsConfig,
    HandPhysicsOutput,
    check_lift_hold_move,
)
from bricard_hand_driver.sim.objects import SimObject, get_object

PALM_L3 = {"closed": 0.110, "half": 0.070, "open": 0.030}  # kinematics node presets [m]
TICK = 2.0 * math.pi / 4096
TORQUE_LIMIT = 1.9


@dataclass
class Rig:
    obj: SimObject | None
    params: GraspParams
    config: HandPhysicsConfig = field(default_factory=HandPhysicsConfig)
    seed: int = 1
    noise_n: float = 0.02

    def __post_init__(self) -> None:
        self.physics = HandPhysics(self.config, self.obj)
        self.ctl = GraspController(self.params)
        start = self.params.open_angles_rad
        self.present = list(start)
        self.goal = list(start)
        self.l3 = PALM_L3["open"]
        self.rng = random.Random(self.seed)
        self.t = 0.0
        self.sample: tuple[float, ...] = (0.0, 0.0, 0.0)
        self.in_flight: tuple[float, ...] | None = None
        self.out: HandPhysicsOutput = self.physics.step(1e-3, tuple(self.present), self.l3)
        self.log: list[tuple[float, GraspCommands, HandPhysicsOutput]] = []

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / 0.01)):
            for _ in range(10):
                for i in range(3):
                    v = max(-4.7, min(4.7, 40.0 * (self.goal[i] - self.present[i])))
                    closing = v * self.config.tendon_sign > 0
                    if closing and self.out.finger_external_torques_nm[i] >= 0.98 * TORQUE_LIMIT:
                        v = 0.0
                    self.present[i] += v * 1e-3
                self.out = self.physics.step(1e-3, tuple(self.present), self.l3)
                self.t += 1e-3
            fresh = self.in_flight is not None
            if self.in_flight is not None:
                self.sample = self.in_flight
            self.in_flight = tuple(
                max(f + self.rng.gauss(0.0, self.noise_n), 0.0)
                for f in self.out.fingertip_forces_n
            )
            fingers = tuple(
                FingerInput(
                    self.sample[i], fresh, round(self.present[i] / TICK) * TICK,
                    self.out.finger_external_torques_nm[i] / TORQUE_LIMIT,
                )
                for i in range(3)
            )
            cmd = self.ctl.step(GraspInputs(fingers, 0.01), self.t)  # type: ignore[arg-type]
            for i, g in enumerate(cmd.finger_goals):
                if g is not None:
                    self.goal[i] = g
            if cmd.palm_mode is not None:
                self.l3 = PALM_L3[cmd.palm_mode]
            self.log.append((self.t, cmd, self.out))

    def states(self) -> list[str]:
        seq: list[str] = []
        for _, cmd, _ in self.log:
            if not seq or seq[-1] != cmd.state:
                seq.append(cmd.state)
        return seq

    def first(self, state: str) -> float:
        return next(t for t, cmd, _ in self.log if cmd.state == state)


def grasp(name: str, seconds: float = 3.5, **changes: object) -> Rig:
    obj = get_object(name)
    rig = Rig(obj, GraspParams(object_size_m=obj.size_m).with_changes(**changes))
    assert rig.ctl.request_grasp(0.0)[0]
    rig.run(seconds)
    return rig


# Objects spanning the catalogue's contact stiffness (300 to 30000 N/m) and all palm modes.
@pytest.mark.parametrize(
    "name", ["plush_toy", "orange", "sphere_80", "sphere_40", "mouse", "plate", "sphere_160"]
)
def test_grasp_settles_on_target_without_overshoot(name: str) -> None:
    rig = grasp(name)
    target = rig.params.target_force_n
    assert rig.states() == ["preshaping", "closing", "squeezing", "holding"]
    peak = max(max(out.fingertip_forces_n) for _, _, out in rig.log)
    assert peak <= 1.15 * target, f"overshoot {100 * (peak / target - 1):.1f} %"
    hold = [out for t, _, out in rig.log if t >= rig.t - 0.5]
    for i in range(3):
        mean = sum(o.fingertip_forces_n[i] for o in hold) / len(hold)
        assert abs(mean - target) <= 0.1 * target, (i, mean)
    assert rig.first("holding") < 2.5


def test_light_object_passes_the_lift_hold_move_rule_heavy_one_needs_more_force() -> None:
    light = grasp("orange")
    samples = [out for t, _, out in light.log if t >= light.t - 0.5]
    assert check_lift_hold_move(samples, get_object("orange")).holds
    heavy = grasp("bottle_large")  # 1.05 kg at 2 N per fingertip: friction too small
    samples = [out for t, _, out in heavy.log if t >= heavy.t - 0.5]
    verdict = check_lift_hold_move(samples, get_object("bottle_large"))
    assert heavy.states()[-1] == "holding"
    assert not verdict.holds and "friction" in verdict.reason
    firm = grasp("bottle_large", target_force_n=12.0, max_force_n=14.0, force_ramp_n_s=10.0)
    samples = [out for t, _, out in firm.log if t >= firm.t - 0.5]
    assert firm.states()[-1] == "holding"
    peak = max(max(out.fingertip_forces_n) for _, _, out in firm.log)
    assert peak <= 1.15 * 12.0
    assert check_lift_hold_move(samples, get_object("bottle_large")).holds

def test_empty_hand_closes_to_the_limit_and_reports_empty() -> None:
    rig = Rig(None, GraspParams())
    rig.ctl.request_grasp(0.0)
    rig.run(4.0)
    assert rig.states() == ["preshaping", "closing", "empty"]
    assert not any(any(out.finger_contact) for _, _, out in rig.log)


def test_slow_slip_resqueezes_and_holds_again() -> None:
    rig = grasp("sphere_80", 2.5)
    rig.physics.start_slip(0.002)  # the object's radius shrinks 2 mm/s
    rig.run(0.6)
    rig.physics.stop_slip()
    rig.run(1.0)
    states = rig.states()
    assert states[-3:] == ["holding", "squeezing", "holding"]
    assert rig.ctl.machine.resqueezes >= 1
    target = rig.ctl.machine.target_n
    assert target > rig.params.target_force_n
    final = rig.log[-1][2].fingertip_forces_n
    assert all(abs(f - target) <= 0.1 * target for f in final)


def test_object_removed_while_holding_is_lost_and_fingers_stop() -> None:
    rig = grasp("sphere_80", 2.5)
    rig.physics.remove_object()
    rig.run(0.5)
    assert rig.states()[-1] == "lost"
    t_lost = rig.first("lost")
    assert t_lost - 2.5 < 0.3
    after = [cmd for t, cmd, _ in rig.log if t > t_lost]
    assert after and not any(cmd.has_goals for cmd in after)


def test_fast_slip_ends_lost() -> None:
    rig = grasp("sphere_80", 2.5)
    rig.physics.start_slip(0.05)
    rig.run(1.0)
    assert "squeezing" in rig.states()[3:]
    assert rig.states()[-1] == "lost"


def test_reversed_servo_direction_grasps_too() -> None:
    config = HandPhysicsConfig(servo_open_angle_rad=3.0, tendon_sign=-1)
    obj = get_object("orange")
    params = GraspParams(
        object_size_m=obj.size_m, open_angles_rad=(3.0, 3.0, 3.0),
        closed_angles_rad=(0.4, 0.4, 0.4),
    )
    rig = Rig(obj, params, config)
    rig.ctl.request_grasp(0.0)
    rig.run(3.0)
    assert rig.states() == ["preshaping", "closing", "squeezing", "holding"]
    final = rig.log[-1][2].fingertip_forces_n
    assert all(abs(f - 2.0) <= 0.2 for f in final)
    goals = [g for _, cmd, _ in rig.log for g in cmd.finger_goals if g is not None]
    assert all(0.4 <= g <= 3.0 for g in goals)
