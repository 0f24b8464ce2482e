"""The shipped parameter files build valid configurations for every node (no ROS needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from bricard_hand_driver.grasp import GraspParams
from bricard_hand_driver.grasp_node import NODE_PARAMS
from bricard_hand_driver.hand_config import HandConfig
from bricard_hand_driver.sensor.calibration import CalibrationConfig, flatten
from bricard_hand_kinematics.config import PALM_PRESETS_M, geometry_from_params, palm_from_params

ROOT = Path(__file__).resolve().parents[1]


def _node_params(doc: dict[str, Any], node: str) -> dict[str, Any]:
    shared = doc.get("/**", {}).get("ros__parameters", {})
    own = doc.get(f"/**/{node}", {}).get("ros__parameters", {})
    return flatten({**shared, **own})


@pytest.mark.parametrize("name", ["sim.yaml", "hand.yaml"])
def test_parameter_file_builds_every_node_configuration(name: str) -> None:
    doc = yaml.safe_load((ROOT / "config" / name).read_text())
    driver = _node_params(doc, "driver")
    hand = HandConfig.from_lists(
        driver["servos.names"], driver["servos.ids"],
        driver["servos.min_angle"], driver["servos.max_angle"],
    )
    assert hand.ids == (1, 2, 3, 4, 5, 6)
    palm_values = {k: v for k, v in driver.items() if k.startswith("palm.")}
    palm, transmission = palm_from_params(palm_values)
    assert transmission.servo_names == ("palm_1", "palm_2", "palm_3")
    assert geometry_from_params(driver).palm.link_length == palm.link_length
    assert driver["prefix"] == ""
    CalibrationConfig.from_parameters({k: v for k, v in driver.items() if k.startswith("sensor")})
    grasp = _node_params(doc, "grasp_controller")
    own = {p.name for p in NODE_PARAMS}  # the node's own parameters, not the machine's
    driver_only = {"servo_port", "sensor_port"}  # shared under /** so that -p wins
    params = GraspParams.from_ros_parameters(
        {k: v for k, v in grasp.items()
         if not k.startswith("palm.") and k not in own and k not in driver_only})
    for i, finger in enumerate(("finger_1", "finger_2", "finger_3")):
        spec = hand.by_name(finger)
        for angle in (params.open_angles_rad[i], params.closed_angles_rad[i]):
            assert spec.min_angle <= angle <= spec.max_angle, (finger, angle)
    kin = _node_params(doc, "kinematics")
    low, high = palm.height_range
    for mode, default in PALM_PRESETS_M.items():
        assert low < kin[f"presets.{mode}"] < high
        assert kin[f"presets.{mode}"] == default, (name, mode)  # one set of presets
