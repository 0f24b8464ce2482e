"""The hand and its scene as MJCF (MuJoCo's model format), generated from the hand geometry.

Pure: it writes XML text and never imports ``mujoco``, so the description can be generated,
read and tested anywhere; :mod:`.mujoco_world` compiles it.  What the model is, and why:

- **Frames.** The hand's base (``palm_base``) is a free body welded to a mocap body
  (``arm``) that the scenario moves (lift, hold, move, lower): the hand is carried with its
  real mass, velocities and accelerations.  In the hand frame the
  palm axis ``z`` points from the M triangle (the base plane, ``z = 0``) through the N
  triangle (``z = L3``) towards the fingertips; the base is mounted upside down (fingers
  down) in the world.
- **Palm.** The triple-symmetric Bricard linkage closed by equality constraints, as
  MuJoCo Menagerie's Robotiq 2F-85 closes its four-bar: each M joint is a slider on a radial
  guide rail (``palm_mN``, one ``slide`` joint); each N joint is a carriage (``palm_nN``) in
  its plane of symmetry (radial and axial ``slide`` joints); the six links are rigid bars
  between an M and an N pivot, spatial tendons held at the link length by ``tendon``
  equalities (bodies on ball joints cost about twice the step), and Eq. 12's ``L2(L1)``
  fixes where each N joint sits on the circle the bars leave it.  The links carry no
  collision geometry.  The carriage keeps the finger parallel to the palm axis, as the
  symmetric linkage does.  Each slider is pulled by its palm servo's cable: a fixed tendon
  ``L1 - direction * r_spool * angle`` held at its reference length by a ``tendon``
  equality, so the linkage's weight and the fingers' loads reach the palm servos.
- **Fingers.** Three phalanges (``finger_N_base``, ``_middle``, ``_tip``) on hinge joints
  with preloaded torsion springs that hold them against the open stop; one fixed tendon per
  finger, ``sum(r_i q_i) - r_spool * servo angle``, limited to be >= 0: a cable that pulls the
  joints into flexion as the servo winds it and goes slack otherwise.  A phalanx stopped
  by contact leaves the tendon to flex the ones beyond it: the finger wraps.
- **Servo shafts.** Each servo's output shaft is a hinge with the gear train's reflected
  inertia (``armature``) and static friction (``frictionloss``), driven by a ``motor``
  actuator whose torque the servo model computes (:meth:`.SimulatedServo.drive_shaft`).
- **Pads.** A thin pad on the inner face of each tip phalanx, under a sensing cap: a
  ``touch`` sensor site over the fingertip's palmar face and round its end
  (``SENSING_CAP_M``), so the fingertip force the FSR feels is the normal force of every
  contact on the cap.
- **Contacts.** Elliptic friction cones and ``impratio`` 10 against slip (Menagerie's
  choice for grippers).  The object's geoms take priority, so its friction and softness
  from the catalogue set every contact it makes; the hand does not collide with itself.
- **Object and support.** The object is a free body (:class:`.objects.Solid`); it rests on
  a table top (with a three-ball cradle for objects that would roll) that is a mocap body of
  its own, so the world can put it anywhere; the fingers cannot pass through the table.

Every generated element is named, and :attr:`HandModel.sources` maps each name to the
geometry parameters it was built from, so that a model MuJoCo refuses is reported with
the parameter to blame (:func:`parameters_in_error`).
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from bricard_hand_kinematics import BricardPalm, PalmTransmission
from bricard_hand_kinematics.bricard import LINKS
from bricard_hand_kinematics.config import DEFAULT_PALM
from bricard_hand_kinematics.hand_geometry import SHARED_PALM_KEYS, HandGeometry

from ..feetech.control_table import STS3215
from .objects import SimObject, Solid

__all__ = [
    "HandModel",
    "HandSpec",
    "PAD_MASS_KG",
    "SceneOptions",
    "ShaftModel",
    "build_model",
    "default_spec",
    "parameters_in_error",
]

Vec3 = tuple[float, float, float]
_SQRT3 = math.sqrt(3.0)
#: Unit directions of the M joints (0, 120, 240 deg) and the N joints (180, 300, 60 deg),
#: as in :mod:`bricard_hand_kinematics.bricard`.
M_DIRS = ((1.0, 0.0), (-0.5, 0.5 * _SQRT3), (-0.5, -0.5 * _SQRT3))
N_DIRS = tuple((-x, -y) for x, y in M_DIRS)
#: Which N joint carries which finger: finger k at N_k.
FINGER_MOUNTS = (0, 1, 2)
#: The 3-D model's own values, not geometry: viscous loss at a finger joint (bearing and
#: spring hysteresis, estimated) and the fingertip pad's thickness proud of the phalanx
#: (the RP-C7.6-ST is 0.2 mm thin; its silicone cover is assumed 1.5 mm).
JOINT_DAMPING_NMS_PER_RAD = 0.002
PAD_THICKNESS_M = 0.0015
PAD_MASS_KG = 0.001  # the pad and its cover
#: The fingertip's sensing cap: the RP-C7.6-ST sits under a cap that carries to it every
#: force on the fingertip's palmar side and round its end, up to this far onto the back
#: of the end [m] (assumed).  The fingertips first meet an object with their rounded end,
#: about 11 mm beyond the disc; the paper's sensors record the contact through each of its
#: grasps (its Fig. 14), which a bare disc the end never presses would not.
SENSING_CAP_M = 0.004
#: The support: a table top (0.5 m square) that the object rests on and the hand must
#: stay clear of, as in the paper's test on a table.
TABLE_HALF_SIZE_M = 0.25


@dataclass(frozen=True, slots=True)
class ShaftModel:
    """A servo's output shaft as the world sees it (not part of the hand's geometry).

    Estimates for the STS3215 (not measured): the motor's rotor inertia reflected through
    its ~1:345 gear train, the gear train's static friction (the torque it takes to
    back-drive an unpowered servo, as the planar world's ``backdrive_friction_nm``) and a
    little viscous loss.  The stall torque is the servo model's.
    """

    armature_kg_m2: float = 0.005
    friction_nm: float = 0.1
    damping_nms_per_rad: float = 0.01
    stall_torque_nm: float = STS3215.stall_torque_nm


@dataclass(frozen=True, slots=True)
class HandSpec:
    """What the MJCF is generated from: the hand's geometry (the one source the URDF uses
    too), the palm's cable transmission (``config/palm.yaml``) and the servo shafts."""

    geometry: HandGeometry = field(default_factory=HandGeometry)
    palm: dict[str, Any] = field(default_factory=lambda: dict(DEFAULT_PALM))
    shaft: ShaftModel = field(default_factory=ShaftModel)

    def with_params(self, values: dict[str, Any]) -> HandSpec:
        """A copy with geometry parameters replaced (``finger.phalanx_lengths``, ...: the
        names of :func:`bricard_hand_kinematics.hand_geometry.geometry_parameters`);
        ``palm.link_length`` and ``palm.spool_radius`` change the transmission too."""
        merged = {**self.geometry.to_params(), **values}
        geometry = HandGeometry.from_params(merged)
        palm = dict(self.palm)
        for key in SHARED_PALM_KEYS:
            if f"palm.{key}" in values:
                palm[key] = values[f"palm.{key}"]
        return replace(self, geometry=geometry, palm=palm)


def default_spec() -> HandSpec:
    """The prototype: ``HandGeometry()`` and the palm of ``config/palm.yaml``."""
    return HandSpec()


@dataclass(frozen=True, slots=True)
class SceneOptions:
    """The world around the hand."""

    #: 2 ms: the stiffest constraint (the tendons' limit, solreflimit 4 ms) still resolved,
    #: at half the CPU of 1 ms steps (the world must run in real time beside the stack).
    timestep_s: float = 0.002
    support_top_m: float = 0.30  # height of the support's top above the floor
    hand_height_m: float = 0.60  # the hand base's height while no object is placed
    image_size: tuple[int, int] = (640, 480)


@dataclass
class HandModel:
    """Generated MJCF text plus what the world needs to know about its names."""

    xml: str
    spec: HandSpec
    obj: SimObject | None
    sources: dict[str, tuple[str, ...]] = field(default_factory=dict)
    l1_ref_m: float = 0.0
    palm_ref: Any = None  # joint positions (6, 3) at the reference L1
    coupling_error_m: float = 0.0  # largest error of the fitted L1 -> L2 coupling


# -- small XML helpers ---------------------------------------------------------------------------
def _f(*values: float) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _sub(parent: ET.Element, tag: str, **attrs: Any) -> ET.Element:
    return ET.SubElement(parent, tag, {k.rstrip("_"): str(v) for k, v in attrs.items()})


def _quat_z_to(d: Sequence[float]) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) rotating +z onto the unit vector ``d``."""
    x, y, z = d
    w = 1.0 + z
    if w < 1e-9:  # opposite: half a turn about x
        return (0.0, 1.0, 0.0, 0.0)
    n = math.sqrt(w * w + y * y + x * x)
    return (w / n, -y / n, x / n, 0.0)


def _finger_frame_quat(nx: float, ny: float) -> tuple[float, float, float, float]:
    """Finger frame in the hand frame: x radially out (towards the N joint), z along the axis."""
    yaw = math.atan2(ny, nx)
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


_CRADLE_BALL_M = 0.004  # radius of the three balls that keep a round object on its post


def _rolls(solid: Solid) -> bool:
    """Would it roll off a flat post top (so it rests in a three-ball cradle)?"""
    if solid.kind in ("sphere", "ellipsoid", "capsule"):
        return True
    return solid.kind == "cylinder" and solid.axis != 2


def _cradle_radius(solid: Solid) -> float:
    return 0.45 * 0.5 * min(solid.extent_m[:2])


def _resting_height(solid: Solid) -> float:
    """Height of a solid's centre above its support's top, resting on it."""
    half_z = 0.5 * solid.extent_m[2]
    if not _rolls(solid):
        return half_z
    ball, ring = _CRADLE_BALL_M, _cradle_radius(solid)
    if solid.kind == "sphere":
        return ball + math.sqrt(max((half_z + ball) ** 2 - ring**2, 0.0))
    return half_z + 1.5 * ball  # settles onto the balls from just above


class _Builder:
    def __init__(self, spec: HandSpec, obj: SimObject | None, scene: SceneOptions):
        self.spec, self.obj, self.scene = spec, obj, scene
        self.g, self.f = spec.geometry.palm, spec.geometry.finger
        self.sources: dict[str, tuple[str, ...]] = {}
        self.transmission = PalmTransmission.from_dict(spec.palm)
        palm: BricardPalm = self.transmission.palm
        lo, hi = palm.l1_range
        # The reference pose (qpos0): the palm where a servo at its zero offset puts it.
        self.l1_ref = min(max(self.transmission.l1_at_zero, lo + 1e-4), hi - 1e-4)
        self.joints = palm.joint_positions(self.l1_ref)

    def name(self, name: str, *params: str) -> str:
        self.sources[name] = params
        return name

    # -- top level --------------------------------------------------------------------------------
    def build(self) -> HandModel:
        scene = self.scene
        transmission, joints, l1_ref = self.transmission, self.joints, self.l1_ref
        root = ET.Element("mujoco", model="bricard_hand")
        _sub(root, "compiler", angle="radian", autolimits="true")
        _sub(root, "option", timestep=_f(scene.timestep_s), integrator="implicitfast",
             cone="elliptic", impratio="10")
        visual = _sub(root, "visual")
        _sub(visual, "global", offwidth=scene.image_size[0], offheight=scene.image_size[1],
             azimuth="120", elevation="-20")
        _sub(visual, "headlight", diffuse="0.6 0.6 0.6", ambient="0.35 0.35 0.35",
             specular="0 0 0")
        _sub(visual, "quality", shadowsize="2048")
        self._assets(root)
        world = _sub(root, "worldbody")
        _sub(world, "light", pos="0.3 -0.3 1.2", dir="-0.3 0.3 -1", directional="true")
        _sub(world, "geom", name=self.name("floor"), type="plane", size="1 1 0.05",
             material="floor", contype="0", conaffinity="3")
        # Cameras for the pictures: they follow the hand as the arm carries it.
        target = "object" if self.obj is not None else "palm_base"
        _sub(world, "camera", name="side", pos="0.30 -0.34 0.62", mode="targetbody",
             target=target, fovy="45")
        _sub(world, "camera", name="front", pos="0.0 -0.45 0.52", mode="targetbody",
             target=target, fovy="45")
        self._support(world)
        if self.obj is not None:
            self._object(world, self.obj)
        self._hand(world, transmission, joints, l1_ref)
        self._tendons_and_equalities(root, transmission)
        self._actuators_and_sensors(root)
        ET.indent(root)
        xml = ET.tostring(root, encoding="unicode")
        return HandModel(xml, self.spec, self.obj, self.sources, l1_ref, joints,
                         self.coupling_error_m)

    def _assets(self, root: ET.Element) -> None:
        asset = _sub(root, "asset")
        _sub(asset, "texture", name="sky", type="skybox", builtin="gradient",
             rgb1="0.55 0.65 0.78", rgb2="0.12 0.14 0.18", width="256", height="1536")
        _sub(asset, "texture", name="grid", type="2d", builtin="checker", rgb1="0.82 0.84 0.86",
             rgb2="0.72 0.75 0.78", width="256", height="256", mark="edge",
             markrgb="0.6 0.6 0.6")
        _sub(asset, "material", name="floor", texture="grid", texrepeat="8 8", reflectance="0.05")
        for name, rgba in (("steel", "0.55 0.57 0.6 1"), ("dark", "0.18 0.19 0.21 1"),
                           ("servo", "0.1 0.1 0.12 1"), ("pad", "0.85 0.65 0.1 1"),
                           ("rail", "0.35 0.36 0.4 1"), ("support", "0.55 0.42 0.3 1"),
                           ("object", "0.85 0.3 0.2 1")):
            _sub(asset, "material", name=name, rgba=rgba, specular="0.3")

    # -- the support and the object ---------------------------------------------------------------
    def _support(self, world: ET.Element) -> None:
        """A table top under the object, with a cradle for objects that would roll."""
        top = self.scene.support_top_m
        body = _sub(world, "body", name="support", mocap="true", pos=_f(0.0, 0.0, top))
        half = TABLE_HALF_SIZE_M
        _sub(body, "geom", name=self.name("support_table"), type="box",
             size=_f(half, half, 0.01), pos=_f(0, 0, -0.01), material="support",
             contype="0", conaffinity="3", friction="0.5 0.005 0.0001")
        if self.obj is not None and _rolls(self.obj.body):
            ring = _cradle_radius(self.obj.body)
            for k in range(3):
                a = 2 * math.pi * k / 3
                _sub(body, "geom", name=self.name(f"support_cradle_{k}"), type="sphere",
                     size=_f(_CRADLE_BALL_M),
                     pos=_f(ring * math.cos(a), ring * math.sin(a), _CRADLE_BALL_M),
                     material="support", contype="0", conaffinity="3")

    def resting_height(self, solid: Solid) -> float:
        return _resting_height(solid)

    def _object(self, world: ET.Element, obj: SimObject) -> None:
        solid = obj.body
        z = self.scene.support_top_m + self.resting_height(solid) + 0.001
        body = _sub(world, "body", name="object", pos=_f(0.0, 0.0, z))
        _sub(body, "freejoint", name="object_free")
        k = obj.stiffness_n_per_m * 3000.0 / (obj.stiffness_n_per_m + 3000.0)  # pad in series
        d = 0.9  # solimp's impedance (dmin = dmax): k_direct = K (1 - d) / (d m)
        k_direct = k * (1.0 - d) / (d * obj.mass_kg)
        b_direct = 2.0 * math.sqrt(k_direct)  # critically damped
        attrs: dict[str, Any] = {
            "name": self.name("object_geom", "object"),
            "material": "object",
            "mass": _f(obj.mass_kg),
            "friction": _f(obj.friction, 0.005, 0.0001),
            "condim": "4",
            "priority": "1",
            "solref": _f(-k_direct, -b_direct),
            "solimp": _f(d, d, 0.001, 0.5, 2),
            "contype": "2",
            "conaffinity": "3",
        }
        if solid.hollow:
            attrs["shellinertia"] = "true"
        x, y, zz = (0.5 * v for v in solid.extent_m)
        if solid.kind == "sphere":
            _sub(body, "geom", type="sphere", size=_f(x), **attrs)
        elif solid.kind == "ellipsoid":
            _sub(body, "geom", type="ellipsoid", size=_f(x, y, zz), **attrs)
        elif solid.kind == "box":
            _sub(body, "geom", type="box", size=_f(x, y, zz), **attrs)
        else:  # cylinder or capsule along its axis
            half = (x, y, zz)
            axis = solid.axis
            radius = half[(axis + 1) % 3]
            length = half[axis] - (radius if solid.kind == "capsule" else 0.0)
            quat = {0: (0.7071068, 0.0, 0.7071068, 0.0), 1: (0.7071068, -0.7071068, 0.0, 0.0),
                    2: (1.0, 0.0, 0.0, 0.0)}[axis]
            _sub(body, "geom", type=solid.kind, size=_f(radius, max(length, 1e-4)),
                 quat=_f(*quat), **attrs)

    # -- the hand -------------------------------------------------------------------------------
    def _hand(self, world: ET.Element, transmission: PalmTransmission, joints: Any,
              l1_ref: float) -> None:
        g, f, shaft = self.g, self.f, self.spec.shaft
        # The arm: a mocap body the scenario moves, holding the hand's base (a free body of
        # its own mass) through a weld, so the hand is carried with real velocities and
        # accelerations and every load of lifting and moving reaches the fingers and servos.
        _sub(world, "body", name="arm", mocap="true",
             pos=_f(0.0, 0.0, self.scene.hand_height_m), quat="0 1 0 0")
        base = _sub(world, "body", name="palm_base",
                    pos=_f(0.0, 0.0, self.scene.hand_height_m), quat="0 1 0 0")
        _sub(base, "freejoint", name="palm_base_free")
        _sub(base, "inertial", pos="0 0 -0.02", mass=_f(g.base_mass + 3 * g.rail_mass + 0.33),
             diaginertia=_f(*(0.5 * g.base_mass * g.base_radius**2 * v for v in (0.5, 0.5, 1))))
        # The base plate under the rails (behind the M plane), the rails, the six servos.
        rail_top = -(g.carriage_height - g.rail_height)
        plate_z = rail_top - g.rail_height - 0.5 * g.base_thickness
        _sub(base, "geom", name=self.name("palm_base_plate", "palm.base_radius",
                                          "palm.base_thickness"),
             type="cylinder", size=_f(g.base_radius, 0.5 * g.base_thickness),
             pos=_f(0, 0, plate_z), material="dark", contype="1", conaffinity="0", mass="0")
        for i, (mx, my) in enumerate(M_DIRS):
            mid = 0.5 * g.rail_length
            _sub(base, "geom", name=self.name(f"palm_rail_{i + 1}", "palm.rail_length",
                                              "palm.rail_width", "palm.rail_height"),
                 type="box", size=_f(mid, 0.5 * g.rail_width, 0.5 * g.rail_height),
                 pos=_f(mid * mx, mid * my, rail_top - 0.5 * g.rail_height),
                 euler=_f(0, 0, math.atan2(my, mx)), material="rail", contype="0",
                 conaffinity="0", mass="0")
        servo_names = [f"palm_{i + 1}" for i in range(3)] + [f"finger_{k + 1}" for k in range(3)]
        for n, name in enumerate(servo_names):
            a = math.pi / 3 * n + (math.pi / 6 if n < 3 else -math.pi / 6)
            r = 0.07 if n < 3 else 0.045
            spool_r, spool_w, spool_m = (
                (g.spool_radius, g.spool_width, g.spool_mass) if n < 3
                else (f.spool_radius, f.spool_width, f.spool_mass))
            body = _sub(base, "body", name=f"{name}_servo",
                        pos=_f(r * math.cos(a), r * math.sin(a), plate_z - 0.025))
            # qpos0 (the reference pose): palm servos at their zero offset, fingers open
            ref = transmission.servos[n].zero_offset if n < 3 else f.servo_open_angles[n - 3]
            _sub(body, "joint", name=self.name(f"{name}_shaft"), type="hinge", axis="0 0 1",
                 ref=_f(ref), armature=_f(shaft.armature_kg_m2),
                 frictionloss=_f(shaft.friction_nm), damping=_f(shaft.damping_nms_per_rad))
            _sub(body, "geom", name=self.name(f"{name}_servo_case"), type="box",
                 size="0.012 0.02 0.016", material="servo", contype="0", conaffinity="0",
                 mass="0")
            _sub(body, "geom", name=self.name(f"{name}_spool", "palm.spool_radius"
                                              if n < 3 else "finger.spool_radius"),
                 type="cylinder", size=_f(spool_r, 0.5 * spool_w), pos="0 0 0.02",
                 material="steel", contype="0", conaffinity="0", mass=_f(spool_m))
        # M joints: a carriage on each rail (with the pin block) carrying half of each of its
        # two links (the links themselves are rods between the pivots, below).
        lo, hi = transmission.l1_min, transmission.l1_max
        m_mass = g.carriage_mass + g.pin_block_mass + g.link_mass
        for i, (mx, my) in enumerate(M_DIRS):
            slider = _sub(base, "body", name=f"palm_m{i + 1}", pos=_f(*joints[i]))
            _sub(slider, "joint", name=self.name(f"palm_m{i + 1}_slide", "palm.l1_min",
                                                 "palm.l1_max"),
                 type="slide", axis=_f(mx, my, 0.0), range=_f(lo - l1_ref, hi - l1_ref),
                 damping="0.5")
            _sub(slider, "geom", name=self.name(f"palm_m{i + 1}_carriage", "palm.carriage_mass",
                                                "palm.pin_block_mass", "palm.link_mass"),
                 type="box", size=_f(0.5 * g.carriage_length, 0.5 * g.carriage_width,
                                     0.5 * (g.carriage_height - g.rail_height)),
                 pos=_f(0, 0, -0.5 * (g.carriage_height - g.rail_height)),
                 euler=_f(0, 0, math.atan2(my, mx)), material="steel", mass=_f(m_mass),
                 contype="0", conaffinity="0")
            _sub(slider, "site", name=f"palm_m{i + 1}_pivot", size="0.004")
        # N joints: a carriage in the joint's plane of symmetry, with half of each link and
        # the finger's mount.
        n_mass = g.link_mass + f.mount_mass
        for j, (nx, ny) in enumerate(N_DIRS):
            carriage = _sub(base, "body", name=f"palm_n{j + 1}", pos=_f(*joints[3 + j]))
            _sub(carriage, "joint", name=self.name(f"palm_n{j + 1}_radial"), type="slide",
                 axis=_f(nx, ny, 0.0), damping="0.5")
            _sub(carriage, "joint", name=self.name(f"palm_n{j + 1}_axial"), type="slide",
                 axis="0 0 1", damping="0.5")
            _sub(carriage, "geom", name=self.name(f"palm_n{j + 1}_geom", "palm.link_mass",
                                                  "finger.mount_mass"),
                 type="sphere", size=_f(0.6 * g.link_width), material="steel",
                 mass=_f(n_mass), contype="0", conaffinity="0")
            _sub(carriage, "site", name=f"palm_n{j + 1}_pivot", size="0.004")
            if j in FINGER_MOUNTS:
                self._finger(carriage, FINGER_MOUNTS.index(j) + 1, nx, ny)

    def _finger(self, carriage: ET.Element, k: int, nx: float, ny: float) -> None:
        f = self.f
        radius = 0.5 * min(f.phalanx_width, f.phalanx_thickness)
        parent = _sub(carriage, "body", name=f"finger_{k}_mount",
                      pos=_f(f.mount_radial_offset * nx, f.mount_radial_offset * ny,
                             f.mount_axial_offset),
                      quat=_f(*_finger_frame_quat(nx, ny)))
        z = 0.0
        for p, part in enumerate(("base", "middle", "tip")):
            length = f.phalanx_lengths[p]
            body = _sub(parent, "body", name=self.name(
                f"finger_{k}_{part}", "finger.phalanx_masses", "finger.phalanx_lengths",
                "finger.phalanx_width", "finger.phalanx_thickness"), pos=_f(0.0, 0.0, z))
            _sub(body, "joint", name=self.name(
                f"finger_{k}_joint_{p + 1}", "finger.joint_min", "finger.joint_max",
                "finger.spring_stiffness", "finger.spring_rest_angles"),
                type="hinge", axis="0 -1 0", range=_f(f.joint_min[p], f.joint_max[p]),
                stiffness=_f(f.spring_stiffness[p]), springref=_f(f.spring_rest_angles[p]),
                damping=_f(JOINT_DAMPING_NMS_PER_RAD), armature="1e-6")
            _sub(body, "geom", name=self.name(
                f"finger_{k}_{part}_geom", "finger.phalanx_lengths", "finger.phalanx_width",
                "finger.phalanx_thickness", "finger.phalanx_masses"),
                type="capsule", fromto=_f(0, 0, 0, 0, 0, length), size=_f(radius),
                mass=_f(f.phalanx_masses[p]), material="steel", contype="1", conaffinity="0")
            if part == "tip":
                # The sensing disc on the palmar face (towards the palm axis: -x), a pad
                # PAD_THICKNESS_M proud of the phalanx so the object meets the sensor there.
                half = 0.5 * f.pad_diameter
                pad_pos = (-(radius + 0.5 * PAD_THICKNESS_M - 0.0005), 0.0, f.pad_position)
                _sub(body, "geom", name=self.name(f"finger_{k}_pad", "finger.pad_diameter",
                                                  "finger.pad_position"),
                     type="cylinder", size=_f(half + 0.0012, 0.5 * PAD_THICKNESS_M),
                     pos=_f(*pad_pos), quat=_f(0.7071068, 0.0, 0.7071068, 0.0),
                     material="pad", mass=_f(PAD_MASS_KG), contype="1", conaffinity="0")
                # What the sensor feels: every contact on the fingertip's cap, from the
                # disc's near edge over the palmar face and round the end (SENSING_CAP_M).
                z0, z1 = f.pad_position - half - 0.002, length + radius + 0.002
                x0, x1 = -(radius + PAD_THICKNESS_M + 0.002), SENSING_CAP_M
                _sub(body, "site", name=f"finger_{k}_pad_site", type="box",
                     size=_f(0.5 * (x1 - x0), radius + 0.002, 0.5 * (z1 - z0)),
                     pos=_f(0.5 * (x0 + x1), 0.0, 0.5 * (z0 + z1)), rgba="1 0.8 0.1 0.0")
                _sub(body, "site", name=f"finger_{k}_tip_site", pos=_f(0, 0, length),
                     size="0.002")
            parent = body
            z = length

    # -- couplings -------------------------------------------------------------------------------
    def _tendons_and_equalities(self, root: ET.Element, transmission: PalmTransmission) -> None:
        f = self.f
        tendon = _sub(root, "tendon")
        for k in range(1, 4):
            d = f.tendon_directions[k - 1]
            t = _sub(tendon, "fixed", name=self.name(
                f"finger_{k}_tendon", "finger.pulley_radii", "finger.spool_radius",
                "finger.servo_open_angles", "finger.tendon_directions"),
                limited="true", solreflimit="0.004 1",
                # taut (length 0) at the open angle, the reference pose: the shaft's ref
                range=_f(-d * f.spool_radius * f.servo_open_angles[k - 1], 1.0))
            for p in range(3):
                _sub(t, "joint", joint=f"finger_{k}_joint_{p + 1}", coef=_f(f.pulley_radii[p]))
            _sub(t, "joint", joint=f"finger_{k}_shaft", coef=_f(-d * f.spool_radius))
        for i, servo in enumerate(transmission.servos):
            t = _sub(tendon, "fixed", name=self.name(f"palm_{i + 1}_cable", "palm.spool_radius",
                                                     "palm.servos"))
            _sub(t, "joint", joint=f"palm_m{i + 1}_slide", coef="1")
            _sub(t, "joint", joint=f"palm_{i + 1}_shaft",
                 coef=_f(-servo.direction * transmission.spool_radius))
        # The six links: rigid bars on a joint at each end, so a fixed distance between
        # their M and N pivots (spatial tendons held at length L by equalities).
        links = []
        for a, b in LINKS:
            m, n = (a, b) if a < 3 else (b, a)
            name = self.name(f"palm_link_m{m + 1}_n{n - 2}", "palm.link_length",
                             "palm.link_width")
            t = _sub(tendon, "spatial", name=name, width=_f(0.5 * self.g.link_width),
                     material="steel")
            _sub(t, "site", site=f"palm_m{m + 1}_pivot")
            _sub(t, "site", site=f"palm_n{n - 2}_pivot")
            links.append(name)
        # What bars on ball joints leave free and the Bricard's revolute joints fix: where each
        # N joint sits for the L1 of its two M joints (Eq. 12), a quartic fitted over the rails.
        coef = self._l2_coupling()
        for j in range(3):
            ms = [m for m, n in ((a, b) if a < 3 else (b, a) for a, b in LINKS) if n == 3 + j]
            radial = _sub(tendon, "fixed", name=f"palm_n{j + 1}_radial_coord")
            _sub(radial, "joint", joint=f"palm_n{j + 1}_radial", coef="1")
            mean = _sub(tendon, "fixed", name=f"palm_n{j + 1}_l1_mean")
            for m in ms:
                _sub(mean, "joint", joint=f"palm_m{m + 1}_slide", coef=_f(1.0 / len(ms)))
        equality = _sub(root, "equality")
        for name in links:
            _sub(equality, "tendon", name=self.name(f"{name}_closure", "palm.link_length"),
                 tendon1=name, solref="0.004 1")
        for j in range(3):
            _sub(equality, "tendon", name=self.name(f"palm_n{j + 1}_bricard", "palm.link_length"),
                 tendon1=f"palm_n{j + 1}_radial_coord", tendon2=f"palm_n{j + 1}_l1_mean",
                 polycoef=_f(*coef), solref="0.004 1")
        for i in range(3):
            _sub(equality, "tendon", name=self.name(f"palm_{i + 1}_cable_length"),
                 tendon1=f"palm_{i + 1}_cable", solref="0.004 1")
        _sub(equality, "weld", name="arm_holds_hand", body1="arm", body2="palm_base",
             solref="0.005 1")

    def _l2_coupling(self) -> tuple[float, ...]:
        """Quartic ``L2 - L2_ref = sum(c_k (L1 - L1_ref)^k)`` over the rails' range (Eq. 12)."""
        palm = self.transmission.palm
        lo, hi = palm.l1_range
        l1s = np.linspace(max(self.transmission.l1_min, lo + 1e-5),
                          min(self.transmission.l1_max, hi - 1e-5), 200)
        l2s = np.asarray(palm.l2_from_l1(l1s), dtype=float)
        l2_ref = float(palm.l2_from_l1(self.l1_ref))
        fit = np.polynomial.polynomial.polyfit(l1s - self.l1_ref, l2s - l2_ref, 4)
        self.coupling_error_m = float(np.max(np.abs(
            np.polynomial.polynomial.polyval(l1s - self.l1_ref, fit) - (l2s - l2_ref))))
        return tuple(float(c) for c in fit)

    def _actuators_and_sensors(self, root: ET.Element) -> None:
        stall = self.spec.shaft.stall_torque_nm
        actuator = _sub(root, "actuator")
        names = [f"palm_{i + 1}" for i in range(3)] + [f"finger_{k + 1}" for k in range(3)]
        for name in names:
            _sub(actuator, "motor", name=self.name(name),
                 joint=f"{name}_shaft", ctrlrange=_f(-stall, stall))
        sensor = _sub(root, "sensor")
        for k in range(1, 4):
            _sub(sensor, "touch", name=f"finger_{k}_pad_force", site=f"finger_{k}_pad_site")


def build_model(
    spec: HandSpec | None = None,
    obj: SimObject | None = None,
    scene: SceneOptions | None = None,
) -> HandModel:
    """The MJCF of the hand (and ``obj`` on its support) for ``spec``."""
    return _Builder(spec or default_spec(), obj, scene or SceneOptions()).build()


def resting_height(solid: Solid) -> float:
    """Height of a solid's centre above its support's top (as :func:`build_model` puts it)."""
    return _resting_height(solid)


_NAME_IN_ERROR = re.compile(r"[Ee]lement name '([^']+)'|name '([^']+)'|'([a-z0-9_]+)'")


def parameters_in_error(message: str, sources: dict[str, tuple[str, ...]]) -> list[str]:
    """The geometry parameters behind the elements a MuJoCo error message names."""
    found: list[str] = []
    for match in _NAME_IN_ERROR.finditer(message):
        name = next(g for g in match.groups() if g)
        for param in sources.get(name, ()):
            if param not in found:
                found.append(param)
    return found


def iter_names(model: HandModel, prefix: str) -> Iterable[str]:
    return (n for n in model.sources if n.startswith(prefix))
