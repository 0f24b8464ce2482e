"""Converters between the public standard messages and plain Python values.

Incoming messages are validated here, once: every function that reads a message from outside
raises ``ValueError`` with a message saying what was wrong and what is allowed, so nodes can
log it and drop the message before anything reaches the servos (a
:class:`~bricard_hand_msgs_py.commands.CommandRefusedError`, which also carries the reason
the node counts it under).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Float64MultiArray, MultiArrayDimension
from visualization_msgs.msg import Marker, MarkerArray

from . import commands as reasons
from .commands import CommandRefusedError
from .names import METRIC_LABELS, PALM_STATE_NAMES


def joint_state(
    names: Sequence[str],
    positions: Sequence[float],
    velocities: Sequence[float] | None = None,
    efforts: Sequence[float] | None = None,
    stamp: Time | None = None,
) -> JointState:
    """Build a JointState; velocities and efforts may be omitted (left empty, as REP allows)."""
    msg = JointState()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = [float(p) for p in positions]
    msg.velocity = [float(v) for v in velocities] if velocities is not None else []
    msg.effort = [float(e) for e in efforts] if efforts is not None else []
    return msg


def append_joints(msg: JointState, names: Sequence[str], positions: Sequence[float]) -> None:
    """Add joints known by position only: velocity and effort (if the message has them) get
    NaN, "not measured", as joint_state_broadcaster reports a missing interface."""
    msg.name.extend(names)
    msg.position.extend(positions)
    if len(msg.velocity):
        msg.velocity.extend([math.nan] * len(names))
    if len(msg.effort):
        msg.effort.extend([math.nan] * len(names))


def targets_from_joint_state(msg: JointState, allowed: Iterable[str]) -> dict[str, float]:
    """Read servo goal angles [rad] by name from a servo/targets message, or raise ValueError.

    A valid message names each servo at most once, only servos in ``allowed``, and carries one
    finite position per name.  Velocity and effort fields are ignored.
    """
    return targets_from_names(msg.name, msg.position, allowed)


def targets_from_names(
    names: Iterable[str], positions: Iterable[float], allowed: Iterable[str]
) -> dict[str, float]:
    """Servo goal angles [rad] by name, checked as :func:`targets_from_joint_state` checks a
    message's names and positions, or ValueError."""
    allowed = tuple(allowed)
    names = list(names)
    positions = list(positions)
    if not names:
        raise CommandRefusedError(f"no servo names; expected some of {', '.join(allowed)}",
                                  reasons.EMPTY)
    if len(names) != len(positions):
        raise CommandRefusedError(
            f"{len(names)} names but {len(positions)} positions; give one position per name",
            reasons.WRONG_LENGTH,
        )
    unknown = [n for n in names if n not in allowed]
    if unknown:
        raise CommandRefusedError(
            f"unknown servo name(s) {unknown}; allowed: {', '.join(allowed)}",
            reasons.UNKNOWN_NAME,
        )
    if len(set(names)) != len(names):
        raise CommandRefusedError(
            f"servo names repeated in {names}; name each servo at most once",
            reasons.REPEATED_NAME,
        )
    bad = {n: p for n, p in zip(names, positions, strict=True) if not math.isfinite(p)}
    if bad:
        raise CommandRefusedError(
            f"non-finite goal angle(s) {bad}; goals must be finite radians", reasons.NOT_FINITE
        )
    return dict(zip(names, (float(p) for p in positions), strict=True))


def stamp_seconds(stamp: Time) -> float:
    """A message stamp (``header.stamp``) as seconds on the clock that stamped it."""
    return stamp.sec + stamp.nanosec * 1e-9


def finite_float(value: object, what: str) -> float:
    """``value`` as a finite float, or ValueError naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{what} must be a number, got {type(value).__name__}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{what} must be finite, got {x}")
    return x


def palm_state(l1: float, l2: float, l3: float, stamp: Time | None = None) -> JointState:
    """palm/state: the palm's circumradii L1, L2 and height L3 [m] as positions."""
    return joint_state(PALM_STATE_NAMES, (l1, l2, l3), stamp=stamp)


def metrics_array(values: Mapping[str, float]) -> Float64MultiArray:
    """palm/metrics: one dimension whose label lists the entries in order."""
    missing = [k for k in METRIC_LABELS if k not in values]
    if missing:
        raise ValueError(f"metrics missing {missing}")
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(
            label=",".join(METRIC_LABELS), size=len(METRIC_LABELS), stride=len(METRIC_LABELS)
        )
    ]
    msg.data = [float(values[k]) for k in METRIC_LABELS]
    return msg


def fingertip_force(force_n: float, frame_id: str, stamp: Time | None = None) -> WrenchStamped:
    """finger_N/force: the calibrated normal force [N] in ``wrench.force.z``."""
    msg = WrenchStamped()
    msg.header.frame_id = frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    msg.wrench.force.z = float(force_n)
    return msg


def palm_markers(
    joints: Sequence[Sequence[float]],
    links: Sequence[tuple[int, int]],
    frame_id: str,
    stamp: Time | None = None,
) -> MarkerArray:
    """The linkage for RViz: the M and N triangles, the six links and the six joints.

    ``joints`` holds M1, M2, M3, N1, N2, N3 (metres); ``links`` the six links as index pairs
    into it (``bricard_hand_kinematics.LINKS``).
    """
    if len(joints) != 6:
        raise ValueError(f"expected 6 joint positions (M1..M3, N1..N3), got {len(joints)}")
    pts = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in joints]
    m, n = pts[:3], pts[3:]

    def marker(
        mid: int, kind: int, points: list[Point], rgba: tuple[float, ...], w: float
    ) -> Marker:
        mk = Marker()
        mk.header.frame_id = frame_id
        if stamp is not None:
            mk.header.stamp = stamp
        mk.ns, mk.id, mk.type, mk.action = "bricard_palm", mid, kind, Marker.ADD
        mk.pose.orientation.w = 1.0
        mk.scale.x = mk.scale.y = mk.scale.z = w
        mk.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
        mk.points = points
        return mk

    def triangle(p: list[Point]) -> list[Point]:
        return [p[0], p[1], p[1], p[2], p[2], p[0]]

    link_points = [pts[i] for pair in links for i in pair]
    out = MarkerArray()
    out.markers = [
        marker(0, Marker.LINE_LIST, triangle(m), (0.1, 0.7, 0.2, 1.0), 0.002),
        marker(1, Marker.LINE_LIST, triangle(n), (0.1, 0.7, 0.2, 1.0), 0.002),
        marker(2, Marker.LINE_LIST, link_points, (0.2, 0.3, 0.9, 1.0), 0.006),
        marker(3, Marker.SPHERE_LIST, pts, (0.9, 0.3, 0.1, 1.0), 0.012),
    ]
    return out
