"""The robot description on the running stack, and two complete hands in one ROS domain.

Two hardware_sim instances, hands in ``/left_hand`` (prefix ``left_``, the three nodes in one
process) and ``/right_hand`` (prefix ``right_``, three processes), both from install/.
Checked: robot_description reaches a late subscriber; joint_states carries exactly the
URDF's moving joints; the URDF's forward kinematics of the published values matches
palm/state; frames are prefixed; a grasp on one hand leaves the other idle; an error bit on
the left's finger servo faults only the left's grasp; the right's diagnostics never name
the left's ports.  Parameters no valid hand has are refused at start, naming them.
"""

from __future__ import annotations

import math
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import yourdfpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from bricard_hand_driver.sim.core import send_control
from bricard_hand_driver.stack import (
    Process,
    call_service,
    executable,
    ros_client_node,
    start_hand,
    start_sim,
    until_ready,
    wait_for,
)
from bricard_hand_msgs_py import names, qos

FINGER_IDS = (4, 5, 6)


@dataclass
class Hand:
    namespace: str
    prefix: str
    ports: dict[str, Any]
    procs: list[Process]
    states: list[str] = field(default_factory=list)
    joints: list[JointState] = field(default_factory=list)
    palm: list[JointState] = field(default_factory=list)
    forces: list[WrenchStamped] = field(default_factory=list)
    markers: list[MarkerArray] = field(default_factory=list)
    clients: dict[str, Any] = field(default_factory=dict)

    def control(self, cmd: str, **args: Any) -> Any:
        return send_control(self.ports["control"], {"cmd": cmd, **args})

    @property
    def state(self) -> str:
        return self.states[-1] if self.states else ""

    def call(self, service: str) -> Trigger.Response:
        return call_service(self.clients[service], Trigger.Request(), f"{service} reply")

    def wait_state(self, wanted: set[str], timeout: float) -> str:
        return wait_for(lambda: self.state if self.state in wanted else None, timeout,
                        f"{self.namespace} grasp/state in {sorted(wanted)} (now {self.state!r})")


@dataclass
class Hands:
    left: Hand
    right: Hand
    node: Any
    diagnostics: list[Any] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)


def _subscribe(node: Any, hand: Hand) -> None:
    ns = hand.namespace
    node.create_subscription(String, f"{ns}/{names.GRASP_STATE}",
                             lambda m: hand.states.append(m.data), qos.LATCHED)
    node.create_subscription(JointState, f"{ns}/{names.JOINT_STATES}", hand.joints.append,
                             qos.STATE)
    node.create_subscription(JointState, f"{ns}/{names.PALM_STATE}", hand.palm.append,
                             qos.STATE)
    node.create_subscription(WrenchStamped, f"{ns}/{names.FINGER_FORCES[0]}",
                             hand.forces.append, qos.STATE)
    node.create_subscription(MarkerArray, f"{ns}/{names.PALM_MARKERS}", hand.markers.append,
                             qos.MARKERS)
    for service in (names.GRASP, names.RELEASE):
        hand.clients[service] = node.create_client(Trigger, f"{ns}/{service}")


@pytest.fixture(scope="module")
def hands(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Hands]:
    tmp = tmp_path_factory.mktemp("two_hands")
    sims, procs = [], []
    built = []
    try:
        for side, layout in (("left", "composed"), ("right", "separate")):
            (tmp / side).mkdir()
            sim, ports = start_sim(tmp / side)
            sims.append(sim)
            ns = f"/{side}_hand"
            hand_procs = start_hand(tmp / side, ports, layout, namespace=ns,
                                    shared={"prefix": f"{side}_"})
            procs += hand_procs
            built.append(Hand(ns, f"{side}_", ports, hand_procs))
        with ros_client_node("test_two_hands", namespace="/") as node:
            h = Hands(built[0], built[1], node)

            def on_diagnostics(msg: DiagnosticArray) -> None:
                with h.lock:
                    h.diagnostics.extend(msg.status)

            node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diagnostics,
                                     qos.DIAGNOSTICS)
            for hand in built:
                _subscribe(node, hand)
            for hand in built:
                wait_for(lambda hand=hand: hand.state == "idle" and hand.palm and hand.forces,
                         40, f"{hand.namespace}: idle, palm/state and forces")
                _relax_stream_timeouts(node, hand)
            yield h
    finally:
        for proc in reversed(procs):
            proc.stop()
        for sim in sims:
            sim.stop()


#: The grasp controllers' stream timeouts in this module [s], at run time.  Two whole hands
#: (eight processes) and this client share two cores here: at loads of 10-14 both hands'
#: streams went quiet for 200-520 ms at once and the grasps faulted with no fault injected.
#: What this module checks is that the hands stay apart; the fault suite judges the
#: defaults (0.1-0.5 s) under load.
STREAM_TIMEOUTS = {"sensor_timeout": 2.0, "servo_timeout": 2.0, "link_timeout_s": 3.0}


def _relax_stream_timeouts(node: Any, hand: Hand) -> None:
    client = node.create_client(SetParameters, f"{hand.namespace}/grasp_controller/set_parameters")
    request = SetParameters.Request(parameters=[
        Parameter(name, value=value).to_parameter_msg() for name, value in STREAM_TIMEOUTS.items()])
    reply = call_service(client, request, "set_parameters", resend_after=2.0)
    assert all(r.successful for r in reply.results), [r.reason for r in reply.results]


_DESCRIPTIONS: dict[str, list[str]] = {}


def _late_description(node: Any, namespace: str) -> str:
    """A subscription made now, long after the driver published: transient local delivers
    it.  (Kept: destroying a subscription under a spinning executor breaks the executor.)"""
    if namespace not in _DESCRIPTIONS:
        got: list[str] = []
        node.create_subscription(String, f"{namespace}/{names.ROBOT_DESCRIPTION}",
                                 got.append, qos.LATCHED)
        _DESCRIPTIONS[namespace] = got
    got = _DESCRIPTIONS[namespace]
    return wait_for(lambda: got[0].data if got else None, 20, f"{namespace} robot_description")


def _load(text: str, path: Path) -> yourdfpy.URDF:
    path.write_text(text)
    return yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False,
                              load_collision_meshes=False)


def test_description_reaches_a_late_subscriber_and_names_every_published_joint(
    hands: Hands, tmp_path: Path
) -> None:
    for hand in (hands.left, hands.right):
        robot = _load(_late_description(hands.node, hand.namespace), tmp_path / "hand.urdf")
        assert robot.base_link == f"{hand.prefix}palm_base"
        assert all(link.startswith(hand.prefix) for link in robot.link_map)
        moving = set(robot.actuated_joint_names)
        # a cycle with every servo read: the six servos first, then every other joint
        count = len(moving)
        msg = wait_for(lambda hand=hand, count=count: next(
            (m for m in reversed(hand.joints) if len(m.name) == count), None),
            10, f"{hand.namespace} joint_states with every joint")
        assert list(msg.name[:6]) == [hand.prefix + n for n in names.SERVO_NAMES]
        assert set(msg.name) == moving and len(msg.name) == len(moving)
        assert len(msg.position) == len(msg.velocity) == len(msg.effort) == len(msg.name)
        assert all(math.isfinite(v) for v in msg.position)
        assert all(math.isnan(v) for v in msg.velocity[6:])  # estimates have no velocity
        # every joint_states message names only URDF joints
        for m in list(hand.joints)[-50:]:
            assert set(m.name) <= moving


def test_forward_kinematics_of_the_published_values_matches_palm_state(
    hands: Hands, tmp_path: Path
) -> None:
    hand = hands.left
    robot = _load(_late_description(hands.node, hand.namespace), tmp_path / "left.urdf")
    hand.control("object_remove")
    pub = hands.node.create_publisher(Float64, f"{hand.namespace}/{names.PALM_HEIGHT_CMD}",
                                      qos.COMMAND)
    wait_for(lambda: pub.get_subscription_count() > 0, 10, "kinematics node")
    time.sleep(0.5)  # the far side of that discovery
    for height in (0.110, 0.070, 0.040):
        _command_height(pub, hand, height)
        time.sleep(0.3)  # settled
        joints = next(m for m in reversed(hand.joints) if len(m.name) >= 18)
        l1, l2, l3 = hand.palm[-1].position
        robot.update_cfg(dict(zip(joints.name, joints.position, strict=True)))
        for i in (1, 2, 3):
            m = robot.get_transform(f"{hand.prefix}palm_m{i}", f"{hand.prefix}palm_base")[:3, 3]
            n = robot.get_transform(f"{hand.prefix}palm_n{i}", f"{hand.prefix}palm_base")[:3, 3]
            assert abs(math.hypot(m[0], m[1]) - l1) < 5e-4 and abs(m[2]) < 5e-4
            assert abs(math.hypot(n[0], n[1]) - l2) < 5e-4 and abs(n[2] - l3) < 5e-4
        # the fingertip frames are in the tree, above the N triangle
        tip = robot.get_transform(f"{hand.prefix}finger_1_tip", f"{hand.prefix}palm_base")
        assert tip[2, 3] > l3


def _command_height(pub: Any, hand: Hand, height: float, timeout: float = 30.0) -> None:
    """Publish the height until the palm is there: a command sent while discovery is still
    one-sided is lost, and repeating a height command is harmless."""
    deadline = time.monotonic() + timeout
    while True:
        pub.publish(Float64(data=height))
        try:
            wait_for(lambda: hand.palm and abs(hand.palm[-1].position[2] - height) < 0.002,
                     2.0, f"palm at {height} m")
            return
        except TimeoutError:
            if time.monotonic() > deadline:
                raise


def test_frames_carry_the_prefix(hands: Hands) -> None:
    for hand in (hands.left, hands.right):
        assert hand.forces[-1].header.frame_id == f"{hand.prefix}finger_1_tip"
        marker = wait_for(lambda hand=hand: hand.markers[-1] if hand.markers else None, 10,
                          f"{hand.namespace} palm/markers")
        assert marker.markers[0].header.frame_id == f"{hand.prefix}palm_base"


def _finger_angles(hand: Hand) -> list[float]:
    msg = hand.joints[-1]
    return [msg.position[list(msg.name).index(hand.prefix + f)] for f in names.FINGER_SERVOS]


def test_a_grasp_on_the_left_leaves_the_right_idle(hands: Hands) -> None:
    left, right = hands.left, hands.right
    left.control("object_place", name="sphere_120")
    right_before = _finger_angles(right)
    right_states = len(right.states)
    assert until_ready(lambda: left.call(names.GRASP)).success
    left.wait_state({"holding"}, 60)
    assert right.states[right_states - 1:] == ["idle"]
    assert _finger_angles(right) == pytest.approx(right_before, abs=0.02)
    assert left.call(names.RELEASE).success
    left.wait_state({"idle"}, 10)


def test_an_error_bit_on_the_lefts_finger_faults_only_the_lefts_grasp(hands: Hands) -> None:
    left, right = hands.left, hands.right
    for hand in (left, right):
        hand.control("object_place", name="sphere_120")
        assert until_ready(lambda hand=hand: hand.call(names.GRASP)).success
    for hand in (left, right):
        hand.wait_state({"holding"}, 60)
    right_states = len(right.states)
    left.control("servo_error_bits", id=FINGER_IDS[1], set=0x04)  # overheat on finger_2
    try:
        left.wait_state({"fault"}, 30)
        time.sleep(2.0)  # two more diagnostics periods: the right must not follow
        # the right keeps its grip (holding, or squeezing again after a slip), never faults
        assert right.state in {"holding", "squeezing"}, right.states[right_states:]
        assert "fault" not in right.states[right_states:]
    finally:
        left.control("servo_error_bits", id=FINGER_IDS[1], clear=0xFF)
    for hand in (left, right):
        hand.call(names.RELEASE)


def test_the_rights_diagnostics_never_name_the_lefts_ports(hands: Hands) -> None:
    with hands.lock:
        statuses = list(hands.diagnostics)
    left_ports = {hands.left.ports["servo_port"], hands.left.ports["sensor_port"]}
    right = [s for s in statuses if s.name.startswith("/right_hand/driver: ")]
    left = [s for s in statuses if s.name.startswith("/left_hand/driver: ")]
    assert right and left
    assert {s.name.split(": ", 1)[1] for s in right} >= {
        *(f"servo {n}" for n in names.SERVO_NAMES), "servo bus", "sensor link"}
    for status in right:
        text = " ".join([status.name, status.message, status.hardware_id,
                         *(f"{kv.key}={kv.value}" for kv in status.values)])
        assert not any(port in text for port in left_ports), text
        assert "/right_hand" in status.hardware_id
    assert any(hands.left.ports["servo_port"] in s.hardware_id for s in left)
    assert any(hands.left.ports["sensor_port"] in s.hardware_id for s in left
               if s.name.endswith("sensor link"))


# -- refused at start -------------------------------------------------------------------------
DRIVER = ("bricard_hand_driver", "driver_node")


@pytest.mark.parametrize(
    ("node", "param", "value", "reason"),
    [
        (DRIVER, "prefix", "left hand", "prefix = 'left hand' cannot start a ROS name"),
        (DRIVER, "prefix", "1st_", "prefix = '1st_' cannot start a ROS name"),
        (DRIVER, "finger.phalanx_lengths", "[0.055,-0.04,0.03]",
         "finger.phalanx_lengths[1] = -0.04 m: must be > 0"),
        (DRIVER, "finger.joint_max", "[1.6,-0.5,1.6]",
         "finger.joint_min[1] = 0.0 rad, finger.joint_max[1] = -0.5 rad: a joint range needs "
         "min < max"),
        (("bricard_hand_kinematics", "kinematics_node"), "prefix", "a/b",
         "prefix = 'a/b' cannot start a ROS name"),
        (("bricard_hand_driver", "grasp_node"), "prefix", "x__", "prefix = 'x__' cannot start"),
    ],
)
def test_parameters_that_make_no_valid_description_are_refused_at_start(
    tmp_path: Path, node: tuple[str, str], param: str, value: str, reason: str
) -> None:
    cmd = [str(executable(*node)), "--ros-args",
           "-r", "__ns:=/refused_hand", "-p", f"{param}:={value}",
           "-p", "servo_port:=/nonexistent", "-p", "sensor_port:=/nonexistent"]
    install = executable(*node).parents[3]
    result = subprocess.run(  # noqa: S603 - our own executable
        ["bash", "-c", '. "$0/setup.sh" && exec "$@"', str(install), *cmd],
        capture_output=True, text=True, timeout=60, cwd=tmp_path,
    )
    assert result.returncode == 2, result.stdout + result.stderr
    assert "refused to start" in result.stderr and reason in result.stderr, result.stderr
    assert "Traceback" not in result.stderr
