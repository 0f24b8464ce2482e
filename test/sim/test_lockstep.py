"""The grasp controller against the MuJoCo world on one simulated clock (``sim/lockstep.py``):
the paper's trial without the stack, the same however loaded the host is."""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco")

from bricard_hand_driver.grasp import GraspParams  # noqa: E402
from bricard_hand_driver.sim.lockstep import SimStackConfig, run_trial  # noqa: E402


def test_the_configuration_is_the_simulated_stacks() -> None:
    config = SimStackConfig.load()
    assert config.cycle_s == pytest.approx(1 / 200.0)
    assert config.finger_limits_rad == ((-0.2, 2.6),) * 3
    params = GraspParams.from_ros_parameters(config.grasp)
    assert params.target_force_n == 2.0 and params.palm_mode == "auto"


def test_a_trial_is_the_same_on_every_run() -> None:
    first = run_trial("cylinder", "closed", seed=3)
    again = run_trial("cylinder", "closed", seed=3)
    assert first.states == again.states
    assert first.protocol == again.protocol
    assert first.why == again.why


def test_a_held_object_goes_through_the_papers_protocol() -> None:
    result = run_trial("cylinder", "auto", seed=1)
    assert result.palm_mode == "closed"  # 50 mm: auto picks the closed palm
    assert [state for _, state in result.states][-1] == "holding"
    protocol = result.protocol
    assert protocol["done"] and protocol["phase"] == "done"
    assert not protocol["dropped"], protocol
    assert protocol["hand_position_m"][0] == pytest.approx(0.20, abs=1e-3)  # moved along x
    assert result.held and result.why.startswith("held through the protocol")


def test_an_unheld_object_is_reported_with_the_grasp_state() -> None:
    result = run_trial("sphere_160", "closed", seed=1)  # wider than the closed fingers
    assert not result.held
    assert result.grasp_state != "holding"
    assert result.why.startswith(f"grasp ended {result.grasp_state}")
    assert result.protocol == {}


def test_an_unknown_object_lists_the_catalogue() -> None:
    with pytest.raises(KeyError, match="known: sphere_160"):
        run_trial("teapot")
