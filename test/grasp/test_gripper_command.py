"""gripper_cmd goals on the grasp machine, no ROS: acceptance, outcomes, pre-emption, cancel.

A small plant stands in for the hand: each finger servo follows its goal at up to 4 rad/s,
and an object (when there is one) touches finger i at closure ``contact[i]`` and pushes back
with 40 N/rad beyond it.  Samples are fresh every 10 ms step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytest

from bricard_hand_driver.grasp import (
    FingerInput,
    GraspController,
    GraspInputs,
    GraspParams,
    Refusal,
)
from bricard_hand_driver.grasp import gripper_command as gc
from bricard_hand_driver.grasp.machine import GraspState
from bricard_hand_msgs_py import commands as reasons

PARAMS = GraspParams(closed_angles_rad=(2.5, 2.5, 2.5), palm_still_s=0.0)
RANGE_N = 15.0
DT = 0.01


@dataclass
class Plant:
    contact: tuple[float, float, float] | None  # closure at which each finger touches [rad]
    stiffness: float = 40.0
    ctl: GraspController = field(default_factory=lambda: GraspController(PARAMS))
    present: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    goal: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    t: float = 0.0

    def forces(self) -> list[float]:
        if self.contact is None:
            return [0.0, 0.0, 0.0]
        return [max(0.0, self.stiffness * (a - c)) for a, c in zip(self.present, self.contact,
                                                                    strict=True)]

    def step(self) -> None:
        for i in range(3):
            self.present[i] += max(-4.0 * DT, min(4.0 * DT, self.goal[i] - self.present[i]))
        self.t += DT
        fingers = tuple(FingerInput(f, True, a) for f, a in zip(self.forces(), self.present,
                                                                 strict=True))
        cmd = self.ctl.step(GraspInputs(fingers, 0.0), self.t)  # type: ignore[arg-type]
        for i, g in enumerate(cmd.finger_goals):
            if g is not None:
                self.goal[i] = g

    def begin(self, position: float, effort: float) -> gc.GoalRun:
        goal = gc.GripperGoal(position, effort)
        assert gc.check_goal(goal, PARAMS, RANGE_N) is None
        run, message = gc.begin(self.ctl, goal, PARAMS, self.t)
        assert run is not None, message
        return run

    def until_done(self, run: gc.GoalRun, seconds: float = 10.0
                   ) -> tuple[gc.Outcome, gc.GripperStatus, str]:
        for _ in range(round(seconds / DT)):
            self.step()
            outcome, st, reason = gc.judge(run, self.ctl)
            if outcome is not gc.Outcome.RUNNING:
                return outcome, st, reason
        raise AssertionError(f"goal still running after {seconds} s in {self.ctl.state}")


# -- goal-time checks --------------------------------------------------------------------------
@pytest.mark.parametrize(("position", "effort", "words", "code"), [
    (math.nan, 2.0, "not a number", reasons.NOT_FINITE),
    (math.inf, 2.0, "not a number", reasons.NOT_FINITE),
    (1.0, math.nan, "max_effort nan", reasons.NOT_FINITE),
    (1.0, -math.inf, "max_effort -inf", reasons.NOT_FINITE),
    (1.0, 0.0, "> 0 N", reasons.OUT_OF_RANGE),
    (1.0, -1.0, "> 0 N", reasons.OUT_OF_RANGE),
    (1.0, 16.0, "above the fingertip sensors' range 15 N", reasons.OUT_OF_RANGE),
    (2.6, 2.0, "outside the finger limits", reasons.OUT_OF_RANGE),
    (-0.3, 2.0, "outside the finger limits", reasons.OUT_OF_RANGE),
    (0.07, 2.0, "outside the finger limits", reasons.OUT_OF_RANGE),
    (1.0, 0.2, "must exceed contact_threshold 0.3 N", reasons.OUT_OF_RANGE),
    (0.0, 0.0, "> 0 N", reasons.OUT_OF_RANGE),
])
def test_bad_goals_are_rejected_with_what_is_allowed(position: float, effort: float,
                                                     words: str, code: str) -> None:
    refusal = gc.check_goal(gc.GripperGoal(position, effort), PARAMS, RANGE_N)
    assert refusal is not None and words in refusal.message, refusal
    assert refusal.reason == code, refusal
    if "finger limits" in refusal.message:
        assert "0 (open) or 0.1..2.5 rad" in refusal.message


def test_a_goal_the_grasp_parameters_refuse_carries_their_reason() -> None:
    """A goal inside the finger limits whose grasp parameters fail validation: the code comes
    from the parameters (here the target force above its range), not from the words."""
    params = PARAMS.with_changes(max_force_n=20.0)
    refusal = gc.check_goal(gc.GripperGoal(1.0, 18.0), params, 20.0)
    assert refusal is not None and "target_force_n=18.0 is outside" in refusal.message
    assert refusal.reason == reasons.OUT_OF_RANGE


def test_the_machine_refusing_a_goal_says_why_as_a_code() -> None:
    """The dry run at goal time: a servo fault that persists refuses the goal as ``fault``."""
    plant = Plant(contact=None)
    plant.begin(2.5, 3.0)
    for _ in range(5):
        plant.step()
    bad = tuple(FingerInput(0.0, True, a, error_bits=0x20) for a in plant.present)
    plant.ctl.step(GraspInputs(bad, 0.0), plant.t)  # type: ignore[arg-type]
    plant.ctl.step(GraspInputs(bad, 0.0), plant.t + DT)  # type: ignore[arg-type]
    assert plant.ctl.state is GraspState.FAULT
    for goal in (gc.GripperGoal(2.5, 3.0), gc.GripperGoal(0.0, 1.0)):
        run, reply = gc.begin(plant.ctl, goal, PARAMS, plant.t + DT, dry_run=True)
        assert run is None and not reply.ok and "fault persists" in reply.message
        assert reply.reason == reasons.FAULT
        assert reply.refusal == Refusal(reasons.FAULT, reply.message)


@pytest.mark.parametrize(("position", "effort"), [(0.0, 1.0), (0.03, 5.0), (0.1, 0.5),
                                                  (2.5, 15.0), (1.2, 2.0)])
def test_good_goals_pass(position: float, effort: float) -> None:
    assert gc.check_goal(gc.GripperGoal(position, effort), PARAMS, RANGE_N) is None


def test_goal_params_put_the_closed_limit_at_the_goal_position_either_way_round() -> None:
    params = PARAMS.with_changes(open_angles_rad=(0.2, -0.1, 1.0),
                                 closed_angles_rad=(2.2, -2.1, -1.0))
    p = gc.goal_params(gc.GripperGoal(1.5, 7.0), params)
    assert p.closed_angles_rad == pytest.approx((1.7, -1.6, -0.5))
    assert p.target_force_n == 7.0 and p.max_force_n == 7.0
    assert p.open_angles_rad == params.open_angles_rad


# -- outcomes ----------------------------------------------------------------------------------
def test_closing_on_an_object_succeeds_stalled_at_the_target_force() -> None:
    plant = Plant(contact=(0.8, 0.9, 1.0))
    outcome, st, reason = plant.until_done(plant.begin(2.5, 3.0))
    assert outcome is gc.Outcome.SUCCEEDED, reason
    assert st.stalled and not st.reached_goal
    assert plant.ctl.state is GraspState.HOLDING
    assert st.effort == pytest.approx(3.0, rel=0.1)
    for force in plant.forces():
        assert force == pytest.approx(3.0, rel=0.1)
    assert 0.8 < st.position < 1.2


def test_closing_with_nothing_in_the_way_succeeds_at_the_position() -> None:
    plant = Plant(contact=None)
    outcome, st, reason = plant.until_done(plant.begin(1.2, 2.0))
    assert outcome is gc.Outcome.SUCCEEDED, reason
    assert st.reached_goal and not st.stalled
    assert st.position == pytest.approx(1.2, abs=0.05)
    assert max(plant.goal) <= 1.2 + 1e-9  # the goal position is the closed limit


def test_an_open_goal_succeeds_when_every_finger_is_open() -> None:
    plant = Plant(contact=(0.8, 0.9, 1.0))
    plant.until_done(plant.begin(2.5, 3.0))
    outcome, st, reason = plant.until_done(plant.begin(0.0, 1.0))
    assert outcome is gc.Outcome.SUCCEEDED, reason
    assert st.reached_goal and not st.stalled
    assert max(plant.present) <= PARAMS.open_tolerance_rad
    assert plant.ctl.state is GraspState.IDLE


def test_an_open_goal_succeeds_when_a_finger_springs_back_after_it_opened() -> None:
    """The release ended on every finger open; a finger measured just past the tolerance at
    the next feedback tick (composed layout, a finger that bounced) must not abort it."""
    plant = Plant(contact=(0.8, 0.9, 1.0))
    plant.until_done(plant.begin(2.5, 3.0))
    run = plant.begin(0.0, 1.0)
    while plant.ctl.state is not GraspState.IDLE:
        plant.step()
    plant.present[0] = PARAMS.open_tolerance_rad + 0.002
    fingers = tuple(FingerInput(0.0, True, a) for a in plant.present)
    plant.ctl.step(GraspInputs(fingers, 0.0), plant.t + DT)  # type: ignore[arg-type]
    outcome, st, reason = gc.judge(run, plant.ctl)
    assert outcome is gc.Outcome.SUCCEEDED, reason
    assert st.reached_goal


def test_one_finger_touching_too_few_aborts_with_the_reason() -> None:
    plant = Plant(contact=(0.5, 9.0, 9.0))  # min_contact_fingers = 2
    outcome, st, reason = plant.until_done(plant.begin(2.0, 2.0))
    assert outcome is gc.Outcome.ABORTED
    assert "only 1 finger(s) touching" in reason
    assert not st.reached_goal and not st.stalled


# -- pre-emption, other requests, cancel -------------------------------------------------------
def test_a_new_goal_while_holding_changes_the_force_without_letting_go() -> None:
    plant = Plant(contact=(0.8, 0.9, 1.0))
    plant.until_done(plant.begin(2.5, 3.0))
    run = plant.begin(2.0, 5.0)
    assert plant.ctl.state is GraspState.SQUEEZING  # not preshaping: no reopening
    lowest = math.inf
    while (result := gc.judge(run, plant.ctl))[0] is gc.Outcome.RUNNING:
        plant.step()
        lowest = min(lowest, *plant.forces())
    outcome, st, reason = result
    assert outcome is gc.Outcome.SUCCEEDED, reason
    assert st.stalled and st.effort == pytest.approx(5.0, rel=0.1)
    assert lowest > 2.5  # never let go on the way
    run = plant.begin(2.0, 1.5)  # and down again
    outcome, st, _ = plant.until_done(run)
    assert outcome is gc.Outcome.SUCCEEDED
    assert all(f == pytest.approx(1.5, rel=0.1) for f in plant.forces())


def test_a_new_goal_inside_the_held_object_starts_over() -> None:
    plant = Plant(contact=(0.8, 0.9, 1.0))
    plant.until_done(plant.begin(2.5, 3.0))
    run = plant.begin(0.6, 2.0)  # closer than the object: open, then close to 0.6
    assert plant.ctl.state is GraspState.PRESHAPING
    outcome, st, reason = plant.until_done(run)
    assert outcome is gc.Outcome.SUCCEEDED, reason
    assert st.reached_goal and max(plant.forces()) == 0.0


def test_a_newer_goal_supersedes_a_running_one() -> None:
    plant = Plant(contact=(0.8, 0.9, 1.0))
    first = plant.begin(2.5, 3.0)
    for _ in range(80):
        plant.step()
    second = plant.begin(0.0, 1.0)
    outcome, _, reason = gc.judge(first, plant.ctl)
    assert outcome is gc.Outcome.ABORTED and "gripper_cmd" in reason
    assert plant.until_done(second)[0] is gc.Outcome.SUCCEEDED


@pytest.mark.parametrize("request_name", ["release", "stop", "grasp"])
def test_a_service_request_while_a_goal_runs_aborts_it(request_name: str) -> None:
    plant = Plant(contact=(0.8, 0.9, 1.0))
    run = plant.begin(0.0, 1.0) if request_name == "grasp" else plant.begin(2.5, 3.0)
    plant.step()
    ok, message = getattr(plant.ctl, f"request_{request_name}")(plant.t)
    assert ok, message
    outcome, st, reason = gc.judge(run, plant.ctl)
    assert outcome is gc.Outcome.ABORTED
    assert reason == f"superseded by a {request_name} request"
    assert not st.reached_goal


def test_the_grasp_service_is_refused_while_a_closing_goal_runs() -> None:
    plant = Plant(contact=(0.8, 0.9, 1.0))
    run = plant.begin(2.5, 3.0)
    plant.step()
    ok, message = plant.ctl.request_grasp(plant.t)
    assert not ok and "already running" in message
    assert gc.judge(run, plant.ctl)[0] is gc.Outcome.RUNNING


def test_cancel_holds_the_fingers_where_they_are() -> None:
    plant = Plant(contact=None)
    run = plant.begin(2.5, 3.0)
    for _ in range(100):
        plant.step()
    assert plant.ctl.state is GraspState.CLOSING
    message = gc.cancel(plant.ctl, plant.t)
    assert "fingers held" in message
    plant.step()
    held = list(plant.goal)
    for _ in range(50):
        plant.step()
    assert plant.goal == held
    assert plant.present == pytest.approx(held, abs=1e-9)
    assert plant.ctl.state is GraspState.IDLE
    assert gc.judge(run, plant.ctl)[0] is gc.Outcome.ABORTED  # the run is over either way


def test_the_dry_run_changes_nothing_and_says_why_not() -> None:
    plant = Plant(contact=(0.8, 0.9, 1.0))
    before = plant.ctl.machine
    run, _ = gc.begin(plant.ctl, gc.GripperGoal(2.5, 3.0), PARAMS, 0.0, dry_run=True)
    assert run is not None and plant.ctl.machine is before and plant.ctl.requests == 0


def test_feedback_reports_the_mean_closure_and_the_touching_force() -> None:
    plant = Plant(contact=(0.8, 0.9, 1.0))
    run = plant.begin(2.5, 3.0)
    seen: list[gc.GripperStatus] = []
    while gc.judge(run, plant.ctl)[0] is gc.Outcome.RUNNING:
        plant.step()
        seen.append(gc.status(plant.ctl.machine, run))
    assert seen[0].position == pytest.approx(0.0, abs=0.05) and seen[0].effort == 0.0
    assert max(s.position for s in seen) > 0.8
    assert not any(s.stalled for s in seen[:-1])
