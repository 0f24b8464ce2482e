"""What the suite sends the stack: command streams, a goal watcher, and the waits on them.

:class:`CommandStreams` sends valid palm heights and finger targets at a fixed rate and keeps
each command's expected goal, so that :meth:`CommandStreams.lost` can match commands one to
one against the goals the simulator received.
"""

from __future__ import annotations

import math
import threading
import time
from collections import defaultdict, deque
from collections.abc import Sequence

from std_msgs.msg import Float64

from bricard_hand_driver.stack.command_sender import SenderProcess, StreamPlan, publish_streams

from .fault_stack import (
    FINGER_IDS,
    NAMESPACE,
    PALM_IDS,
    FaultStack,
    angle_of,
    joint_state,
    ticks_of,
    wait_for,
)
from .scenario import (
    Outcome,
)


# -- what the stack is sent -----------------------------------------------------------------------
class CommandStreams:
    """Valid palm heights (through the kinematics node) and finger targets (straight to the
    driver) at a fixed rate, on a thread (or, ``own_process``, from a process of its own:
    :mod:`~bricard_hand_driver.stack.command_sender`); every command's expected goal ticks are
    kept so that :meth:`lost` can match commands one to one against the goals the simulator
    received (``sent`` is filled once :meth:`stop` returns when in a process of its own)."""

    def __init__(self, stack: FaultStack, rate_hz: float = 20.0, *, palm: bool = True,
                 fingers: bool = True, steps: int = 41, own_process: bool = False) -> None:
        self.stack = stack
        low, high = (0.055, 0.075) if steps <= 50 else (0.05, 0.08)
        heights = [low + (high - low) * k / (steps - 1) for k in range(steps)]
        span = 400 if steps <= 50 else steps - 1
        finger_ticks = [2000 + round(span * k / (steps - 1)) for k in range(steps)]
        self.plan = StreamPlan(
            period_s=1.0 / rate_hz, heights=heights,
            palm_ticks=[ticks_of(stack.workspace.servo_targets_for_height(h)[0])
                        for h in heights],
            finger_angles=[angle_of(t) for t in finger_ticks], finger_ticks=finger_ticks,
            palm_id=PALM_IDS[0], finger_id=FINGER_IDS[0], palm=palm, fingers=fingers)
        self.own_process = own_process
        self.sent: dict[int, list[tuple[float, int]]] = {PALM_IDS[0]: [], FINGER_IDS[0]: []}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._process: SenderProcess | None = None

    def start(self) -> CommandStreams:
        if self.own_process:
            self._process = SenderProcess(self.plan, NAMESPACE)
            return self
        self._thread = threading.Thread(target=self._run, name="commands", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        if self._process is not None:
            self.sent = self._process.stop()

    def __enter__(self) -> CommandStreams:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        publish_streams(self.plan, self.stack.height_pub, self.stack.targets_pub,
                        self._stop.is_set, self.sent)

    def out_of_order(self, goals: Sequence[tuple[float, int, int]], window: float = 0.5,
                     skip: tuple[float, float] = (math.inf, math.inf)) -> int:
        """Goals that applied an older command after a newer one (each goal is matched to the
        newest command with its value sent in the ``window`` before it).  Only writes of
        exactly one stream's three servos count: holds write all six (stop, reconnect) or a
        group without its lost servo, and are not commands."""
        bad = 0
        ids_at: dict[float, set[int]] = defaultdict(set)
        for t, i, _ in goals:
            ids_at[t].add(i)
        streams = (set(PALM_IDS), set(FINGER_IDS))
        goals = [g for g in goals if ids_at[g[0]] in streams and not skip[0] <= g[0] <= skip[1]]
        for sid, sent in self.sent.items():
            newest = -1
            j = 0
            recent: dict[int, int] = {}  # value -> index of its newest command so far
            for t, i, ticks in goals:
                if i != sid:
                    continue
                while j < len(sent) and sent[j][0] <= t + 0.002:
                    recent[sent[j][1]] = j
                    j += 1
                k = recent.get(ticks)
                if k is None or sent[k][0] < t - window:
                    continue  # not a command of this stream (a hold, a stop)
                if k < newest:
                    bad += 1
                newest = max(newest, k)
        return bad

    def count(self, since: float = -math.inf, until: float = math.inf) -> int:
        return sum(1 for v in self.sent.values() for t, _ in v if since <= t <= until)

    def lost(self, goals: Sequence[tuple[float, int, int]], since: float = -math.inf,
             until: float = math.inf, window: float = 0.5, superseded_ok: bool = False) -> int:
        """Commands sent in [since, until] whose goal never reached the bus within ``window``.

        With ``superseded_ok``, a command overtaken by a newer one of the same stream that
        did reach the bus within ``window`` of it is not lost: the driver hands goals that
        arrive during a bus read over to the bus thread, newest per servo, so when one read
        outlasts a command period (a silent servo's timeouts) only the newest goes out.
        """
        missing = 0
        for sid, sent in self.sent.items():
            written = [w is not None for w in self._written_at(sid, goals, window)]
            for k, (t, _) in enumerate(sent):
                if written[k] or not since <= t <= until:
                    continue
                if superseded_ok and any(written[j] for j in range(k + 1, len(sent))
                                         if sent[j][0] <= t + window):
                    continue
                missing += 1
        return missing

    def _written_at(self, sid: int, goals: Sequence[tuple[float, int, int]],
                    window: float) -> list[float | None]:
        """For each command of stream ``sid``: when its own goal reached the bus (within
        ``window``), matched one to one by value in order, or None."""
        queues: dict[int, deque[float]] = defaultdict(deque)
        for t, i, ticks in goals:
            if i == sid:
                queues[ticks].append(t)
        written: list[float | None] = []
        for t, ticks in self.sent[sid]:
            q = queues[ticks]
            while q and q[0] < t - 0.002:
                q.popleft()
            written.append(q.popleft() if q and q[0] <= t + window else None)
        return written

    def delays(self, goals: Sequence[tuple[float, int, int]], window: float = 1.0
               ) -> list[float | None]:
        """For every command: seconds from its publish until its goal, or a newer command's
        of the same stream, reached the bus (a command overtaken by a newer one that was
        written is not lost: newest wins per servo); None when neither did within ``window``."""
        out: list[float | None] = []
        for sid, sent in self.sent.items():
            written = self._written_at(sid, goals, window)
            for k, (t, _) in enumerate(sent):
                times = [w for j, w in enumerate(written[k:], start=k)
                         if w is not None and sent[j][0] <= t + window]
                out.append(min(times) - t if times else None)
        return out


class GoalWatcher:
    """Every goal the simulator receives, polled from its bounded log during long floods."""

    def __init__(self, stack: FaultStack, period: float = 0.5) -> None:
        self.stack = stack
        self.period = period
        self.records: list[tuple[float, int, int]] = []
        self._last = time.monotonic()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="goal-watcher", daemon=True)

    def __enter__(self) -> GoalWatcher:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(10.0)
        self._poll()

    def _poll(self) -> None:
        got = self.stack.goals(since=self._last + 1e-9)
        if got:
            self.records += got
            self._last = got[-1][0]

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self._poll()


def wait_quiet(stack: FaultStack, quiet: float = 0.5, timeout: float = 5.0) -> None:
    """Wait until no goal has reached the bus for ``quiet`` seconds (commands of an earlier
    scenario may still be in flight through a loaded node)."""
    def calm() -> bool:
        return not stack.goals(since=time.monotonic() - quiet)

    wait_for(calm, timeout, f"{quiet} s without goals on the bus", poll=0.05)


#: Marker commands of :func:`drain`, outside every value the command streams and
#: commands_work send (palm heights 0.05..0.08 m, finger ticks 2000..2999, 0.2/0.25 rad).
DRAIN_HEIGHT_M = 0.045
DRAIN_FINGER_RAD = -0.1


def drain(stack: FaultStack, quiet: float = 0.5, timeout: float = 10.0) -> None:
    """Every command sent so far has reached the bus (or been dropped): a marker palm height
    (through kinematics) and a marker finger target (straight to the driver) are sent and
    awaited on the bus.  Each path keeps the order of its messages, so nothing sent before a
    marker can arrive after it, however late a loaded node is; a fixed quiet time alone
    (0.5 s) was not enough under load.  Then ``quiet`` s without goals (the grasp
    controller's own holds)."""
    palm = ticks_of(stack.workspace.servo_targets_for_height(DRAIN_HEIGHT_M)[0])
    finger = ticks_of(DRAIN_FINGER_RAD)
    t0 = time.monotonic()
    stack.height_pub.publish(Float64(data=DRAIN_HEIGHT_M))
    stack.targets_pub.publish(joint_state(["finger_1"], [DRAIN_FINGER_RAD]))

    def arrived() -> bool:
        got = {(i, k) for _, i, k in stack.goals(since=t0)}
        return (PALM_IDS[0], palm) in got and (FINGER_IDS[0], finger) in got

    wait_for(arrived, timeout, "the marker commands on the bus", poll=0.05)
    wait_quiet(stack, quiet, timeout)


#: The bar bench/faults.py holds the stack to: once a fault is cleared and the stack has
#: recovered, every new command reaches the bus (itself, or overtaken by a newer one of its
#: stream that does) within this [s] (``Durations.command_limit_s``).
FRESH_LIMIT_S = 0.1


def check_late(stack: FaultStack, out: Outcome, streams: CommandStreams,
               goals: Sequence[tuple[float, int, int]], t_end: float, what: str,
               window: float = 0.5, rate_hz: float = 20.0, limit_s: float = FRESH_LIMIT_S
               ) -> None:
    """What became of the commands sent up to ``t_end`` (the streams that ran through the
    fault) is noted; then, the faults cleared, a fresh stream must reach the bus
    (:func:`check_fresh_commands`)."""
    sent = streams.count(t_end - window, t_end)
    late = streams.lost(goals, since=t_end - window, until=t_end, superseded_ok=True)
    if late:
        out.note(f"{late} of {sent} commands in the last {window} s {what} did not reach the "
                 "bus (nor a newer one of their stream)")
    check_fresh_commands(stack, out, what, rate_hz, limit_s=limit_s)


def check_fresh_commands(stack: FaultStack, out: Outcome, what: str, rate_hz: float = 20.0,
                         seconds: float = 1.0, limit_s: float = FRESH_LIMIT_S) -> None:
    """A fresh stream of palm heights (through the kinematics node) and finger targets
    (straight to the driver) for ``seconds``: every command must reach the bus, itself or
    overtaken by a newer one of its stream that does, within ``limit_s``."""
    fresh = CommandStreams(stack, rate_hz, steps=1000 if rate_hz > 50 else 41)
    t0 = time.monotonic()
    before = refusals(stack, t0)
    fresh.start()
    time.sleep(seconds)
    fresh.stop()
    last = max(t for sent in fresh.sent.values() for t, _ in sent)
    window = limit_s + 1.0  # a command later than this is "never" (the limit judges the rest)

    def settled() -> bool:  # every command has had its window, or has its goal on the bus
        if time.monotonic() > last + window:
            return True
        return None not in fresh.delays(stack.goals(since=t0 - 0.01), window)

    wait_for(settled, window + 5.0, "the fresh commands on the bus", poll=0.05)
    delays = fresh.delays(stack.goals(since=t0 - 0.01), window)
    done = sorted(d for d in delays if d is not None)
    missing = len(delays) - len(done)
    worst = done[-1] if done else float("nan")
    slow = sum(1 for d in done if d > limit_s)
    if done:
        out.command_delay_s = max(out.command_delay_s or 0.0, worst)
    if not out.check(missing == 0 and slow == 0 and bool(done),
                     f"{what}: of {len(delays)} fresh commands {missing} never reached the bus "
                     f"and {slow} took over {limit_s * 1000:.0f} ms (the slowest "
                     f"{worst * 1000:.0f} ms)"):
        after = refusals(stack, time.monotonic())
        counted = {k: v - before.get(k, 0) for k, v in after.items() if v != before.get(k, 0)}
        out.note(f"{what}: refusals counted meanwhile: {counted or 'none'}")
    if done:
        # how many were overtaken before their own goal was written (newest wins per servo):
        # an older judge counted these as lost
        overtaken = fresh.lost(stack.goals(since=t0 - 0.01), window=window) - missing
        out.note(f"{what}: {len(delays)} fresh commands on the bus in p50 "
                 f"{done[len(done) // 2] * 1000:.1f} ms, max {worst * 1000:.1f} ms "
                 f"({overtaken} of them through a newer command of their stream)")


def refusals(stack: FaultStack, since: float) -> dict[str, int]:
    """Every refusal and drop counted so far by the driver and the kinematics node (their
    ``commands`` statuses collected after ``since``), as ``node: reason`` -> count."""
    out: dict[str, int] = {}
    for key in ("driver", "kinematics"):
        try:
            counts = stack.command_counts(key, since)
        except TimeoutError:
            continue
        for name, value in counts.items():
            if name.startswith(("refused: ", "dropped: ")):
                out[f"{key} {name}"] = value
    return out


def commands_work(stack: FaultStack, out: Outcome, what: str, timeout: float = 10.0) -> None:
    """A palm height (through kinematics) and a finger target reach the bus within
    ``timeout`` (repeated: a restarted node's endpoints take DDS discovery time to match)."""
    t0 = time.monotonic()
    k = 0

    def done() -> bool:
        nonlocal k
        k += 1
        stack.height_pub.publish(Float64(data=(0.06, 0.065)[k % 2]))
        stack.targets_pub.publish(joint_state(["finger_2"], [(0.2, 0.25)[k % 2]]))
        written = {g[1] for g in stack.goals(since=t0)}
        return set(PALM_IDS) <= written and 5 in written

    try:
        wait_for(done, timeout, "commands to reach the bus", poll=0.1)
    except TimeoutError:
        written = {g[1] for g in stack.goals(since=t0)}
        out.check(False, f"{what}: palm and finger commands did not reach the bus within "
                  f"{timeout} s (servos written: {sorted(written)})")
    else:
        out.note(f"{what}: commands work {time.monotonic() - t0:.2f} s after asking")
