"""End-to-end grasps: driver, kinematics and grasp controller from install/, on hardware_sim.

Every test runs on both layouts: ``composed`` (``hand_node``, the three nodes in one process,
the grasp controller attached to the driver) and ``separate`` (the three executables).
Objects are placed, removed and made to slip through the simulator's control socket; the
test talks to the hand only through the public services, topics and parameters.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import SetBool, Trigger

from bricard_hand_driver.feetech.units import ticks_to_rad
from bricard_hand_driver.sim.core import send_control
from bricard_hand_driver.sim.objects import get_object
from bricard_hand_driver.stack import (
    LAYOUTS,
    Process,
    call_service,
    on_spin_thread,
    ros_client_node,
    start_hand,
    start_sim,
    until_ready,
    wait_for,
)
from bricard_hand_msgs_py import names, qos

TARGET = 2.0
PALM_IDS = (1, 2, 3)
FINGER_IDS = (4, 5, 6)
OVERLOAD = 0x20


@dataclass
class Stack:
    layout: str
    ports: dict[str, Any]
    procs: list[Process]
    node: Any
    states: list[tuple[float, str]] = field(default_factory=list)
    forces: list[list[tuple[float, float]]] = field(default_factory=lambda: [[], [], []])

    def control(self, cmd: str, **args: Any) -> Any:
        return send_control(self.ports["control"], {"cmd": cmd, **args})

    @property
    def state(self) -> str:
        return self.states[-1][1] if self.states else ""

    def call(self, client: Any) -> Trigger.Response:
        """A request, asked again while the controller says "try again shortly": the
        fixture's readiness (grasp/state idle, forces) does not say the controller has
        been matched with the driver yet, and a fresh stack's first tests came that soon."""
        return until_ready(lambda: call_service(client, Trigger.Request(), "service reply"))

    def wait_state(self, wanted: set[str], timeout: float) -> str:
        try:
            return wait_for(lambda: self.state if self.state in wanted else None, timeout,
                            f"grasp/state in {sorted(wanted)}")
        except TimeoutError as exc:  # say where it is now, not where it was when asked
            raise TimeoutError(f"{exc} (now {self.state!r})") from None

    def set_params(self, **values: Any) -> Any:
        params = [Parameter(name, value=v if isinstance(v, str) else float(v)).to_parameter_msg()
                  for name, v in values.items()]
        return call_service(self.param_client, SetParameters.Request(parameters=params),
                            "set_parameters", resend_after=2.0)

    def place(self, name: str) -> None:
        """Put ``name`` in the hand and tell the controller its size (palm_mode auto)."""
        self.control("object_place", name=name)
        assert self.set_params(object_size=get_object(name).size_m).results[0].successful

    def open_hand(self) -> None:
        if self.state not in {"idle"}:
            self.call(self.release)
            self.wait_state({"idle"}, 5)


@pytest.fixture(scope="module", params=LAYOUTS)
def stack(request: pytest.FixtureRequest,
          tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    layout = request.param
    tmp = tmp_path_factory.mktemp(f"grasp-{layout}")
    sim, ports = start_sim(tmp)
    procs = start_hand(tmp, ports, layout)
    with ros_client_node("test_grasp") as node:
        s = Stack(layout, ports, procs, node)
        node.create_subscription(
            String, names.GRASP_STATE, lambda m: s.states.append((time.monotonic(), m.data)),
            qos.LATCHED,
        )
        for i, topic in enumerate(names.FINGER_FORCES):
            node.create_subscription(
                WrenchStamped, topic,
                lambda m, i=i: s.forces[i].append((time.monotonic(), m.wrench.force.z)),
                qos.STATE,
            )
        s.grasp = node.create_client(Trigger, names.GRASP)
        s.release = node.create_client(Trigger, names.RELEASE)
        s.grasp_stop = node.create_client(Trigger, names.GRASP_STOP)
        s.hand_stop = node.create_client(Trigger, names.STOP)
        s.torque = node.create_client(SetBool, names.TORQUE_ENABLE)
        s.param_client = node.create_client(
            SetParameters, f"{names.GRASP_NODE}/set_parameters"
        )
        try:
            wait_for(lambda: s.state == "idle", 30, "grasp controller idle")
            wait_for(lambda: all(s.forces), 30, "fingertip forces from the driver")
            yield s
        finally:
            for proc in reversed(procs):
                proc.stop()
            sim.stop()


def _peak_and_final(stack: Stack, since: float) -> tuple[list[float], list[float]]:
    peaks, finals = [], []
    for series in stack.forces:
        values = [f for t, f in series if t >= since]
        peaks.append(max(values))
        finals.append(sum(values[-20:]) / len(values[-20:]))
    return peaks, finals


@pytest.mark.parametrize("obj", ["sphere_80", "plush_toy", "apple"])
def test_grasp_reaches_and_holds_the_target_force(stack: Stack, obj: str) -> None:
    stack.open_hand()
    stack.place(obj)
    mark = time.monotonic()
    reply = stack.call(stack.grasp)
    assert reply.success, reply.message
    stack.wait_state({"holding"}, 15)
    time.sleep(1.0)
    assert stack.state == "holding"
    peaks, finals = _peak_and_final(stack, mark)
    for i in range(3):
        assert abs(finals[i] - TARGET) <= 0.10 * TARGET, f"finger {i + 1}: {finals[i]:.3f} N"
        assert peaks[i] <= 1.15 * TARGET, f"finger {i + 1} overshot to {peaks[i]:.3f} N"
    reply = stack.call(stack.release)
    assert reply.success, reply.message
    stack.wait_state({"idle"}, 5)
    # judged on the forces as they arrive: a client lagging a loaded host still holds the
    # last samples of the squeeze for a while after the fingers opened
    wait_for(lambda: all(abs(f[-1][1]) < 0.1 for f in stack.forces) or None, 5,
             "the fingers to stop pressing after release")


def test_grasp_while_grasping_is_refused_with_a_reason(stack: Stack) -> None:
    stack.open_hand()
    stack.place("sphere_80")
    assert stack.call(stack.grasp).success
    reply = stack.call(stack.grasp)
    assert not reply.success and reply.message
    stack.wait_state({"holding"}, 15)
    stack.call(stack.release)
    stack.wait_state({"idle"}, 5)


def test_empty_hand_ends_empty(stack: Stack) -> None:
    stack.open_hand()
    stack.control("object_remove")
    assert stack.call(stack.grasp).success
    stack.wait_state({"empty"}, 15)


def test_an_attached_controller_never_subscribes_to_the_readings(stack: Stack) -> None:
    """hand_node: the grasp controller takes its readings from the driver, not the topics."""

    def readers(topic: str) -> set[str]:
        return {i.node_name for i in stack.node.get_subscriptions_info_by_topic(
            f"{names.DEFAULT_NAMESPACE}/{topic}")}

    if stack.layout != "composed":
        pytest.skip("three processes: the controller subscribes to the readings")
    topics = [*names.FINGER_FORCES, names.JOINT_STATES, names.PALM_STATE]
    stack.open_hand()
    stack.control("object_remove")
    wait_for(lambda: all(names.GRASP_NODE not in readers(t) for t in topics), 10,
             "no subscription of the idle grasp controller")


def test_object_removed_while_holding_is_lost(stack: Stack) -> None:
    stack.open_hand()
    stack.place("sphere_80")
    assert stack.call(stack.grasp).success
    stack.wait_state({"holding"}, 15)
    stack.control("object_remove")
    stack.wait_state({"lost"}, 3)


def test_slip_is_resqueezed_or_lost(stack: Stack) -> None:
    for _attempt in range(3):
        stack.open_hand()
        stack.place("sphere_80")
        assert stack.call(stack.grasp).success
        stack.wait_state({"holding"}, 15)
        mark = time.monotonic()
        stack.control("object_slip", rate_m_s=0.002)
        try:
            wait_for(lambda mark=mark: any(s == "squeezing" and t > mark
                                           for t, s in stack.states),
                     5, "a re-squeeze after the slip")
            end = stack.wait_state({"holding", "lost", "fault"}, 10)
        finally:
            stack.control("object_slip", rate_m_s=0.0)
        if end != "fault":
            return
        # a starved host can fault the re-squeeze on a late servo reading (seen: "finger_1
        # servo silent for 120 ms (limit 100 ms)"): not what this test asks about, try again
    pytest.fail(f"every re-squeeze ended in fault: {[s for _, s in stack.states[-15:]]}")


def test_stalled_sensor_stream_faults_and_stops_the_fingers(stack: Stack) -> None:
    stack.open_hand()
    stack.control("object_remove")
    assert stack.call(stack.grasp).success
    stack.wait_state({"closing"}, 5)
    time.sleep(0.2)
    stall_at = time.monotonic()
    stack.control("sensor_stall", on=True)
    try:
        stack.wait_state({"fault"}, 2)
        time.sleep(0.3)
        # The stream ends with the last sample that reached us: a starved host can still
        # deliver samples read before the stall for a while after it (seen: 0.5 s), so the
        # 150 ms run from there, not from the command.
        last_sample = max([t for series in stack.forces for t, _ in series], default=stall_at)
        goals = stack.control("servo_goal_log", since=max(stall_at, last_sample) + 0.15)
        finger_goals = {(sid, ticks) for _, sid, ticks in goals if int(sid) in FINGER_IDS}
        # after 150 ms at most the one hold goal per finger: no further closing
        per_finger: dict[int, set[int]] = {}
        for sid, ticks in finger_goals:
            per_finger.setdefault(int(sid), set()).add(int(ticks))
        assert all(len(v) <= 1 for v in per_finger.values()), per_finger
        states = {s["id"]: s for s in stack.control("servo_state")}
        assert not any(states[i]["moving"] for i in FINGER_IDS)
    finally:
        stack.control("sensor_stall", on=False)
    stack.call(stack.release)
    stack.wait_state({"idle"}, 5)


def test_stop_writes_no_further_finger_goals(stack: Stack) -> None:
    stack.open_hand()
    stack.control("object_remove")
    assert stack.call(stack.grasp).success
    stack.wait_state({"closing"}, 5)
    reply = stack.call(stack.grasp_stop)
    assert reply.success, reply.message
    time.sleep(0.1)
    mark = time.monotonic()
    time.sleep(0.5)
    goals = stack.control("servo_goal_log", since=mark)
    assert [g for g in goals if int(g[1]) in FINGER_IDS] == []
    assert stack.state == "idle"


def test_parameters_out_of_range_are_refused_with_a_reason(stack: Stack) -> None:
    result = stack.set_params(target_force=500.0).results[0]
    assert not result.successful and result.reason
    result = stack.set_params(palm_mode="sideways").results[0]
    assert not result.successful and "palm_mode" in result.reason
    result = stack.set_params(contact_threshold=3.0).results[0]  # above target_force
    assert not result.successful and "contact_threshold" in result.reason


def test_changed_target_force_applies_to_the_next_grasp(stack: Stack) -> None:
    stack.open_hand()
    assert stack.set_params(target_force=3.0).results[0].successful
    try:
        stack.place("sphere_80")
        mark = time.monotonic()
        assert stack.call(stack.grasp).success
        stack.wait_state({"holding"}, 15)
        time.sleep(1.0)
        _, finals = _peak_and_final(stack, mark)
        assert all(abs(f - 3.0) <= 0.3 for f in finals), finals
    finally:
        stack.set_params(target_force=TARGET)
        stack.open_hand()


def test_hand_wide_stop_ends_the_grasp_and_no_finger_goal_follows(stack: Stack) -> None:
    """The driver's ``stop`` while the fingers close: they hold, the grasp sequence ends.

    Composed, the driver stops the attached controller before it writes the hold, so not
    one finger goal reaches the bus after the reply.  Separate, a goal already on its way
    over DDS when the stop is announced may still land: 0.1 s of grace.
    """
    stack.open_hand()
    stack.control("object_remove")
    assert stack.call(stack.grasp).success
    stack.wait_state({"closing"}, 5)
    time.sleep(0.1)
    reply = stack.call(stack.hand_stop)
    assert reply.success, reply.message
    mark = time.monotonic() + (0.0 if stack.layout == "composed" else 0.1)
    time.sleep(0.6)
    goals = stack.control("servo_goal_log", since=mark)
    assert [g for g in goals if int(g[1]) in FINGER_IDS] == []
    assert not any(s["moving"] for s in stack.control("servo_state") if s["id"] in FINGER_IDS)
    wait_for(lambda: stack.state == "idle", 10, "grasp/state idle after the hand-wide stop")


def driver_counts_since(counts: list[tuple[float, dict[str, int]]], since: float
                        ) -> dict[str, int]:
    """The first of the driver's command counters (its /diagnostics ``commands`` status,
    1 Hz) received after ``since``."""
    return wait_for(lambda: next((c for t, c in counts if t >= since), None), 10,
                    "the driver's commands status")


def test_a_tripped_palm_servo_faults_the_grasp_until_torque_enable_clears_it(
        stack: Stack) -> None:
    """A palm servo held past its overload torque trips (torque off): the palm no longer
    holds its shape, so a grasp faults and the next is refused with the remedy, and the
    driver refuses palm goals (saying why, counted on /diagnostics) while finger goals still
    go through; once ``torque_enable`` has cleared the trip, palm commands and grasps run
    again."""
    stack.open_hand()
    stack.control("object_remove")
    driver_status = f"{names.DEFAULT_NAMESPACE}/{names.DRIVER_NODE}: servo palm_1"
    commands_status = f"{names.DEFAULT_NAMESPACE}/{names.DRIVER_NODE}: commands"
    seen: list[str] = []
    unload: list[str | None] = []  # the servo's unload condition, as the driver read it
    counts: list[tuple[float, dict[str, int]]] = []  # (received, the driver's counters)
    heights: list[float] = []

    def on_diagnostics(m: DiagnosticArray) -> None:
        for st in m.status:
            if st.name == driver_status and st.level == DiagnosticStatus.ERROR:
                seen.append(st.message)
                unload.append({v.key: v.value for v in st.values}.get("unload_condition"))
            elif st.name == commands_status:
                counts.append((time.monotonic(), {v.key: int(v.value) for v in st.values}))

    subs = [stack.node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diagnostics,
                                           qos.DIAGNOSTICS),
            stack.node.create_subscription(JointState, names.PALM_STATE,
                                           lambda m: heights.append(m.position[2]), qos.STATE)]
    height_pub = stack.node.create_publisher(Float64, names.PALM_HEIGHT_CMD, qos.COMMAND)
    targets_pub = stack.node.create_publisher(JointState, names.SERVO_TARGETS, qos.COMMAND)
    try:
        wait_for(lambda: (heights and counts and height_pub.get_subscription_count()
                          and targets_pub.get_subscription_count()), 10,
                 "palm/state, the driver's commands status, the kinematics node and the driver")
        height = heights[-1]  # the palm's shape before the trip, to command it back to
        palm_1 = PALM_IDS[0]
        stack.control("servo_external_torque", id=palm_1, nm=5.0)  # far past the stall torque
        try:
            wait_for(lambda: stack.control("servo_state", id=palm_1)[0]["status"] & OVERLOAD,
                     10, "palm_1 tripping its overload protection")
        finally:
            stack.control("servo_external_torque", id=palm_1, nm=0.0)
        assert not stack.control("servo_state", id=palm_1)[0]["torque_enabled"]
        # /diagnostics says so on the servo, with the remedy
        wait_for(lambda: any("overload" in m and "torque_enable" in m for m in seen), 10,
                 f"{driver_status} ERROR with overload and its remedy (seen {seen[-1:]})")
        assert unload[-1] == "0x2C"  # the factory's: overheat, overcurrent, overload
        # a palm command now is refused by the driver, with the servo and the remedy, and
        # nothing of it reaches the bus
        mark = time.monotonic()
        refused = counts[-1][1]["refused: tripped"]

        def palm_command_refused() -> bool:
            height_pub.publish(Float64(data=height))
            time.sleep(0.2)
            return counts[-1][1]["refused: tripped"] > refused

        wait_for(palm_command_refused, 10, "the driver counting a palm command as "
                 f"'refused: tripped' (now {counts[-1][1]})")
        refusal = ("overload on palm_1: its protection turned its torque off, so the "
                   "palm group is held; free it, then call torque_enable")
        driver_log = stack.procs[0].log_text()
        assert refusal in driver_log, driver_log[-2000:]
        goals = stack.control("servo_goal_log", since=mark)
        assert [g for g in goals if int(g[1]) in PALM_IDS] == []
        # the fingers still take goals (here, where they are)
        fingers = [s for s in stack.control("servo_state") if s["id"] in FINGER_IDS]
        finger_targets = JointState(name=list(names.FINGER_SERVOS),
                                    position=[ticks_to_rad(s["position_ticks"]) for s in fingers])
        mark = time.monotonic()

        def finger_goals_written() -> bool:
            targets_pub.publish(finger_targets)
            time.sleep(0.2)
            goals = stack.control("servo_goal_log", since=mark)
            return {int(g[1]) for g in goals} >= set(FINGER_IDS)

        wait_for(finger_goals_written, 10, "finger goals on the bus while palm_1 is tripped")
        assert stack.call(stack.grasp).success  # its readings start with the grasp
        stack.wait_state({"fault"}, 5)
        reply = stack.call(stack.grasp)
        assert not reply.success
        assert "palm_1 servo error 0x20 (overload)" in reply.message, reply.message
        assert "torque_enable" in reply.message, reply.message
        refused = driver_counts_since(counts, time.monotonic() + 0.3)["refused: tripped"]
        reply = call_service(stack.torque, SetBool.Request(data=True), "torque_enable")
        assert reply.success, reply.message
        assert stack.control("servo_state", id=palm_1)[0]["status"] & OVERLOAD == 0
        # the same palm command is written now
        mark = time.monotonic()

        def palm_command_written() -> bool:
            height_pub.publish(Float64(data=height))
            time.sleep(0.2)
            goals = stack.control("servo_goal_log", since=mark)
            return {int(g[1]) for g in goals} >= set(PALM_IDS)

        wait_for(palm_command_written, 10, "palm goals on the bus after torque_enable")
        after = driver_counts_since(counts, time.monotonic() + 0.3)
        assert after["refused: tripped"] == refused, after  # none refused after torque_enable
    finally:
        def destroy() -> None:
            for sub in subs:
                stack.node.destroy_subscription(sub)
            stack.node.destroy_publisher(height_pub)
            stack.node.destroy_publisher(targets_pub)

        on_spin_thread(stack.node, destroy)
    # the bits clear with the next cycle (composed) or /diagnostics period (separate)
    wait_for(lambda: stack.call(stack.grasp).success, 10, "a grasp accepted again")
    stack.wait_state({"empty"}, 30)
    stack.open_hand()
