"""Grasp state machine, driven by scripted inputs with a per-step expectation table.

Each script row is one step: the time, an optional request, the inputs (forces, angles, ...)
and the state expected after the step (``None`` = do not check), plus an optional check of
the commands.  No ROS, no clock, no sleeping: ``now`` is the row's time.
"""

from __future__ import annotations

import copy
import math
import pickle
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bricard_hand_driver.grasp import (
    FingerInput,
    GraspCommands,
    GraspController,
    GraspInputs,
    GraspParams,
    GraspState,
    Reply,
)
from bricard_hand_driver.grasp.machine import TIMEOUT_CONFIRM_S, FingerMode
from bricard_hand_msgs_py import commands as reasons

P = GraspParams()  # defaults: open 0.0, closed 2.6 rad, target 2 N, contact 0.3 N x 3 samples
DT = 0.01  # the node's cycle in these scripts (100 Hz)


def inputs(
    forces: Sequence[float] = (0.0, 0.0, 0.0),
    angles: Sequence[float | None] = (0.0, 0.0, 0.0),
    *,
    fresh: bool = True,
    loads: Sequence[float] = (0.0, 0.0, 0.0),
    responding: Sequence[bool] = (True, True, True),
    errors: Sequence[int] = (0, 0, 0),
    age: float = 0.01,
    palm: float | None = None,
    palm_errors: tuple[int, int, int] = (0, 0, 0),
) -> GraspInputs:
    fingers = tuple(
        FingerInput(forces[i], fresh, angles[i], loads[i], responding[i], errors[i])
        for i in range(3)
    )
    return GraspInputs(fingers, age, palm_height_m=palm,  # type: ignore[arg-type]
                       palm_error_bits=palm_errors)


@dataclass
class Row:
    t: float
    inp: GraspInputs
    expect: GraspState | None = None
    request: str | None = None
    check: Callable[[GraspCommands], object] | None = None


@dataclass
class Run:
    ctl: GraspController = field(default_factory=lambda: GraspController(P))
    commands: list[GraspCommands] = field(default_factory=list)
    replies: list[tuple[bool, str]] = field(default_factory=list)

    def play(self, rows: Sequence[Row]) -> Run:
        for n, row in enumerate(rows):
            if row.request == "grasp":
                self.replies.append(self.ctl.request_grasp(row.t))
            elif row.request == "release":
                self.replies.append(self.ctl.request_release(row.t))
            elif row.request == "stop":
                self.replies.append(self.ctl.request_stop(row.t))
            cmd = self.ctl.step(row.inp, row.t)
            self.commands.append(cmd)
            if row.expect is not None:
                assert cmd.state == row.expect.value, (n, row.t, cmd)
            if row.check is not None:
                assert row.check(cmd) is not False, (n, row.t, cmd)
        return self

    @property
    def state(self) -> GraspState:
        return self.ctl.state


def goals_are(*expected: float | None, tol: float = 1e-9) -> Callable[[GraspCommands], bool]:
    def check(cmd: GraspCommands) -> bool:
        for got, want in zip(cmd.finger_goals, expected, strict=True):
            if (got is None) != (want is None):
                return False
            if got is not None and want is not None and abs(got - want) > tol:
                return False
        return True

    return check


def no_goals(cmd: GraspCommands) -> bool:
    return not cmd.has_goals


def to_closing(run: Run, t0: float = 0.0) -> float:
    """Script: grasp request, preshape with open fingers, palm settle -> closing."""
    rows = [
        Row(t0, inputs(), GraspState.PRESHAPING, "grasp", goals_are(0.0, 0.0, 0.0)),
        Row(t0 + 0.25, inputs(), GraspState.PRESHAPING, check=no_goals),
        Row(t0 + P.palm_settle_s + 0.01, inputs(), GraspState.CLOSING, check=goals_are(0, 0, 0)),
    ]
    run.play(rows)
    return t0 + P.palm_settle_s + 0.01


def close_on_object(run: Run, contact_at: Sequence[float], t: float) -> tuple[float, list[float]]:
    """Script: the fingers follow the ramp (present = goal) and touch at ``contact_at``.

    Returns the time and the present angles once every finger has reported contact.
    """
    angles = [0.0, 0.0, 0.0]
    for _ in range(400):
        t += DT
        forces = [1.0 if angles[i] >= contact_at[i] else 0.0 for i in range(3)]
        cmd = run.ctl.step(inputs(forces, angles), t)
        run.commands.append(cmd)
        for i, g in enumerate(cmd.finger_goals):
            if g is not None:
                angles[i] = g
        if cmd.state != GraspState.CLOSING.value:
            return t, angles
    raise AssertionError("closing never ended")


# -- the happy path ----------------------------------------------------------------------------
def test_preshape_commands_palm_once_and_opens_fingers() -> None:
    run = Run(GraspController(P.with_changes(object_size_m=0.04)))
    #   t      inputs                      -> state        commands
    run.play(
        [
            Row(0.00, inputs(angles=(0.3, 0.2, 0.4)), GraspState.PRESHAPING, "grasp",
                lambda c: c.palm_mode == "closed" and c.finger_goals == (0.0, 0.0, 0.0)),
            Row(0.01, inputs(angles=(0.2, 0.1, 0.2)), GraspState.PRESHAPING,
                check=lambda c: c.palm_mode is None and not c.has_goals),
            # open, but the palm has not settled yet (0.5 s)
            Row(0.30, inputs(), GraspState.PRESHAPING),
            Row(0.51, inputs(), GraspState.CLOSING, check=lambda c: c.reason is not None),
        ]
    )
    assert run.commands[0].reason and "palm closed" in run.commands[0].reason
    assert sum(c.palm_mode is not None for c in run.commands) == 1


def test_preshaping_waits_for_readings_not_seen_yet() -> None:
    # a grasp requested before the node has heard from the driver at all (its subscriptions
    # still being matched): preshaping waits instead of faulting on an "infinitely old" stream
    run = Run()
    nothing = GraspInputs(
        tuple(FingerInput(math.nan, False, None, responding=False) for _ in range(3)),  # type: ignore[arg-type]
        math.inf, math.inf,
    )
    run.play([Row(0.00, nothing, GraspState.PRESHAPING, "grasp"),
              Row(0.30, nothing, GraspState.PRESHAPING),
              Row(0.40, inputs(), GraspState.PRESHAPING),
              Row(0.51, inputs(), GraspState.CLOSING)])
    # ... but a driver that never comes is still a fault, at the preshape timeout
    run = Run()
    run.play([Row(0.0, nothing, GraspState.PRESHAPING, "grasp"),
              Row(P.preshape_timeout_s + 0.01, nothing, GraspState.FAULT)])


def test_happy_path_fingers_wait_for_each_other_then_squeeze_and_hold() -> None:
    run = Run()
    t = to_closing(run)
    # finger_1 touches first (0.4 rad), the others later (0.8, 1.0 rad)
    t, angles = close_on_object(run, (0.4, 0.8, 1.0), t)
    assert run.state is GraspState.SQUEEZING
    # after finger_1 reported contact its goal stayed put while the others ramped on
    states = [c.state for c in run.commands]
    first_contact = next(
        n for n, c in enumerate(run.commands) if c.state == "closing" and c.finger_goals[0]
        is not None and c.finger_goals[0] >= 0.4
    )
    later_goals_f1 = [c.finger_goals[0] for c in run.commands[first_contact + 4 :]]
    later_goals_f2 = [c.finger_goals[1] for c in run.commands[first_contact + 4 :]]
    assert all(g is None for g in later_goals_f1)
    assert any(g is not None for g in later_goals_f2)
    assert states.count("squeezing") == 1
    # squeeze: force proportional to advance beyond contact, 40 N/rad (the default estimate)
    contact = list(angles)
    goals = list(angles)
    for _ in range(300):
        t += DT
        forces = [1.0 + 40.0 * max(goals[i] - contact[i], 0.0) for i in range(3)]
        cmd = run.ctl.step(inputs(forces, goals), t)
        for i, g in enumerate(cmd.finger_goals):
            if g is not None:
                assert g >= contact[i] - 1e-9  # the loop never backs off below contact here
                goals[i] = g
        if cmd.state == "holding":
            break
    assert run.state is GraspState.HOLDING
    final = [1.0 + 40.0 * (goals[i] - contact[i]) for i in range(3)]
    assert all(abs(f - P.target_force_n) <= 0.1 * P.target_force_n for f in final)
    # holding in band: the goals stay still
    for _ in range(20):
        t += DT
        cmd = run.ctl.step(inputs(final, goals), t)
        assert cmd.state == "holding" and not cmd.has_goals


def test_closing_ramp_speed_and_limits() -> None:
    run = Run()
    t = to_closing(run)
    angles = [0.0, 0.0, 0.0]
    cmd = run.ctl.step(inputs(angles=angles), t + DT)
    assert cmd.finger_goals[0] == pytest.approx(P.closing_speed_rad_s * DT)
    # a servo that does not follow: the goal never runs more than max_goal_lead_rad ahead
    # of it (no wind-up) ...
    for k in range(20):  # 0.2 s < stall_time_s
        run.commands.append(run.ctl.step(inputs(angles=angles), t + DT * (k + 2)))
    goals = [g for c in run.commands for g in c.finger_goals if g is not None]
    assert run.ctl.machine.fingers[0].goal_a == pytest.approx(P.max_goal_lead_rad)
    assert max(goals) <= P.max_goal_lead_rad + 1e-9
    # ... and once its readings have shown no progress for stall_time_s that counts as
    # contact (the backup); the time counted is the time the fresh readings cover
    k = 22
    while run.ctl.state is GraspState.CLOSING and k < 100:
        cmd = run.ctl.step(inputs(angles=angles), t + DT * k)
        k += 1
    assert cmd.state == "squeezing" and "stall" in (cmd.reason or "")
    assert DT * (k - 1) >= P.stall_time_s - 1e-9


def test_a_gap_in_the_readings_is_not_a_stall() -> None:
    run = Run()
    t = to_closing(run)
    angles = [0.0, 0.0, 0.0]
    run.ctl.step(inputs(angles=angles), t + DT)
    # a loaded host delivers nothing for 0.5 s, then the same (old) positions arrive
    cmd = run.ctl.step(inputs(angles=angles, age=0.0), t + DT + 0.5)
    assert cmd.state == "closing"
    # nor does a step without fresh readings count
    quiet = GraspInputs(
        tuple(FingerInput(0.0, False, a, angle_fresh=False) for a in angles),  # type: ignore[arg-type]
        0.0,
    )
    for k in range(1, 40):
        cmd = run.ctl.step(quiet, t + DT + 0.5 + k * DT)
    assert cmd.state == "closing"


# -- release -----------------------------------------------------------------------------------
def test_release_opens_fingers_then_idle_when_open() -> None:
    run = Run()
    run.ctl.request_grasp(0.0)
    #   t      inputs                          -> state       commands
    run.play(
        [
            Row(0.01, inputs(), GraspState.PRESHAPING),
            Row(0.02, inputs(angles=(1.0, 1.0, 1.0)), GraspState.RELEASING, "release",
                goals_are(0.0, 0.0, 0.0)),
            Row(0.10, inputs(angles=(0.5, 0.4, 0.3)), GraspState.RELEASING, check=no_goals),
            Row(0.20, inputs(angles=(0.04, 0.0, 0.01)), GraspState.IDLE,
                check=lambda c: "released" in (c.reason or "")),
            Row(0.30, inputs(), GraspState.IDLE, check=no_goals),
        ]
    )


def test_release_timeout_goes_idle() -> None:
    run = Run()
    run.play(
        [
            Row(0.0, inputs(angles=(1, 1, 1)), GraspState.RELEASING, "release"),
            Row(1.0, inputs(angles=(0.6, 0.6, 0.6)), GraspState.RELEASING),
            Row(0.01 + P.release_timeout_s + 0.01, inputs(angles=(0.5, 0.5, 0.5)),
                GraspState.IDLE, check=lambda c: "release timeout" in (c.reason or "")),
        ]
    )


# -- empty -------------------------------------------------------------------------------------
def test_empty_when_closed_limit_reached_without_contact() -> None:
    run = Run()
    t = to_closing(run)
    t, angles = close_on_object(run, (math.inf, math.inf, math.inf), t)
    assert run.state is GraspState.EMPTY
    assert "no contact" in (run.commands[-1].reason or "")
    assert all(a >= P.closed_angles_rad[0] - P.limit_tolerance_rad for a in angles)
    assert t - P.palm_settle_s < P.closing_timeout_s
    cmd = run.ctl.step(inputs(angles=angles), t + DT)
    assert cmd.state == "empty" and not cmd.has_goals


def test_empty_when_fewer_fingers_than_required_touch() -> None:
    run = Run()
    t = to_closing(run)
    close_on_object(run, (0.5, math.inf, math.inf), t)
    assert run.state is GraspState.EMPTY
    assert "only 1 finger" in (run.commands[-1].reason or "")


# -- holding, slip and loss --------------------------------------------------------------------
def to_holding(run: Run) -> tuple[float, list[float]]:
    """Script: grasp with contact at 0.5 rad and force 2 N right away -> holding."""
    t = to_closing(run)
    t, angles = close_on_object(run, (0.5, 0.5, 0.5), t)
    for _ in range(100):  # the setpoint ramps from the contact force (1 N) to 2 N
        t += DT
        run.ctl.step(inputs((2.0, 2.0, 2.0), angles), t)
        if run.state is not GraspState.SQUEEZING:
            break
    assert run.state is GraspState.HOLDING
    return t, angles


def test_lost_when_every_force_vanishes_while_holding() -> None:
    run = Run()
    t, angles = to_holding(run)
    rows = [
        # all forces gone: a slip first asks for a re-squeeze ...
        Row(t + 0.01, inputs((0.0, 0.0, 0.0), angles), GraspState.SQUEEZING),
        Row(t + 0.05, inputs((0.0, 0.0, 0.0), angles), GraspState.SQUEEZING),
        # ... and once they stay gone for lost_time_s the object is lost: hold still
        Row(t + 0.02 + P.lost_time_s, inputs((0.0, 0.0, 0.0), angles), GraspState.LOST,
            check=goals_are(*angles)),
        Row(t + 0.30, inputs((0.0, 0.0, 0.0), angles), GraspState.LOST, check=no_goals),
    ]
    run.play(rows)


def test_slip_resqueezes_with_a_higher_target_then_holds() -> None:
    run = Run()
    t, angles = to_holding(run)
    low = P.target_force_n - P.hold_band_n - 0.1
    run.play([Row(t + DT, inputs((low, 2.0, 2.0), angles), GraspState.SQUEEZING,
                  check=lambda c: "slip on finger_1" in (c.reason or ""))])
    target = run.ctl.machine.target_n
    assert target == pytest.approx(P.target_force_n * P.slip_target_gain)
    goals = list(angles)
    t += DT
    for _ in range(200):
        t += DT
        forces = [low + 40.0 * (goals[0] - angles[0]), 2.0 + 40 * (goals[1] - angles[1]),
                  2.0 + 40 * (goals[2] - angles[2])]
        cmd = run.ctl.step(inputs(forces, goals), t)
        for i, g in enumerate(cmd.finger_goals):
            if g is not None:
                goals[i] = g
        if cmd.state == "holding":
            break
    assert run.state is GraspState.HOLDING
    assert abs(forces[0] - target) <= 0.1 * target
    assert run.ctl.machine.resqueezes == 1


def search_after_a_strike(run: Run, seconds: float,
                          found_at: float = math.inf) -> tuple[float, float, list[float]]:
    """Script: contact at 0.5 rad on a strike, whose force then falls into the sensors' dead
    band (reads 0) while the fingers follow their goals; the force comes back (1 N) once a
    finger has closed to ``found_at``.  Returns when squeezing began, the time at the end and
    the fingers' angles."""
    t = to_closing(run)
    start, angles = close_on_object(run, (0.5, 0.5, 0.5), t)
    assert run.state is GraspState.SQUEEZING
    t, end = start, start + seconds
    while t < end and run.state is GraspState.SQUEEZING:
        t += DT
        forces = [1.0 if a >= found_at else 0.0 for a in angles]
        cmd = run.ctl.step(inputs(forces, angles), t)
        run.commands.append(cmd)
        for i, g in enumerate(cmd.finger_goals):
            if g is not None:
                angles[i] = g
    return start, t, angles


def test_a_strike_whose_force_fades_is_searched_for_not_lost() -> None:
    """The first squeeze: the fingers close again on the touch speed past lost_time_s, and
    squeeze once the force is back."""
    run = Run()
    found_at = 0.5 + 0.5 * P.touch_speed_rad_s  # half a second of searching
    _, _, angles = search_after_a_strike(run, 0.4)
    assert run.state is GraspState.SQUEEZING  # 0.4 s without force: well past lost_time_s
    assert all(f.mode is FingerMode.APPROACH for f in run.ctl.machine.fingers)
    assert all(a > 0.5 + 0.02 for a in angles)  # closing again, from the contact
    run = Run()
    search_after_a_strike(run, 0.8, found_at=found_at)
    assert run.state is GraspState.SQUEEZING
    assert all(f.mode is FingerMode.SQUEEZE for f in run.ctl.machine.fingers)


def test_a_strike_with_nothing_behind_it_is_lost_at_the_ceiling_or_the_squeeze_timeout() -> None:
    run = Run()
    start, t, angles = search_after_a_strike(run, P.squeeze_timeout_s + 1.0)
    assert run.state is GraspState.LOST
    assert t - start == pytest.approx(P.squeeze_timeout_s, abs=0.05)
    assert "object lost while squeezing" in (run.commands[-1].reason or "")
    assert max(angles) <= 0.5 + P.max_squeeze_advance_rad + 1e-9
    assert "holding" not in [c.state for c in run.commands]  # never held at no force
    # with a short advance the ceiling ends the search before the timeout
    run = Run(GraspController(P.with_changes(max_squeeze_advance_rad=0.05)))
    start, t, _ = search_after_a_strike(run, P.squeeze_timeout_s + 1.0)
    assert run.state is GraspState.LOST
    assert t - start < 0.05 / P.touch_speed_rad_s + 2 * P.settle_time_s < P.squeeze_timeout_s


def test_slip_bounded_by_the_advance_ceiling_then_lost() -> None:
    run = Run()
    t, angles = to_holding(run)
    goals = list(angles)
    states = []
    for _ in range(400):  # the goal advances at most max_goal_rate_rad_s
        t += DT
        cmd = run.ctl.step(inputs((0.5, 0.5, 0.5), goals), t)  # force never comes back
        states.append(cmd.state)
        for i, g in enumerate(cmd.finger_goals):
            if g is not None:
                goals[i] = g
    # the re-squeeze advanced at most max_squeeze_advance_rad beyond contact
    assert max(goals) <= angles[0] + P.max_squeeze_advance_rad + 1e-9
    assert run.state is GraspState.HOLDING  # 0.5 N is still a grip: it holds at the ceiling
    run.play([Row(t + 0.01, inputs((0.0, 0.0, 0.0), goals), None),
              Row(t + 0.02 + P.lost_time_s, inputs((0.0, 0.0, 0.0), goals), GraspState.LOST)])
    assert "squeezing" in states


def test_over_force_while_holding_eases_back_without_leaving_holding() -> None:
    run = Run()
    t, angles = to_holding(run)
    high = P.target_force_n + P.hold_band_n + 0.3
    cmd = run.ctl.step(inputs((high, 2.0, 2.0), angles), t + DT)
    assert cmd.state == "holding"
    cmd = run.ctl.step(inputs((high, 2.0, 2.0), angles), t + 2 * DT)
    assert cmd.state == "holding"
    assert cmd.finger_goals[0] is not None and cmd.finger_goals[0] < angles[0]


def test_hold_timeout_releases_when_configured() -> None:
    run = Run(GraspController(P.with_changes(hold_timeout_s=1.0)))
    t, angles = to_holding(run)
    run.play([Row(t + 0.5, inputs((2.0, 2.0, 2.0), angles), GraspState.HOLDING),
              Row(t + 1.1, inputs((2.0, 2.0, 2.0), angles), GraspState.RELEASING,
                  check=goals_are(0.0, 0.0, 0.0))])


# -- the force loop: units, stiffness, anti wind-up, lost contact -----------------------------
def to_squeezing(run: Run, contact: float = 0.5) -> tuple[float, list[float]]:
    """Script: grasp, every finger touches at ``contact`` -> squeezing (force 1 N there)."""
    t = to_closing(run)
    t, angles = close_on_object(run, (contact,) * 3, t)
    assert run.state is GraspState.SQUEEZING
    return t, angles


def squeeze(
    run: Run, t: float, contact: list[float], seconds: float, *, rate_hz: float = 100.0,
    k_true: float = 40.0, servo: Callable[[list[float], list[float]], list[float]] | None = None,
    forces: Callable[[list[float]], list[float]] | None = None,
    start: list[float] | None = None,
) -> tuple[float, list[float], list[float]]:
    """Run the squeeze against a linear contact ``F = 1 N + k_true * (angle - contact)``.

    ``servo(goals, present)`` gives the next present angles (default: it follows at once);
    the fingers start at ``start`` (default: the contact angles).  Returns the time, the
    goals and the present angles.
    """
    present = list(start if start is not None else contact)
    goals = list(present)
    dt = 1.0 / rate_hz
    for _ in range(round(seconds * rate_hz)):
        t += dt
        f = [1.0 + k_true * (present[i] - contact[i]) for i in range(3)]
        if forces is not None:
            f = forces(f)
        cmd = run.ctl.step(inputs([max(x, 0.0) for x in f], present, age=0.0), t)
        for i, g in enumerate(cmd.finger_goals):
            if g is not None:
                goals[i] = g
        present = servo(goals, present) if servo is not None else list(goals)
    return t, goals, present


def test_force_loop_gain_is_per_second_not_per_sample() -> None:
    # the same squeeze sampled at 100 Hz and at 200 Hz moves the goal the same way in time
    ends = {}
    for rate in (100.0, 200.0):
        run = Run(GraspController(P.with_changes(force_ramp_n_s=100.0)))
        t, contact = to_squeezing(run)
        _, goals, _ = squeeze(run, t, contact, 0.1, rate_hz=rate)
        ends[rate] = goals[0] - contact[0]
    assert ends[100.0] > 0.005
    assert ends[200.0] == pytest.approx(ends[100.0], rel=0.1)


def test_stiffness_estimate_takes_a_stiffer_contact_at_once_a_softer_one_gradually() -> None:
    firm = P.with_changes(target_force_n=5.0, max_force_n=6.0)
    run = Run(GraspController(firm))
    t, contact = to_squeezing(run)
    squeeze(run, t, contact, 1.0, k_true=120.0)  # three times the initial 40 N/rad
    assert run.ctl.machine.fingers[0].k_est == pytest.approx(120.0, rel=0.15)
    soft = Run()
    t, contact = to_squeezing(soft)
    t, goals, present = squeeze(soft, t, contact, 0.3, k_true=5.0)
    k_early = soft.ctl.machine.fingers[0].k_est
    assert 5.0 < k_early < 40.0  # on its way down, from above (the conservative side)
    squeeze(soft, t, contact, 2.0, k_true=5.0, start=present)
    assert soft.state is GraspState.HOLDING
    assert soft.ctl.machine.fingers[0].k_est >= 5.0 * 0.9


def test_goal_never_runs_ahead_of_a_lagging_servo_while_squeezing() -> None:
    run = Run()
    t, contact = to_squeezing(run)
    seen = []

    def slow(goals: list[float], present: list[float]) -> list[float]:  # 0.02 rad/s at most
        seen.append(goals[0] - present[0])
        return [p + max(min(g - p, 0.0002), -0.0002) for g, p in zip(goals, present, strict=True)]

    t, goals, present = squeeze(run, t, contact, 1.0, servo=slow)
    assert max(seen) <= P.max_goal_lead_rad + 1e-9
    assert run.state is GraspState.SQUEEZING  # still on its way, not at a "ceiling"
    assert all(f.mode.value == "squeeze" for f in run.ctl.machine.fingers)
    # once the servo catches up there is no burst: the force ends on target
    t, goals, present = squeeze(run, t, contact, 2.0, start=present)
    assert run.state is GraspState.HOLDING
    final = [1.0 + 40.0 * (present[i] - contact[i]) for i in range(3)]
    assert all(abs(f - P.target_force_n) <= 0.1 * P.target_force_n for f in final)


def test_a_finger_that_loses_contact_while_squeezing_closes_again() -> None:
    run = Run()
    t, contact = to_squeezing(run)
    # finger 1's side of the object gives way by 0.05 rad: its force is gone (it used to be
    # declared "at its ceiling" and the grasp held at 0 N); it must close again and squeeze
    moved = [contact[0] + 0.05, contact[1], contact[2]]
    modes: list[str] = []
    states: list[str] = []

    def record(f: list[float]) -> list[float]:
        modes.append(run.ctl.machine.fingers[0].mode.value)
        states.append(run.ctl.state.value)
        return f

    t, goals, present = squeeze(run, t, moved, 3.0, start=contact, forces=record)
    assert "approach" in modes and "ceiling" not in modes
    first = modes.index("approach")
    assert set(states[first:modes.index("squeeze", first)]) == {"squeezing"}
    assert run.state is GraspState.HOLDING
    final = [1.0 + 40.0 * (present[i] - moved[i]) for i in range(3)]
    assert all(abs(f - P.target_force_n) <= 0.1 * P.target_force_n for f in final), final


def test_settled_only_once_the_servo_has_reached_its_goal() -> None:
    run = Run()
    t, contact = to_squeezing(run)
    # the servo does not follow while the force loop asks for more: the goals run ahead
    t, ahead, present = squeeze(run, t, contact, 0.3, servo=lambda g, p: p)
    assert ahead[0] - present[0] > 0.004
    # the readings now say "on target" with the servo short of its goal: the force predicted
    # at the goal is too high, so the loop takes the goal back before anything settles
    for _ in range(60):
        t += DT
        run.ctl.step(inputs((2.0, 2.0, 2.0), present, age=0.0), t)
        for f in run.ctl.machine.fingers:
            if f.mode.value == "settled":
                assert abs(f.goal_a - f.present_a) <= 0.004
    assert run.state is GraspState.HOLDING
    assert all(f.goal_a < a - 0.004 for f, a in zip(run.ctl.machine.fingers, ahead, strict=True))


def test_closing_ramp_waits_while_the_sensor_is_late() -> None:
    run = Run()
    t = to_closing(run)
    cmd = run.ctl.step(inputs(age=0.0), t + DT)
    assert cmd.finger_goals[0] is not None
    late = inputs(fresh=False, age=P.sensor_pause_s + 0.01)
    for k in range(2, 6):
        cmd = run.ctl.step(late, t + k * DT)
        assert cmd.state == "closing" and not cmd.has_goals
    cmd = run.ctl.step(inputs(age=0.0), t + 6 * DT)
    assert cmd.finger_goals[0] is not None


def test_nothing_from_the_driver_for_the_link_timeout_faults() -> None:
    run = Run()
    t = to_closing(run)
    quiet = GraspInputs(inputs().fingers, 0.0, P.link_timeout_s + 0.01)
    assert run.ctl.step(quiet, t + DT).state == "closing"  # one step alone judges nothing
    later = GraspInputs(inputs().fingers, 0.0, P.link_timeout_s + 0.01 + DT)
    cmd = run.ctl.step(later, t + 2 * DT)
    assert cmd.state == "fault" and "no readings from the driver" in (cmd.reason or "")


def test_a_timeout_seen_on_one_late_step_only_is_no_fault() -> None:
    # a busy host runs the step late: every stream looks old, and what arrived meanwhile is
    # taken before the next step, which sees the streams fresh again
    run = Run()
    t = to_closing(run)
    stale = inputs(fresh=False, age=P.sensor_timeout_s + 0.2)
    quiet = GraspInputs(inputs().fingers, 0.0, P.link_timeout_s + 0.2)
    for k, late in enumerate((stale, quiet)):
        t0 = t + 2 * k * DT
        assert run.ctl.step(late, t0 + DT).state == "closing"
        assert run.ctl.step(inputs(age=0.0), t0 + DT + TIMEOUT_CONFIRM_S).state == "closing"
    # seen again later, it starts over: a fault only once a later step confirms it
    t += 4 * DT + TIMEOUT_CONFIRM_S
    assert run.ctl.step(stale, t + DT).state == "closing"
    assert run.ctl.step(stale, t + DT + TIMEOUT_CONFIRM_S / 2).state == "closing"
    cmd = run.ctl.step(stale, t + DT + TIMEOUT_CONFIRM_S)
    assert cmd.state == "fault" and "stale" in (cmd.reason or "")


def test_a_timeout_seen_before_a_request_is_not_confirmed_after_it() -> None:
    run = Run()
    t = to_closing(run)
    stale = inputs(fresh=False, age=P.sensor_timeout_s + 0.2)
    assert run.ctl.step(stale, t + DT).state == "closing"  # seen once, not confirmed
    assert run.ctl.request_stop(t + 2 * DT).ok
    run.ctl.step(inputs(age=0.0), t + 2 * DT)
    assert run.ctl.state is GraspState.IDLE
    assert run.ctl.request_grasp(t + 1.0).ok
    # the new grasp's first step runs late: long after the old sighting, still a suspicion
    assert run.ctl.step(stale, t + 1.0 + DT).state != "fault"


# -- faults ------------------------------------------------------------------------------------
def test_stale_sensor_faults_and_freezes_goals_at_present_on_the_step_that_confirms_it(
) -> None:
    run = Run()
    t = to_closing(run)
    present = (0.31, 0.29, 0.30)
    #   t        inputs                          -> state      commands
    run.play(
        [
            Row(t + DT, inputs(angles=present), GraspState.CLOSING),
            Row(t + 2 * DT, inputs(angles=present, fresh=False, age=0.15), GraspState.CLOSING,
                no_goals),
            Row(t + 3 * DT, inputs(angles=present, fresh=False, age=0.16), GraspState.FAULT,
                goals_are(*present)),
            Row(t + 4 * DT, inputs(angles=(0.5, 0.5, 0.5), fresh=False, age=0.17),
                GraspState.FAULT, no_goals),
        ]
    )
    assert "stale" in (run.commands[-2].reason or "")
    # the fault persists: a new grasp is refused with the reason; a release is not, since
    # opening needs no force sensing
    ok, msg = run.ctl.request_grasp(t + 0.1)
    assert not ok and "fault persists" in msg and "stale" in msg
    ok, msg = run.ctl.request_release(t + 0.1)
    assert ok and run.ctl.state is GraspState.RELEASING
    cmd = run.ctl.step(inputs(angles=present, fresh=False, age=0.2), t + 0.11)
    assert cmd.state == "releasing" and cmd.finger_goals == (0.0, 0.0, 0.0)
    # once the stream is back, a grasp is accepted again
    run.ctl.step(inputs(angles=present), t + 0.2)
    assert run.ctl.request_grasp(t + 0.21)[0]


def test_silent_servo_faults_holding_its_last_known_position() -> None:
    run = Run()
    t = to_closing(run)
    run.play([Row(t + DT, inputs(angles=(0.2, 0.2, 0.2)), GraspState.CLOSING)])
    t += DT
    silent = inputs(angles=(0.25, None, 0.25), responding=(True, False, True))
    run.play([Row(t + 0.05, silent, GraspState.CLOSING),
              Row(t + 0.02 + P.servo_timeout_s, silent, GraspState.CLOSING),
              Row(t + 0.02 + P.servo_timeout_s + TIMEOUT_CONFIRM_S, silent, GraspState.FAULT,
                  goals_are(0.25, 0.2, 0.25))])
    assert "finger_2 servo silent" in (run.commands[-1].reason or "")
    # while the servo stays silent, neither a grasp nor a release moves the fingers
    run.ctl.step(silent, t + 0.2)
    ok, msg = run.ctl.request_release(t + 0.21)
    assert not ok and "fault persists" in msg and "silent" in msg
    assert not run.ctl.request_grasp(t + 0.21)[0]


@pytest.mark.parametrize(("bits", "name"), [(0x20, "overload"), (0x04, "overheat")])
def test_servo_error_bits_fault(bits: int, name: str) -> None:
    run = Run()
    t, angles = to_holding(run)
    run.play([Row(t + DT, inputs((2, 2, 2), angles, errors=(0, 0, bits)), GraspState.FAULT,
                  goals_are(*angles))])
    assert f"finger_3 servo error 0x{bits:02X} ({name})" in (run.commands[-1].reason or "")


def test_a_tripped_palm_servo_faults_a_grasp_and_refuses_the_next_until_it_clears() -> None:
    """An overload trip turns a palm servo's torque off: the palm no longer holds its shape."""
    run = Run()
    t, angles = to_holding(run)
    tripped = inputs((2, 2, 2), angles, palm_errors=(0, 0x20, 0))
    run.play([Row(t + DT, tripped, GraspState.FAULT, goals_are(*angles))])
    reason = run.commands[-1].reason or ""
    assert "palm_2 servo error 0x20 (overload)" in reason and "torque_enable" in reason
    run.ctl.step(tripped, t + 2 * DT)
    ok, msg = run.ctl.request_grasp(t + 3 * DT)
    assert not ok and "fault persists" in msg and "palm_2" in msg
    # the fingers still open: letting go of the object needs no palm
    ok, msg = run.ctl.request_release(t + 3 * DT)
    assert ok, msg
    cmd = run.ctl.step(tripped, t + 4 * DT)
    assert cmd.state == "releasing" and cmd.finger_goals == (0.0, 0.0, 0.0)
    run.ctl.step(tripped, t + 5 * DT)
    assert run.ctl.state is GraspState.RELEASING


def test_a_grasp_asked_for_while_a_palm_servo_is_tripped_faults_before_the_palm_moves() -> None:
    run = Run()
    run.play([Row(0.0, inputs(palm_errors=(0x20, 0, 0)), GraspState.FAULT, "grasp")])
    assert run.commands[-1].palm_mode is None
    assert "palm_1 servo error" in (run.commands[-1].reason or "")
    run.ctl.step(inputs(), DT)  # torque_enable cleared the trip
    assert run.ctl.request_grasp(2 * DT)[0]


def test_masked_palm_error_bits_do_not_fault() -> None:
    run = Run(GraspController(P.with_changes(error_mask=0x20)))
    t, angles = to_holding(run)
    run.play([Row(t + DT, inputs((2, 2, 2), angles, palm_errors=(0x01, 0x01, 0x01)),
                  GraspState.HOLDING)])


def test_error_mask_ignores_masked_bits() -> None:
    run = Run(GraspController(P.with_changes(error_mask=0x20)))
    t, angles = to_holding(run)
    run.play([Row(t + DT, inputs((2, 2, 2), angles, errors=(0x01, 0, 0)), GraspState.HOLDING)])


def test_preshaping_waits_for_a_moving_palm_to_stop() -> None:
    """The palm takes as long as it takes: closing starts once palm/state is still."""
    run = Run()
    t, height = 0.0, 0.074
    run.play([Row(t, inputs(palm=height), GraspState.PRESHAPING, "grasp")])
    while t < P.palm_settle_s + 0.5:  # moving at 40 mm/s, well past palm_settle_s
        t += DT
        height -= 0.04 * DT
        run.play([Row(t, inputs(palm=height), GraspState.PRESHAPING)])
    stopped = t
    while t + DT < stopped + P.palm_still_s - DT / 2:  # still, not for palm_still_s yet
        t += DT
        run.play([Row(t, inputs(palm=height + 1e-4), GraspState.PRESHAPING)])
    run.play([Row(stopped + P.palm_still_s + DT, inputs(palm=height), GraspState.CLOSING)])


def test_preshaping_without_a_palm_height_waits_palm_settle_s_only() -> None:
    run = Run()
    run.play([Row(0.0, inputs(), GraspState.PRESHAPING, "grasp"),
              Row(P.palm_settle_s - DT, inputs(), GraspState.PRESHAPING),
              Row(P.palm_settle_s + DT, inputs(), GraspState.CLOSING)])


def test_a_palm_still_moving_at_the_preshape_timeout_is_a_fault() -> None:
    run = Run()
    t, height = 0.0, 0.074
    run.play([Row(t, inputs(palm=height), GraspState.PRESHAPING, "grasp")])
    while t <= P.preshape_timeout_s:
        t += DT
        height -= 0.01 * DT
        run.play([Row(t, inputs(palm=height))])
    assert run.commands[-1].state == "fault"
    assert "the palm still moving" in (run.commands[-1].reason or "")


# -- timeouts ----------------------------------------------------------------------------------
def test_preshape_timeout_faults_when_a_finger_does_not_open() -> None:
    run = Run()
    stuck = inputs(angles=(0.0, 0.4, 0.0))
    run.play([Row(0.0, stuck, GraspState.PRESHAPING, "grasp"),
              Row(1.0, stuck, GraspState.PRESHAPING),
              Row(P.preshape_timeout_s + 0.01, stuck, GraspState.FAULT)])
    assert "preshape timeout: finger_2" in (run.commands[-1].reason or "")
    # a timeout is not a standing condition: the next step clears it, a new grasp is accepted
    run.ctl.step(stuck, P.preshape_timeout_s + 0.02)
    assert run.ctl.request_grasp(P.preshape_timeout_s + 0.03)[0]


def test_closing_timeout_faults_when_a_finger_neither_touches_nor_reaches_the_limit() -> None:
    run = Run()
    t0 = to_closing(run)
    t = t0
    angle = 0.0
    while t < t0 + P.closing_timeout_s + 0.05:
        t += DT
        angle += 0.1 * DT  # a servo crawling at 0.1 rad/s: moving, so never stalled
        cmd = run.ctl.step(inputs(angles=(angle, angle, angle)), t)
        if cmd.state != "closing":
            break
    assert cmd.state == "fault"
    assert "closing timeout" in (cmd.reason or "")
    assert cmd.finger_goals == pytest.approx((angle, angle, angle))


def test_squeeze_timeout_holds_at_the_forces_reached() -> None:
    run = Run()
    t = to_closing(run)
    t, angles = close_on_object(run, (0.5, 0.5, 0.5), t)
    t_sq = t
    k = 0
    cmd = None
    while t < t_sq + P.squeeze_timeout_s + 0.05:
        t += DT
        k += 1
        f = 1.0 if k % 2 else 3.0  # never settles inside the tolerance
        cmd = run.ctl.step(inputs((f, f, f), angles), t)
        if cmd.state != "squeezing":
            break
    assert cmd is not None and cmd.state == "holding"
    assert "squeeze timeout" in (cmd.reason or "")


# -- contact backups ---------------------------------------------------------------------------
def test_contact_by_servo_load_when_the_tip_sensor_sees_nothing() -> None:
    run = Run()
    t = to_closing(run)
    angles = [0.0, 0.0, 0.0]
    for _ in range(100):
        t += DT
        loads = [0.6 if a >= 0.3 else 0.05 for a in angles]
        cmd = run.ctl.step(inputs(angles=angles, loads=loads), t)
        for i, g in enumerate(cmd.finger_goals):
            if g is not None:
                angles[i] = g
        if cmd.state != "closing":
            break
    assert cmd.state == "squeezing"
    assert "load" in (cmd.reason or "")


def test_contact_by_stall_when_the_finger_stops_advancing() -> None:
    run = Run()
    t = to_closing(run)
    angles = [0.0, 0.0, 0.0]
    for _ in range(200):
        t += DT
        cmd = run.ctl.step(inputs(angles=angles), t)
        for i, g in enumerate(cmd.finger_goals):
            if g is not None:
                angles[i] = min(g, 0.4)  # blocked at 0.4 rad, no force, no load reading
        if cmd.state != "closing":
            break
    assert cmd.state == "squeezing"
    assert "stall" in (cmd.reason or "")


def test_a_noise_spike_below_the_sample_count_is_not_contact() -> None:
    run = Run()
    t = to_closing(run)
    angles = [0.2, 0.2, 0.2]
    run.ctl.step(inputs((0.5, 0.0, 0.0), angles), t + DT)
    run.ctl.step(inputs((0.5, 0.0, 0.0), angles), t + 2 * DT)
    run.ctl.step(inputs((0.0, 0.0, 0.0), angles), t + 3 * DT)  # gone again: count resets
    cmd = run.ctl.step(inputs((0.5, 0.0, 0.0), angles), t + 4 * DT)
    assert cmd.state == "closing"
    assert run.ctl.machine.fingers[0].mode.value == "approach"
    # stale (not fresh) repeats of one sample do not count either
    for k in range(5):
        run.ctl.step(inputs((0.5, 0.0, 0.0), angles, fresh=False), t + (5 + k) * DT)
    assert run.ctl.machine.fingers[0].mode.value == "approach"


# -- requests ----------------------------------------------------------------------------------
def test_grasp_refused_while_running_with_reason() -> None:
    run = Run()
    to_closing(run)
    ok, msg = run.ctl.request_grasp(1.0)
    assert not ok
    assert "already running" in msg and "closing" in msg
    assert run.state is GraspState.CLOSING


def test_each_refusal_carries_its_reason_code() -> None:
    """The node counts a refusal under ``reply.reason``, never under words of the message."""
    accepted = GraspController(P).request_grasp(0.0)
    assert accepted == (True, "grasp started: palm open") and accepted.reason is None
    run = Run()
    to_closing(run)
    busy = run.ctl.request_grasp(0.9)
    assert busy.reason == reasons.BUSY and not busy.ok and "already running" in busy.message
    run.ctl.step(inputs(age=1.0), 1.0)
    run.ctl.step(inputs(age=1.0), 1.0 + TIMEOUT_CONFIRM_S)
    assert run.state is GraspState.FAULT
    fault = run.ctl.request_grasp(1.02)
    assert fault.reason == reasons.FAULT and "fault persists" in fault.message
    stopped = run.ctl.request_stop(1.03)  # a stop is never refused, even while a fault persists
    assert stopped.ok and stopped.reason is None and "fault persists" in stopped.message
    # a servo fault that persists refuses a release too
    run = Run()
    t = to_closing(run)
    silent = inputs(angles=(0.25, None, 0.25), responding=(True, False, True))
    run.ctl.step(silent, t + 0.05)
    run.ctl.step(silent, t + 0.05 + P.servo_timeout_s + TIMEOUT_CONFIRM_S)
    run.ctl.step(silent, t + 0.06 + P.servo_timeout_s + TIMEOUT_CONFIRM_S)
    assert run.state is GraspState.FAULT
    release = run.ctl.request_release(t + 0.4)
    assert release.reason == reasons.FAULT and "release refused: fault persists" in release.message
    # parameters that went bad behind the constructor's back
    ctl = GraspController(P)
    bad = P.with_changes()
    object.__setattr__(bad, "target_force_n", math.nan)
    invalid = ctl.request_grasp(0.0, bad)
    assert invalid.reason == reasons.INVALID and "invalid parameters" in invalid.message


def test_a_reply_is_an_immutable_accepted_message_pair() -> None:
    refused = Reply.refused(reasons.BUSY, "no")
    ok, message = refused
    assert (ok, message) == (False, "no") and refused[0] is False and refused.reason == "busy"
    assert refused.refusal is not None and refused.refusal.reason == reasons.BUSY
    assert Reply.accepted("yes").refusal is None
    with pytest.raises(AttributeError):
        refused.reason = reasons.FAULT  # type: ignore[misc]
    with pytest.raises(ValueError, match="needs a reason"):
        Reply(False, "no reason")
    with pytest.raises(ValueError, match="needs a reason"):
        Reply(True, "accepted", reasons.BUSY)
    assert copy.copy(refused).reason == reasons.BUSY and pickle.loads(
        pickle.dumps(refused)).reason == reasons.BUSY


def test_grasp_accepted_again_from_empty_and_lost() -> None:
    run = Run()
    t = to_closing(run)
    close_on_object(run, (math.inf,) * 3, t)
    assert run.state is GraspState.EMPTY
    assert run.ctl.request_grasp(10.0)[0]
    run = Run()
    t, angles = to_holding(run)
    run.ctl.step(inputs(angles=angles), t + 0.01)
    run.ctl.step(inputs(angles=angles), t + 0.5)
    assert run.state is GraspState.LOST
    assert run.ctl.request_grasp(t + 0.6)[0]


def test_stop_holds_present_positions_then_sends_nothing() -> None:
    run = Run()
    t = to_closing(run)
    run.ctl.step(inputs(angles=(0.2, 0.3, 0.4)), t + DT)
    ok, msg = run.ctl.request_stop(t + 2 * DT)
    assert ok and "closing" in msg
    cmd = run.ctl.step(inputs(angles=(0.21, 0.31, 0.41)), t + 2 * DT)
    assert cmd.state == "idle"
    assert cmd.finger_goals == pytest.approx((0.21, 0.31, 0.41))
    for k in range(50):
        cmd = run.ctl.step(inputs((3, 3, 3), (0.5, 0.5, 0.5), loads=(1, 1, 1)), t + (3 + k) * DT)
        assert cmd.state == "idle" and not cmd.has_goals and cmd.palm_mode is None


def test_stop_while_a_fault_persists_keeps_the_fault() -> None:
    run = Run()
    to_closing(run)
    run.ctl.step(inputs(age=1.0), 1.0)
    run.ctl.step(inputs(age=1.0), 1.0 + TIMEOUT_CONFIRM_S)
    assert run.state is GraspState.FAULT
    ok, msg = run.ctl.request_stop(1.01)
    assert ok and "fault persists" in msg
    assert run.ctl.step(inputs(age=1.0), 1.02).state == "fault"


def test_invalid_params_refused_with_reason() -> None:
    ctl = GraspController(P)
    with pytest.raises(ValueError, match=r"target_force_n=40\.0 is outside the allowed range"):
        P.with_changes(target_force_n=40.0)
    # a params object that went bad behind the constructor's back is refused at the request
    bad = P.with_changes()
    object.__setattr__(bad, "closing_speed_rad_s", -1.0)
    ok, msg = ctl.request_grasp(0.0, bad)
    assert not ok and "invalid parameters" in msg and "closing_speed_rad_s" in msg
    assert ctl.state is GraspState.IDLE


# -- sign convention ---------------------------------------------------------------------------
def test_reversed_fingers_close_towards_lower_angles() -> None:
    p = P.with_changes(open_angles_rad=(3.0, 0.0, 3.0), closed_angles_rad=(0.4, 2.6, 0.4))
    ctl = GraspController(p)
    ctl.request_grasp(0.0)
    present = (3.0, 0.0, 3.0)
    cmd = ctl.step(inputs(angles=present), 0.0)
    assert cmd.finger_goals == (3.0, 0.0, 3.0)
    ctl.step(inputs(angles=present), 0.6)
    cmd = ctl.step(inputs(angles=present), 0.61)
    g = cmd.finger_goals
    assert g[0] is not None and g[1] is not None and g[2] is not None
    assert g[0] < 3.0 and g[1] > 0.0 and g[2] < 3.0


# -- goals always inside the limits (property) -------------------------------------------------
_finger = st.builds(
    FingerInput,
    force_n=st.floats(-1.0, 20.0),
    force_fresh=st.booleans(),
    angle_rad=st.one_of(st.none(), st.floats(-7.0, 7.0)),
    load=st.floats(-1.0, 1.0),
    responding=st.booleans(),
    error_bits=st.sampled_from([0, 0, 0, 0x20]),
)
_event = st.tuples(
    st.sampled_from([None, None, None, None, "grasp", "release", "stop"]),
    st.floats(0.001, 0.3),
    st.tuples(_finger, _finger, _finger),
    st.floats(0.0, 0.3),
)
_limits = st.tuples(st.floats(-3.0, 3.0), st.floats(0.2, 3.0), st.booleans())


@settings(max_examples=60, deadline=None)
@given(limits=st.lists(_limits, min_size=3, max_size=3), events=st.lists(_event, max_size=60))
def test_goals_always_inside_the_finger_limits(
    limits: list[tuple[float, float, bool]], events: list
) -> None:
    opens = tuple(o for o, _, _ in limits)
    closeds = tuple(o + (d if up else -d) for o, d, up in limits)
    p = P.with_changes(
        open_angles_rad=opens, closed_angles_rad=closeds, stall_time_s=0.05,
        palm_settle_s=0.0, lost_time_s=0.0,
    )
    ctl = GraspController(p)
    now = 0.0
    for request, dt, fingers, age in events:
        if request == "grasp":
            ctl.request_grasp(now)
        elif request == "release":
            ctl.request_release(now)
        elif request == "stop":
            ctl.request_stop(now)
        now += dt
        cmd = ctl.step(GraspInputs(fingers, age), now)
        assert cmd.state in {s.value for s in GraspState}
        for i, g in enumerate(cmd.finger_goals):
            if g is not None:
                low, high = sorted((opens[i], closeds[i]))
                assert low - 1e-12 <= g <= high + 1e-12


# -- a controller that sleeps while nothing runs, and 1 kHz samples ------------------------------
def test_forgotten_readings_make_preshaping_wait_and_a_stop_hold_nothing_unseen() -> None:
    # an idle controller stops taking readings (grasp_node's dormant states); what it knew
    # then is forgotten before the next request, so a finger's old last_seen cannot fault it
    run = Run()
    run.play([Row(0.0, inputs(angles=(0.5, 0.5, 0.5)), GraspState.IDLE)])
    run.ctl.forget_readings()
    m = run.ctl.machine
    assert all(f.present_a is None and f.last_seen is None for f in m.fingers)
    assert m.last_now is None and m.palm_ref_m is None
    nothing = GraspInputs(
        tuple(FingerInput(math.nan, False, None, responding=False) for _ in range(3)),  # type: ignore[arg-type]
        math.inf, math.inf,
    )
    # 60 s asleep: the servos are judged from the request on, not from what was seen before
    run.play([Row(60.0, nothing, GraspState.PRESHAPING, "grasp", goals_are(0.0, 0.0, 0.0)),
              Row(60.3, nothing, GraspState.PRESHAPING),
              Row(60.4, inputs(), GraspState.PRESHAPING),
              Row(60.51, inputs(), GraspState.CLOSING)])
    # a stop with nothing seen since waking writes no hold goal (no stale position as a goal)
    run = Run()
    run.play([Row(0.0, inputs(angles=(0.5, 0.5, 0.5)), GraspState.IDLE)])
    run.ctl.forget_readings()
    run.play([Row(1.0, nothing, GraspState.IDLE, "stop", no_goals)])


def test_closing_waits_for_a_first_fingertip_sample() -> None:
    # fingers open and the palm settled, but the fingertips never seen: no closing blind
    silent_sensor = GraspInputs(
        tuple(FingerInput(math.nan, False, 0.0) for _ in range(3)),  # type: ignore[arg-type]
        math.inf, 0.0,
    )
    run = Run()
    run.play([Row(0.0, silent_sensor, GraspState.PRESHAPING, "grasp"),
              Row(0.6, silent_sensor, GraspState.PRESHAPING),
              Row(0.7, inputs(), GraspState.CLOSING)])
    run = Run()
    run.play([Row(0.0, silent_sensor, GraspState.PRESHAPING, "grasp"),
              Row(P.preshape_timeout_s + 0.01, silent_sensor, GraspState.FAULT)])
    assert "no fingertip sample yet" in (run.commands[-1].reason or "")


def test_a_force_hovering_at_the_threshold_confirms_contact() -> None:
    # an object that gives way at the threshold (the MuJoCo world's orange, lifted off its
    # support by the fingertips) holds the force just around it: 0.31, 0.27, 0.31, ... until
    # the finger has pressed 0.02 rad further.  The servo lags one cycle behind its goal.
    # A finger stopped at its present angle on every crossing never got further (a dip let
    # the goal on by one step, the next crossing took it back) and waited until the closing
    # timeout; after the first touch it goes on closing at the touch speed instead
    run = Run()
    t = to_closing(run)
    present = goal = 0.0
    touched_at = None
    goals = []
    for k in range(300):
        t += DT
        if present < 0.3:
            force = 0.0  # closing towards the object, 0.3 rad away
        elif touched_at is not None and present >= touched_at + 0.02:
            force = 0.5
        else:
            force = 0.31 if k % 2 == 0 else 0.27
        cmd = run.ctl.step(inputs((force,) * 3, (present,) * 3), t)
        if touched_at is None and run.ctl.machine.fingers[0].touched:
            touched_at = present
        present = goal  # one cycle behind
        if cmd.finger_goals[0] is not None:
            goal = cmd.finger_goals[0]
        if touched_at is not None:
            goals.append(goal)
        if cmd.state != "closing":
            break
    assert cmd.state == "squeezing" and "force" in (cmd.reason or ""), cmd
    # closing on from the first touch to the confirmation (which holds at the contact angle)
    closing_on = goals[1:-1]
    assert all(b >= a for a, b in zip(closing_on, closing_on[1:], strict=False))
    assert present >= touched_at + 0.02


def test_contact_takes_contact_time_s_as_well_as_contact_samples() -> None:
    # at 1 kHz three samples over the threshold span 2 ms: a finger's impact spike is that
    # long, and must not confirm a contact; the same force held for contact_time_s does
    run = Run()
    t = to_closing(run)
    assert P.contact_samples == 3 and P.contact_time_s == pytest.approx(0.01)
    over = [0.5, 0.5, 0.5]
    for k in range(3):  # three fresh samples, 1 ms apart
        run.play([Row(t + 0.001 * (k + 1), inputs(over, (0.3, 0.3, 0.3)), GraspState.CLOSING)])
    assert all(f.contact_count == 3 for f in run.ctl.machine.fingers)
    # the spike is over: under the threshold again, the count starts over
    run.play([Row(t + 0.004, inputs((0.0, 0.0, 0.0), (0.3, 0.3, 0.3)), GraspState.CLOSING)])
    assert all(f.contact_count == 0 for f in run.ctl.machine.fingers)
    # a contact that stays: confirmed once its samples span contact_time_s
    t0 = t + 0.005
    for k in range(9):
        run.play([Row(t0 + 0.001 * k, inputs(over, (0.3, 0.3, 0.3)), GraspState.CLOSING)])
    run.play([Row(t0 + 0.0101, inputs(over, (0.3, 0.3, 0.3)), GraspState.SQUEEZING)])


def test_a_release_after_forgetting_waits_for_readings_instead_of_faulting() -> None:
    # empty (dormant), readings forgotten, then a release: nothing seen yet is no fault
    run = Run()
    run.play([Row(0.0, inputs(angles=(1.0, 1.0, 1.0)), GraspState.IDLE)])
    run.ctl.forget_readings()
    nothing = GraspInputs(
        tuple(FingerInput(math.nan, False, None, responding=False) for _ in range(3)),  # type: ignore[arg-type]
        math.inf, math.inf,
    )
    run.play([Row(10.0, nothing, GraspState.RELEASING, "release", goals_are(0.0, 0.0, 0.0)),
              Row(10.2, nothing, GraspState.RELEASING),
              Row(10.3, inputs(angles=(0.0, 0.0, 0.0)), GraspState.IDLE)])
