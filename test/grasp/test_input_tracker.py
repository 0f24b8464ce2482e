"""The grasp controller's input tracking (pure): freshness, stamps, ages, touch, forgetting."""

from __future__ import annotations

import math

import pytest

from bricard_hand_driver.grasp.input_tracker import JOINTS_SLACK_S, InputTracker, age

THRESHOLD = 0.3


def _sample(tracker: InputTracker, forces: tuple[float, float, float], stamp: float,
            arrival: float = 0.0) -> bool:
    return tracker.add_forces(((i, f, stamp) for i, f in enumerate(forces)), arrival, THRESHOLD)


def _cycle(tracker: InputTracker, stamp: float, angles: dict[int, float],
           arrival: float = 0.0) -> bool:
    return tracker.add_joints(stamp, {i: (a, 0.1 * i) for i, a in angles.items()}, arrival)


def test_nothing_seen_is_never_fresh_and_infinitely_old() -> None:
    inputs = InputTracker().take_inputs(now=1.0)
    assert inputs.sensor_age_s == math.inf and inputs.link_age_s == math.inf
    for finger in inputs.fingers:
        assert not finger.force_fresh and not finger.angle_fresh and not finger.responding
        assert math.isnan(finger.force_n) and finger.angle_rad is None
    assert inputs.palm_height_m is None


def test_a_reading_is_fresh_for_one_step_only() -> None:
    tracker = InputTracker()
    _sample(tracker, (0.1, 0.2, 0.0), stamp=10.0)
    _cycle(tracker, 10.0, {0: 0.5, 1: 0.6, 2: 0.7})
    first = tracker.take_inputs(now=0.01)
    assert all(f.force_fresh and f.angle_fresh for f in first.fingers)
    assert [f.force_n for f in first.fingers] == [0.1, 0.2, 0.0]
    assert [f.angle_rad for f in first.fingers] == [0.5, 0.6, 0.7]
    assert [f.load for f in first.fingers] == pytest.approx([0.0, 0.1, 0.2])
    second = tracker.take_inputs(now=0.02)
    assert not any(f.force_fresh or f.angle_fresh for f in second.fingers)
    assert [f.force_n for f in second.fingers] == [0.1, 0.2, 0.0]  # kept, only not fresh


def test_the_sensor_age_is_on_the_driver_s_clock_against_the_cycle_before_the_newest() -> None:
    tracker = InputTracker()
    _sample(tracker, (0.0, 0.0, 0.0), stamp=10.000)
    _cycle(tracker, 10.005, {0: 0.0, 1: 0.0, 2: 0.0})
    _cycle(tracker, 10.010, {0: 0.0, 1: 0.0, 2: 0.0})
    # the reference is the cycle before the newest (10.005): the newest's messages may still
    # be on their way; arriving late on the caller's clock does not age anything
    inputs = tracker.take_inputs(now=99.0)
    assert inputs.sensor_age_s == pytest.approx(0.005)
    assert inputs.link_age_s == pytest.approx(99.0)


def test_the_freshest_fingertip_sets_the_sensor_age() -> None:
    tracker = InputTracker()
    tracker.add_forces([(0, 0.1, 10.00)], 0.0, THRESHOLD)
    tracker.add_forces([(1, 0.1, 10.08), (2, 0.1, 10.02)], 0.0, THRESHOLD)
    _cycle(tracker, 10.09, {0: 0.0, 1: 0.0, 2: 0.0})
    _cycle(tracker, 10.10, {0: 0.0, 1: 0.0, 2: 0.0})
    assert tracker.take_inputs(now=0.0).sensor_age_s == pytest.approx(0.01)  # 10.09 - 10.08


def test_a_servo_left_out_of_the_newest_cycle_is_not_responding() -> None:
    tracker = InputTracker()
    _cycle(tracker, 1.0, {0: 0.1, 1: 0.2, 2: 0.3})
    _cycle(tracker, 1.005, {0: 0.1, 2: 0.3})
    fingers = tracker.take_inputs(now=0.0).fingers
    assert [f.responding for f in fingers] == [True, False, True]
    assert fingers[1].angle_rad == 0.2  # its last angle stays known (a fault holds it there)


def test_an_older_cycle_than_one_seen_is_ignored() -> None:
    tracker = InputTracker()
    assert _cycle(tracker, 2.0, {0: 0.1, 1: 0.2, 2: 0.3})
    assert not _cycle(tracker, 1.0, {0: 9.0})
    fingers = tracker.take_inputs(now=0.0).fingers
    assert fingers[0].angle_rad == 0.1 and all(f.responding for f in fingers)


def test_servos_stop_responding_when_the_cycles_stop_while_the_forces_come() -> None:
    tracker = InputTracker()
    _cycle(tracker, 1.0, {0: 0.0, 1: 0.0, 2: 0.0})
    _sample(tracker, (0.0, 0.0, 0.0), stamp=1.0 + JOINTS_SLACK_S / 2)
    _sample(tracker, (0.0, 0.0, 0.0), stamp=1.0 + JOINTS_SLACK_S / 2 + 0.001)
    assert all(f.responding for f in tracker.take_inputs(now=0.0).fingers)
    _sample(tracker, (0.0, 0.0, 0.0), stamp=1.0 + 2 * JOINTS_SLACK_S)
    _sample(tracker, (0.0, 0.0, 0.0), stamp=1.0 + 2 * JOINTS_SLACK_S + 0.001)
    assert not any(f.responding for f in tracker.take_inputs(now=0.0).fingers)


def test_touch_is_a_crossing_of_the_threshold_upwards() -> None:
    tracker = InputTracker()
    assert not _sample(tracker, (0.1, 0.1, 0.1), stamp=1.0)
    assert _sample(tracker, (0.1, 0.4, 0.1), stamp=1.001)  # finger 2 crossed
    assert not _sample(tracker, (0.1, 0.5, 0.1), stamp=1.002)  # still over: no new touch
    assert not _sample(tracker, (0.1, 0.2, 0.1), stamp=1.003)  # falling back is no touch
    fresh = InputTracker()
    assert fresh.add_forces([(0, 0.5, 1.0)], 0.0, THRESHOLD)  # first reading already over


def test_a_sample_is_complete_when_every_finger_has_an_unseen_force() -> None:
    tracker = InputTracker()
    tracker.add_forces([(0, 0.1, 1.0), (1, 0.1, 1.0)], 0.0, THRESHOLD)
    assert not tracker.sample_complete
    tracker.add_forces([(2, 0.1, 1.0)], 0.0, THRESHOLD)
    assert tracker.sample_complete
    tracker.take_inputs(now=0.0)
    assert not tracker.sample_complete


def test_forget_drops_the_readings_but_not_the_error_bits() -> None:
    tracker = InputTracker()
    _sample(tracker, (1.0, 1.0, 1.0), stamp=5.0, arrival=5.0)
    _cycle(tracker, 5.0, {0: 1.0, 1: 1.0, 2: 1.0})
    tracker.set_palm_height(0.07)
    tracker.set_error_bits(2, 0x20)
    tracker.set_palm_error_bits(0, 0x20)
    tracker.forget()
    inputs = tracker.take_inputs(now=6.0)
    assert inputs.sensor_age_s == math.inf and inputs.link_age_s == math.inf
    assert inputs.palm_height_m is None
    assert all(f.angle_rad is None and not f.responding for f in inputs.fingers)
    assert [f.error_bits for f in inputs.fingers] == [0, 0, 0x20]
    assert inputs.palm_error_bits == (0x20, 0, 0)
    tracker.forget(errors=True)  # a source that reports them with every cycle
    inputs = tracker.take_inputs(now=6.0)
    assert [f.error_bits for f in inputs.fingers] == [0, 0, 0]
    assert inputs.palm_error_bits == (0, 0, 0)


def test_a_palm_height_that_is_not_finite_is_unknown() -> None:
    tracker = InputTracker()
    tracker.set_palm_height(0.07)
    assert tracker.take_inputs(now=0.0).palm_height_m == 0.07
    tracker.set_palm_height(math.nan)
    assert tracker.take_inputs(now=0.0).palm_height_m is None


def test_age_of_what_was_never_seen_is_infinite() -> None:
    assert age(1.0, -math.inf) == math.inf and age(-math.inf, 1.0) == math.inf
    assert age(1.0, 2.0) == 0.0  # a stamp newer than the reference is not negative
