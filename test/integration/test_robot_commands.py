"""The README's real-robot command lines, and the launch file's, with hardware_sim's ports.

Each ``ros2 run`` line of the README's "Running on a real robot" block that passes the ports
with ``-p`` runs as written, from install/, with the shipped ``config/hand.yaml`` and the
simulator's port paths in place of ``/dev/...``: the driver must come up active on *those*
ports, whatever the file says.  (rclpy applies the file's node-specific entries after the
``/**`` ones, where ``-p`` lands, so a port in a node-specific section would win; the file
keeps them under ``/**``.)

The launch file cannot run here (no launch package on the Python package index), so it is
checked in two halves: its source passes the port arguments after the parameter file to
every node that runs the driver, and the command line launch_ros builds from that (a second
``--params-file`` keyed ``/**`` for ``hand_node``, which has no ``name=``, and by the node's
full name for ``driver_node``, as ``launch_ros.actions.Node`` writes parameter dicts) brings
the driver up on the simulator's ports.
"""

from __future__ import annotations

import ast
import re
import shlex
from pathlib import Path
from typing import Any

import pytest
import yaml
from geometry_msgs.msg import WrenchStamped
from lifecycle_msgs.srv import GetState
from rcl_interfaces.srv import GetParameters
from sensor_msgs.msg import JointState

from bricard_hand_driver.sim.core import send_control
from bricard_hand_driver.stack import (
    NAMESPACE,
    Process,
    call_service,
    executable,
    install_dir,
    start_sim,
    wait_for,
)
from bricard_hand_driver.stack import ros_client_node as ros_test_node
from bricard_hand_msgs_py import names, qos

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
LAUNCH = ROOT / "src" / "bricard_hand_driver" / "launch" / "bricard_hand.launch.py"
ACTIVE = 3  # lifecycle_msgs/msg/State.PRIMARY_STATE_ACTIVE


def readme_robot_commands() -> list[str]:
    """The ``ros2 run`` lines of the README's real-robot block that pass ports with -p."""
    text = README.read_text()
    section = text[text.index("## Running on a real robot"):]
    block = re.search(r"```bash\n(.*?)```", section, re.S)
    assert block is not None, "no bash block under 'Running on a real robot'"
    joined = block.group(1).replace("\\\n", " ")
    return [line.strip() for line in joined.splitlines()
            if line.strip().startswith("ros2 run ") and "-p servo_port:=" in line]


def as_argv(command: str, ports: dict[str, Any]) -> list[str]:
    """A README line as the argv ``ros2 run`` would exec, with the simulator's ports."""
    words = shlex.split(command.split("#")[0])
    assert words[:2] == ["ros2", "run"], command
    argv = [str(executable(words[2], words[3]))]
    for word in words[4:]:
        if word.endswith("config/hand.yaml"):
            word = str(ROOT / "config" / "hand.yaml")
        elif word.startswith("servo_port:="):
            word = f"servo_port:={ports['servo_port']}"
        elif word.startswith("sensor_port:="):
            word = f"sensor_port:={ports['sensor_port']}"
        argv.append(word)
    return argv


def check_driver_on(ports: dict[str, Any], proc: Process) -> None:
    """The driver is active, its port parameters are the simulator's, and both links carry
    data (joint_states from the bus, fingertip forces from the board)."""
    with ros_test_node("test_robot_commands") as node:
        joints: list[JointState] = []
        forces: list[Any] = []
        node.create_subscription(JointState, names.JOINT_STATES, joints.append, qos.STATE)
        node.create_subscription(WrenchStamped, names.FINGER_FORCES[0], forces.append, qos.STATE)
        state = node.create_client(GetState, f"{names.DRIVER_NODE}/get_state")
        params = node.create_client(GetParameters, f"{names.DRIVER_NODE}/get_parameters")

        def active() -> bool:
            if not state.wait_for_service(timeout_sec=1.0):
                return False
            reply = call_service(state, GetState.Request(), "get_state", resend_after=2.0)
            return reply.current_state.id == ACTIVE

        try:
            wait_for(active, 60, "the driver to be active")
        except TimeoutError:
            raise AssertionError(f"driver not active: {proc.log_text()[-3000:]}") from None
        reply = call_service(params, GetParameters.Request(names=["servo_port", "sensor_port"]),
                             "parameters", resend_after=2.0)
        assert [v.string_value for v in reply.values] == [ports["servo_port"],
                                                          ports["sensor_port"]]
        wait_for(lambda: joints and forces, 30, "joint_states and finger_1/force")
        assert f"on {ports['servo_port']}, sensor board on {ports['sensor_port']}" in \
            proc.log_text()
    stats = send_control(ports["control"], {"cmd": "servo_stats"})
    assert stats["packets_received"] > 0


def test_the_readme_names_both_layouts() -> None:
    commands = readme_robot_commands()
    executables = sorted(shlex.split(c)[3] for c in commands)
    assert executables == ["driver_node", "hand_node"], commands


@pytest.mark.parametrize("index", [0, 1])
def test_readme_robot_command_comes_up_on_the_ports_given_with_p(
        index: int, tmp_path: Path) -> None:
    command = readme_robot_commands()[index]
    sim, ports = start_sim(tmp_path)
    proc = Process(as_argv(command, ports), tmp_path / "node.log")
    try:
        check_driver_on(ports, proc)
    finally:
        proc.stop()
        sim.stop()


# -- the launch file -------------------------------------------------------------------------
def test_the_launch_file_passes_the_ports_after_the_parameter_file() -> None:
    tree = ast.parse(LAUNCH.read_text())
    ports_keys: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "ports" for t in node.targets):
            assert isinstance(node.value, ast.Dict)
            ports_keys = {k.value for k in node.value.keys if isinstance(k, ast.Constant)}
    assert ports_keys == {"servo_port", "sensor_port"}
    driver_nodes = 0
    for call in ast.walk(tree):
        if not (isinstance(call, ast.Call) and any(
                isinstance(a, ast.Constant) and a.value in ("hand_node", "driver_node")
                for a in call.args)):
            continue
        lists = [a for a in call.args if isinstance(a, ast.List)]
        lists += [k.value for k in call.keywords
                  if k.arg == "parameters" and isinstance(k.value, ast.List)]
        assert len(lists) == 1, ast.dump(call)
        order = [e.id for e in lists[0].elts if isinstance(e, ast.Name)]
        assert order.index("params") < order.index("ports"), order
        driver_nodes += 1
    assert driver_nodes == 2


@pytest.mark.parametrize(("executable_name", "node_name"), [("hand_node", None),
                                                            ("driver_node", "driver")])
def test_the_launch_command_line_comes_up_on_the_launch_ports(
        executable_name: str, node_name: str | None, tmp_path: Path) -> None:
    sim, ports = start_sim(tmp_path)
    key = "/**" if node_name is None else f"{NAMESPACE}/{node_name}"
    launch_params = tmp_path / "launch_params_ports.yaml"
    launch_params.write_text(yaml.dump({key: {"ros__parameters": {
        "servo_port": ports["servo_port"], "sensor_port": ports["sensor_port"]}}}))
    argv = [str(executable("bricard_hand_driver", executable_name)), "--ros-args"]
    if node_name is not None:
        argv += ["-r", f"__node:={node_name}"]
    installed = install_dir() / "bricard_hand_driver" / "share" / "bricard_hand_driver"
    argv += ["-r", f"__ns:={NAMESPACE}", "--params-file", str(installed / "config" / "hand.yaml"),
             "--params-file", str(launch_params)]
    proc = Process(argv, tmp_path / "node.log")
    try:
        check_driver_on(ports, proc)
    finally:
        proc.stop()
        sim.stop()
