"""Closed loop, no ROS: the grasp machine against the hand physics, on two rigs.

``Rig``, the simple one: physics at 1 kHz; each finger servo follows its goal with a P law
(40 1/s) under a 4.7 rad/s speed limit (STS3215 at 7.4 V), does not advance once the tendon
torque reaches its limit, and reports its position in 4096-step ticks and its load as a
fraction of 1.9 N m.  The fingertip sensors are sampled at 100 Hz with 0.02 N of noise and
reach the machine one sample late; the machine steps at 100 Hz.  The palm height follows the
commanded mode at once (the kinematics node's presets).

``StackRig`` (below) has the real stack's timing: the simulator's servo motion model, the
500 Hz board and the driver's 200 Hz cycle, and late, jittery delivery of the readings.
The first force loop passed on ``Rig`` and failed on the stack; ``StackRig`` catches that.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field, replace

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


# -- the real stack's timing -------------------------------------------------------------------
class StackRig:
    """The closed loop with the timing of the real stack (driver, sensor board, simulator).

    What :class:`Rig` leaves out, and what made the first force loop fail on the real stack:

    - the finger servos are the simulator's own :class:`SimulatedServo` motion model (speed,
      acceleration and torque-speed limits; it brakes at 30 rad/s^2, so it runs past a goal
      that stops suddenly), fed the tendon load;
    - the sensor board samples at 500 Hz with 0.02 N of noise; the driver's 200 Hz cycle
      low-passes the samples (first order, ``filter_hz``) and hands on the latest, together
      with the servo positions and loads read in the same cycle;
    - every cycle's readings reach the machine ``latency`` later: a floor plus an
      exponential tail (a loaded 2-core machine), in order; the machine steps on each and on
      a 100 Hz timer; goals reach the servo ``goal_latency_s`` after the step.
    """

    def __init__(
        self,
        obj: SimObject | None,
        params: GraspParams,
        *,
        seed: int = 1,
        cycle_hz: float = 200.0,
        filter_hz: float = 100.0,
        latency_s: tuple[float, float] = (0.004, 0.01),
        goal_latency_s: float = 0.002,
        noise_n: float = 0.02,
        config: HandPhysicsConfig | None = None,
    ) -> None:
        from bricard_hand_driver.sim.servo_bus_sim import SimulatedServo

        self.config = config or HandPhysicsConfig()
        self.physics = HandPhysics(self.config, obj)
        self.obj = obj
        self.params = params
        self.ctl = GraspController(params)
        self.rng = random.Random(seed)
        self.servos = []
        for i in range(3):
            servo = SimulatedServo(4 + i, position=2048 + params.open_angles_rad[i] / TICK)
            servo.set_register(40, 1)  # torque on
            self.servos.append(servo)
        self.cycle_s = 1.0 / cycle_hz
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * filter_hz / 500.0) if filter_hz else 1.0
        self.latency_s = latency_s
        self.goal_latency_s = goal_latency_s
        self.noise_n = noise_n
        self.l3 = PALM_L3["open"]
        self.t = 0.0
        self.filtered = [0.0, 0.0, 0.0]
        self.out = self.physics.step(1e-3, self.angles(), self.l3)
        self.inbox: list[tuple[float, GraspInputs | None]] = []  # (delivery time, inputs)
        self.goal_box: list[tuple[float, int, float]] = []
        self.next_cycle = self.next_timer = 0.0
        self.last_delivery = 0.0
        self.log: list[tuple[float, GraspCommands, HandPhysicsOutput]] = []
        self.goal_log: list[tuple[float, int, float]] = []  # (time on the bus, finger, angle)
        self.true_log: list[tuple[float, tuple[float, float, float]]] = []

    def angles(self) -> tuple[float, float, float]:
        return tuple((s.actual - 2048.0) * TICK for s in self.servos)  # type: ignore[return-value]

    def _deliver(self, inputs: GraspInputs | None, now: float) -> None:
        cmd = self.ctl.step(inputs, now) if inputs is not None else None
        if cmd is None:
            return
        for i, g in enumerate(cmd.finger_goals):
            if g is not None:
                self.goal_box.append((now + self.goal_latency_s, i, g))
        if cmd.palm_mode is not None:
            self.l3 = PALM_L3[cmd.palm_mode]
        self.log.append((now, cmd, self.out))

    def run(self, seconds: float) -> None:
        end = self.t + seconds
        last_inputs: GraspInputs | None = None
        last_arrival = self.t
        while self.t < end - 1e-9:
            self.t += 1e-3
            t = self.t
            for servo in self.servos:
                servo.step(t)
            self.out = self.physics.step(1e-3, self.angles(), self.l3)
            for i, servo in enumerate(self.servos):
                shaft = -self.config.tendon_sign * self.out.finger_external_torques_nm[i]
                if shaft != servo.external_torque_nm:
                    servo.external_torque_nm = shaft
                    servo.mark_dirty()
            self.true_log.append((t, self.out.fingertip_forces_n))
            if round(t * 1000) % 2 == 0:  # a 500 Hz sensor sample, low-passed by the driver
                for i, f in enumerate(self.out.fingertip_forces_n):
                    noisy = max(f + self.rng.gauss(0.0, self.noise_n), 0.0)
                    self.filtered[i] += self.alpha * (noisy - self.filtered[i])
            if t >= self.next_cycle:
                self.next_cycle += self.cycle_s
                fingers = tuple(
                    FingerInput(
                        self.filtered[i], True, self.servos[i].present_position * TICK
                        - 2048 * TICK, abs(self.servos[i].motor_torque_nm) / TORQUE_LIMIT,
                        angle_fresh=True,
                    )
                    for i in range(3)
                )
                lo, tail = self.latency_s
                at = max(t + lo + self.rng.expovariate(1.0 / tail), self.last_delivery)
                self.last_delivery = at
                self.inbox.append((at, GraspInputs(fingers, 0.0)))  # type: ignore[arg-type]
            while self.inbox and self.inbox[0][0] <= t:
                _, inputs = self.inbox.pop(0)
                self._deliver(inputs, t)
                last_inputs, last_arrival = inputs, t
            if t >= self.next_timer:  # the node's 100 Hz timer: nothing fresh
                self.next_timer += 0.01
                if last_inputs is not None:
                    stale = GraspInputs(
                        tuple(replace(x, force_fresh=False, angle_fresh=False)
                              for x in last_inputs.fingers),  # type: ignore[arg-type]
                        0.0, t - last_arrival,
                    )
                    self._deliver(stale, t)
            while self.goal_box and self.goal_box[0][0] <= t:
                _, i, g = self.goal_box.pop(0)
                self.servos[i].set_goal_register(2048 + round(g / TICK))
                self.goal_log.append((t, i, g))

    def states(self) -> list[str]:
        seq: list[str] = []
        for _, cmd, _ in self.log:
            if not seq or seq[-1] != cmd.state:
                seq.append(cmd.state)
        return seq

    def first(self, state: str) -> float:
        return next(t for t, cmd, _ in self.log if cmd.state == state)

    def peak(self) -> float:
        return max(max(f) for _, f in self.true_log)

    def final(self, window_s: float = 0.5) -> list[float]:
        tail = [f for t, f in self.true_log if t >= self.t - window_s]
        return [sum(f[i] for f in tail) / len(tail) for i in range(3)]


def stack_grasp(name: str, seconds: float, **kwargs: object) -> StackRig:
    obj = get_object(name)
    rig = StackRig(obj, GraspParams(object_size_m=obj.size_m), **kwargs)  # type: ignore[arg-type]
    assert rig.ctl.request_grasp(0.0)[0]
    rig.run(seconds)
    return rig


# What failed on the real stack: sphere_80 in the half palm (stiff contact, ~35 N/rad), a
# plush toy (soft, ~4 N/rad) and a plate (the stiffest pad contact), with the readings of a
# loaded host: 5 ms floor plus a 15 ms mean exponential tail (p99 about 75 ms, as measured
# in grasp_node on the shared 2-core machine).
@pytest.mark.parametrize("name", ["sphere_80", "plush_toy", "plate"])
def test_stack_timing_grasp_holds_on_target_without_overshoot(name: str) -> None:
    rig = stack_grasp(name, 5.0, latency_s=(0.005, 0.015))
    target = rig.params.target_force_n
    assert rig.states() == ["preshaping", "closing", "squeezing", "holding"], rig.states()
    assert rig.peak() <= 1.15 * target, f"overshoot {100 * (rig.peak() / target - 1):.1f} %"
    assert all(abs(f - target) <= 0.05 * target for f in rig.final()), rig.final()
    assert all(f.mode.value != "ceiling" for f in rig.ctl.machine.fingers)


def test_stack_timing_the_same_grasp_at_100_and_200_hz() -> None:
    # gains in physical units: the driver's cycle rate changes how often, not how fast
    rigs = {hz: stack_grasp("sphere_80", 4.0, cycle_hz=hz, latency_s=(0.004, 0.004))
            for hz in (100.0, 200.0)}
    for rig in rigs.values():
        assert rig.states()[-1] == "holding"
        assert rig.peak() <= 1.15 * rig.params.target_force_n
    squeeze = {hz: rig.first("holding") - rig.first("squeezing") for hz, rig in rigs.items()}
    assert squeeze[200.0] == pytest.approx(squeeze[100.0], rel=0.35), squeeze


def test_stack_timing_contact_overshoot_is_bounded_by_the_goal_lead() -> None:
    # very late readings (10 ms floor, 40 ms mean tail: p99 about 200 ms): the closing ramp
    # waits for them, so the blind advance past the contact is the goal lead at most
    rig = stack_grasp("plate", 5.0, latency_s=(0.01, 0.04))
    assert "squeezing" in rig.states()
    assert rig.peak() <= 1.15 * rig.params.target_force_n
