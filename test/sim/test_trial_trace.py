"""A lockstep trial traced (``sim/trial_trace.py``): what it records is the trial's, its push
angles agree with the geometry, and its command line refuses bad input."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

from bricard_hand_driver.sim import trial_trace  # noqa: E402
from bricard_hand_driver.sim.lockstep import (  # noqa: E402
    BUS_TICK_S,
    PALM_SETTLE_S,
    LockstepHand,
    TrialResult,
    run_trial,
)
from bricard_hand_driver.sim.objects import get_object  # noqa: E402
from bricard_hand_driver.sim.trial_trace import TrialTrace  # noqa: E402

OBJECT, MODE = "orange", "open"  # held through the protocol, on its pads


class GeometryCheck:
    """Beside the trace: each contact's push angle from its position on the sphere (its
    normal runs through the centre), computed apart from MuJoCo's contact frame."""

    def __init__(self) -> None:
        self.pairs: list[tuple[float, float]] = []

    def __call__(self, hand: LockstepHand) -> None:
        if hand.tick % 50:
            return
        centre = hand.world.object_in_hand()
        for c in hand.world.hand_contacts():
            if c.force_n < 0.05:
                continue
            d = [p - q for p, q in zip(c.position_m, centre, strict=True)]
            # the finger pushes along -d; towards the palm is -z
            geometric = math.degrees(math.asin(d[2] / math.sqrt(sum(v * v for v in d))))
            self.pairs.append((c.lift_deg, geometric))


@pytest.fixture(scope="module")
def traced() -> tuple[TrialResult, TrialTrace, GeometryCheck]:
    trace = TrialTrace(period_s=0.02)
    check = GeometryCheck()

    def both(hand: LockstepHand) -> None:
        trace(hand)
        check(hand)

    result = run_trial(OBJECT, MODE, seed=1, hold_s=1.0, observer=both)
    return result, trace, check


def test_the_trace_runs_from_the_placing_to_the_end_of_the_trial(traced) -> None:
    result, trace, _ = traced
    t = [s.t_s for s in trace.samples]
    assert t[0] == pytest.approx(PALM_SETTLE_S + BUS_TICK_S)
    assert result.sim_time_s - 0.02 <= t[-1] <= result.sim_time_s
    gaps = {round(b - a, 6) for a, b in zip(t, t[1:], strict=False)}
    assert gaps <= {0.02, 0.021}  # the period, or a tick more where it fell between ticks


def test_the_trace_has_the_trials_states_and_the_protocols_phases(traced) -> None:
    result, trace, _ = traced
    assert result.held, result.why
    states = [s for _, s in trial_trace._transitions(trace.samples, "grasp_state")]
    assert states[1:] == [s for _, s in result.states]  # "idle" until the request
    phases = [p for _, p in trial_trace._transitions(trace.samples, "phase")]
    assert phases[:5] == ["grasp", "lift", "hold", "move", "lower"]
    hold = [s for s in trace.samples if s.phase == "hold"]
    assert all(min(s.pads_n) > 0.2 for s in hold)  # held on all three pads
    assert all(abs(s.object_m[0]) < 0.03 and abs(s.object_m[1]) < 0.03 for s in hold)


def test_the_push_angles_agree_with_the_sphere_geometry(traced) -> None:
    _, _, check = traced
    assert len(check.pairs) > 20
    assert max(abs(geometric) for _, geometric in check.pairs) > 20  # a sign would show
    for lift, geometric in check.pairs:
        assert lift == pytest.approx(geometric, abs=1.0)


def test_the_csv_and_the_plot(traced, tmp_path: Path) -> None:
    _, trace, _ = traced
    rows = list(csv.reader(trial_trace.write_csv(trace, tmp_path / "t.csv").open()))
    assert rows[0][:4] == ["t_s", "grasp_state", "phase", "pad_n_1"]
    assert len(rows) == len(trace.samples) + 1
    assert all(len(r) == len(rows[0]) for r in rows)
    png = trial_trace.plot(trace, tmp_path / "t.png", "test", target_n=2.0)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="empty trace"):
        trial_trace.plot(TrialTrace(), tmp_path / "e.png", "empty")


def test_the_command_line_refuses_an_unknown_object_and_a_bad_period(capsys) -> None:
    assert trial_trace.main(["teapot"]) == 2
    err = capsys.readouterr().err
    assert "unknown object 'teapot'" in err and "orange" in err
    for period in ("nan", "0", "5"):
        assert trial_trace.main([get_object("orange").name, "--period", period]) == 2
        assert "--period" in capsys.readouterr().err
