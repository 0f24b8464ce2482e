"""Faults mid-grasp: ports, stream, silent servo, error bits, corruption and node kills while
the hand holds an object.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable

from std_srvs.srv import Trigger

from bricard_hand_driver.feetech.control_table import ErrorBit

from ..processes import until_ready
from .checks import (
    check_first_goals_reread,
    first_joints_after,
)
from .fault_stack import (
    FINGER_IDS,
    FaultStack,
    wait_for,
)
from .kills import GRASP_IN_HAND_NODE, _kill, _others_alive
from .scenario import (
    Durations,
    Outcome,
    scenario,
)


# -- grasp scenarios (need grasp_controller and the object world) ----------------------------------
def _world(stack: FaultStack) -> bool:
    try:
        stack.control("object_list")
    except RuntimeError:
        return False
    return True


def _grasp_state(stack: FaultStack) -> str:
    last = stack.grasp_states.last()
    return last[1] if last else ""


def _wait_grasp(stack: FaultStack, wanted: set[str], timeout: float) -> str | None:
    try:
        return wait_for(lambda: _grasp_state(stack) if _grasp_state(stack) in wanted else None,
                        timeout, f"grasp/state in {sorted(wanted)}", poll=0.01)
    except TimeoutError:
        return None


class GraspNotSteadyError(Exception):
    """Without any fault the grasp did not reach a steady hold: nothing to inject into."""


#: Grasps tried before a fault is injected, when one ends in ``fault`` on its own.
PRE_FAULT_GRASPS = 3


def _grasp(stack: FaultStack, out: Outcome, obj: str = "sphere_80") -> float:
    """Open the hand, place ``obj``, grasp and wait for a steady hold; returns the start time.

    Raises :class:`GraspNotSteadyError` when the grasp is not holding (or re-squeezing) 0.5 s
    after it first held: that is the grasp's own quality (test/integration/test_grasp.py),
    not a fault this suite injects.  A grasp that ends in ``fault`` before anything is
    injected is tried again, up to ``PRE_FAULT_GRASPS`` times, and noted in ``out``: a
    starved host can deliver a servo reading later than the controller's 100 ms limit (seen:
    "finger_1 servo silent for 302 ms" at a load average of 9 on 2 cores), which is the
    host's doing, not the fault the scenario asks about.
    """
    for attempt in range(1, PRE_FAULT_GRASPS + 1):
        _release(stack)
        stack.control("object_place", name=obj)
        t0 = time.monotonic()
        # A just-restarted grasp controller refuses until DDS has matched it with the driver
        # ("try again shortly"): that is start-up, not the grasp's quality, so ask again.
        reply = until_ready(lambda: stack.call(stack.grasp_srv, Trigger.Request()))
        if not reply.success:
            raise GraspNotSteadyError(f"grasp refused: {reply.message}")
        _wait_grasp(stack, {"holding", "lost", "empty", "fault", "idle"}, 20.0)
        time.sleep(0.5)
        state = _grasp_state(stack)
        if state in {"holding", "squeezing"}:
            return t0
        trace = _state_trace(stack, t0, t0)
        if state != "fault" or attempt == PRE_FAULT_GRASPS:
            raise GraspNotSteadyError(trace)
        out.note(f"grasp {attempt} ended in fault before any fault was injected ({trace}): "
                 "grasped again")
    raise AssertionError("unreachable")


def _not_steady(out: Outcome, exc: GraspNotSteadyError) -> None:
    """Without any fault injected, the grasp must reach a steady hold: a failure (of the
    grasp, not of the fault handling), never a skip that would hide it."""
    out.check(False, "the grasp did not reach a steady hold before any fault was injected "
              f"(grasp/state: {str(exc)[:300]})")


def _release(stack: FaultStack) -> None:
    if _grasp_state(stack) not in {"idle", ""}:
        stack.call(stack.release_srv, Trigger.Request())
        if _wait_grasp(stack, {"idle"}, 6.0) is None:
            stack.call(stack.grasp_stop_srv, Trigger.Request())
            _wait_grasp(stack, {"idle"}, 3.0)


def _finish_grasp(stack: FaultStack, out: Outcome) -> None:
    stack.clear_faults()
    time.sleep(0.3)
    _release(stack)
    out.check(_grasp_state(stack) == "idle",
              f"the grasp could not be released afterwards (state {_grasp_state(stack)})")
    stack.control("object_remove")


def _no_squeeze(stack: FaultStack, out: Outcome, since: float, until: float,
                hold: dict[int, int], what: str) -> None:
    """No finger goal in [since, until] closes beyond ``hold`` (+2 ticks): no blind squeeze."""
    for t, sid, ticks in stack.goals(since=since):
        if t <= until and sid in hold and ticks > hold[sid] + 2:
            out.check(False, f"{what}: finger servo {sid} commanded to {ticks} beyond its "
                      f"held {hold[sid]} ticks")
            return


def _grasp_fault(stack: FaultStack, out: Outcome, inject: Callable[[], None],
                 clear: Callable[[], None], what: str, *, outage: float = 0.6,
                 allowed: frozenset[str] = frozenset({"fault", "holding", "squeezing"})) -> None:
    try:
        t_grasp = _grasp(stack, out)
    except GraspNotSteadyError as exc:
        _not_steady(out, exc)
        _finish_grasp(stack, out)
        return
    positions = {i: s["position_ticks"] for i, s in stack.servo_states().items()}
    hold = {i: positions[i] for i in FINGER_IDS}
    t_peak = time.monotonic()
    before = []
    for f in stack.forces:
        f.caught_up(t_peak)
        before += [v for _, v, _ in f.published(t_peak - 0.5, t_peak)]
    if not out.check(bool(before), f"{what}: no fingertip force published while holding"):
        _finish_grasp(stack, out)
        return
    peak_before = max(before)
    inject()
    t_fault = time.monotonic()  # after the simulator's reply: the fault is on
    time.sleep(outage)
    t_clear = time.monotonic()
    clear()
    time.sleep(2.0)
    state = _grasp_state(stack)
    out.check(state in allowed, f"{what}: grasp ended in {state!r}, not {sorted(allowed)}")
    _no_squeeze(stack, out, t_fault + 0.15, t_clear, hold, what)
    t_after = time.monotonic()
    for f in stack.forces:
        f.caught_up(t_after)
    peak_after = max(max((v for _, v, _ in f.published(t_clear, t_after)), default=0.0)
                     for f in stack.forces)
    out.check(peak_after <= max(peak_before + 0.5, 0.5),
              f"{what}: fingertip force rose to {peak_after:.2f} N (was {peak_before:.2f} N)")
    out.note("grasp/state: " + _state_trace(stack, t_grasp, t_fault))
    _finish_grasp(stack, out)


def _state_trace(stack: FaultStack, since: float, origin: float) -> str:
    """grasp/state changes since ``since`` as 'state@t' with t relative to ``origin``."""
    items = stack.grasp_states.items(since)
    trace, last = [], None
    for t, state in items:
        if state != last:
            trace.append(f"{state}@{t - origin:+.2f}s")
            last = state
    return " ".join(trace) or "unchanged"


def _grasp_guard(stack: FaultStack, out: Outcome) -> bool:
    if not _world(stack):
        out.check(False, "hardware_sim has no object world: object_list failed")
        return False
    return True


@scenario("grasp_servo_replug", "servo port unplugged and replugged mid-grasp (holding)",
          """The grasp controller sees the finger servos stop answering (joint_states stop)
          and goes to fault, holding the fingers; no finger goal closes further during the
          outage; after the replug the driver holds the re-read positions, the fingertip
          force does not rise, and the grasp ends in fault (or holding), then releases.""",
          grasp=True)
def grasp_servo_replug(stack: FaultStack, d: Durations, out: Outcome) -> None:
    if _grasp_guard(stack, out):
        _grasp_fault(stack, out, lambda: stack.control("unplug", port="servo"),
                     lambda: stack.control("replug", port="servo"), "servo replug")


@scenario("grasp_sensor_replug", "sensor port unplugged and replugged mid-grasp (holding)",
          """The stale stream (> sensor_timeout) puts the grasp in fault at once with every
          finger held where it is; no finger goal closes further while the forces are
          missing; the forces come back within 1 s of the replug and never exceed what they
          were; the grasp stays in fault until released.""", grasp=True)
def grasp_sensor_replug(stack: FaultStack, d: Durations, out: Outcome) -> None:
    if _grasp_guard(stack, out):
        _grasp_fault(stack, out, lambda: stack.control("unplug", port="sensor"),
                     lambda: stack.control("replug", port="sensor"), "sensor replug",
                     allowed=frozenset({"fault"}))


@scenario("grasp_sensor_stall", "sensor stream stalled mid-grasp (holding)",
          """As for the unplugged sensor: fault, fingers held, no squeeze.""", grasp=True,
          quick=False)
def grasp_sensor_stall(stack: FaultStack, d: Durations, out: Outcome) -> None:
    if _grasp_guard(stack, out):
        _grasp_fault(stack, out, lambda: stack.control("sensor_stall", on=True),
                     lambda: stack.control("sensor_stall", on=False), "sensor stall",
                     allowed=frozenset({"fault"}))


@scenario("grasp_nano_reset", "Nano reset mid-grasp (holding), banner lost",
          """The reset costs a few samples at most: the grasp ends holding (or in fault if
          the stream went stale) without the force rising.""", grasp=True, quick=False)
def grasp_nano_reset(stack: FaultStack, d: Durations, out: Outcome) -> None:
    if _grasp_guard(stack, out):
        _grasp_fault(stack, out, lambda: stack.control("sensor_reset", banner=False),
                     lambda: None, "Nano reset", outage=0.1)


@scenario("grasp_silent_finger", "finger servo silent mid-grasp (holding)",
          """The silent finger servo puts the grasp in fault (servo_timeout); the driver
          refuses finger goals while it is lost; no finger closes further; the grasp stays in
          fault until released.""", grasp=True, quick=False)
def grasp_silent_finger(stack: FaultStack, d: Durations, out: Outcome) -> None:
    if _grasp_guard(stack, out):
        _grasp_fault(stack, out, lambda: stack.control("servo_silence", id=5, on=True),
                     lambda: stack.control("servo_silence", id=5, on=False), "silent finger",
                     allowed=frozenset({"fault"}))


@scenario("grasp_overload", "overload bit on a finger servo mid-grasp (holding)",
          """The overload bit reaches the grasp controller (through /diagnostics on the
          separate layout, with the driver's bus cycles on the composed one) and the grasp
          goes to fault, fingers held, no squeeze.""", grasp=True, quick=False)
def grasp_overload(stack: FaultStack, d: Durations, out: Outcome) -> None:
    if _grasp_guard(stack, out):
        _grasp_fault(stack, out,
                     lambda: stack.control("servo_error_bits", id=4, set=int(ErrorBit.OVERLOAD)),
                     lambda: stack.control("servo_error_bits", id=4, clear=0xFF), "overload",
                     outage=1.0, allowed=frozenset({"fault"}))


@scenario("grasp_corruption", "1% corruption on both links mid-grasp (holding, 5 s)",
          """Retries and CRCs absorb the noise: the grasp keeps holding (or faults), the force
          does not rise.""", grasp=True, quick=False)
def grasp_corruption(stack: FaultStack, d: Durations, out: Outcome) -> None:
    def on() -> None:
        stack.control("servo_corrupt", fraction=0.01)
        stack.control("sensor_corrupt", fraction=0.01)

    def off() -> None:
        stack.control("servo_corrupt", fraction=0.0)
        stack.control("sensor_corrupt", fraction=0.0)

    if _grasp_guard(stack, out):
        _grasp_fault(stack, out, on, off, "corruption", outage=5.0)


def _kill_grasp(stack: FaultStack, d: Durations, out: Outcome, sig: int) -> None:
    if not _grasp_guard(stack, out):
        return
    try:
        _grasp(stack, out)
    except GraspNotSteadyError as exc:
        _not_steady(out, exc)
        _finish_grasp(stack, out)
        return
    before = stack.servo_states()
    t_kill, _ = _kill(stack, out, "grasp", sig)
    time.sleep(0.5)
    after = stack.servo_states()
    written = [g for g in stack.goals(since=t_kill + 0.05) if g[1] in FINGER_IDS]  # in flight
    out.check(not written, f"finger goals written with the grasp controller dead: {written[:3]}")
    moved = {}
    for i in FINGER_IDS:  # a finger may finish the step to its last goal, nothing more
        pos, goal = before[i]["position_ticks"], before[i]["goal_ticks"]
        if not min(pos, goal) - 2 <= after[i]["position_ticks"] <= max(pos, goal) + 2:
            moved[i] = (pos, goal, after[i]["position_ticks"])
    out.check(not moved, f"fingers moved beyond their last goals with the grasp controller "
              f"dead (position, goal, now): {moved}")
    out.check(all(after[i]["torque_enabled"] for i in FINGER_IDS), "fingers lost torque")
    _others_alive(stack, out, "grasp")
    t_start = time.monotonic()
    stack.start_node("grasp")
    state = _wait_grasp(stack, {"idle"}, 30.0)
    out.recovered(time.monotonic() - t_start if state else None, None, "grasp restart")
    time.sleep(0.5)
    # the new controller exists from its first grasp/state on; a goal before that was sent
    # by the old one and delivered late (a loaded driver): noted, not blamed on the new one
    first = stack.grasp_states.items(t_start)
    t_new = first[0][0] - 0.05 if first else t_start
    finger_goals = [g for g in stack.goals(since=t_start) if g[1] in FINGER_IDS]
    late = [g for g in finger_goals if g[0] < t_new]
    if late:
        out.note(f"{len(late)} finger goals from the old controller arrived after the restart "
                 f"began, {late[0][0] - t_kill:.2f} s after its death")
    moved = [(round(g[0] - t_new, 3), g[1], g[2]) for g in finger_goals if g[0] >= t_new]
    out.check(not moved, f"the restarted grasp controller moved the fingers (s after it "
              f"started, id, ticks): {moved[:3]}")
    _finish_grasp(stack, out)


@scenario("grasp_kill_term", "SIGTERM of grasp_controller mid-grasp, then a restart",
          """It exits cleanly; the fingers keep holding (torque on, nothing moves); the driver
          and kinematics keep running; the restarted controller starts idle and writes no
          finger goal until asked; release then opens the hand.""", grasp=True,
          kills=("grasp",), composed=GRASP_IN_HAND_NODE)
def grasp_kill_term(stack: FaultStack, d: Durations, out: Outcome) -> None:
    _kill_grasp(stack, d, out, signal.SIGTERM)


@scenario("grasp_kill_kill", "SIGKILL of grasp_controller mid-grasp, then a restart",
          """As for SIGTERM: the fingers hold, the other nodes run on, the restarted
          controller is idle and moves nothing until asked.""", grasp=True, kills=("grasp",),
          composed=GRASP_IN_HAND_NODE)
def grasp_kill_kill(stack: FaultStack, d: Durations, out: Outcome) -> None:
    _kill_grasp(stack, d, out, signal.SIGKILL)


@scenario("grasp_kill_driver", "SIGKILL of the driver mid-grasp, then a restart",
          """The servos keep holding the object (torque on, last goals); the grasp controller
          sees the joint states stop and goes to fault; the restarted driver holds the
          re-read positions; the force does not rise; release works. Composed layout: the
          grasp controller dies with hand_node and the restarted one starts idle (it must not
          move the fingers until asked).""", grasp=True, kills=("driver",), quick=False)
def grasp_kill_driver(stack: FaultStack, d: Durations, out: Outcome) -> None:
    if not _grasp_guard(stack, out):
        return

    def restart() -> None:
        _kill(stack, out, "driver", signal.SIGKILL)

    def back() -> None:
        t = time.monotonic()
        stack.start_node("driver")
        out.recovered(first_joints_after(stack, t, 30.0), None, "driver restart")
        check_first_goals_reread(stack, out, t, "after the restart")
        if stack.composed:
            # the new controller's latched grasp/state reaches this client some seconds
            # after the process is up (measured 3 s: DDS repairs the first, missed sample
            # of a transient-local writer on its next heartbeat); wait for it, like the
            # restart of grasp_node in grasp_kill_*, before the state is judged
            seen = _wait_grasp(stack, {"idle"}, 30.0)
            out.recovered(time.monotonic() - t if seen else None, None,
                          "hand_node restart to grasp/state idle")
            time.sleep(0.5)
            # the driver's reconnect hold is each finger's first goal; nothing may follow
            # from the new controller until it is asked
            goals = [g for g in stack.goals(since=t) if g[1] in FINGER_IDS]
            first = {sid: next((g for g in goals if g[1] == sid), None) for sid in FINGER_IDS}
            moved = [g for g in goals if g is not first[g[1]]]
            out.check(not moved, "the restarted grasp controller moved the fingers "
                      f"(t, id, ticks): {moved[:3]}")

    # separate: the grasp controller outlives the driver and sees the joint states stop;
    # composed: it dies with hand_node, and the restarted one is idle (a new controller)
    _grasp_fault(stack, out, restart, back, "driver killed", outage=0.5,
                 allowed=frozenset({"idle"} if stack.composed else {"fault"}))
