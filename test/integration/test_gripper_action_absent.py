"""Where control_msgs cannot be imported the grasp controller runs without gripper_cmd: one log
line says why and its services work (its own module: the stacks of ``test_gripper_action.py``
share the namespace and must be gone).

The node starts from install/ as ``ros2 run`` starts it, and then the directory control_msgs
is imported from is taken out of its ``PYTHONPATH`` (after the workspace's setup file, which
may chain to the control_msgs build when the workspace was built with it sourced).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from std_msgs.msg import String
from std_srvs.srv import Trigger

from bricard_hand_driver.stack import NAMESPACE, Process, call_service, executable, wait_for
from bricard_hand_driver.stack import ros_client_node as ros_test_node
from bricard_hand_msgs_py import names, qos

control_msgs = pytest.importorskip(
    "control_msgs", reason="control_msgs is not installed at all: every test runs without it")

ROOT = Path(__file__).resolve().parents[2]
WITHOUT = ('keep=""; IFS=:; for p in $PYTHONPATH; do [ "${p%/}" = "$0" ] || '
           'keep="${keep:+$keep:}$p"; done; export PYTHONPATH="$keep"; exec "$@"')


def test_without_control_msgs_the_grasp_controller_runs_without_the_action(
        tmp_path: Path) -> None:
    site = os.path.dirname(os.path.dirname(control_msgs.__file__))
    cmd = ["bash", "-c", WITHOUT, site, str(executable("bricard_hand_driver", "grasp_node")),
           "--ros-args", "-r", f"__ns:={NAMESPACE}", "--params-file",
           str(ROOT / "config" / "sim.yaml")]
    proc = Process(cmd, tmp_path / "grasp_node.log")
    try:
        with ros_test_node("test_no_control_msgs") as node:
            states: list[str] = []
            node.create_subscription(String, names.GRASP_STATE, lambda m: states.append(m.data),
                                     qos.LATCHED)
            wait_for(lambda: "gripper_cmd action off: control_msgs is not importable" in
                     proc.log_text(), 60, "the log line saying why")
            assert proc.log_text().count("gripper_cmd action off") == 1
            wait_for(lambda: states and states[-1] == "idle", 30, "grasp/state idle")
            client = node.create_client(Trigger, names.RELEASE)
            # A release of an idle controller changes nothing, so it may be sent again.
            reply = call_service(client, Trigger.Request(), "release", resend_after=2.0)
            assert reply.success, reply.message
    finally:
        proc.stop()
