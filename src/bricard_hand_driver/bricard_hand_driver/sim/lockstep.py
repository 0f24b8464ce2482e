"""The grasp controller against the MuJoCo world on simulated time: no ROS, no ports.

A trial here is the paper's test (place, grasp, lift 0.30 m, hold 3 s, move along x, lower)
with the same pieces the stack runs, stepped together on one simulated clock: the six
simulated servos (``SimulatedServoBus``), the MuJoCo world (``MujocoWorld``), and the pure
grasp controller (``bricard_hand_driver.grasp``) with the simulator's grasp parameters
(``config/sim.yaml``).  Whatever the host's load, the result is the physics' and the
controller's, not the scheduler's: the stack's own runs (``bench/table3.py``) add the
serial links, the nodes and the host's timing on top of it.

What stands in for the stack's wiring, and how it differs:
- the sensor board: every millisecond (the driver's ``sensor_rate``, 1 kHz) a board sample of
  the pad forces of the millisecond before, through the board's RP-C7.6-ST model
  (:class:`~..sensor.fsr_model.FsrModel`: its dead band below ``trigger_n``, hysteresis, ADC
  noise and quantisation) to ADC codes, and back to newtons through the driver's
  :class:`~..sensor.calibration.Calibrator` with the calibration of ``config/sim.yaml``; the
  link's framing and the tare (a zero under 1 mN with the fingers open) are left out;
- the driver's bus cycle: every cycle (``cycle_rate``, 200 Hz) each finger servo's present
  angle, load and status byte, the palm servos' status bytes and the palm height;
- the grasp node: both reach the controller through the node's own
  :class:`~..grasp.input_tracker.InputTracker`, and the controller steps by the node's own
  :class:`~..grasp.step_schedule.StepSchedule`: on a board sample once every fingertip has a
  new one, at most at ``sample_step_rate``, and at once on a force crossing the contact
  threshold; on its timer (``step_rate``) when no sample stepped it for a timer period; only
  while a grasp or a release runs (not in the dormant states); a finger goal goes out only
  when its servo step changes;
- the kinematics node: a palm mode becomes the three palm servo goals through its own
  ``PalmWorkspace`` (its presets, margin and inverse solution);
- finger goals are kept inside the driver's servo limits (the driver refuses one outside).

The clock is a count of 1 ms bus ticks (``t = n * BUS_TICK_S``), and every schedule above
counts ticks, so a period does not drift with the rounding of a sum.

The configuration is the workspace's ``config/sim.yaml`` (``BRICARD_WS`` or the current
directory, as for the stacks).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from bricard_hand_kinematics import PalmTransmission
from bricard_hand_kinematics.config import DEFAULT_PALM
from bricard_hand_kinematics.workspace import PalmWorkspace

from ..feetech.control_table import STS
from ..feetech.units import rad_to_ticks, ticks_to_rad
from ..grasp import GraspController, GraspParams
from ..grasp.input_tracker import InputTracker
from ..grasp.machine import CLOSED_END_STATES, DORMANT_STATES
from ..grasp.step_schedule import SAMPLE_STEP_RATE_HZ, STEP_RATE_HZ, StepSchedule
from ..sensor.calibration import CalibrationConfig, Calibrator
from ..sensor.fsr_model import DEFAULT_FINGERTIPS, Divider, FsrModel
from ..stack.processes import workspace_root
from .mujoco_world import MujocoWorld, ProtocolSpec
from .objects import get_object
from .pty_link import PtyLink
from .servo_bus_sim import SimulatedServoBus

BUS_TICK_S = 0.001  #: the servo bus and the world advance in steps of this
FINGER_IDS = (4, 5, 6)
PALM_IDS = (1, 2, 3)
END_STATES = ("holding", "empty", "lost", "fault", "idle")
PALM_SETTLE_S = 2.0  #: time given to the palm to reach its mode before the object is placed
#: A finger's contact force that a pad would feel as contact (the RP-C7.6-ST triggers at
#: 0.29 N; the default contact threshold): pressed this hard by two fingers, an object the
#: controller calls lost is still in the hand (:attr:`TrialResult.pressed_unfelt`).
UNFELT_CONTACT_N = 0.3
#: The grasp node's own step rates [Hz] (its parameters' defaults; ``config/sim.yaml`` may set
#: them): on fingertip samples at most, and on its timer without samples.
GRASP_NODE_DEFAULTS = {"sample_step_rate": SAMPLE_STEP_RATE_HZ, "step_rate": STEP_RATE_HZ}


@dataclass(frozen=True)
class SimStackConfig:
    """What the lockstep takes from ``config/sim.yaml``: the grasp node's parameters, the
    driver's cycle rate, finger servo limits and fingertip calibration, the kinematics node's
    presets and margin."""

    grasp: dict[str, Any]
    cycle_s: float
    sample_step_s: float
    timer_step_s: float
    finger_limits_rad: tuple[tuple[float, float], ...]
    palm_presets_m: dict[str, float]
    workspace_margin_m: float
    calibration: CalibrationConfig

    @classmethod
    def load(cls, path: Path | None = None) -> SimStackConfig:
        path = path or workspace_root() / "config" / "sim.yaml"
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
        grasp = dict(doc["/**/grasp_controller"]["ros__parameters"])
        grasp["open_angles_rad"] = doc["/**"]["ros__parameters"]["open_angles_rad"]
        driver = doc["/**/driver"]["ros__parameters"]
        servos = driver["servos"]
        limits = tuple((float(servos["min_angle"][servos["ids"].index(sid)]),
                        float(servos["max_angle"][servos["ids"].index(sid)]))
                       for sid in FINGER_IDS)
        kinematics = doc["/**/kinematics"]["ros__parameters"]
        node = GRASP_NODE_DEFAULTS | {k: grasp.pop(k) for k in GRASP_NODE_DEFAULTS
                                      if k in grasp}
        return cls(grasp, 1.0 / float(driver["cycle_rate"]),
                   1.0 / float(node["sample_step_rate"]), 1.0 / float(node["step_rate"]), limits,
                   {k: float(v) for k, v in kinematics["presets"].items()},
                   float(kinematics["workspace_margin"]),
                   CalibrationConfig.from_parameters({"sensor": driver["sensor"]}))


@dataclass
class TrialResult:
    """One trial: how the grasp ended and what the protocol saw."""

    obj: str
    palm_mode: str
    grasp_state: str
    reason: str
    held: bool
    protocol: dict[str, Any] = field(default_factory=dict)
    states: list[tuple[float, str]] = field(default_factory=list)
    forces_at_hold_n: tuple[float, ...] = (0.0, 0.0, 0.0)
    #: each finger's contact force on the object when the grasp ended [N], wherever on the
    #: finger it presses (the pads feel only what presses their sensing cap)
    contact_forces_n: tuple[float, ...] = (0.0, 0.0, 0.0)
    sim_time_s: float = 0.0
    snapshot: dict[str, Any] | None = None  #: the world during the hold (for a picture)

    @property
    def pressed_unfelt(self) -> bool:
        """The grasp ended ``lost`` with fingers still pressing the object where their pads
        do not feel it (off the sensing cap): lost to the controller, not to the physics."""
        return self.grasp_state == "lost" and sum(
            f >= UNFELT_CONTACT_N for f in self.contact_forces_n) >= 2

    @property
    def why(self) -> str:
        ended = "" if self.grasp_state == "holding" else (
            f"; grasp ended {self.grasp_state}: {self.reason}")
        if self.pressed_unfelt:
            ended += (" (the fingers still press it off their pads: "
                      + "/".join(f"{f:.2f}" for f in self.contact_forces_n) + " N)")
        if self.grasp_state not in CLOSED_END_STATES:
            return f"grasp ended {self.grasp_state}: {self.reason}"
        p = self.protocol
        if not p.get("done"):
            return "protocol did not finish" + ended
        if p["dropped"]:
            return (f"dropped during {p['dropped_phase']} (after {p['dropped_at_s']:.1f} s)"
                    + ended)
        return (f"held through the protocol (largest shift {1000 * p['max_shift_m']:.1f} mm)"
                + ended)


class _PadForces:
    """Stands in for the sensor board's input: keeps the pad forces the world hands it."""

    def __init__(self) -> None:
        self.forces: tuple[float, ...] = (0.0, 0.0, 0.0)

    def set_forces(self, forces: Sequence[float]) -> None:
        self.forces = tuple(float(f) for f in forces)


class _FingertipReadings:
    """Pad forces [N] as the driver reads them: the board's FSR model per fingertip (seeded
    as the simulated board seeds its own), then the driver's calibration."""

    def __init__(self, calibration: CalibrationConfig, seed: int) -> None:
        seeds = np.random.SeedSequence(seed).spawn(len(DEFAULT_FINGERTIPS))
        divider = Divider()
        self.models = [FsrModel(params, divider, np.random.default_rng(s))
                       for params, s in zip(DEFAULT_FINGERTIPS, seeds, strict=True)]
        self.calibrator = Calibrator(calibration)

    def read(self, t_s: float, forces: Sequence[float]) -> tuple[float, ...]:
        codes = [model.adc(f) for model, f in zip(self.models, forces, strict=True)]
        return self.calibrator.process(t_s, codes).forces_n


def _ticks(seconds: float) -> int:
    return max(1, round(seconds / BUS_TICK_S))


class LockstepHand:
    """Servos, world and grasp controller on one simulated clock."""

    def __init__(self, params: GraspParams, config: SimStackConfig, *, seed: int = 1) -> None:
        self.bus = SimulatedServoBus(PtyLink(Path("/nonexistent/servo"), 1_000_000))
        for servo in self.bus.servo_list:
            servo.set_register(STS.TORQUE_ENABLE.address, 1)
        self.pads = _PadForces()
        self.world = MujocoWorld(self.bus, self.pads)
        transmission = PalmTransmission.from_dict(DEFAULT_PALM)
        self.workspace = PalmWorkspace(transmission.palm, transmission, config.palm_presets_m,
                                       config.workspace_margin_m)
        self.params = params
        self.config = config
        self.controller = GraspController(params)
        self.readings = _FingertipReadings(config.calibration, seed)
        self.inputs = InputTracker()
        self.tick = 0
        self._cycle_ticks = _ticks(config.cycle_s)
        self._sample_step_ticks = _ticks(config.sample_step_s)
        self._timer_ticks = _ticks(config.timer_step_s)
        # the grasp node's stepping rules, on whole ticks
        self.schedule = StepSchedule(self._sample_step_ticks, self._timer_ticks, rad_to_ticks,
                                     len(FINGER_IDS))
        self._listening = False  # as the grasp node: readings and steps only while active
        self._sampled_forces = (0.0, 0.0, 0.0)
        self.states: list[tuple[float, str]] = []
        self.last_reason = ""
        #: called after every tick with the hand (a recorder, e.g. ``trial_trace.TrialTrace``)
        self.observer: Callable[[LockstepHand], None] | None = None
        self.set_palm(params.resolved_palm_mode())

    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self.tick * BUS_TICK_S

    def set_palm(self, mode: str) -> None:
        """The palm servo goals of a preset, as the kinematics node computes them."""
        for sid, angle in zip(PALM_IDS, self.workspace.servo_targets_for_mode(mode), strict=True):
            self.bus.servo(sid).set_goal_register(rad_to_ticks(float(angle)))

    def request_grasp(self) -> tuple[bool, str]:
        """A grasp request, as the node takes it: every reading forgotten, then listening."""
        self._listen()
        return self.controller.request_grasp(self.t)

    def advance(self, seconds: float) -> None:
        """Step the servos and the world by ``seconds``; readings and controller steps on
        their own schedules."""
        for _ in range(_ticks(seconds)):
            self.tick += 1
            t = self.t
            self.bus.tick(t)
            self.world.step(t)
            if self._listening:
                self._board_sample(t)
                if self.tick % self._cycle_ticks == 0:
                    self._bus_cycle(t)
                if (self._listening and self.tick % self._timer_ticks == 0
                        and self.schedule.timer_steps(self.tick)):
                    self._step()
            self._sampled_forces = self.pads.forces
            if self.observer is not None:
                self.observer(self)

    def _listen(self) -> None:
        if self._listening:
            return
        self._listening = True
        self.inputs.forget(errors=True)  # attached: the error bits come with every cycle
        self.controller.forget_readings()
        self.schedule.forget()

    def _board_sample(self, t: float) -> None:
        forces = self.readings.read(t, self._sampled_forces)
        touch = self.inputs.add_forces([(i, f, t) for i, f in enumerate(forces)], t,
                                       self.controller.machine.params.contact_threshold_n)
        if self.schedule.sample_steps(self.tick, complete=self.inputs.sample_complete,
                                      touch=touch, state=self.controller.state):
            self._step()

    def _bus_cycle(self, t: float) -> None:
        fingers = {}
        for i, sid in enumerate(FINGER_IDS):
            servo = self.bus.servo(sid)
            stall = servo.model.stall_torque_nm
            load = servo.motor_torque_nm / stall if stall else 0.0
            fingers[i] = (ticks_to_rad(servo.present_position), abs(load))
            self.inputs.set_error_bits(i, servo.status_byte)
        for p, sid in enumerate(PALM_IDS):
            self.inputs.set_palm_error_bits(p, self.bus.servo(sid).status_byte)
        self.inputs.add_joints(t, fingers, t)
        self.inputs.set_palm_height(self.world.palm_shape()[2])

    def _step(self) -> None:
        cmd = self.controller.step(self.inputs.take_inputs(self.t), self.t)
        if not self.states or self.states[-1][1] != cmd.state:
            self.states.append((self.t, cmd.state))
        for i, goal in self.schedule.stepped(self.tick, cmd.state, cmd.finger_goals):
            low, high = self.config.finger_limits_rad[i]
            self.bus.servo(FINGER_IDS[i]).set_goal_register(rad_to_ticks(min(max(goal, low),
                                                                              high)))
        if cmd.palm_mode is not None:
            self.set_palm(cmd.palm_mode)
        if cmd.reason:
            self.last_reason = cmd.reason
        if cmd.state in DORMANT_STATES:
            self._listening = False

    @property
    def state(self) -> str:
        return self.states[-1][1] if self.states else "idle"

    def run_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Advance in 50 ms steps until ``done()`` or ``timeout_s`` of simulated time."""
        end = self.t + timeout_s
        while self.t < end:
            self.advance(0.05)
            if done():
                return True
        return False


def run_trial(obj: str, palm_mode: str = "auto", *, object_size_known: bool = True,
              seed: int = 1, changes: dict[str, Any] | None = None, hold_s: float = 3.0,
              grasp_timeout_s: float = 20.0, snapshot: bool = False,
              config: SimStackConfig | None = None,
              observer: Callable[[LockstepHand], None] | None = None) -> TrialResult:
    """Place ``obj``, set the palm, grasp, and run the paper's protocol once the fingers
    have closed (the grasp ended ``holding``, ``empty`` or ``lost``: the fingers stay where
    they are); the trial succeeds when the object is never dropped.

    ``palm_mode`` and the object's size are the grasp parameters a caller sets; with
    ``object_size_known`` False the size is left unknown (0), as a new user leaves it.
    ``observer`` is called after every tick from the object's placing on.
    """
    body = get_object(obj)
    config = config or SimStackConfig.load()
    values = config.grasp | {"palm_mode": palm_mode,
                             "object_size": body.size_m if object_size_known else 0.0}
    params = GraspParams.from_ros_parameters(values).with_changes(**(changes or {}))
    hand = LockstepHand(params, config, seed=seed)
    hand.advance(PALM_SETTLE_S)  # the palm reaches its mode
    hand.world.place_object(body)
    hand.observer = observer
    hand.advance(0.5)
    reply = hand.request_grasp()
    if not reply[0]:
        raise RuntimeError(f"grasp refused: {reply[1]}")
    start = len(hand.states)
    hand.run_until(lambda: len(hand.states) > start + 1 and hand.state in END_STATES,
                   grasp_timeout_s)
    result = TrialResult(obj, params.resolved_palm_mode(), hand.state, hand.last_reason,
                         held=False,
                         contact_forces_n=tuple(hand.world.contact_forces()[0]))
    # The paper lifts the hand once the fingers have closed, and only the physics says whether
    # the object comes along: the protocol runs after any end with the fingers closed.
    if hand.state in CLOSED_END_STATES:
        result.forces_at_hold_n = hand.pads.forces
        spec = ProtocolSpec(hold_s=hold_s)
        hand.world.start_protocol(spec)
        in_hold = lambda: hand.world.protocol_state()["phase"] == "hold"  # noqa: E731
        if snapshot and hand.run_until(in_hold, spec.lift_s + 1.0):
            hand.advance(min(1.0, 0.5 * hold_s))
            result.snapshot = hand.world.snapshot()
        hand.run_until(lambda: hand.world.protocol_state()["done"], 60.0)
        result.protocol = hand.world.protocol_state()
        result.held = bool(result.protocol["done"] and not result.protocol["dropped"])
    result.states = list(hand.states)
    result.sim_time_s = hand.t
    return result
