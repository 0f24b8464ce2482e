"""The driver's seam for in-process controllers (hand_node's attachment), in this process.

No hardware: ``auto_start`` is off and the HandIO is a stand-in, so what is checked is the
wiring (:mod:`bricard_hand_driver.controller_interface`): only active controllers get
samples, a failing one neither starves the others nor stops the stream, a failing one does
not keep a stop's hold from being written, and goals handed in go through the same checks
as a servo/targets message; and the tare refuses while an attached or announced grasp runs.
"""

from __future__ import annotations

import concurrent.futures
from collections.abc import Iterator

import pytest
import rclpy
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import Trigger

from bricard_hand_driver.controller_interface import (
    BusCycle,
    FingertipSample,
    ServoGoals,
)
from bricard_hand_driver.driver_node import DriverNode


@pytest.fixture
def driver() -> Iterator[DriverNode]:
    context = rclpy.Context()
    rclpy.init(context=context)
    node = DriverNode(context=context,
                      parameter_overrides=[Parameter("auto_start", value=False)])
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


class _Controller:
    """A HandController that records what it is handed (or fails, if told to)."""

    def __init__(self, broken: bool = False) -> None:
        self.broken = broken
        self.samples: list[FingertipSample] = []
        self.cycles: list[BusCycle] = []
        self.stops = 0
        self.state = ""

    def on_sample(self, sample: FingertipSample) -> None:
        if self.broken:
            raise RuntimeError("boom")
        self.samples.append(sample)

    def on_cycle(self, cycle: BusCycle) -> None:
        self.cycles.append(cycle)

    def on_stop(self) -> None:
        self.stops += 1
        if self.broken:
            raise RuntimeError("boom")

    def published_state(self) -> str:
        return self.state


SAMPLE = FingertipSample(12.5, (0.1, 0.2, 0.3))


def test_only_active_controllers_get_samples(driver: DriverNode) -> None:
    controller = _Controller()
    driver.attach_controller(controller)
    driver._notify_sample(SAMPLE)  # noqa: SLF001 - the sensor thread's call
    assert controller.samples == []  # attached (for stops) but not active
    driver.activate_controller(controller)
    driver.activate_controller(controller)  # twice is once
    driver._notify_sample(SAMPLE)  # noqa: SLF001
    assert controller.samples == [SAMPLE]
    driver.deactivate_controller(controller)
    driver._notify_sample(SAMPLE)  # noqa: SLF001
    assert controller.samples == [SAMPLE]


def test_a_failing_controller_does_not_starve_the_others(driver: DriverNode) -> None:
    broken, working = _Controller(broken=True), _Controller()
    driver.activate_controller(broken)
    driver.activate_controller(working)
    driver._notify_sample(SAMPLE)  # noqa: SLF001 - the sensor thread's call
    assert working.samples == [SAMPLE]


def test_goals_handed_in_are_checked_like_a_message(driver: DriverNode) -> None:
    written: list[dict[str, float]] = []

    class _IO:
        def set_targets(self, targets: dict[str, float]) -> dict[int, int]:
            written.append(targets)
            return {}

    driver.io = _IO()  # type: ignore[assignment]
    try:
        driver.set_targets(ServoGoals.of(["finger_1"], [0.5]))
        driver.set_targets(ServoGoals.of(["finger_1"], [float("nan")]))  # refused
        driver.set_targets(ServoGoals.of(["thumb"], [0.5]))  # refused
    finally:
        driver.io = None
    assert written == [{"finger_1": 0.5}]
    assert driver.commands.get("refused: not finite") == 1
    assert driver.commands.get("refused: unknown name") == 1


def test_servo_goals_need_one_angle_per_name() -> None:
    with pytest.raises(ValueError, match="2 names but 1 angles"):
        ServoGoals(("finger_1", "finger_2"), (0.1,))


class _HeldIO:
    """Stands in for HandIO: records the stop."""

    servo_connected = True
    torque_on = True

    def __init__(self) -> None:
        self.stopped = 0

    def stop(self) -> bool:
        self.stopped += 1
        return True


def test_a_failing_stop_listener_does_not_keep_the_hold_from_being_written(
    driver: DriverNode,
) -> None:
    broken, grasp = _Controller(broken=True), _Controller()
    driver.attach_controller(broken)
    driver.attach_controller(grasp)
    io = _HeldIO()
    driver.io = io  # type: ignore[assignment]
    try:
        reply = driver._on_stop(Trigger.Request(), Trigger.Response())  # noqa: SLF001
    finally:
        driver.io = None
    assert (broken.stops, grasp.stops) == (1, 1)  # both ran, before the hold
    assert io.stopped == 1
    assert reply.success, reply.message


class _TareIO:
    """Stands in for HandIO's tare: fresh samples at rest, a tare that never ends by itself."""

    def __init__(self) -> None:
        self.sensor = self
        self.started = self.cancelled = 0

    def is_stale(self, _now: float) -> bool:
        return False

    def last_raw_forces(self, _now: float) -> tuple[float, ...]:
        return (0.1, 0.1, 0.1)

    @property
    def tare_in_progress(self) -> bool:
        return self.started > self.cancelled

    def start_tare(self) -> None:
        self.started += 1

    def tare_done(self, _previous: object) -> None:
        return None

    def cancel_tare(self) -> None:
        self.cancelled += 1


def test_the_tare_knows_an_attached_grasp_runs_before_its_topic_says_so(
    driver: DriverNode,
) -> None:
    grasp = _Controller()
    driver.attach_controller(grasp)
    io = _TareIO()
    driver.io = io  # type: ignore[assignment]
    try:
        grasp.state = "preshaping"  # published, not yet delivered to the driver's executor
        refused = driver._begin_tare("tare service", None)  # noqa: SLF001 - the service's check
        assert refused is not None and "a grasp is running" in refused
        assert io.started == 0
    finally:
        driver.io = None


def test_a_grasp_that_starts_inside_the_tare_window_cancels_the_tare(
    driver: DriverNode,
) -> None:
    io = _TareIO()
    driver.io = io  # type: ignore[assignment]
    try:
        reply: concurrent.futures.Future[tuple[bool, str]] = concurrent.futures.Future()
        assert driver._begin_tare("tare service", reply) is None  # noqa: SLF001
        driver._settle_tares(service=True)  # noqa: SLF001 - the window is still open
        assert not reply.done() and io.started == 1
        driver._on_grasp_state(String(data="closing"))  # noqa: SLF001 - grasp/state arrives
        driver._settle_tares(service=True)  # noqa: SLF001
        ok, message = reply.result(timeout=0)
        assert not ok and "a grasp is running (grasp/state closing)" in message
        assert io.cancelled == 1  # the old zero stays
    finally:
        driver.io = None
