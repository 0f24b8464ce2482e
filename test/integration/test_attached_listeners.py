"""The driver's in-process hooks (hand_node's attachment), on a driver node in this process.

No hardware: ``auto_start`` is off and the HandIO is a stand-in, so what is checked is the
wiring: a failing force listener neither stops the others nor the published stream, and a
failing stop listener does not keep the hold from being written.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
import rclpy
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from bricard_hand_driver.driver_node import DriverNode
from bricard_hand_msgs_py import converters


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


def _sample() -> list[Any]:
    return [converters.fingertip_force(f, f"finger_{i + 1}_tip", None)
            for i, f in enumerate((0.1, 0.2, 0.3))]


def test_a_failing_force_listener_does_not_starve_the_others(driver: DriverNode) -> None:
    seen: list[list[float]] = []

    def broken(_msgs: list[Any]) -> None:
        raise RuntimeError("boom")

    driver.add_force_listener(broken)
    driver.add_force_listener(lambda msgs: seen.append([m.wrench.force.z for m in msgs]))
    driver._notify_forces(_sample())  # noqa: SLF001 - the sensor thread's call
    assert seen == [[0.1, 0.2, 0.3]]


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
    calls: list[str] = []

    def broken() -> None:
        calls.append("broken")
        raise RuntimeError("boom")

    driver.add_stop_listener(broken)
    driver.add_stop_listener(lambda: calls.append("grasp"))
    io = _HeldIO()
    driver.io = io  # type: ignore[assignment]
    try:
        reply = driver._on_stop(Trigger.Request(), Trigger.Response())  # noqa: SLF001
    finally:
        driver.io = None
    assert calls == ["broken", "grasp"]  # both ran, before the hold
    assert io.stopped == 1
    assert reply.success, reply.message
