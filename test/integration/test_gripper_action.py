"""gripper_cmd (control_msgs/action/GripperCommand) from another process, on both layouts.

The test node is a plain rclpy ActionClient, as MoveIt's gripper controller handle is: goals
close on a catalogue object in hardware_sim (the hand physics) and come back stalled at the
requested fingertip force, open goals come back with reached_goal, bad goals are rejected at
goal time with the reason in the controller's log, a newer goal pre-empts an older one, a
cancel holds the fingers, and a service request ends a running goal.  Skipped, saying why,
where control_msgs is not installed (``make test`` builds it where ``../shared/ros`` is).
"""

from __future__ import annotations

import math
import re
import statistics
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest

try:
    from control_msgs.action import GripperCommand
except ImportError as exc:
    pytest.skip(f"control_msgs is not importable ({exc}): the gripper_cmd action is off; "
                "make test builds control_msgs where ../shared/ros is", allow_module_level=True)

from action_msgs.msg import GoalStatus
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.srv import SetParameters
from rclpy.action import ActionClient
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from bricard_hand_driver.sim.core import send_control
from bricard_hand_driver.sim.objects import get_object
from bricard_hand_driver.stack import (
    LAYOUTS,
    Process,
    SpinThreadCalls,
    TriggerClients,
    call_service,
    start_hand,
    start_sim,
    wait_for,
)
from bricard_hand_driver.stack import ros_client_node as ros_test_node
from bricard_hand_msgs_py import names, qos

OBJECT = "sphere_80"
CLOSED = 2.5  # closed_angles_rad in config/sim.yaml: the largest closing goal


@dataclass
class Hand:
    layout: str
    ports: dict[str, Any]
    procs: list[Process]
    node: Any
    client: Any = None
    calls: Any = None  # SpinThreadCalls: the action client's requests go out on the spin thread
    states: list[str] = field(default_factory=list)
    forces: list[list[tuple[float, float]]] = field(default_factory=lambda: [[], [], []])
    fingers: list[tuple[float, list[float]]] = field(default_factory=list)
    triggers: Any = None  # TriggerClients, made at start

    def control(self, cmd: str, **args: Any) -> Any:
        return send_control(self.ports["control"], {"cmd": cmd, **args})

    def log(self) -> str:
        return self.procs[-1].log_text()  # the grasp controller's process

    def send(self, position: float, effort: float) -> tuple[Any, list[tuple[float, Any]]]:
        """Send a goal; returns its handle (None: rejected) and the list its feedback fills."""
        feedback: list[tuple[float, Any]] = []
        goal = GripperCommand.Goal()
        goal.command.position, goal.command.max_effort = position, effort
        future = self.calls.call(lambda: self.client.send_goal_async(
            goal, feedback_callback=lambda m: feedback.append((time.monotonic(), m.feedback))))
        handle = wait_for(lambda: future.result() if future.done() else None, 20, "goal reply")
        return (handle if handle.accepted else None), feedback

    def result(self, handle: Any, timeout: float = 30.0) -> Any:
        future = self.calls.call(handle.get_result_async)
        return wait_for(lambda: future.result() if future.done() else None, timeout,
                        "the goal's result")

    def call(self, service: str) -> Trigger.Response:
        return self.triggers.call(service)

    def set_params(self, **values: float) -> None:
        client = self.node.create_client(SetParameters, f"{names.GRASP_NODE}/set_parameters")
        try:
            params = [Parameter(k, value=float(v)).to_parameter_msg() for k, v in values.items()]
            reply = call_service(client, SetParameters.Request(parameters=params), "set",
                                 resend_after=2.0)
            assert all(r.successful for r in reply.results), reply
        finally:
            self.node.destroy_client(client)

    def open_hand(self) -> None:
        """Idle with the fingers open, nothing in the hand (each test starts there)."""
        self.control("object_remove")
        if self.states[-1] != "idle" or max(self.finger_angles()) > 0.05:
            self.call(names.RELEASE)
            wait_for(lambda: self.states[-1] == "idle" and max(self.finger_angles()) < 0.05,
                     20, "open fingers")

    def finger_angles(self) -> list[float]:
        return self.fingers[-1][1]

    def still(self, seconds: float) -> list[float] | None:
        """The finger angles if they have not moved (2 ticks) over the last ``seconds``."""
        now = time.monotonic()
        recent = [a for t, a in self.fingers if t >= now - seconds]
        if len(recent) < 3 or self.fingers[0][0] > now - seconds:
            return None
        ok = all(abs(x - y) <= 0.003 for a in recent for x, y in zip(a, recent[-1], strict=True))
        return recent[-1] if ok else None

    def settled_forces(self, seconds: float = 0.4) -> list[float]:
        start = time.monotonic()
        time.sleep(seconds)
        return [statistics.fmean(f for t, f in series if t >= start) for series in self.forces]


@pytest.fixture(scope="module", params=LAYOUTS)
def hand(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
         ) -> Iterator[Hand]:
    tmp = tmp_path_factory.mktemp(f"gripper-{request.param}")
    sim, ports = start_sim(tmp)
    procs = start_hand(tmp, ports, request.param)
    with ros_test_node("test_gripper_action") as node:
        h = Hand(request.param, ports, procs, node, calls=SpinThreadCalls(node))
        h.triggers = TriggerClients(node, names.GRASP, names.RELEASE)
        node.create_subscription(String, names.GRASP_STATE, lambda m: h.states.append(m.data),
                                 qos.LATCHED)
        for i, topic in enumerate(names.FINGER_FORCES):
            node.create_subscription(
                WrenchStamped, topic,
                lambda m, i=i: h.forces[i].append((time.monotonic(), m.wrench.force.z)),
                qos.STATE)

        def joints(msg: JointState) -> None:
            by = dict(zip(msg.name, msg.position, strict=False))
            if all(n in by for n in names.FINGER_SERVOS):
                h.fingers.append((time.monotonic(), [by[n] for n in names.FINGER_SERVOS]))

        node.create_subscription(JointState, names.JOINT_STATES, joints, qos.STATE)
        h.client = ActionClient(node, GripperCommand, names.GRIPPER_CMD)
        try:
            assert h.client.wait_for_server(timeout_sec=60), h.log()[-3000:]
            wait_for(lambda: h.states and h.states[-1] == "idle" and all(h.forces)
                     and h.fingers, 60, "an idle hand with forces and joint_states")
            # Idle and streaming does not say the controller has been matched with the
            # driver yet (until then it rejects goals as not ready): an open goal, which
            # changes nothing on an open hand, is sent until one is accepted.
            opened = wait_for(lambda: h.send(0.0, 2.0)[0], 30, "an open goal accepted",
                              poll=0.2)
            h.result(opened)
            wait_for(lambda: h.states[-1] == "idle", 20, "grasp/state idle")
            yield h
        finally:
            for proc in reversed(procs):
                proc.stop()
            sim.stop()


#: Faults the grasp machine raises on a late reading (a heavily loaded host): not what these
#: tests ask about.  A test whose grasp ended in one of them runs again, up to ATTEMPTS times.
LOAD_FAULTS = ("servo silent for", "sensor stream stale", "no readings from the driver")
ATTEMPTS = 3


def _load_fault(log: str) -> str | None:
    for reason in re.findall(r"grasp state: fault \((.*)\)", log):
        if any(words in reason for words in LOAD_FAULTS):
            return reason
    return None


def on_healthy_grasps(hand: Hand, body: Callable[[], None]) -> None:
    """Run ``body``; again (at most ATTEMPTS times) if it failed while the grasp faulted on a
    late reading, never when it failed for another reason."""
    faults = []
    for _ in range(ATTEMPTS):
        mark = len(hand.log())
        try:
            body()
            return
        except (AssertionError, TimeoutError):
            fault = _load_fault(hand.log()[mark:])
            if fault is None:
                raise
            faults.append(fault)
            wait_for(lambda: hand.call(names.RELEASE).success, 20, "a release accepted",
                     poll=0.2)
    pytest.fail(f"every attempt faulted on a late reading: {faults}")


@pytest.mark.parametrize(("position", "effort", "words"), [
    (math.nan, 2.0, "not a number"),
    (1.5, 0.0, "must be a fingertip force > 0 N"),
    (1.5, -2.0, "must be a fingertip force > 0 N"),
    (1.5, 40.0, "above the fingertip sensors' range 15 N"),
    (3.0, 2.0, "outside the finger limits: allowed 0 (open) or 0.1..2.5 rad"),
    (1.5, 0.1, "must exceed contact_threshold 0.3 N"),
])
def test_a_bad_goal_is_rejected_and_the_reason_logged(
        hand: Hand, position: float, effort: float, words: str) -> None:
    handle, _ = hand.send(position, effort)
    assert handle is None
    wait_for(lambda: words in hand.log(), 10, f"{words!r} in the controller's log")
    assert hand.states[-1] == "idle"


def test_a_goal_closes_on_the_object_and_returns_stalled_at_max_effort(hand: Hand) -> None:
    def attempt() -> None:
        hand.open_hand()
        hand.control("object_place", name=OBJECT)
        hand.set_params(object_size=get_object(OBJECT).size_m)
        effort = 3.0
        start = time.monotonic()
        handle, feedback = hand.send(CLOSED, effort)
        assert handle is not None
        reply = hand.result(handle)
        took = time.monotonic() - start
        assert reply.status == GoalStatus.STATUS_SUCCEEDED, hand.log()[-3000:]
        result = reply.result
        assert result.stalled and not result.reached_goal
        assert result.effort == pytest.approx(effort, rel=0.1)
        wait_for(lambda: hand.states[-1] == "holding", 5, "grasp/state holding")
        forces = hand.settled_forces()
        for force in forces:
            assert force == pytest.approx(effort, rel=0.1), forces
        # feedback all the way, at 10 Hz or more
        times = [t for t, _ in feedback]
        assert len(times) >= 10 * (took - 1.0), (len(times), took)
        assert max(b - a for a, b in zip(times, times[1:], strict=False)) < 1.0
        assert feedback[-1][1].position > 0.3 and not feedback[0][1].stalled

    on_healthy_grasps(hand, attempt)



def test_an_open_goal_returns_reached_goal_with_the_fingers_open(hand: Hand) -> None:
    def attempt() -> None:
        if hand.states[-1] != "holding":
            hand.control("object_place", name=OBJECT)
            handle, _ = hand.send(CLOSED, 2.0)
            assert hand.result(handle).status == GoalStatus.STATUS_SUCCEEDED
        handle, _ = hand.send(0.0, 1.0)
        assert handle is not None
        reply = hand.result(handle)
        assert reply.status == GoalStatus.STATUS_SUCCEEDED
        assert reply.result.reached_goal and not reply.result.stalled
        assert reply.result.position == pytest.approx(0.0, abs=0.05)
        # The result is the controller's view; this node's joint_states and grasp/state
        # come on their own streams and can arrive a cycle or more after it.
        wait_for(lambda: max(hand.finger_angles()) < 0.06 and hand.states[-1] == "idle", 5,
                 f"joint_states with the fingers open and grasp/state idle (at the result: "
                 f"{hand.finger_angles()}, {hand.states[-1]!r})")

    on_healthy_grasps(hand, attempt)



def test_a_new_goal_pre_empts_the_running_one(hand: Hand) -> None:
    def attempt() -> None:
        hand.open_hand()
        first, feedback = hand.send(CLOSED, 2.0)
        assert first is not None
        wait_for(lambda: feedback and hand.states[-1] == "closing", 20, "the first goal closing")
        second, _ = hand.send(0.0, 1.0)
        assert second is not None
        assert hand.result(first).status == GoalStatus.STATUS_ABORTED
        reply = hand.result(second)
        assert reply.status == GoalStatus.STATUS_SUCCEEDED and reply.result.reached_goal
        wait_for(lambda: "pre-empted by a newer goal" in hand.log(), 10, "the pre-emption logged")

    on_healthy_grasps(hand, attempt)



def test_cancel_holds_the_fingers_where_they_are(hand: Hand) -> None:
    def attempt() -> None:
        hand.open_hand()  # nothing in the hand: the fingers close freely
        handle, feedback = hand.send(CLOSED, 2.0)
        assert handle is not None
        wait_for(lambda: hand.states[-1] == "closing" and max(hand.finger_angles()) > 0.4, 20,
                 "the fingers closing")
        cancel = hand.calls.call(handle.cancel_goal_async)
        wait_for(lambda: cancel.done(), 20, "the cancel reply")
        assert len(cancel.result().goals_canceling) == 1
        reply = hand.result(handle)
        assert reply.status == GoalStatus.STATUS_CANCELED
        wait_for(lambda: hand.states[-1] == "idle", 10, "grasp/state idle")
        held = wait_for(lambda: hand.still(0.2), 10, "the fingers to stand still")
        since = time.monotonic()
        wait_for(lambda: hand.fingers[-1][0] > since + 0.7, 10, "0.7 s more of joint_states")
        later = [a for t, a in hand.fingers if t > since]
        for angles in later:  # not closing on, not opening
            assert angles == pytest.approx(held, abs=0.01)
        assert 0.3 < min(held) < CLOSED - 0.3

    on_healthy_grasps(hand, attempt)



def test_a_service_request_ends_a_running_goal(hand: Hand) -> None:
    def attempt() -> None:
        hand.open_hand()
        handle, _ = hand.send(CLOSED, 2.0)
        assert handle is not None
        wait_for(lambda: hand.states[-1] == "closing", 20, "the goal closing")
        refused = hand.call(names.GRASP)  # a grasp is running: the service is refused
        assert not refused.success and "already running" in refused.message
        assert hand.call(names.RELEASE).success
        reply = hand.result(handle)
        assert reply.status == GoalStatus.STATUS_ABORTED
        wait_for(lambda: "superseded by a release request" in hand.log(), 10,
                 "the release's superseding logged")
        wait_for(lambda: hand.states[-1] == "idle", 20, "released")

    on_healthy_grasps(hand, attempt)
