"""Nodes started in any order: a command sent before the driver is there is not lost silently.

Right after start-up a node's ``servo/targets`` publisher may not be matched to the driver
yet; a palm command published then would vanish.  The kinematics node keeps the newest one
for ``pending_timeout`` and sends it once a subscriber appears; the grasp node refuses a grasp
(whose preshape goals go out once) until the driver listens.  Here a plain subscriber on
``servo/targets`` stands in for the driver, so no hardware_sim is needed.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from bricard_hand_driver.stack import (
    Process,
    call_service,
    on_spin_thread,
    ros_client_node,
    start_node,
    wait_for,
)
from bricard_hand_msgs_py import names, qos


@pytest.fixture(scope="module")
def lone_nodes(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Any, Path]]:
    tmp = tmp_path_factory.mktemp("startup")
    kinematics = start_node(tmp, "bricard_hand_kinematics", "kinematics_node",
                            {"pending_timeout": 1.0})
    grasp = start_node(tmp, "bricard_hand_driver", "grasp_node")
    procs: list[Process] = [kinematics, grasp]
    try:
        with ros_client_node("startup_test") as node:
            yield node, tmp
    finally:
        for proc in procs:
            proc.stop()


def _targets_seen_after_subscribing(node: Any, height: float, delay: float) -> list[JointState]:
    pub = node.create_publisher(Float64, names.PALM_HEIGHT_CMD, qos.COMMAND)
    wait_for(lambda: pub.get_subscription_count() > 0, 30, "the kinematics node")
    time.sleep(0.3)
    pub.publish(Float64(data=height))  # nobody listens on servo/targets yet
    time.sleep(delay)
    seen: list[JointState] = []
    sub = node.create_subscription(JointState, names.SERVO_TARGETS, seen.append, qos.COMMAND)
    try:
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and not seen:
            time.sleep(0.02)
        time.sleep(0.2)
        return list(seen)
    finally:
        on_spin_thread(node, lambda: (node.destroy_subscription(sub), node.destroy_publisher(pub)))


# First: the other tests subscribe to servo/targets for a while, and the removal of a
# subscription takes a moment to be seen.
def test_a_grasp_before_the_driver_listens_is_refused_with_the_reason(lone_nodes: Any) -> None:
    node, _ = lone_nodes
    client = node.create_client(Trigger, names.GRASP)
    # A grasp without a driver is refused and runs nothing, so it may be sent again: this
    # client is new and the grasp node has just started, the case whose first reply a loaded
    # host drops (see call_service).
    reply = call_service(client, Trigger.Request(), "the grasp reply", timeout=30,
                         resend_after=2.0)
    assert not reply.success
    assert "no driver" in reply.message and names.SERVO_TARGETS in reply.message


def test_a_palm_command_before_the_driver_is_sent_when_it_appears(lone_nodes: Any) -> None:
    node, tmp = lone_nodes
    seen = _targets_seen_after_subscribing(node, 0.05, delay=0.0)
    assert len(seen) == 1, f"expected the one pending command, saw {len(seen)}"
    assert list(seen[0].name) == list(names.PALM_SERVOS)
    wait_for(lambda: "no driver subscribed" in (tmp / "kinematics_node.log").read_text(), 5,
             "the kinematics node saying it keeps the command")


def test_a_palm_command_older_than_the_timeout_is_dropped_with_a_warning(
    lone_nodes: Any,
) -> None:
    node, tmp = lone_nodes
    seen = _targets_seen_after_subscribing(node, 0.06, delay=1.5)  # pending_timeout is 1 s
    assert seen == []
    wait_for(lambda: "palm command dropped" in (tmp / "kinematics_node.log").read_text(), 5,
             "the drop warning in the kinematics log")
