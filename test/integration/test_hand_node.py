"""``hand_node``: the three nodes in one process, from install/, on hardware_sim.

The grasps themselves run on both layouts in test_grasp.py; this checks what is particular
to the composed process: the three nodes with their usual names, the palm commanded through
the kinematics node inside it, the grasp controller's goals going straight to the driver
(not over servo/targets), and a SIGTERM that exits 0 with the servos relaxed.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Iterator
from typing import Any

import pytest
from rclpy.qos import HistoryPolicy, QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from bricard_hand_driver.sim.core import send_control
from bricard_hand_driver.stack import (
    Process,
    call_service,
    on_spin_thread,
    ros_client_node,
    start_hand,
    start_sim,
    wait_for,
)
from bricard_hand_msgs_py import names, qos

PALM_IDS = (1, 2, 3)
FINGER_IDS = (4, 5, 6)


@pytest.fixture(scope="module")
def hand(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    tmp = tmp_path_factory.mktemp("hand_node")
    sim, ports = start_sim(tmp)
    (proc,) = start_hand(tmp, ports, "composed")
    with ros_client_node("test_hand_node") as node:
        palm: list[JointState] = []
        node.create_subscription(JointState, names.PALM_STATE, palm.append, qos.STATE)
        states: list[str] = []  # grasp/state
        node.create_subscription(String, names.GRASP_STATE, lambda m: states.append(m.data),
                                 qos.LATCHED)
        height_pub = node.create_publisher(Float64, names.PALM_HEIGHT_CMD, qos.COMMAND)
        try:
            wait_for(lambda: palm and states and states[-1] == "idle", 30,
                     "palm/state and an idle grasp controller")
            wait_for(lambda: height_pub.get_subscription_count() > 0, 10, "kinematics node")
            time.sleep(0.5)  # the far side of that discovery
            yield {"proc": proc, "ports": ports, "node": node, "palm": palm,
                   "height_pub": height_pub, "sim": sim, "states": states}
        finally:
            proc.stop()
            sim.stop()


def _call(client: Any) -> Trigger.Response:
    return call_service(client, Trigger.Request(), "service reply")


def _control(hand: dict[str, Any], cmd: str, **args: Any) -> Any:
    return send_control(hand["ports"]["control"], {"cmd": cmd, **args})


def test_one_process_serves_the_three_nodes_by_their_usual_names(hand: dict[str, Any]) -> None:
    node = hand["node"]
    wanted = {names.DRIVER_NODE, names.KINEMATICS_NODE, names.GRASP_NODE}
    found = wait_for(
        lambda: wanted <= {n for n, ns in node.get_node_names_and_namespaces()
                           if ns == "/bricard_hand"} or None,
        10, f"nodes {sorted(wanted)} in /bricard_hand",
    )
    assert found
    assert hand["proc"].alive()


def test_grasp_goals_are_on_servo_applied_targets_and_reach_the_bus_once(
    hand: dict[str, Any],
) -> None:
    """Attached, the goals go straight to the driver, which publishes the ones it took on
    servo/applied_targets for whoever watches; each reaches the bus once."""
    node = hand["node"]
    seen: list[JointState] = []
    # Every message counted: with the interface's depth of 10, a client whose executor falls
    # behind the grasp's goal stream (hundreds a second) loses the oldest, and the count of
    # bus writes per message seen grows (seen: 1149 finger writes, 319 messages taken).
    every = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=qos.COMMAND.reliability,
                       durability=qos.COMMAND.durability)
    sub = node.create_subscription(JointState, names.SERVO_APPLIED_TARGETS, seen.append, every)
    grasp = node.create_client(Trigger, names.GRASP)
    release = node.create_client(Trigger, names.RELEASE)
    try:
        wait_for(lambda: len(node.get_publishers_info_by_topic(
            f"/bricard_hand/{names.SERVO_APPLIED_TARGETS}")) >= 1, 10,
            "the servo/applied_targets publisher")
        _control(hand, "object_place", name="sphere_80")
        time.sleep(0.5)  # matched on the driver's side, and asked for (every 0.1 s)
        mark = time.monotonic()
        assert _call(grasp).success
        wait_for(lambda: hand["states"][-1] in {"holding", "empty", "fault", "lost"}, 20,
                 "the grasp to end")
        assert hand["states"][-1] == "holding", hand["states"][-5:]
        time.sleep(0.3)
        finger_msgs = [m for m in seen if set(m.name) <= set(names.FINGER_SERVOS)]
        assert len(finger_msgs) > 20, "no finger goals seen on servo/applied_targets"
        writes = [g for g in _control(hand, "servo_goal_log", since=mark)
                  if int(g[1]) in FINGER_IDS]
        # one write per goal message (three servos each) at most: nothing applied twice
        assert len(writes) <= 3 * len(finger_msgs) + 9, (len(writes), len(finger_msgs))
    finally:
        assert _call(release).success
        wait_for(lambda: hand["states"][-1] == "idle", 10, "idle after release")
        _control(hand, "object_remove")
        on_spin_thread(node, lambda: node.destroy_subscription(sub))


def test_a_height_command_moves_the_palm_through_the_kinematics_node(
    hand: dict[str, Any],
) -> None:
    for height in (0.05, 0.09):
        hand["height_pub"].publish(Float64(data=height))
        wait_for(lambda h=height: abs(hand["palm"][-1].position[2] - h) <= 5e-4, 3,
                 f"palm/state L3 = {height} m")


def test_sigterm_exits_0_and_relaxes_every_servo(hand: dict[str, Any]) -> None:
    proc: Process = hand["proc"]
    assert all(s["torque_enabled"] for s in _control(hand, "servo_state"))
    proc.signal(signal.SIGTERM)
    code = proc.popen.wait(timeout=15)
    assert code == 0, proc.log_text()[-3000:]
    assert not any(s["torque_enabled"] for s in _control(hand, "servo_state"))
    assert "Traceback" not in proc.log_text()
