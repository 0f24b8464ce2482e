"""The contact -> reaction figure of bench/grasp.py: the bar is judged on it, so it is tested.

Synthetic simulator logs: ``forces`` rows are [t, f1, f2, f3] at every change, ``goals``
rows [t, servo id, ticks] (finger 1 is servo 4).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest


def _load_bench_grasp():  # noqa: ANN202 - a module
    """bench/grasp.py under a name of its own (bench/ is not a package, and its module
    names, kinematics or faults, must not shadow anything on sys.path)."""
    path = Path(__file__).resolve().parents[1] / "bench" / "grasp.py"
    spec = importlib.util.spec_from_file_location("bench_grasp", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while defining
    spec.loader.exec_module(module)
    return module


Trial = _load_bench_grasp().Trial

THRESHOLD = 0.3


def trial(forces: list[list[float]], goals: list[list[float]]) -> Trial:
    return Trial("sphere_80", "auto", 2.0, THRESHOLD, 0.0, 10.0, [], forces, goals)


def ramp(until: float, start: float = 1.0, step_s: float = 0.005) -> list[list[float]]:
    """Closing-ramp goals for finger 1: one tick up every ``step_s`` up to ``until``."""
    steps = round((until - start) / step_s)
    return [[start + k * step_s, 4, 2000 + k] for k in range(steps)]


def test_a_sustained_crossing_starts_the_clock() -> None:
    forces = [[1.0, 0.1, 0, 0], [2.0, 0.35, 0, 0], [2.1, 0.5, 0, 0]]
    goals = [*ramp(2.0), [2.0035, 4, 1990]]
    t = trial(forces, goals)
    assert t.crossing(0) == 2.0
    assert t.contact_reaction_ms() == [pytest.approx(3.5)]


def test_a_damping_spike_shorter_than_a_board_sample_does_not() -> None:
    # 1 ms over the threshold and back under it: no 1 kHz board is sure to see that
    forces = [[1.0, 0.1, 0, 0], [2.0, 0.4, 0, 0], [2.001, 0.2, 0, 0], [2.006, 0.35, 0, 0]]
    goals = [*ramp(2.006), [2.009, 4, 1990]]
    t = trial(forces, goals)
    assert t.first_touch(0) == 2.0
    assert t.crossing(0) == 2.006
    assert t.contact_reaction_ms() == [pytest.approx(3.0)]
    assert t.contact_reaction_ms("first_touch") == [pytest.approx(9.0)]


def test_a_reaction_before_the_simulated_crossing_counts_as_0_not_as_a_later_goal() -> None:
    # the noisy calibrated reading crossed first: the ramp was pulled back 2 ms early
    forces = [[1.0, 0.1, 0, 0], [2.0, 0.35, 0, 0]]
    goals = [*ramp(1.998), [1.998, 4, 1990], [2.012, 4, 1985]]
    assert trial(forces, goals).contact_reaction_ms() == [0.0]


def test_an_opening_long_before_and_a_repeated_tick_are_not_reactions() -> None:
    forces = [[1.0, 0.1, 0, 0], [2.0, 0.35, 0, 0]]
    goals = [[0.5, 4, 2400], [0.6, 4, 1900],  # preshape: the fingers open
             *ramp(2.0), [2.001, 4, 2199], [2.004, 4, 1990]]  # 2199 repeats the last tick
    assert trial(forces, goals).contact_reaction_ms() == [pytest.approx(4.0)]


def test_no_crossing_no_figure() -> None:
    forces = [[1.0, 0.1, 0, 0], [2.0, 0.2, 0, 0]]
    assert trial(forces, ramp(3.0)).contact_reaction_ms() == []


def test_the_in_process_breakdown_splits_the_figure_at_the_driver_stamps() -> None:
    # crossing 2.0; the driver stamps samples every 1 ms; the goal that pulls the ramp back
    # is stamped taken at 2.0016 and reaches the bus at 2.0018 (servo/applied_targets
    # carries radians: only its fall matters)
    forces = [[1.0, 0.1, 0, 0], [2.0, 0.5, 0, 0]]
    goals = [*ramp(2.0), [2.0018, 4, 1990]]
    t = trial(forces, goals)
    t.force_msgs = [[(s + 0.0005, s, 0.5 if s >= 2.001 else 0.1)
                     for s in (1.998, 1.999, 2.000, 2.001)], [], []]
    names = ["finger_1"]
    t.target_msgs = [(1.990, names, [1.00]), (1.995, names, [1.01]),
                     (2.0016, names, [0.99]), (2.010, names, [0.98])]
    stages = t.stages_ms(0, in_process=True)
    assert stages == pytest.approx((1.0, 0.6, 0.2))
    assert sum(stages) == pytest.approx(t.contact_reaction_ms()[0])
