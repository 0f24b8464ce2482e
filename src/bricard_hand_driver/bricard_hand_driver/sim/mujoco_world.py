"""The MuJoCo world inside ``hardware_sim --physics mujoco``: the hand, an object, a support.

:class:`MujocoWorld` is a :class:`~.core.World` like the planar :class:`~.hand_world.HandWorld`
and replaces it behind the same servo bus and sensor board, which stay byte-exact.  It runs
on a thread of its own (a step costs hundreds of microseconds; on the simulator's loop thread
it delayed every servo reply), which wakes every ``WAKE_S`` and catches the model up to the
clock in control ticks of ``SERVO_SUBSTEPS`` physics steps (2 ms each).  Each tick it

1. asks each simulated servo for its motor torque (:meth:`.SimulatedServo.drive_shaft`: the
   goal, speed and acceleration registers, its position loop, its torque limit) given the
   shaft's angle and speed in the model, and applies it to the shaft's ``motor``;
2. steps the model ``SERVO_SUBSTEPS`` steps with those torques held (a host that
   stalled the thread for more than ``MAX_CATCH_UP_STEPS`` steps loses that simulated time
   instead of racing to catch up; ``dropped_time_s`` counts it): the palm servos' cables
   move the Bricard linkage, the finger servos wind the tendons, the fingers wrap around
   the object, the object rests on its support or hangs in the grasp;
3. hands the pad contact forces (the ``touch`` sensors) to the sensor board, which turns
   them into ADC counts through its FSR model.

Present position, speed and load therefore come from the model's shafts.  While nothing
moves (every speed under ``REST_SPEED`` and the servos' torques unchanged, no mocap motion)
the step is skipped: the state is a static equilibrium and stepping would reproduce it.

**The arm.** The hand's base is a mocap body; :class:`HandMotion` moves it.  Placing an
object puts it on its support right under the hand, at the grasp position for the present
palm: the finger bases ``APPROACH_STANDOFF_M`` above the object's top when it fits between
the open fingers (never with a fingertip in the table), otherwise the open fingertips that
far above it.  Until a finger touches the object, the arm keeps the hand at that position as
the palm changes shape (a palm closing lowers the finger bases by up to 40 mm) and as the
closing fingers' tips rise (the hand follows them down, so they close low around the
object).  ``protocol_start`` then runs the paper's
protocol: lift 0.30 m, hold 3 s, move along x, lower; the object counts as dropped as soon
as it has moved more than ``DROP_DISTANCE_M`` out of the hand since the lift began: away from
the palm or sideways, in the hand's frame.  Drawn deeper into the hand, towards the palm,
it is still held (the palm stops it).

Thread-safety: the stepping thread holds :attr:`MujocoWorld.lock` while it steps, and the
control commands take it on the simulator's loop thread; the servo bus reads the servos'
registers there between ticks (each value is written whole).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any, NamedTuple

import mujoco
import numpy as np

from .core import SimCore
from .hand_physics import G
from .hand_world import (
    FINGER_SERVO_IDS,
    PALM_SERVO_IDS,
    ForceSink,
    object_commands,
    object_info,
)
from .mjcf import (
    N_DIRS,
    HandModel,
    HandSpec,
    SceneOptions,
    build_model,
    default_spec,
    parameters_in_error,
    resting_height,
)
from .objects import SimObject, get_object
from .protocol import ProtocolSpec
from .servo_bus_sim import SimulatedServoBus

__all__ = ["GeometryError", "HandMotion", "MujocoWorld", "ProtocolSpec"]

_RAD_PER_TICK = 2.0 * math.pi / 4096.0
_CENTRE = 2048.0
#: The world's thread wakes this often and steps the model up to the clock; a batch of more
#: than MAX_CATCH_UP_STEPS steps (the host stalled the thread) drops simulated time instead.
WAKE_S = 0.002
MAX_CATCH_UP_STEPS = 25
REST_SPEED = 2e-4  # [rad/s or m/s]: below this everywhere, a step changes nothing
APPROACH_STANDOFF_M = 0.010
FIT_CLEARANCE_M = 0.004  # the open fingers must clear the object by this to close around it
TABLE_CLEARANCE_M = 0.005  # the open fingertips stay this far above the table
DROP_DISTANCE_M = 0.030
_FORCE_EPS_N = 1e-3
_ARM_SPEED_M_S = 0.15  # the arm's speed while it keeps the hand at the grasp position
#: The servo models, the pads and the arm run once per this many physics steps (the model's
#: timestep is 2 ms, SceneOptions.timestep_s: a 500 Hz control tick).  More substeps would
#: hold the servos' torques over several steps; the six servo models in Python cost about
#: what MuJoCo's step does, so they run at the step's rate and no faster.
SERVO_SUBSTEPS = 1
#: Contacts and the arm's target are looked at every this many control ticks (10 ms), not
#: every tick: a contact query costs about a tick's Python time, and nothing they feed is
#: faster.
CHECK_EVERY_STEPS = 5
SWITCH_INTERVAL_S = 0.0002  # the GIL hand-over between the world's and the loop's threads


class HandContact(NamedTuple):
    """One contact between a finger and the object, in the hand base's frame."""

    finger: int  #: 0-2
    part: str  #: the finger's geom: ``base``, ``middle``, ``tip`` or ``pad``
    position_m: tuple[float, float, float]
    normal: tuple[float, float, float]  #: unit, from the finger into the object
    force_n: float  #: the normal force

    @property
    def lift_deg(self) -> float:
        """How steeply the finger pushes the object towards the palm, in degrees above the
        hand's horizontal plane (negative: out of the hand)."""
        return math.degrees(math.asin(max(-1.0, min(1.0, -self.normal[2]))))


class GeometryError(ValueError):
    """MuJoCo refused to compile the generated model; names the geometry parameters."""

    def __init__(self, message: str, parameters: Sequence[str]) -> None:
        self.mujoco_message = message
        self.parameters = list(parameters)
        blame = (f"; check the geometry parameter(s) {', '.join(self.parameters)}"
                 if self.parameters else "")
        super().__init__(f"MuJoCo cannot compile the hand model: {message.strip()}{blame}")


def compile_model(model: HandModel) -> mujoco.MjModel:
    """``mujoco.MjModel`` of ``model``; a refusal becomes a :class:`GeometryError`."""
    try:
        return mujoco.MjModel.from_xml_string(model.xml)
    except ValueError as exc:
        raise GeometryError(str(exc), parameters_in_error(str(exc), model.sources)) from None


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class HandMotion:
    """Where the arm puts the hand's base: a queue of minimum-jerk segments (pure)."""

    def __init__(self, start: Sequence[float]) -> None:
        self.position = np.array(start, dtype=float)
        self._segments: list[tuple[str, float, np.ndarray]] = []
        self._seg_start = 0.0
        self._seg_from = self.position.copy()
        self.phase = "idle"

    @property
    def busy(self) -> bool:
        return bool(self._segments)

    def run(self, segments: Sequence[tuple[str, float, Sequence[float]]], now: float) -> None:
        self._segments = [(p, float(t), np.array(d, dtype=float)) for p, t, d in segments]
        self._seg_start, self._seg_from = now, self.position.copy()
        self.phase = self._segments[0][0] if self._segments else "idle"

    def stop(self) -> None:
        self._segments = []
        self.phase = "idle"

    def pause(self, seconds: float) -> None:
        """Move the running segment's start ``seconds`` later: simulated time the world
        dropped does not pass for the arm, which would otherwise jump ahead in one step."""
        self._seg_start += seconds

    def update(self, now: float) -> bool:
        """Advance to ``now``; returns whether the base moves."""
        moved = False
        while self._segments:
            phase, duration, delta = self._segments[0]
            s = (now - self._seg_start) / duration if duration > 0 else 1.0
            self.position = self._seg_from + delta * _min_jerk(s)
            self.phase = phase
            moved = moved or bool(delta.any())
            if s < 1.0:
                break
            # The next segment starts where and when this one ended (not at this update).
            self._segments.pop(0)
            self._seg_start += duration
            self._seg_from = self.position.copy()
            self.phase = self._segments[0][0] if self._segments else "done"
        return moved


class MujocoWorld:
    """The MuJoCo hand between the simulated servos and the sensor board."""

    def __init__(
        self,
        servo_bus: SimulatedServoBus,
        board: ForceSink | None = None,
        *,
        obj: SimObject | None = None,
        spec: HandSpec | None = None,
        scene: SceneOptions | None = None,
        palm_ids: Sequence[int] = PALM_SERVO_IDS,
        finger_ids: Sequence[int] = FINGER_SERVO_IDS,
    ) -> None:
        if len(palm_ids) != 3 or len(finger_ids) != 3:
            raise ValueError("MujocoWorld needs three palm and three finger servo IDs")
        self.servo_bus = servo_bus
        self.board = board
        self.spec = spec or default_spec()
        self.scene = scene or SceneOptions()
        self.servo_ids = tuple(int(i) for i in palm_ids) + tuple(int(i) for i in finger_ids)
        self.protocol_spec = ProtocolSpec()
        self.motion = HandMotion((0.0, 0.0, self.scene.hand_height_m))
        self.now = 0.0
        self._clock: float | None = None  # simulated time, following the wall clock
        self._forces_sent = (0.0, 0.0, 0.0)
        self._torques = [0.0] * 6
        self._wake = True
        self._slip_rate = 0.0
        self._touched = False
        self._protocol: dict[str, Any] | None = None
        self._after_count = 0
        self._arm_target: float | None = None
        self.lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.reset_stats()
        for sid in self.servo_ids:
            servo = servo_bus.servos.get(sid)
            if servo is not None:
                servo.attach_shaft(servo.actual)
        self._load(obj, keep_state=False)

    # -- the model --------------------------------------------------------------------------------
    @property
    def obj(self) -> SimObject | None:
        return self.hand_model.obj

    def _load(self, obj: SimObject | None, keep_state: bool) -> None:
        """(Re)build the model with ``obj``; the hand keeps its state when ``keep_state``."""
        hand_model = build_model(self.spec, obj, self.scene)
        model = compile_model(hand_model)
        data = mujoco.MjData(model)
        old = (self.model, self.data) if keep_state else None
        self.hand_model, self.model, self.data = hand_model, model, data
        jid = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)  # noqa: E731
        names = [f"palm_{i + 1}" for i in range(3)] + [f"finger_{k + 1}" for k in range(3)]
        self._shaft_qpos = [int(model.jnt_qposadr[jid(f"{n}_shaft")]) for n in names]
        self._shaft_dof = [int(model.jnt_dofadr[jid(f"{n}_shaft")]) for n in names]
        self._actuator = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n)
                          for n in names]
        self._touch_adr = [int(model.sensor_adr[mujoco.mj_name2id(
            model, mujoco.mjtObj.mjOBJ_SENSOR, f"finger_{k}_pad_force")]) for k in (1, 2, 3)]
        body = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)  # noqa: E731
        self._hand_mocap = int(model.body_mocapid[body("arm")])
        self._base_body = body("palm_base")
        base_joint = jid("palm_base_free")
        self._base_qadr = int(model.jnt_qposadr[base_joint])
        self._base_dadr = int(model.jnt_dofadr[base_joint])
        self._support_mocap = int(model.body_mocapid[body("support")])
        self._object_body = body("object") if obj is not None else -1
        # Per geom: the finger (0-2) whose phalanx or pad it is, -1 for any other geom; and
        # whether it is the object's.  Contacts are then classified with numpy, not a loop.
        finger_of_body = np.full(model.nbody, -1, dtype=np.int64)
        for b in range(model.nbody):
            bname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or ""
            if bname.startswith("finger_") and not bname.endswith("_servo"):
                finger_of_body[b] = int(bname.split("_")[1]) - 1
        self._geom_finger = finger_of_body[model.geom_bodyid]
        self._geom_is_object = model.geom_bodyid == self._object_body
        self._palm_joint = {n: int(model.jnt_qposadr[jid(n)]) for n in (
            [f"palm_m{i}_slide" for i in (1, 2, 3)] + [f"palm_n{j}_radial" for j in (1, 2, 3)]
            + [f"palm_n{j}_axial" for j in (1, 2, 3)])}
        self._finger_joint_qpos = [[int(model.jnt_qposadr[jid(f"finger_{k}_joint_{p}")])
                                    for p in (1, 2, 3)] for k in (1, 2, 3)]
        if old is not None:
            self._copy_hand_state(*old)
        else:
            self._pose_from_servos()
        data.mocap_pos[self._hand_mocap] = self.motion.position
        data.mocap_quat[self._hand_mocap] = (0.0, 1.0, 0.0, 0.0)
        if old is None:
            self._base_to_arm()
        if obj is not None:
            self._fit = self._fit_constants()
            self._place_support()
        mujoco.mj_forward(model, data)
        self._touched = False
        self._arm_target = None
        self._wake = True

    def _base_to_arm(self) -> None:
        """Put the hand's base where the arm holds it, at rest."""
        data = self.data
        data.qpos[self._base_qadr:self._base_qadr + 3] = self.motion.position
        data.qpos[self._base_qadr + 3:self._base_qadr + 7] = (0.0, 1.0, 0.0, 0.0)
        data.qvel[self._base_dadr:self._base_dadr + 6] = 0.0

    def _copy_hand_state(self, old_model: mujoco.MjModel, old_data: mujoco.MjData) -> None:
        """Joint by joint, the hand of the old model into the new one (same names)."""
        model, data = self.model, self.data
        for j in range(model.njnt):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            if not name or name == "object_free":
                continue
            k = mujoco.mj_name2id(old_model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if k < 0:
                continue
            n_q = {0: 7, 1: 4}.get(int(model.jnt_type[j]), 1)
            n_v = {0: 6, 1: 3}.get(int(model.jnt_type[j]), 1)
            qa, qb = int(model.jnt_qposadr[j]), int(old_model.jnt_qposadr[k])
            va, vb = int(model.jnt_dofadr[j]), int(old_model.jnt_dofadr[k])
            data.qpos[qa:qa + n_q] = old_data.qpos[qb:qb + n_q]
            data.qvel[va:va + n_v] = old_data.qvel[vb:vb + n_v]

    def _pose_from_servos(self) -> None:
        """Shafts at the servos' angles, the palm where those angles put it, fingers open."""
        data, hm = self.data, self.hand_model
        angles = []
        for n, sid in enumerate(self.servo_ids):
            servo = self.servo_bus.servos.get(sid)
            a = 0.0 if servo is None else (servo.actual - _CENTRE) * _RAD_PER_TICK
            angles.append(a)
            data.qpos[self._shaft_qpos[n]] = a
        from bricard_hand_kinematics import PalmTransmission

        transmission = PalmTransmission.from_dict(self.spec.palm)
        clamped = [min(max(a, s.min_angle), s.max_angle)
                   for a, s in zip(angles[:3], transmission.servos, strict=True)]
        l1, _ = transmission.l1_from_servo_angles(clamped)
        palm = transmission.palm
        lo, hi = palm.l1_range
        l1 = min(max(l1, lo + 1e-4), hi - 1e-4)
        l2, l3 = float(palm.l2_from_l1(l1)), float(palm.height_from_l1(l1))
        ref = hm.palm_ref
        l2_ref = math.hypot(ref[3][0], ref[3][1])
        l3_ref = float(ref[3][2])
        for i in (1, 2, 3):
            data.qpos[self._palm_joint[f"palm_m{i}_slide"]] = l1 - hm.l1_ref_m
            data.qpos[self._palm_joint[f"palm_n{i}_radial"]] = l2 - l2_ref
            data.qpos[self._palm_joint[f"palm_n{i}_axial"]] = l3 - l3_ref

    # -- geometry of the grasp position -----------------------------------------------------------
    def palm_shape(self) -> tuple[float, float, float]:
        """(L1, L2, L3) [m] of the model's palm now (means over the three joints)."""
        data, hm = self.data, self.hand_model
        ref = hm.palm_ref
        l1 = hm.l1_ref_m + sum(data.qpos[self._palm_joint[f"palm_m{i}_slide"]]
                               for i in (1, 2, 3)) / 3.0
        l2 = math.hypot(ref[3][0], ref[3][1]) + sum(
            data.qpos[self._palm_joint[f"palm_n{i}_radial"]] for i in (1, 2, 3)) / 3.0
        l3 = float(ref[3][2]) + sum(
            data.qpos[self._palm_joint[f"palm_n{i}_axial"]] for i in (1, 2, 3)) / 3.0
        return l1, l2, l3

    def _fit_constants(self) -> tuple[float, list[float]]:
        """For the placed object: its top above the support's top, and per finger the
        object's reach towards that finger (its footprint's extent in that direction)."""
        obj = self.obj
        assert obj is not None
        solid = obj.body
        half = [0.5 * v for v in solid.extent_m]
        extents = []
        for nx, ny in N_DIRS:  # the hand is upside down: world y = -hand y
            ux, uy = nx, -ny
            if solid.kind in ("cylinder", "capsule") and solid.axis != 2:
                axis = solid.axis
                r = half[(axis + 1) % 3]
                along = abs(ux) if axis == 0 else abs(uy)
                extents.append(r + (half[axis] - (r if solid.kind == "capsule" else 0.0)) * along)
            elif solid.kind == "box":
                extents.append(half[0] * abs(ux) + half[1] * abs(uy))
            else:  # sphere, ellipsoid, upright cylinder: the footprint ellipse
                extents.append(math.hypot(half[0] * ux, half[1] * uy))
        return resting_height(solid) + half[2], extents

    def finger_reach_depth(self) -> float:
        """How far the fingers reach below the M plane now [m]: the deepest joint or tip
        of the three, along the palm axis, plus the phalanx radius."""
        f = self.spec.geometry.finger
        data = self.data
        radius = 0.5 * min(f.phalanx_width, f.phalanx_thickness)
        deepest = 0.0
        for qs in self._finger_joint_qpos:
            angle = depth = 0.0
            for length, adr in zip(f.phalanx_lengths, qs, strict=True):
                angle += float(data.qpos[adr])
                depth += length * math.cos(angle)
                deepest = max(deepest, depth)
        _, _, l3 = self.palm_shape()
        return l3 - f.mount_axial_offset + deepest + radius

    def grasp_height(self) -> float:
        """World height of the hand's base at the grasp position for the present palm and
        the present flexion of the fingers (see the module doc)."""
        _, l2, l3 = self.palm_shape()
        f = self.spec.geometry.finger
        top, extents = self._fit
        radius = 0.5 * min(f.phalanx_width, f.phalanx_thickness)
        reach = l2 + f.mount_radial_offset - radius - FIT_CLEARANCE_M
        fits = max(extents) < reach
        table_z = float(self.data.mocap_pos[self._support_mocap][2])
        top_z = table_z + top
        base = top_z + APPROACH_STANDOFF_M + l3 - f.mount_axial_offset
        if not fits:
            return base + f.length + radius
        # Lowered onto the object (the finger bases above its top), but never with a
        # fingertip into the table: as the fingers close and their tips rise, the hand
        # follows them down, so they close low around the object.
        return max(base, table_z + TABLE_CLEARANCE_M + self.finger_reach_depth())

    def _place_support(self, offset_xy: Sequence[float] = (0.0, 0.0)) -> None:
        """The support (and the object resting on it) under the hand, at the grasp position."""
        model, data = self.model, self.data
        hand = self.motion.position
        x, y = float(hand[0] + offset_xy[0]), float(hand[1] + offset_xy[1])
        data.mocap_pos[self._support_mocap] = (x, y, 0.0)
        # grasp_height() is the support's height plus a constant: solve for the support.
        z_top = max(float(hand[2]) - self.grasp_height(), 0.05)
        data.mocap_pos[self._support_mocap] = (x, y, z_top)
        joint = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "object_free")
        qadr, dadr = int(model.jnt_qposadr[joint]), int(model.jnt_dofadr[joint])
        assert self.obj is not None
        data.qpos[qadr:qadr + 3] = (x, y, z_top + resting_height(self.obj.body) + 0.0005)
        data.qpos[qadr + 3:qadr + 7] = (1.0, 0.0, 0.0, 0.0)
        data.qvel[dadr:dadr + 6] = 0.0

    # -- World ------------------------------------------------------------------------------------
    # The model steps on a thread of its own: a step costs a few hundred microseconds on the
    # shared machine, and on the simulator's loop thread that would hold back every servo
    # reply by as much.  MuJoCo releases the GIL while it steps, so the loop thread answers
    # the bus meanwhile.  The lock keeps commands (world_state, object_place, ...) from
    # running in the middle of a step.
    def start(self) -> None:
        """Step the model in real time on its own thread (until :meth:`stop`)."""
        if self._thread is not None:
            return
        # This thread's Python (the servos' controllers, a few tens of microseconds a step)
        # must not keep the loop thread waiting for the GIL for Python's default 5 ms.
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL_S))
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mujoco-world", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def _run(self) -> None:
        """Wake every ``WAKE_S`` and step the model up to the clock (a batch of steps)."""
        while not self._stop.is_set():
            with self.lock:
                self._step(time.monotonic())
            time.sleep(WAKE_S)

    def step(self, now: float) -> None:
        """The simulator loop's tick: steps here only while no thread of its own runs."""
        if self._thread is None:
            with self.lock:
                self._step(now)

    def _step(self, now: float) -> None:
        """Advance the model up to ``now`` in control ticks of ``SERVO_SUBSTEPS`` steps
        (see the module doc)."""
        t0, c0 = time.perf_counter(), time.thread_time()
        self.steps += 1
        model, data = self.model, self.data
        dt = model.opt.timestep
        if self._clock is None:
            self._clock = now - dt
        n = int((now - self._clock) / dt + 1e-9)
        if n > MAX_CATCH_UP_STEPS:  # too far behind: drop simulated time, do not race
            dropped = (n - MAX_CATCH_UP_STEPS) * dt
            self.dropped_s += dropped
            self._clock += dropped
            # The arm's segments and the protocol's clock skip it too: the hand must not
            # jump along its path (an acceleration no arm makes would shake the object out).
            self.motion.pause(dropped)
            if self._protocol is not None:
                self._protocol["start"] += dropped
            n = MAX_CATCH_UP_STEPS
        ticks = n // SERVO_SUBSTEPS
        if ticks <= 0:
            self._account(t0, c0, 0)
            return
        tick_s = SERVO_SUBSTEPS * dt
        servos = self.servo_bus.servos
        drivers = [servos.get(sid) for sid in self.servo_ids]
        torques = self._torques
        stepped = 0
        for _ in range(ticks):
            self._clock += tick_s
            t_k = self._clock
            self.now = t_k
            moving_base = self._update_arm(t_k, tick_s)
            qs = data.qpos[self._shaft_qpos].tolist()
            vs = data.qvel[self._shaft_dof].tolist()
            torques_changed = False
            for i, servo in enumerate(drivers):
                q, v = qs[i], vs[i]
                if servo is None or not servo.shaft_driven:
                    tau = -20.0 * q - 0.5 * v  # no servo there: the shaft rests at zero
                else:
                    tau = servo.drive_shaft(t_k, _CENTRE + q / _RAD_PER_TICK, v / _RAD_PER_TICK)
                if abs(tau - torques[i]) > 1e-6:
                    torques_changed = True
                torques[i] = tau
            data.ctrl[self._actuator] = torques
            if self._slip_rate and self._object_body >= 0:
                self._apply_slip()
            if (not torques_changed and not moving_base and not self._wake
                    and self._at_rest()):
                self.skipped_steps += 1
                continue
            self._wake = False
            mujoco.mj_step(model, data, SERVO_SUBSTEPS)
            stepped += SERVO_SUBSTEPS
            self._after_step()
        self.physics_steps += stepped
        self.sim_time_s += ticks * tick_s
        self._account(t0, c0, stepped)

    def _at_rest(self) -> bool:
        return float(np.max(np.abs(self.data.qvel))) < REST_SPEED if self.model.nv else True

    def _update_arm(self, now: float, tick_s: float) -> bool:
        """Move the hand's base: the protocol, or keeping the grasp position before a touch."""
        data = self.data
        moved = self.motion.update(now)
        if not self.motion.busy and self._object_body >= 0 and not self._touched \
                and self._protocol is None:
            # The target follows the palm's shape, which changes over tens of milliseconds.
            if self._arm_target is None or self._after_count % CHECK_EVERY_STEPS == 0:
                self._arm_target = self.grasp_height()
            target = self._arm_target
            z = float(self.motion.position[2])
            if abs(target - z) > 2e-4:
                reach = _ARM_SPEED_M_S * tick_s
                dz = max(-reach, min(reach, target - z))
                self.motion.position[2] = z + dz
                moved = True
        if moved:
            data.mocap_pos[self._hand_mocap] = self.motion.position
        return moved

    def _after_step(self) -> None:
        data = self.data
        forces = tuple(max(0.0, float(data.sensordata[a])) for a in self._touch_adr)
        if self.board is not None:
            last = self._forces_sent
            if any(abs(f - g) > _FORCE_EPS_N for f, g in zip(forces, last, strict=True)) or (
                    forces != last and not any(forces)):
                self.board.set_forces(forces)
                self._forces_sent = forces  # type: ignore[assignment]
        self._after_count += 1
        if (self._object_body >= 0 and not self._touched and data.ncon
                and self._after_count % CHECK_EVERY_STEPS == 0):
            self._touched = bool(self.fingers_in_contact())
        if self._protocol is not None:
            self._track_protocol()

    def _object_contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """Indices of the hand-object contacts and the finger (0-2) of each."""
        data = self.data
        if self._object_body < 0 or data.ncon == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        g1, g2 = data.contact.geom1, data.contact.geom2
        finger = np.where(self._geom_is_object[g1], self._geom_finger[g2],
                          np.where(self._geom_is_object[g2], self._geom_finger[g1], -1))
        index = np.flatnonzero(finger >= 0)
        return index, finger[index]

    def _apply_slip(self) -> None:
        """A pull out of the hand (along its palm axis, world -z) growing with the slip rate."""
        self.data.xfrc_applied[self._object_body, 2] = -2500.0 * self._slip_rate
        self._wake = True

    def _account(self, t0: float, c0: float, stepped: int) -> None:
        cost = time.perf_counter() - t0
        self._cost_total += cost
        self._cpu_total += time.thread_time() - c0
        self.step_max_s = max(self.step_max_s, cost)
        if stepped:
            self._stepped_cost += cost

    def reset_stats(self) -> None:
        """Restart the step counters and cost figures in :meth:`state`."""
        self.steps = self.physics_steps = self.skipped_steps = 0
        self._cost_total = self._stepped_cost = self._cpu_total = 0.0
        self.step_max_s = 0.0
        self.sim_time_s = 0.0
        self.dropped_s = 0.0

    # -- objects ----------------------------------------------------------------------------------
    def place_object(
        self, obj: SimObject | str, offset_xy_m: Sequence[float] = (0.0, 0.0)
    ) -> dict[str, Any]:
        """Put an object on its support under the hand, at the grasp position (see module)."""
        if isinstance(obj, str):
            obj = get_object(obj)
        if len(offset_xy_m) != 2 or not all(math.isfinite(float(v)) for v in offset_xy_m):
            raise ValueError(f"offset_xy_m={offset_xy_m!r} must be two finite numbers [m]")
        self._protocol = None
        self.motion.stop()
        self._slip_rate = 0.0
        # The arm brings the hand home (where the last protocol left it does not matter).
        self.motion.position = np.array((0.0, 0.0, self.scene.hand_height_m))
        self._load(obj, keep_state=True)
        self._base_to_arm()
        self._place_support((float(offset_xy_m[0]), float(offset_xy_m[1])))
        mujoco.mj_forward(self.model, self.data)
        return object_info(obj)

    def remove_object(self) -> str | None:
        """Take the object (and its support) away; returns its name (None if none)."""
        name = None if self.obj is None else self.obj.name
        self._protocol = None
        self.motion.stop()
        self._slip_rate = 0.0
        self._load(None, keep_state=True)
        return name

    def slip_object(self, rate_m_s: float) -> None:
        """Pull the object out of the hand, harder the larger ``rate_m_s``; 0 stops."""
        rate = float(rate_m_s)
        if not (math.isfinite(rate) and rate >= 0.0):
            raise ValueError(f"slip rate {rate_m_s!r} m/s must be a finite number >= 0")
        if rate > 0.0 and self.obj is None:
            raise ValueError("no object in the hand to slip")
        self._slip_rate = rate
        if rate == 0.0 and self._object_body >= 0:
            self.data.xfrc_applied[self._object_body, :] = 0.0
        self._wake = True

    # -- the protocol -----------------------------------------------------------------------------
    def start_protocol(self, spec: ProtocolSpec | None = None) -> dict[str, Any]:
        """Lift, hold, move along x and lower the hand (the paper's success test)."""
        if self.obj is None:
            raise ValueError("no object placed: place one and grasp it first")
        spec = spec or self.protocol_spec
        self.motion.run(spec.segments(), self.now)
        self._protocol = {
            "spec": spec, "start": self.now, "rel0": self.object_in_hand(),
            "dropped": False, "dropped_phase": None, "dropped_at_s": None,
            "max_shift_m": 0.0, "max_out_m": 0.0, "min_contacts": 3,
        }
        self._wake = True
        return self.protocol_state()

    def object_in_hand(self) -> np.ndarray:
        """The object's centre in the hand base's frame [m] (z from the palm towards the
        fingertips)."""
        data = self.data
        rot = data.xmat[self._base_body].reshape(3, 3)
        return rot.T @ (data.xpos[self._object_body] - data.xpos[self._base_body])

    def _track_protocol(self) -> None:
        p = self._protocol
        assert p is not None
        moved = self.object_in_hand() - p["rel0"]
        p["max_shift_m"] = max(p["max_shift_m"], float(np.linalg.norm(moved)))
        # The hand's z runs from the palm towards the fingertips: +z is out of the hand.
        out = math.hypot(math.hypot(float(moved[0]), float(moved[1])), max(float(moved[2]), 0.0))
        p["max_out_m"] = max(p["max_out_m"], out)
        if not p["dropped"] and out > DROP_DISTANCE_M:
            p["dropped"], p["dropped_phase"] = True, self.motion.phase
            p["dropped_at_s"] = self.now - p["start"]
        if self.motion.busy and self._after_count % CHECK_EVERY_STEPS == 0:
            p["min_contacts"] = min(p["min_contacts"], len(self.fingers_in_contact()))

    def protocol_state(self) -> dict[str, Any]:
        p = self._protocol
        if p is None:
            return {"phase": "idle", "done": False, "dropped": False}
        return {
            "phase": self.motion.phase,
            "done": not self.motion.busy,
            "elapsed_s": self.now - p["start"],
            "dropped": p["dropped"],
            "dropped_phase": p["dropped_phase"],
            "dropped_at_s": p["dropped_at_s"],
            "max_shift_m": p["max_shift_m"],
            "max_out_m": p["max_out_m"],
            "min_fingers_in_contact": p["min_contacts"],
            "hand_position_m": [float(v) for v in self.motion.position],
        }

    # -- inspection -------------------------------------------------------------------------------
    def fingers_in_contact(self) -> set[int]:
        """The fingers (0-2) touching the object."""
        return {int(k) for k in self._object_contacts()[1]}

    def finger_joint_angles(self) -> list[list[float]]:
        """Per finger the base, middle and tip joint angles [rad] (0 straight)."""
        qpos = self.data.qpos
        return [[float(qpos[a]) for a in qs] for qs in self._finger_joint_qpos]

    def hand_contacts(self) -> list[HandContact]:
        """Every contact between a finger and the object, in the hand base's frame."""
        data, model = self.data, self.model
        rot = data.xmat[self._base_body].reshape(3, 3)
        origin = data.xpos[self._base_body]
        force = np.zeros(6)
        out = []
        index, fingers = self._object_contacts()
        for i, k in zip(index.tolist(), fingers.tolist(), strict=True):
            contact = data.contact[i]
            mujoco.mj_contactForce(model, data, i, force)
            object_first = bool(self._geom_is_object[contact.geom1])
            geom = contact.geom2 if object_first else contact.geom1
            # MuJoCo's normal points from geom1 to geom2: turn it from the finger to the object
            normal = rot.T @ contact.frame[:3] * (-1.0 if object_first else 1.0)
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom) or ""
            out.append(HandContact(
                int(k), name.removeprefix(f"finger_{k + 1}_").removesuffix("_geom"),
                tuple(float(v) for v in rot.T @ (contact.pos - origin)),  # type: ignore[arg-type]
                tuple(float(v) for v in normal),  # type: ignore[arg-type]
                float(force[0])))
        return out

    def contact_forces(self) -> tuple[list[float], float]:
        """Per finger the summed normal force on the object [N], and the friction capacity
        ``sum(mu * N)`` over all hand-object contacts."""
        data, model = self.data, self.model
        normals = [0.0, 0.0, 0.0]
        capacity = 0.0
        force = np.zeros(6)
        index, fingers = self._object_contacts()
        for i, k in zip(index.tolist(), fingers.tolist(), strict=True):
            mujoco.mj_contactForce(model, data, i, force)
            normals[k] += float(force[0])
            capacity += float(data.contact.friction[i, 0]) * float(force[0])
        return normals, capacity

    def state(self, **_hold_kwargs: float) -> dict[str, Any]:
        """The same keys as the planar world's :meth:`HandWorld.state` where they apply,
        plus ``physics: "mujoco"``, ``protocol`` and the real-time figures in ``stats``."""
        data = self.data
        obj = self.obj
        l1, l2, l3 = self.palm_shape()
        normals, capacity = self.contact_forces()
        in_contact = [n > 0.0 for n in normals]
        required = 0.0 if obj is None else obj.mass_kg * G
        fingers_flexion = self.finger_joint_angles()
        protocol = self.protocol_state()
        holds = obj is not None and sum(in_contact) >= 2 and not protocol["dropped"]
        reason = ("no object in the hand" if obj is None else
                  "dropped" if protocol["dropped"] else
                  f"{sum(in_contact)} finger(s) touch it, friction capacity {capacity:.2f} N "
                  f"against its weight {required:.2f} N")
        servos = self.servo_bus.servos
        shafts = [float(data.qpos[a]) for a in self._shaft_qpos]
        stepped = self.physics_steps
        return {
            "physics": "mujoco",
            "time": self.now,
            "object": None if obj is None else obj.name,
            "object_info": None if obj is None else object_info(obj),
            "object_position_m": None if obj is None else
            [float(v) for v in data.xpos[self._object_body]],
            "palm_servo_angles_rad": shafts[:3],
            "palm_l1_m": l1,
            "palm_l2_m": l2,
            "palm_l3_m": l3,
            "finger_base_radius_m": l2 + self.spec.geometry.finger.mount_radial_offset,
            "finger_ids": list(self.servo_ids[3:]),
            "finger_angles_rad": shafts[3:],
            "finger_torque_enabled": [
                sid in servos and servos[sid].torque_enabled for sid in self.servo_ids[3:]],
            "finger_joint_angles_rad": fingers_flexion,
            "flexion_rad": [sum(f) for f in fingers_flexion],
            "forces_n": list(self._forces_sent),
            "normal_forces_n": normals,
            "contacts": in_contact,
            "tip_contacts": [f > 0.0 for f in self._forces_sent],
            "servo_torques_nm": list(self._torques),
            "hand_position_m": [float(v) for v in self.motion.position],
            "protocol": protocol,
            "hold": {
                "holds": holds,
                "friction_capacity_n": capacity,
                "required_n": required,
                "margin_n": capacity - required,
                "reason": reason,
            },
            "stats": {
                "steps": self.steps,
                "physics_steps": stepped,
                "skipped_steps": self.skipped_steps,
                "sim_time_s": self.sim_time_s,
                "dropped_time_s": self.dropped_s,
                "step_us_mean": self._cost_total / self.steps * 1e6 if self.steps else 0.0,
                "step_us_max": self.step_max_s * 1e6,
                "physics_step_us_mean": self._stepped_cost / stepped * 1e6 if stepped else 0.0,
                "stepping_wall_s": self._cost_total,
                "stepping_cpu_s": self._cpu_total,
                # Simulated time over the wall time its stepping took (the host's load and the
                # other threads' turns included), and over the CPU time the stepping used.
                "realtime_factor": (self.sim_time_s / self._cost_total
                                    if self._cost_total else math.inf),
                "realtime_factor_cpu": (self.sim_time_s / self._cpu_total
                                        if self._cpu_total else math.inf),
            },
        }

    def snapshot(self) -> dict[str, Any]:
        """What a renderer in another process needs: the MJCF and the state (see render)."""
        data = self.data
        return {
            "xml": self.hand_model.xml,
            "qpos": [float(v) for v in data.qpos],
            "mocap_pos": [[float(v) for v in row] for row in data.mocap_pos],
            "mocap_quat": [[float(v) for v in row] for row in data.mocap_quat],
            "time": self.now,
        }

    # -- control commands -------------------------------------------------------------------------
    def register_commands(self, core: SimCore) -> None:
        """The planar world's commands (``object_place``, ``object_remove``, ``object_slip``,
        ``object_list``, ``world_state``) plus ``protocol_start``, ``protocol_state``,
        ``hand_move`` and ``world_snapshot``."""

        def state(cmd: dict[str, Any]) -> dict[str, Any]:
            result = self.state()
            if cmd.get("reset_stats"):
                self.reset_stats()
            return result

        def protocol(cmd: dict[str, Any]) -> dict[str, Any]:
            keys = ("lift_m", "hold_s", "move_m", "lift_s", "move_s")
            unknown = sorted(set(cmd) - {"cmd", *keys})
            if unknown:
                raise ValueError(f"protocol_start: unknown argument(s) {unknown}; known: {keys}")
            spec = ProtocolSpec(**{k: float(cmd[k]) for k in keys if k in cmd})
            return self.start_protocol(spec)

        def hand_move(cmd: dict[str, Any]) -> list[float]:
            to = cmd.get("to")
            duration = float(cmd.get("duration_s", 1.0))
            if (not isinstance(to, (list, tuple)) or len(to) != 3
                    or not all(math.isfinite(float(v)) for v in to)):
                raise ValueError(f"hand_move needs 'to': [x, y, z] in metres, got {to!r}")
            if not (math.isfinite(duration) and 0.0 < duration <= 30.0):
                raise ValueError(f"hand_move duration_s={duration!r} must be in (0, 30] s")
            if not 0.05 <= float(to[2]) <= 2.0:
                raise ValueError(f"hand_move height {to[2]!r} m must be in [0.05, 2] m")
            delta = [float(v) - float(p) for v, p in zip(to, self.motion.position, strict=True)]
            self._touched = True  # the arm is driven from outside now
            self.motion.run([("move", duration, delta)], self.now)
            return [float(v) for v in to]

        def locked(fn: Any) -> Any:
            def run(cmd: dict[str, Any]) -> Any:
                with self.lock:
                    return fn(cmd)
            return run

        for name, fn in (
            *object_commands(self).items(),
            ("world_state", state),
            ("protocol_start", protocol),
            ("protocol_state", lambda _c: self.protocol_state()),
            ("hand_move", hand_move),
            ("world_snapshot", lambda _c: self.snapshot()),
        ):
            core.register(name, locked(fn))

