"""The hand on both executors ``BRICARD_HAND_EXECUTOR`` chooses, and a refused choice.

The nodes spin on rclpy's EventsExecutor by default and on the SingleThreadedExecutor with
``BRICARD_HAND_EXECUTOR=single`` (``bricard_hand_msgs_py.runtime``).  On each (``hand_node``
on both, the three executables on the EventsExecutor) every process logs the executor it
runs, the driver starts itself (its lifecycle's auto-start timer), a subscriber that joins
late still gets the latched ``grasp/state``, a palm height and a finger target reach the
bus, the ``tare`` service (which waits for its window on a thread of its own) and a grasp
are answered, and every process ends with exit code 0 on SIGINT.  Any other value stops the
process before it starts a node, with exit code 2 and the values allowed.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from bricard_hand_driver.feetech.units import rad_to_ticks
from bricard_hand_driver.sim.core import send_control
from bricard_hand_driver.stack import (
    Process,
    TriggerClients,
    start_hand,
    start_sim,
    until_ready,
    wait_for,
)
from bricard_hand_driver.stack import ros_client_node as ros_test_node
from bricard_hand_msgs_py import names, qos
from bricard_hand_msgs_py.runtime import EXECUTOR_ENV, executor_choice

EXECUTOR_CLASS = {"events": "EventsExecutor", "single": "SingleThreadedExecutor"}
FINGER_1_ID = 4
FINGER_TARGET = 0.3  # [rad]


def test_the_choice_is_read_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(EXECUTOR_ENV, raising=False)
    assert executor_choice() == "events"
    monkeypatch.setenv(EXECUTOR_ENV, " Single ")
    assert executor_choice() == "single"
    monkeypatch.setenv(EXECUTOR_ENV, "multi")
    with pytest.raises(ValueError, match="allowed events, single"):
        executor_choice()


@pytest.fixture(scope="module", params=[("events", "composed"), ("events", "separate"),
                                        ("single", "composed")], ids="-".join)
def hand(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
         ) -> Iterator[tuple[str, dict[str, Any], list[Process], Any, TriggerClients]]:
    choice, layout = request.param
    tmp = tmp_path_factory.mktemp(f"executor-{choice}-{layout}")
    with pytest.MonkeyPatch.context() as env:
        env.setenv(EXECUTOR_ENV, choice)
        sim, ports = start_sim(tmp)
        procs = start_hand(tmp, ports, layout)
    try:
        with ros_test_node(f"test_executor_{choice}_{layout}") as node:
            seen: list[JointState] = []
            node.create_subscription(JointState, names.JOINT_STATES, seen.append, qos.STATE)
            triggers = TriggerClients(node, names.TARE, names.GRASP, names.RELEASE)
            wait_for(lambda: seen, 60, "joint_states from the driver (it started itself)")
            yield choice, ports, procs, node, triggers
    finally:
        for proc in reversed(procs):
            proc.stop()
        sim.stop()


def test_every_process_logs_its_executor(hand: tuple) -> None:
    choice, _, procs, _, _ = hand
    for proc in procs:
        wait_for(lambda p=proc: f"executor: {EXECUTOR_CLASS[choice]}" in p.log_text(), 20,
                 f"the executor line ({EXECUTOR_CLASS[choice]}) in {proc.cmd[0]}'s log")


def test_a_late_subscriber_gets_the_latched_grasp_state(hand: tuple) -> None:
    *_, node, _ = hand
    time.sleep(1.0)  # the state was published at start, well before this subscriber
    states: list[str] = []
    # kept to the end: destroyed while the node spins, a subscription can take the spin
    # thread's wait down with it
    node.create_subscription(String, names.GRASP_STATE, lambda m: states.append(m.data),
                             qos.LATCHED)
    wait_for(lambda: states, 20, "the latched grasp/state")
    assert states[0] == "idle", states


def test_commands_reach_the_bus(hand: tuple) -> None:
    _, ports, _, node, _ = hand
    heights = node.create_publisher(Float64, names.PALM_HEIGHT_CMD, qos.COMMAND)
    targets = node.create_publisher(JointState, names.SERVO_TARGETS, qos.COMMAND)
    since = time.monotonic()
    finger_ticks = rad_to_ticks(FINGER_TARGET)

    def written() -> bool:
        goals = send_control(ports["control"], {"cmd": "servo_goal_log", "since": since})
        ids = {int(i) for _, i, _ in goals}
        finger = {int(k) for _, i, k in goals if int(i) == FINGER_1_ID}
        return {1, 2, 3} <= ids and finger_ticks in finger

    def send_and_look() -> bool:  # sent again until it lands: discovery may still run
        heights.publish(Float64(data=0.065))
        targets.publish(JointState(name=["finger_1"], position=[FINGER_TARGET]))
        time.sleep(0.2)
        return written()

    wait_for(send_and_look, 30, "a palm height and a finger target on the bus", poll=0.0)


def test_the_tare_service_answers_after_its_window(hand: tuple) -> None:
    _, _, procs, _, triggers = hand
    # settled either way ("tare on start: tared ..." or "not tared on start: ..."): until
    # then a tare call is refused as already running.  The commands above may have moved a
    # finger before the fingertip stream was up on a loaded host, and a finger not open
    # skips the tare on start; the service takes no such condition.
    wait_for(lambda: "tare on start" in (log := procs[0].log_text()) or
             "tared on start" in log, 30, "the tare on start")
    start = time.monotonic()
    reply: Trigger.Response = triggers.call(names.TARE)
    assert reply.success and reply.message.startswith("tared: offsets"), reply.message
    assert time.monotonic() - start >= 0.2  # the averaging window (0.25 s) has passed


def test_a_grasp_and_a_release_are_answered(hand: tuple) -> None:
    *_, triggers = hand
    grasp = until_ready(lambda: triggers.call(names.GRASP))
    assert grasp.success, grasp.message
    wait_for(lambda: triggers.call(names.RELEASE).success, 20, "a release accepted", poll=0.2)


def test_sigint_ends_every_process_with_0(hand: tuple) -> None:
    _, _, procs, _, _ = hand
    for proc in reversed(procs):
        assert proc.stop() == 0, proc.log_text()[-2000:]


def test_an_unknown_executor_is_refused(tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(EXECUTOR_ENV, "multi")
    sim, ports = start_sim(tmp_path)
    try:
        (proc,) = start_hand(tmp_path, ports, "composed")
        wait_for(lambda: not proc.alive(), 30, "hand_node to exit")
        assert proc.popen.returncode == 2
        assert "BRICARD_HAND_EXECUTOR='multi': allowed events, single" in proc.log_text()
    finally:
        sim.stop()
