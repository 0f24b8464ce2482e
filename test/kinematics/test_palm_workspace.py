"""Palm command validation and the palm parameter defaults (no ROS needed)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from bricard_hand_kinematics.config import DEFAULT_PALM, palm_from_params, palm_params
from bricard_hand_kinematics.workspace import PalmCommandError, PalmWorkspace

ROOT = Path(__file__).resolve().parents[2]
PRESETS = {"closed": 0.110, "half": 0.070, "open": 0.030}


@pytest.fixture
def workspace() -> PalmWorkspace:
    palm, transmission = palm_from_params({p.name: p.default for p in palm_params()})
    return PalmWorkspace(palm, transmission, PRESETS, margin=0.002)


def test_palm_yaml_matches_the_code_defaults() -> None:
    assert yaml.safe_load((ROOT / "config/palm.yaml").read_text())["palm"] == DEFAULT_PALM


def test_sim_yaml_palm_block_matches_the_code_defaults() -> None:
    sim = yaml.safe_load((ROOT / "config/sim.yaml").read_text())
    assert sim["/**"]["ros__parameters"]["palm"] == DEFAULT_PALM


def test_height_inside_the_workspace_gives_three_angles_that_reproduce_it(
    workspace: PalmWorkspace,
) -> None:
    angles = workspace.servo_targets_for_height(0.05)
    l1, spread = workspace.transmission.l1_from_servo_angles(angles)
    assert spread == pytest.approx(0.0, abs=1e-15)
    assert workspace.palm.height_from_l1(l1) == pytest.approx(0.05, abs=1e-12)


@pytest.mark.parametrize("mode", list(PRESETS))
def test_every_preset_reaches_its_height(workspace: PalmWorkspace, mode: str) -> None:
    angles = workspace.servo_targets_for_mode(mode)
    l1, _ = workspace.transmission.l1_from_servo_angles(angles)
    assert workspace.palm.height_from_l1(l1) == pytest.approx(PRESETS[mode], abs=1e-12)


@pytest.mark.parametrize(
    "bad", [math.nan, math.inf, -math.inf, -0.01, 0.0, 0.119, 0.5, "0.05", None, True, [0.05]]
)
def test_bad_heights_are_refused_with_the_valid_range(
    workspace: PalmWorkspace, bad: object
) -> None:
    low, high = workspace.height_limits
    with pytest.raises(PalmCommandError) as err:
        workspace.servo_targets_for_height(bad)
    assert f"[{low:.4f}, {high:.4f}]" in str(err.value)


@pytest.mark.parametrize("bad", ["", "wide", "OPEN!", None, 3])
def test_unknown_modes_are_refused_naming_the_allowed_ones(
    workspace: PalmWorkspace, bad: object
) -> None:
    with pytest.raises(PalmCommandError, match="allowed: closed, half, open"):
        workspace.servo_targets_for_mode(bad)


def test_a_preset_outside_the_workspace_is_a_configuration_error() -> None:
    palm, transmission = palm_from_params({p.name: p.default for p in palm_params()})
    with pytest.raises(ValueError, match="preset 'open'"):
        PalmWorkspace(palm, transmission, {"open": 0.001}, margin=0.002)
