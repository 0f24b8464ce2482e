"""End to end on the simulated hand: driver + kinematics nodes from install/, hardware_sim on ptys.

A test node talks to the stack only through the public topics and services; what reaches the
servos is read back from the simulator's own record of the bytes it received.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from bricard_hand_driver.feetech.units import rad_to_ticks
from bricard_hand_driver.sim.core import send_control
from bricard_hand_driver.stack import (
    NAMESPACE,
    Process,
    call_service,
    on_spin_thread,
    ros_client_node,
    start_node,
    start_sim,
    wait_for,
)
from bricard_hand_kinematics.config import palm_from_params, palm_params
from bricard_hand_msgs_py import names, qos

# Servos start away from their centres (inside the configured limits) to catch any jump.
INITIAL = {1: 1900, 2: 2200, 3: 2100, 4: 2000, 5: 2300, 6: 2100}
PALM_IDS = (1, 2, 3)
PRESETS = {"closed": 0.110, "half": 0.070, "open": 0.030}


@dataclass
class Hand:
    tmp: Path
    sim: Process
    ports: dict[str, Any]
    driver: Process
    kinematics: Process
    node: Any
    palm_state: list[JointState] = field(default_factory=list)
    joint_states: list[JointState] = field(default_factory=list)

    def control(self, cmd: str, **args: Any) -> Any:
        return send_control(self.ports["control"], {"cmd": cmd, **args})

    def goals(self, since: float = -math.inf) -> list[list[float]]:
        return self.control("servo_goal_log", since=since)

    def positions(self) -> dict[int, int]:
        return {s["id"]: s["position_ticks"] for s in self.control("servo_state")}


#: The bound on a palm command's effect on the bus [s]: generous, never a speed bar.
SETTLE_S = 10.0


def _expected_ticks(height: float) -> list[int]:
    palm, transmission = palm_from_params({p.name: p.default for p in palm_params()})
    return [rad_to_ticks(a) for a in transmission.servo_angles_from_l1(palm.l1_from_height(height))]


@pytest.fixture(scope="module")
def hand(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Hand]:
    tmp = tmp_path_factory.mktemp("hand")
    start = ",".join(f"{k}={v}" for k, v in INITIAL.items())
    sim, ports = start_sim(tmp, "--initial-positions", start)
    port_params = {"servo_port": ports["servo_port"], "sensor_port": ports["sensor_port"]}
    driver = start_node(tmp, "bricard_hand_driver", "driver_node", port_params)
    kinematics = start_node(tmp, "bricard_hand_kinematics", "kinematics_node")
    with ros_client_node() as node:
        h = Hand(tmp, sim, ports, driver, kinematics, node)
        node.create_subscription(JointState, names.PALM_STATE, h.palm_state.append, qos.STATE)
        node.create_subscription(JointState, names.JOINT_STATES, h.joint_states.append, qos.STATE)
        h.height_pub = node.create_publisher(Float64, names.PALM_HEIGHT_CMD, qos.COMMAND)
        h.mode_pub = node.create_publisher(String, names.PALM_MODE_CMD, qos.COMMAND)
        h.targets_pub = node.create_publisher(JointState, names.SERVO_TARGETS, qos.COMMAND)
        h.torque = node.create_client(SetBool, names.TORQUE_ENABLE)
        h.stop = node.create_client(Trigger, names.STOP)
        try:
            wait_for(lambda: h.joint_states, 30, "joint_states from the driver")
            wait_for(lambda: h.height_pub.get_subscription_count() > 0, 10, "kinematics node")
            wait_for(lambda: h.targets_pub.get_subscription_count() > 0, 10, "driver subscribed")
            # The kinematics node's own servo/targets publisher must be discovered too, or the
            # first height command is published before the driver hears it (and is lost).
            wait_for(lambda: any(i.node_name == names.KINEMATICS_NODE for i in
                                 node.get_publishers_info_by_topic(names.SERVO_TARGETS)),
                     10, "the kinematics node's servo/targets publisher")
            time.sleep(0.5)  # the driver's side of that discovery
            yield h
        finally:
            for proc in (kinematics, driver, sim):
                proc.stop()


def _call(client: Any, request: Any) -> Any:
    # Torque on/off, stop and a refused parameter change may all be asked twice.
    return call_service(client, request, "service reply", resend_after=2.0)


def _settle_on_height(hand: Hand, height: float) -> None:
    expected = _expected_ticks(height)

    def reached() -> bool:
        pos = hand.positions()
        return all(abs(pos[i] - t) <= 2 for i, t in zip(PALM_IDS, expected, strict=True))

    # The move itself takes ~0.3 s; the bound is generous (a loaded host delays the command,
    # seen: over 1 s at load 2): how fast commands reach the bus is bench/latency.py's.
    wait_for(reached, SETTLE_S, f"palm servos at transmission(IK({height})) = {expected} ticks")

    def palm_reports() -> bool:
        return bool(hand.palm_state) and abs(hand.palm_state[-1].position[2] - height) <= 5e-4

    wait_for(palm_reports, SETTLE_S, f"palm/state L3 = {height} m within 0.5 mm")


def test_01_startup_writes_no_goal_but_the_present_positions(hand: Hand) -> None:
    goals = hand.goals()
    assert goals, "activation must write the hold goals"
    for _, servo_id, ticks in goals:
        assert ticks == INITIAL[int(servo_id)], f"servo {servo_id} got goal {ticks} at startup"
    assert hand.positions() == INITIAL  # nothing moved
    assert hand.control("servo_limit_violations")["count"] == 0


def test_02_height_command_moves_the_palm_there(hand: Hand) -> None:
    hand.height_pub.publish(Float64(data=0.05))
    _settle_on_height(hand, 0.05)


@pytest.mark.parametrize("mode", list(PRESETS))
def test_03_every_preset_works(hand: Hand, mode: str) -> None:
    hand.mode_pub.publish(String(data=mode))
    _settle_on_height(hand, PRESETS[mode])


BAD_HEIGHTS = [math.nan, math.inf, -math.inf, -0.01, 0.0, 0.12, 0.5, 1e300]


def test_04_bad_commands_are_refused_and_never_reach_the_bus(hand: Hand) -> None:
    hand.mode_pub.publish(String(data="half"))
    _settle_on_height(hand, PRESETS["half"])
    time.sleep(0.2)
    mark = time.monotonic()
    for value in BAD_HEIGHTS:
        hand.height_pub.publish(Float64(data=value))
    for mode in ["", "wide", "CLOSED!", "open; rm -rf /", "x" * 10000]:
        hand.mode_pub.publish(String(data=mode))
    bad_targets = [
        JointState(name=["palm_1"], position=[math.nan]),
        JointState(name=["palm_1", "palm_2"], position=[0.1]),
        JointState(name=["thumb"], position=[0.1]),
        JointState(name=["palm_1", "palm_1"], position=[0.1, 0.1]),
        JointState(name=[], position=[]),
        JointState(name=["finger_1"], position=[3.0]),  # above its 2.6 rad limit
        JointState(name=["palm_1", "finger_2"], position=[0.0, -1.0]),  # one bad: none written
    ]
    for msg in bad_targets:
        hand.targets_pub.publish(msg)
    time.sleep(1.0)
    assert hand.goals(since=mark) == []
    # Each refusal is logged as its message is taken: on a loaded host, maybe after the sleep.
    for proc, words in ((hand.kinematics, ("palm/height_cmd refused", "outside the workspace",
                                           "palm/mode_cmd refused",
                                           "allowed: closed, half, open")),
                        (hand.driver, ("servo/targets refused, nothing written",))):
        wait_for(lambda proc=proc, words=words: all(w in proc.log_text() for w in words), 10,
                 f"{words} in the log")
    assert hand.driver.alive() and hand.kinematics.alive()


def test_05_torque_off_relaxes_and_on_holds_without_a_jump(hand: Hand) -> None:
    reply = _call(hand.torque, SetBool.Request(data=False))
    assert reply.success, reply.message
    states = hand.control("servo_state")
    assert not any(s["torque_enabled"] for s in states)
    hand.control("servo_external_torque", id=4, nm=0.0)
    mark = time.monotonic()
    before = hand.positions()
    reply = _call(hand.torque, SetBool.Request(data=True))
    assert reply.success, reply.message
    assert all(s["torque_enabled"] for s in hand.control("servo_state"))
    for _, servo_id, ticks in hand.goals(since=mark):
        assert abs(ticks - before[int(servo_id)]) <= 1


def test_06_stop_holds_every_servo_where_it_is(hand: Hand) -> None:
    hand.mode_pub.publish(String(data="open"))
    wait_for(lambda: any(s["moving"] for s in hand.control("servo_state")), SETTLE_S,
             "palm moving")
    reply = _call(hand.stop, Trigger.Request())
    assert reply.success, reply.message
    time.sleep(0.3)
    first = hand.positions()
    time.sleep(0.3)
    assert hand.positions() == first, "servos kept moving after stop"
    assert not any(s["moving"] for s in hand.control("servo_state"))


def test_07_palm_markers_draw_the_measured_palm_while_someone_listens(hand: Hand) -> None:
    seen: list[MarkerArray] = []
    # Kept to the end of the module: not destroyed while the client node spins.
    hand.node.create_subscription(MarkerArray, names.PALM_MARKERS, seen.append, qos.MARKERS)
    hand.mode_pub.publish(String(data="half"))
    _settle_on_height(hand, PRESETS["half"])
    mark = len(seen)
    wait_for(lambda: len(seen) > mark + 2, 5.0, "palm/markers (10 Hz)")
    markers = seen[-1].markers
    assert markers and all(m.header.frame_id == "palm_base" for m in markers)
    top = max(p.z for m in markers for p in m.points)
    assert abs(top - hand.palm_state[-1].position[2]) < 1e-3, "markers not at the palm height"


@pytest.mark.parametrize(("node_name", "name", "value"), [
    (names.DRIVER_NODE, "cycle_rate", 100.0),
    (names.DRIVER_NODE, "servo_port", "/dev/null"),
    (names.KINEMATICS_NODE, "presets.open", 0.04),
])
def test_08_start_only_parameters_refuse_a_run_time_change(
    hand: Hand, node_name: str, name: str, value: Any
) -> None:
    """A parameter read only at start says so, rather than 'set' and nothing changes."""
    client = hand.node.create_client(SetParameters, f"{NAMESPACE}/{node_name}/set_parameters")
    try:
        param = Parameter(name, value=value).to_parameter_msg()
        reply = _call(client, SetParameters.Request(parameters=[param]))
        assert not reply.results[0].successful
        assert "read-only" in reply.results[0].reason
    finally:
        on_spin_thread(hand.node, lambda: hand.node.destroy_client(client))
