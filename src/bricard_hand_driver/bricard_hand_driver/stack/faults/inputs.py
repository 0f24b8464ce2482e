"""Floods and bad input: a 1 kHz command flood, malformed messages, out-of-range parameters.
"""

from __future__ import annotations

import math
import random
import time
from collections import defaultdict
from collections.abc import Callable, Iterable
from typing import Any

from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from bricard_hand_msgs_py import names

from .checks import (
    MIN_RATE_HZ,
    bus_rate,
    check_memory,
    joint_rate,
    memory_by_process,
    rate,
)
from .fault_stack import (
    ALL_NAMES,
    INJECTED,
    NAMESPACE,
    FaultStack,
    joint_state,
)
from .scenario import (
    Durations,
    Outcome,
    scenario,
)
from .streams import (
    CommandStreams,
    GoalWatcher,
    commands_work,
    drain,
)


@scenario(
    "flood", "command flood at 1 kHz (palm/height_cmd and servo/targets)",
    """1 kHz of valid palm heights (through kinematics) and 1 kHz of finger targets (straight to
    the driver), sent by a process of their own, for 5 s (quick) or 30 s (soak): the bus cycle
    keeps running (the servo reads the simulator answers: at >= 30 % of their rate before the
    flood in bench/faults.py, >= 5 Hz in the tests), a stop in the middle of the flood holds
    (answered within 0.5 s in bench/faults.py, 3 s in the tests), commands are applied in the
    order they were sent (never an older one after a newer one), one command after the flood
    is applied at once, memory stays bounded (RSS growth <= 20 MiB per node), no crash.
    Commands lost counts those coalesced or dropped by the keep-last-10 command QoS and the
    driver's one-write-per-message path.""",
)
def flood(stack: FaultStack, d: Durations, out: Outcome) -> None:
    drain(stack)
    before = memory_by_process(stack)
    baseline = joint_rate(stack)
    now = time.monotonic()
    bus_baseline = bus_rate(stack, now - 1.0, now)
    streams = CommandStreams(stack, d.flood_hz, steps=1000, own_process=True)
    skip = (math.inf, math.inf)
    with GoalWatcher(stack) as watcher:
        streams.start()  # returns once the sender's topics have their subscribers
        t0 = time.monotonic()
        try:
            time.sleep(d.flood_s / 2)
            ts = time.monotonic()
            reply = stack.call(stack.stop_srv, Trigger.Request(), timeout=5.0)
            took = time.monotonic() - ts
            # the stop's holds, and the grasp controller holding the fingers on stop_event
            skip = (ts, ts + took + 0.5)
            out.check(reply.success and took <= d.flood_stop_limit_s,
                      f"stop during the flood: {reply.success} after {took:.3f} s (allowed: "
                      f"{d.flood_stop_limit_s} s)")
            out.note(f"stop answered in {took * 1000:.0f} ms during the flood")
            time.sleep(d.flood_s / 2)
        finally:
            streams.stop()
        t1 = time.monotonic()
        time.sleep(0.5)
    # The bus cycle is judged by the simulator's log of the reads it answered.  A reply the
    # starved driver takes late is a miss, and that cycle's joint_states leaves the servo
    # out, so complete joint_states fall faster than the cycle does: their rate is a note.
    reads = bus_rate(stack, t0, t1)
    out.check(reads >= max(d.flood_bus_fraction * bus_baseline, MIN_RATE_HZ),
              f"the bus cycle read servos at {reads:.0f} Hz during the flood (before the "
              f"fault: {bus_baseline:.0f} Hz)")
    stack.joints.caught_up(t1)
    complete = [j for j in stack.joints.published(t0, t1) if set(j.names) >= ALL_NAMES]
    out.note(f"servo reads {reads:.0f} Hz during the flood ({bus_baseline:.0f} Hz before); "
             f"complete joint_states {rate(complete, t0, t1):.0f} Hz ({baseline:.0f} Hz before)")
    sent = streams.count()
    out.commands_lost = streams.lost(watcher.records)
    applied = sent - out.commands_lost
    out.note(f"{sent} commands in {t1 - t0:.1f} s ({sent / (t1 - t0):.0f}/s), {applied} applied "
             f"({applied / (t1 - t0):.0f}/s), {out.commands_lost} superseded or dropped "
             f"({100.0 * out.commands_lost / max(sent, 1):.1f} %)")
    reordered = streams.out_of_order(watcher.records, skip=skip)
    out.check(reordered == 0, f"{reordered} goals applied an older command after a newer one")
    commands_work(stack, out, "after the flood", timeout=2.0)
    check_memory(stack, out, before, d.memory_limit_mb)


def malformed_messages(rng: random.Random, stack: FaultStack) -> Iterable[tuple[Any, Any]]:
    """(publisher, message) pairs that are invalid by construction, cycling over every input
    topic of the running nodes: NaN, inf, wrong lengths, unknown names, empty, duplicates,
    out of range, out of the workspace, huge.

    ROS strings are C strings: one with an embedded NUL arrives cut at the NUL ('open\\0x' is
    the valid 'open'), so validity is judged on what arrives."""
    low, high = stack.workspace.height_limits
    presets = set(stack.workspace.presets)
    limits = {s.name: (s.min_angle, s.max_angle) for s in stack.hand.servos}
    known = list(names.SERVO_NAMES)

    def bad_float() -> float:
        return rng.choice([math.nan, math.inf, -math.inf, -math.nan, 1e308, -1e308])

    def height() -> Float64:
        return Float64(data=rng.choice([
            bad_float(), low - 1e-9, high + 1e-9, -0.0, 0.0, 5e-324, rng.uniform(-10, low - 1e-6),
            rng.uniform(high + 1e-6, 10.0), -rng.expovariate(1.0), 0.12, 0.5]))

    def mode() -> String:
        while True:
            text = rng.choice([
                "", " ", "x" * rng.randint(1, 20_000), "opne", "half-open", "OPEN!",
                "closed;open", "\x00open", "open\x00", "ope\u0301n", "\u00f6ffen", "🖐", "None",
                "".join(chr(rng.randint(0, 0x2FF)) for _ in range(rng.randint(1, 40))),
                rng.choice(list(presets)) + rng.choice(["!", "_", "2", " x"])])
            if text.split("\x00")[0].strip().lower() not in presets:
                return String(data=text)

    def angle_outside(name: str) -> float:
        lo, hi = limits[name]
        return rng.choice([lo - 1e-6, hi + 1e-6, rng.uniform(hi, 100.0), rng.uniform(-100, lo),
                           bad_float()])

    def target() -> JointState:
        kind = rng.randrange(9)
        subset = rng.sample(known, rng.randint(1, 6))
        if kind == 0:
            return joint_state([], [])
        if kind == 1:
            return joint_state(subset, [0.1] * (len(subset) + rng.choice([-1, 1])))
        if kind == 2:
            return joint_state([rng.choice(["thumb", "palm_4", "finger_0", "PALM_1", "palm_1 ",
                                            "", "\x00finger_1", "*"])], [0.1])
        if kind == 3:
            n = subset[0]
            return joint_state([n, n], [0.1, 0.1])
        if kind == 4:
            return joint_state(subset, [angle_outside(n) for n in subset])
        if kind == 5:  # one bad among good ones: all or nothing
            values = [0.5 * (limits[n][0] + limits[n][1]) for n in subset]
            values[rng.randrange(len(values))] = bad_float()
            return joint_state(subset, values)
        if kind == 6:
            return joint_state([f"servo_{i}" for i in range(1000)], [0.0] * 1000)
        if kind == 7:
            msg = joint_state([], [0.1, 0.2])
            return msg
        msg = joint_state(subset, [angle_outside(n) for n in subset])
        msg.velocity = [bad_float()] * len(subset)
        return msg

    def palm_state() -> JointState:
        kind = rng.randrange(4)
        msg = [joint_state([], []),
               joint_state(list(names.PALM_STATE_NAMES), [bad_float()] * 3),
               joint_state(list(names.PALM_STATE_NAMES), [rng.uniform(-5, 5)] * 3),
               joint_state(["palm_l1"], [])][kind]
        msg.header.frame_id = INJECTED
        return msg

    def joints() -> JointState:
        msg = joint_state(list(names.FINGER_SERVOS), [bad_float()] * 3)
        if rng.random() < 0.5:
            msg = joint_state(list(names.FINGER_SERVOS), [0.0])
        msg.header.frame_id = INJECTED
        return msg

    def force() -> WrenchStamped:
        msg = WrenchStamped()
        msg.header.frame_id = INJECTED
        msg.wrench.force.z = bad_float()
        return msg

    makers: list[tuple[Any, Callable[[], Any]]] = [
        (stack.height_pub, height), (stack.mode_pub, mode), (stack.targets_pub, target),
        (stack.palm_state_pub, palm_state),
    ]
    if stack.alive("grasp"):  # the grasp controller's inputs
        makers.append((stack.joint_states_pub, joints))
        # composed: the attached grasp controller takes its forces and joint readings from
        # the driver's threads and subscribes to neither topic; the garbage is still sent
        # (no node may take it), but there it exercises only the topics' other readers
        makers += [(pub, force) for pub in stack.force_pubs]
    while True:
        for pub, make in makers:
            yield pub, make()


@scenario(
    "malformed", "10^4 random malformed messages on every input topic (quick: 10^3)",
    """Every message is refused and logged (kinematics: 'refused', driver: 'refused, nothing
    written'); not one goal reaches a servo during the barrage (a hold the driver writes after
    reporting a servo lost, at positions just reported, is no command); no node crashes;
    memory stays bounded; afterwards a valid palm preset and a valid finger target still work.
    Topics:
    palm/height_cmd, palm/mode_cmd, servo/targets, palm/state (kinematics input), and with the
    grasp controller running joint_states and finger_N/force (its inputs).""",
)
def malformed(stack: FaultStack, d: Durations, out: Outcome) -> None:
    drain(stack)
    before = memory_by_process(stack)
    offsets = stack.log_offsets()
    grasp_before = stack.grasp_states.last()
    counts_before = {k: stack.command_counts(k, time.monotonic()) for k in ("driver", "kinematics")}
    rng = random.Random(8)
    t0 = time.monotonic()
    messages = malformed_messages(rng, stack)
    sent: dict[str, int] = defaultdict(int)
    topic_of = {id(stack.targets_pub): "driver", id(stack.height_pub): "kinematics",
                id(stack.mode_pub): "kinematics"}
    for k in range(d.malformed_n):
        pub, msg = next(messages)
        pub.publish(msg)
        sent[topic_of.get(id(pub), "other")] += 1
        if k % 20 == 19:
            time.sleep(0.01)  # ~2000 messages/s: every one is processed, none is dropped
    time.sleep(1.0)
    t1 = time.monotonic()
    holds, commanded = _loss_holds(stack, stack.goals(since=t0), t0)
    out.check(commanded == [], f"{len(commanded)} goals written during the barrage, e.g. "
              f"{commanded[:3]}")
    if holds:
        out.note(f"{len(holds)} holds written during the barrage, each at a position its "
                 "servo had just reported, after the driver reported a servo lost (the "
                 "simulator answered late on the busy host): a loss of feedback stops motion")
    logs = stack.new_log_text(offsets)
    out.check("refused" in logs.get("kinematics", ""), "the kinematics node logged no refusal")
    out.check("refused, nothing written" in logs.get("driver", ""),
              "the driver logged no refusal")
    # every command that arrived was refused and counted under its reason, none accepted
    for key, before_k in counts_before.items():
        after_k = stack.command_counts(key, time.monotonic())
        delta = {n: v - before_k.get(n, 0) for n, v in after_k.items()}
        out.check(delta["accepted"] == 0, f"{key} accepted {delta['accepted']} of the garbage")
        out.check(0 < delta["refused"] <= sent[key], f"{key}: {delta['refused']} refusals "
                  f"counted for {sent[key]} messages sent")
        reasons = {n: v for n, v in delta.items() if n.startswith("refused: ") and v}
        out.note(f"{key}: {delta['refused']} of {sent[key]} messages counted as refused: "
                 f"{reasons}")
    if grasp_before is not None and stack.alive("grasp"):
        now_state = stack.grasp_states.last()
        out.check(now_state == grasp_before, f"grasp/state changed to {now_state} by garbage")
    if stack.composed:
        # The attached controller takes its readings from the driver's threads, so the
        # garbage on its former input topics cannot reach it (and grasp/state cannot change
        # because of it): what is checked here is that it does not subscribe to them.
        listening = [topic for topic in (names.JOINT_STATES, *names.FINGER_FORCES)
                     if any(i.node_name == names.GRASP_NODE for i in
                            stack.node.get_subscriptions_info_by_topic(
                                f"{NAMESPACE}/{topic}"))]
        out.check(not listening, f"the attached grasp controller subscribes to {listening}")
    check_memory(stack, out, before, d.memory_limit_mb)
    commands_work(stack, out, "after the barrage", timeout=2.0)
    out.note(f"{d.malformed_n} messages in {t1 - t0 - 1.0:.1f} s")


def _loss_holds(stack: FaultStack, goals: list[tuple[float, int, int]], since: float
                ) -> tuple[list[tuple[float, int, int]], list[tuple[float, int, int]]]:
    """``goals`` split into the driver's holds after a loss of feedback, and the rest.

    A servo that misses its reads (a simulator starved by the host answers late) is lost,
    and the driver holds the rest of its group where they are: one write without the lost
    servo, each goal a position its servo reported just before.  That is no command reaching
    the bus; anything else is.  Holds count only when the driver reports missed reads (its
    bus timeouts grew, or a servo lost: a loss shorter than a diagnostics period shows only
    in the counter)."""
    before = stack.diag_items("servo bus", since - 3.0, since)
    after = stack.diag_items("servo bus", since)
    missed = bool(before and after) and (
        int(after[-1].values.get("timeouts", 0)) > int(before[-1].values.get("timeouts", 0)))
    lost = missed or any(
        d.level == 2 and "lost" in d.message
        for name in names.SERVO_NAMES for d in stack.diag_items(f"servo {name}", since))
    if not goals or not lost:
        return [], goals
    replies = stack.position_replies(since=since - 0.5)
    holds, commanded = [], []
    for goal in goals:
        t, sid, ticks = goal
        reported = any(r[1] == sid and r[2] == ticks and t - 0.5 <= r[0] <= t for r in replies)
        (holds if reported else commanded).append(goal)
    return holds, commanded


# -- parameters ---------------------------------------------------------------------------------
BAD_DRIVER_PARAMS: list[tuple[str, Any]] = [
    ("cycle_rate", 0.0), ("cycle_rate", 1e6), ("cycle_rate", math.nan), ("cycle_rate", math.inf),
    ("cycle_rate", "fast"), ("cycle_rate", 200), ("servo_baud", 0), ("retries", -1),
    ("feedback_loss_cycles", 0), ("reconnect_interval", 0.0), ("reconnect_interval", 1e9),
    ("sensor_stale_timeout", 0.0), ("sensor_stale_timeout", math.nan), ("adapter_margin", -1.0),
    ("diagnostics_rate", 0.0), ("servos.names", ["a", "b", "c", "d", "e", "f"]),
    ("servos.min_angle", [-10.0] * 6), ("servos.max_angle", [10.0] * 6),
    ("servos.max_angle", [math.nan] * 6), ("servos.ids", [7, 8, 9, 10, 11, 12]),
    ("sensor.finger_1.c", 5.0), ("palm.link_length", -1.0),
]
BAD_KINEMATICS_PARAMS: list[tuple[str, Any]] = [
    ("presets.closed", 5.0), ("presets.half", -1.0), ("presets.open", math.nan),
    ("workspace_margin", 1.0), ("marker_rate", -1.0), ("marker_rate", 1e6),
    ("palm.l1_max", 1.0),
]
BAD_GRASP_PARAMS: list[tuple[str, Any]] = [
    ("target_force", 500.0), ("target_force", math.nan), ("contact_threshold", 3.0),
    ("palm_mode", "sideways"), ("close_speed", -1.0), ("closed_angles_rad", [10.0] * 3),
    ("open_angles_rad", [math.nan] * 3),
]


@scenario(
    "params", "parameters set out of range at run time",
    """Every out-of-range, non-finite, wrongly typed or read-only value is refused with a
    reason (the descriptors' ranges, read-only servo limits, the grasp controller's whole-set
    validation); the nodes keep their values and keep running; the servo limits enforced by
    the driver are unchanged (a finger target of 2.7 rad is still refused and never reaches
    the bus) and a valid command still works.""",
)
def params(stack: FaultStack, d: Durations, out: Outcome) -> None:
    groups = [("driver", BAD_DRIVER_PARAMS), ("kinematics", BAD_KINEMATICS_PARAMS)]
    if stack.alive("grasp"):
        groups.append(("grasp", BAD_GRASP_PARAMS))
    drain(stack)
    for key, bad in groups:
        param_names = sorted({n for n, _ in bad})
        original = stack.get_params(key, param_names)
        for name, value in bad:
            ok, reason = stack.set_param(key, name, value)
            out.check(not ok, f"{key}: {name} := {value!r} was accepted")
            out.check(ok or bool(reason), f"{key}: {name} := {value!r} refused without a reason")
        after = stack.get_params(key, param_names)
        changed = [n for n, a, b in zip(param_names, original, after, strict=True)
                   if not _same(a, b)]
        out.check(not changed, f"{key}: parameters changed: {changed}")
    t0 = time.monotonic()
    stack.targets_pub.publish(joint_state(["finger_1"], [2.7]))
    stack.targets_pub.publish(joint_state(["palm_1", "palm_2", "palm_3"], [3.1] * 3))
    time.sleep(0.4)
    out.check(stack.goals(since=t0) == [], "a goal beyond the configured limits was written")
    commands_work(stack, out, "after the parameter changes", timeout=2.0)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return bool(a == b)
