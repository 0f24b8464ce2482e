"""The grasp controller against the MuJoCo world on one simulated clock (``sim/lockstep.py``):
the paper's trial without the stack, the same however loaded the host is."""

from __future__ import annotations

import pytest

pytest.importorskip("mujoco")

from bricard_hand_driver.grasp import GraspParams  # noqa: E402
from bricard_hand_driver.grasp.machine import CLOSED_END_STATES  # noqa: E402
from bricard_hand_driver.sim.lockstep import (  # noqa: E402
    BUS_TICK_S,
    GRASP_NODE_DEFAULTS,
    LockstepHand,
    SimStackConfig,
    TrialResult,
    run_trial,
)
from bricard_hand_driver.sim.objects import get_object  # noqa: E402


def test_the_configuration_is_the_simulated_stacks() -> None:
    config = SimStackConfig.load()
    assert config.cycle_s == pytest.approx(1 / 200.0)
    assert config.finger_limits_rad == ((-0.2, 2.6),) * 3
    assert config.palm_presets_m == {"closed": 0.110, "half": 0.070, "open": 0.030}
    params = GraspParams.from_ros_parameters(config.grasp)
    assert params.target_force_n == 2.0 and params.palm_mode == "auto"


def test_the_step_rates_are_the_grasp_nodes() -> None:
    pytest.importorskip("rclpy")
    from bricard_hand_driver.grasp_node import NODE_PARAMS

    defaults = {p.name: p.default for p in NODE_PARAMS}
    assert {k: defaults[k] for k in GRASP_NODE_DEFAULTS} == GRASP_NODE_DEFAULTS
    config = SimStackConfig.load()
    assert config.sample_step_s == pytest.approx(1 / 200.0)
    assert config.timer_step_s == pytest.approx(1 / 100.0)


def test_the_controller_steps_as_the_grasp_node_steps_it() -> None:
    """On board samples at most every 5 ms, at once on a threshold crossing, not at all
    while dormant; the clock counts whole ticks."""
    config = SimStackConfig.load()
    hand = LockstepHand(GraspParams.from_ros_parameters(config.grasp), config)
    steps: list[int] = []
    step = hand._step

    def counted() -> None:
        steps.append(hand.tick)
        step()

    hand._step = counted  # type: ignore[method-assign]
    hand.advance(0.5)
    assert steps == [] and hand.state == "idle"  # dormant: no readings, no steps
    assert hand.t == 500 * BUS_TICK_S
    hand.world.place_object(get_object("cylinder"))
    assert hand.request_grasp()[0]
    hand.run_until(lambda: hand.state == "squeezing", 10.0)
    gaps = [b - a for a, b in zip(steps, steps[1:], strict=False)]
    assert min(gaps) >= 1 and max(gaps) <= 5  # 200 Hz on samples (the timer never needed)
    assert any(g < 5 for g in gaps)  # a crossing stepped at once


def test_the_pads_are_read_through_the_fsr_model_and_the_drivers_calibration() -> None:
    """As through the stack: nothing below the RP-C7.6-ST's turn-on force, then newtons
    within the ADC's resolution."""
    config = SimStackConfig.load()
    hand = LockstepHand(GraspParams.from_ros_parameters(config.grasp), config)
    light, firm, hard = 0.15, 0.5, 3.0
    readings = [hand.readings.read(0.005 * k, (light, firm, hard)) for k in range(40)]
    assert all(r[0] < 0.01 for r in readings)  # below trigger_n: the film is open
    mean_firm = sum(r[1] for r in readings) / len(readings)
    mean_hard = sum(r[2] for r in readings) / len(readings)
    assert mean_firm == pytest.approx(firm, rel=0.05)
    assert mean_hard == pytest.approx(hard, rel=0.05)
    assert len({r[2] for r in readings}) > 1  # the ADC's noise reaches the controller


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


def test_the_protocol_runs_after_any_closing_and_the_physics_decides() -> None:
    # Wider than the closed fingers: they close over its top and find nothing to hold.
    result = run_trial("sphere_160", "closed", seed=1)
    assert result.grasp_state == "empty"
    assert result.protocol["done"] and result.protocol["dropped"]
    assert result.protocol["dropped_phase"] == "lift"
    assert not result.held
    assert result.why.startswith("dropped during lift")
    assert "grasp ended empty" in result.why


def test_a_grasp_that_did_not_close_is_reported_without_a_protocol() -> None:
    for state in ("fault", "idle"):
        result = TrialResult("orange", "open", state, "servo finger_1 silent", held=False)
        assert result.why == f"grasp ended {state}: servo finger_1 silent"
    assert {"holding", "empty", "lost"} == set(CLOSED_END_STATES)


def test_a_lost_grasp_with_two_fingers_still_pressing_says_so() -> None:
    """Lost to the controller (the pads feel nothing) while two fingers still press the
    object off their pads: the trial's line says so, with each finger's contact force."""
    protocol = {"done": True, "dropped": True, "dropped_phase": "lift", "dropped_at_s": 0.5}
    pressed = TrialResult("cylinder", "open", "lost", "object lost while squeezing",
                          held=False, protocol=protocol, contact_forces_n=(0.86, 0.85, 0.1))
    assert pressed.pressed_unfelt
    assert pressed.why.endswith("(the fingers still press it off their pads: "
                                "0.86/0.85/0.10 N)")
    for state, forces in (("lost", (0.86, 0.1, 0.0)), ("holding", (0.9, 0.9, 0.9))):
        other = TrialResult("cylinder", "open", state, "", held=False, protocol=protocol,
                            contact_forces_n=forces)
        assert not other.pressed_unfelt and "off their pads" not in other.why


def test_an_unknown_object_lists_the_catalogue() -> None:
    with pytest.raises(KeyError, match="known: sphere_160"):
        run_trial("teapot")
