"""control_msgs/action/GripperCommand on the grasp machine (pure: no rclpy, no clock, no I/O).

The ``gripper_cmd`` action of the grasp controller follows ros2_controllers'
gripper_action_controller with ``allow_stalling: true``, on this hand's fingers:

- ``command.position`` is the finger closure [rad]: the finger servo angle measured from the
  open angle towards the closed one (``open_angles_rad`` -> ``closed_angles_rad``), 0 = open;
  with the shipped open angles of 0 it is the servo angle itself.  Allowed: 0 (open, within
  ``open_tolerance_rad``) or from :data:`MIN_CLOSE_RAD` to the smallest finger travel
  ``|closed_angles_rad - open_angles_rad|``.
- ``command.max_effort`` is the fingertip target force [N]: above ``contact_threshold`` for a
  closing goal, at most the fingertip sensors' range, > 0 for every goal.
- A closing goal runs a grasp with that closed limit and that target force: close until
  contact, squeeze, hold.  Holding ends it: succeeded, ``stalled = true``,
  ``reached_goal = false`` (the allow_stalling convention).  Closed to the goal position
  with nothing touching ends it too: succeeded, ``reached_goal = true``.  While an object is
  already held and inside the new closed limit, the goal squeezes it to the new force instead
  of opening first (:func:`~.machine.request_retarget`).
- An open goal releases; every finger open ends it: succeeded, ``reached_goal = true``.
- Anything else that ends the grasp (fault, lost, empty with too few fingers, the release
  timeout, a grasp, release or stop from a service) aborts the goal with the machine's reason.

Result and feedback fields: ``position`` is the mean closure of the three fingers [rad],
``effort`` the mean force of the fingers touching (at or above ``contact_threshold``) [N],
``stalled`` true while holding, ``reached_goal`` true when every finger is at the goal
position (open goal: open; closing goal: at its closed limit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import StrEnum

from bricard_hand_msgs_py import commands as reasons
from bricard_hand_msgs_py.commands import CommandRefusedError

from .machine import (
    RELEASED_OPEN,
    FingerMode,
    GraspController,
    GraspMachine,
    GraspState,
    request_grasp,
    request_release,
    request_retarget,
    request_stop,
)
from .params import GraspParams
from .refusal import Refusal, Reply

__all__ = [
    "MIN_CLOSE_RAD",
    "GoalKind",
    "GoalRun",
    "GripperGoal",
    "GripperStatus",
    "Outcome",
    "begin",
    "cancel",
    "check_goal",
    "goal_params",
    "judge",
    "status",
]

#: The smallest closing goal [rad]: GraspParams wants a closed limit at least this far from
#: open.
MIN_CLOSE_RAD = 0.1

#: States in which the fingers carry a grasp that a new goal pre-empts (a stop first).
_RUNNING = frozenset(
    {GraspState.PRESHAPING, GraspState.CLOSING, GraspState.SQUEEZING, GraspState.HOLDING}
)


@dataclass(frozen=True, slots=True)
class GripperGoal:
    """``GripperCommand.Goal.command``: position [rad] and max_effort [N]."""

    position: float
    max_effort: float


@dataclass(frozen=True, slots=True)
class GripperStatus:
    """The fields shared by ``GripperCommand`` feedback and result."""

    position: float  # mean finger closure [rad]
    effort: float  # mean fingertip force of the touching fingers [N]
    stalled: bool  # holding
    reached_goal: bool  # every finger at the goal position


class GoalKind(StrEnum):
    OPEN = "open"
    CLOSE = "close"


class Outcome(StrEnum):
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    ABORTED = "aborted"
    CANCELED = "canceled"


@dataclass(frozen=True, slots=True)
class GoalRun:
    """An accepted goal being carried out."""

    goal: GripperGoal
    kind: GoalKind
    requests: int  # the controller's request count once the goal's own requests were made


def _kind(goal: GripperGoal, params: GraspParams) -> GoalKind:
    return GoalKind.OPEN if abs(goal.position) <= params.open_tolerance_rad else GoalKind.CLOSE


def goal_params(goal: GripperGoal, params: GraspParams) -> GraspParams:
    """The grasp parameters of a closing goal: ``params`` with the closed limit at the goal
    position and the goal's force as the target (raises ``ValueError`` naming the field)."""
    closed = tuple(
        o + sign * goal.position
        for o, sign in zip(params.open_angles_rad, params.closing_signs, strict=True)
    )
    return params.with_changes(
        closed_angles_rad=closed,
        target_force_n=goal.max_effort,
        max_force_n=max(params.max_force_n, goal.max_effort),
    )


def check_goal(goal: GripperGoal, params: GraspParams, sensor_range_n: float) -> Refusal | None:
    """Why ``goal`` is rejected (None: it is acceptable), naming what is allowed, with the
    reason code the rejection is counted under (``not finite``, ``out of range``...)."""
    most = min(params.travels_rad)
    limits = (f"0 (open) or {MIN_CLOSE_RAD:g}..{most:.3g} rad (closed_angles_rad; 0 = "
              "open_angles_rad)")
    if not math.isfinite(goal.position):
        return Refusal(reasons.NOT_FINITE,
                       f"position {goal.position!r} is not a number: allowed {limits}")
    if not math.isfinite(goal.max_effort) or goal.max_effort <= 0.0:
        return Refusal(
            reasons.OUT_OF_RANGE if math.isfinite(goal.max_effort) else reasons.NOT_FINITE,
            f"max_effort {goal.max_effort!r} N: must be a fingertip force > 0 N, at most "
            f"the sensors' range {sensor_range_n:g} N")
    if goal.max_effort > sensor_range_n:
        return Refusal(reasons.OUT_OF_RANGE,
                       f"max_effort {goal.max_effort:g} N is above the fingertip sensors' range "
                       f"{sensor_range_n:g} N")
    kind = _kind(goal, params)
    if kind is GoalKind.OPEN:
        return None
    if not MIN_CLOSE_RAD <= goal.position <= most:
        return Refusal(reasons.OUT_OF_RANGE, f"position {goal.position:g} rad is outside the "
                       f"finger limits: allowed {limits}")
    if goal.max_effort <= params.contact_threshold_n:
        return Refusal(reasons.OUT_OF_RANGE,
                       f"max_effort {goal.max_effort:g} N must exceed contact_threshold "
                       f"{params.contact_threshold_n:g} N: the squeeze starts at contact")
    try:
        goal_params(goal, params)
    except ValueError as exc:
        reason = exc.reason if isinstance(exc, CommandRefusedError) else reasons.INVALID
        return Refusal(reason,
                       f"position {goal.position:g} rad, max_effort {goal.max_effort:g} N: {exc}")
    return None


def _requests(
    m: GraspMachine, goal: GripperGoal, params: GraspParams, now: float
) -> tuple[GraspMachine, Reply]:
    """The machine requests that carry out ``goal`` (pre-empting whatever runs)."""
    if _kind(goal, params) is GoalKind.OPEN:
        return request_release(m, now)
    p = goal_params(goal, params)
    if m.state in (GraspState.SQUEEZING, GraspState.HOLDING):
        m2, reply = request_retarget(m, now, p)
        if reply.ok:
            return m2, reply
    if m.state in _RUNNING:
        m, _ = request_stop(m, now)  # the preshape below opens the fingers again
    return request_grasp(m, now, p)


def begin(
    controller: GraspController, goal: GripperGoal, params: GraspParams, now: float,
    *, dry_run: bool = False,
) -> tuple[GoalRun | None, Reply]:
    """Carry out an accepted goal on ``controller`` (``dry_run``: only say whether the machine
    would take it).  Returns the run (None if the machine refused) and the machine's reply
    (its message, and a refusal's reason code)."""
    if dry_run:
        _, reply = _requests(controller.machine, goal, params, now)
    else:
        reply = controller.apply(lambda m: _requests(m, goal, params, now), "gripper_cmd")
    if not reply.ok:
        return None, reply
    return GoalRun(goal, _kind(goal, params), controller.requests), reply


def cancel(controller: GraspController, now: float) -> str:
    """A cancel: the fingers hold where they are (the grasp/stop service's request)."""
    _, message = controller.apply(lambda m: request_stop(m, now), "gripper_cmd cancel")
    return message


def status(m: GraspMachine, run: GoalRun | None) -> GripperStatus:
    """Feedback fields for ``run`` on machine ``m``."""
    p = m.params
    known = [f.present_a for f in m.fingers if f.present_a is not None]
    position = math.fsum(known) / len(known) if known else 0.0
    touching = [f.force_n for f in m.fingers if f.force_n >= p.contact_threshold_n]
    effort = math.fsum(touching) / len(touching) if touching else 0.0
    reached = False
    if run is not None and len(known) == len(m.fingers):
        if run.kind is GoalKind.OPEN:
            reached = all(a <= p.open_tolerance_rad for a in known)
        else:
            reached = all(a >= run.goal.position - p.limit_tolerance_rad for a in known)
    stalled = run is not None and run.kind is GoalKind.CLOSE and m.state is GraspState.HOLDING
    return GripperStatus(position, effort, stalled, reached)


def judge(
    run: GoalRun, controller: GraspController
) -> tuple[Outcome, GripperStatus, str]:
    """Where ``run`` stands: running, or how it ended and why (the result's fields)."""
    m = controller.machine
    st = status(m, run)
    if controller.requests != run.requests:
        return (Outcome.ABORTED, replace(st, stalled=False, reached_goal=False),
                f"superseded by a {controller.last_request} request")
    s = m.state
    if run.kind is GoalKind.CLOSE:
        if s is GraspState.HOLDING:
            return Outcome.SUCCEEDED, replace(st, stalled=True, reached_goal=False), m.reason
        if s is GraspState.EMPTY and all(f.mode is FingerMode.LIMIT for f in m.fingers):
            return Outcome.SUCCEEDED, replace(st, reached_goal=True), m.reason
        if s in _RUNNING:
            return Outcome.RUNNING, st, ""
    else:
        if s is GraspState.RELEASING:
            return Outcome.RUNNING, st, ""
        if s is GraspState.IDLE and (st.reached_goal or m.reason == RELEASED_OPEN):
            return Outcome.SUCCEEDED, replace(st, reached_goal=True), m.reason
    return Outcome.ABORTED, replace(st, stalled=False), f"{s.value}: {m.reason}"
