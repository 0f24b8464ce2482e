"""The grasp controller counts each refusal under the reason code it carries, in this process.

No driver and no executor: the node's service, goal and parameter callbacks are called
directly, so what is checked is where each ``refused: <reason>`` comes from: the grasp core's
replies, :class:`~bricard_hand_driver.grasp.params.GraspParamsError`, and only for rclpy's
own descriptor checks, rclpy's text.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from types import SimpleNamespace
from typing import Any

import pytest
import rclpy
from rclpy.action import GoalResponse
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from bricard_hand_driver.grasp_node import GraspNode


@pytest.fixture
def node() -> Iterator[GraspNode]:
    context = rclpy.Context()
    rclpy.init(context=context)
    grasp = GraspNode(context=context)
    try:
        yield grasp
    finally:
        grasp.destroy_node()
        rclpy.shutdown(context=context)


def _refused(node: GraspNode) -> dict[str, int]:
    return {k: v for k, v in node.commands.items() if k.startswith("refused: ") and v}


def _goal(position: float, max_effort: float) -> Any:
    """A stand-in for a GripperCommand goal request (control_msgs may be absent)."""
    return SimpleNamespace(command=SimpleNamespace(position=position, max_effort=max_effort))


def test_a_grasp_without_a_driver_is_refused_as_not_ready(node: GraspNode) -> None:
    response = node._on_grasp(Trigger.Request(), Trigger.Response())  # noqa: SLF001
    assert not response.success and "try again shortly" in response.message
    assert _refused(node) == {"refused: not ready": 1}
    response = node._on_stop(Trigger.Request(), Trigger.Response())  # noqa: SLF001
    assert response.success and node.commands.accepted == 1


@pytest.mark.parametrize(("position", "effort", "key"), [
    (math.nan, 2.0, "refused: not finite"),
    (1.0, math.inf, "refused: not finite"),
    (3.5, 2.0, "refused: out of range"),
    (1.0, 16.0, "refused: out of range"),  # above sensor_range, 15 N
    (1.0, 2.0, "refused: not ready"),  # a good goal, but no driver takes finger goals
])
def test_gripper_goals_are_rejected_under_their_reason(node: GraspNode, position: float,
                                                       effort: float, key: str) -> None:
    assert node._gripper_goal(_goal(position, effort)) is GoalResponse.REJECT  # noqa: SLF001
    assert _refused(node) == {key: 1}


@pytest.mark.parametrize(("name", "value", "key"), [
    # the grasp's own validation: the code comes with GraspParamsError
    ("open_angles_rad", [math.nan] * 3, "refused: not finite"),
    ("closed_angles_rad", [10.0] * 3, "refused: out of range"),
    ("closed_angles_rad", [2.6, 2.6], "refused: wrong length"),
    ("contact_threshold", 3.0, "refused: invalid"),  # above target_force
    ("palm_mode", "sideways", "refused: invalid"),
    # rclpy's descriptor checks: read from rclpy's text
    ("target_force", 500.0, "refused: out of range"),
    ("target_force", math.nan, "refused: out of range"),
    ("target_force", "strong", "refused: wrong type"),
    ("step_rate", 50.0, "refused: read-only"),
])
def test_parameter_sets_are_refused_under_their_reason(node: GraspNode, name: str, value: Any,
                                                       key: str) -> None:
    before = node.params
    result = node.set_parameters_atomically([Parameter(name, value=value)])
    assert not result.successful and result.reason
    assert _refused(node) == {key: 1}
    assert node.params is before


def test_a_good_set_is_accepted_and_an_unknown_name_counted(node: GraspNode) -> None:
    assert node.set_parameters_atomically([Parameter("target_force", value=3.0)]).successful
    assert node.params.target_force_n == 3.0 and node.commands.accepted == 1
    with pytest.raises(ParameterNotDeclaredException):
        node.set_parameters_atomically([Parameter("grip", value=1.0)])
    # after a refusal by rclpy, a refusal of ours is still counted under its own code
    node.set_parameters_atomically([Parameter("step_rate", value=50.0)])
    node.set_parameters_atomically([Parameter("palm_mode", value="sideways")])
    assert _refused(node) == {"refused: unknown name": 1, "refused: read-only": 1,
                              "refused: invalid": 1}
