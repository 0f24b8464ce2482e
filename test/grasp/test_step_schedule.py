"""StepSchedule: when the grasp controller steps and which finger goals a step sends (the
rules the grasp node and the lockstep share)."""

from __future__ import annotations

import math

from bricard_hand_driver.feetech.units import rad_to_ticks
from bricard_hand_driver.grasp.machine import ACTIVE_STATES, DORMANT_STATES
from bricard_hand_driver.grasp.step_schedule import StepSchedule


def schedule() -> StepSchedule:
    return StepSchedule(sample_interval=5, timer_period=10, quantize=rad_to_ticks)


def test_a_complete_sample_steps_at_most_once_per_interval_a_touch_at_once() -> None:
    s = schedule()
    assert s.sample_steps(0, complete=True, touch=False, state="closing")  # nothing yet
    s.stepped(0, "closing", (0.1, 0.1, 0.1))
    assert not s.sample_steps(4, complete=True, touch=False, state="closing")
    assert not s.sample_steps(5, complete=False, touch=False, state="closing")
    assert s.sample_steps(4, complete=False, touch=True, state="closing")  # a crossing
    assert s.sample_steps(5, complete=True, touch=False, state="closing")


def test_samples_step_only_in_an_active_state_the_timer_in_any() -> None:
    s = schedule()
    for state in DORMANT_STATES:
        assert state not in ACTIVE_STATES
        assert not s.sample_steps(100, complete=True, touch=True, state=state)
    s.stepped(0, "idle", (None, None, None))
    assert not s.timer_steps(9) and s.timer_steps(10)


def test_a_goal_goes_out_when_its_servo_step_changes_and_all_on_a_new_state() -> None:
    s = schedule()
    step = 2 * math.pi / 4096  # one servo step [rad]
    assert s.stepped(0, "closing", (0.5, 0.5, None)) == [(0, 0.5), (1, 0.5)]
    assert s.stepped(1, "closing", (0.5 + 0.2 * step, 0.5 + step, math.nan)) == [
        (1, 0.5 + step)]  # finger 1 within the same step; NaN and None are never sent
    assert s.stepped(2, "squeezing", (0.5, 0.5 + step, 0.7)) == [
        (0, 0.5), (1, 0.5 + step), (2, 0.7)]
    s.forget()  # a new grasp: every goal goes out again, the next sample steps
    assert s.sample_steps(3, complete=True, touch=False, state="squeezing")
    assert s.stepped(3, "squeezing", (0.5, 0.5, 0.5)) == [(0, 0.5), (1, 0.5), (2, 0.5)]
