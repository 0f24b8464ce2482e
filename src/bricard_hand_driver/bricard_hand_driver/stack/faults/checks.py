"""Checks the scenarios share: rates, fresh data after a fault, stale windows, forces, memory.

Every window is judged by header stamp (when the node published), never by arrival, once the
client has caught up with it (``Series.caught_up``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence
from typing import Any

from .fault_stack import (
    ALL_NAMES,
    FINGER_IDS,
    PALM_IDS,
    FaultStack,
    Joints,
)
from .scenario import (
    Outcome,
    note_miss,
)

# -- checks shared by scenarios ------------------------------------------------------------------
#: The lowest joint_states rate a rate check accepts, whatever the rate before the fault:
#: publishing goes on (a load average of 40 left the driver 16 to 27 Hz of its 200 Hz).
MIN_RATE_HZ = 5.0


def rate(items: Sequence[Any], since: float, until: float) -> float:
    return len(items) / max(until - since, 1e-9)


def check_rate(stack: FaultStack, out: Outcome, since: float, until: float, baseline: float,
               what: str, servos: frozenset[str] = ALL_NAMES) -> None:
    """joint_states carrying ``servos`` were published between ``since`` and ``until`` (by
    header stamp, so a late client does not count against the driver): at least 30 % of the
    rate they had just before the fault (``baseline``, on the same shared machine, whose load
    moves the rate by a factor of two) and at least ``MIN_RATE_HZ``."""
    stack.joints.caught_up(until)  # what was published just before ``until`` may be on its way
    items = [j for j in stack.joints.published(since, until) if set(j.names) >= servos]
    r = rate(items, since, until)
    out.check(r >= max(0.3 * baseline, MIN_RATE_HZ),
              f"joint_states at {r:.0f} Hz {what} (before the "
              f"fault: {baseline:.0f} Hz; bus reads {bus_rate(stack, since, until):.0f} Hz)")


def joint_rate(stack: FaultStack, window: float = 1.0) -> float:
    """The current rate of complete joint_states [Hz] by header stamp (the baseline for
    check_rate), over the last ``window``."""
    until = time.monotonic()
    stack.joints.caught_up(until)
    items = [j for j in stack.joints.published(until - window, until)
             if set(j.names) >= ALL_NAMES]
    return rate(items, until - window, until)


def bus_rate(stack: FaultStack, since: float, until: float, sid: int = FINGER_IDS[-1]) -> float:
    """How often servo ``sid`` answered a read between ``since`` and ``until`` [Hz] (the
    simulator's reply log: the driver's bus cycle, whatever this client received)."""
    replies = [r for r in stack.position_replies(since=since) if r[1] == sid and r[0] <= until]
    return rate(replies, since, until)


def check_first_goals_reread(stack: FaultStack, out: Outcome, since: float, what: str,
                             ids: Iterable[int] = PALM_IDS + FINGER_IDS) -> None:
    """After ``since`` the first goal each servo receives equals the position it last
    reported before that goal (and some position was reported after ``since``)."""
    goals = stack.goals(since=since)
    replies = stack.position_replies(since=since)
    for sid in ids:
        first = next((g for g in goals if g[1] == sid), None)
        if not out.check(first is not None, f"{what}: no goal was written to servo {sid}"):
            continue
        assert first is not None
        before = [r for r in replies if r[1] == sid and r[0] <= first[0]]
        if not out.check(bool(before), f"{what}: servo {sid} got goal {first[2]} before its "
                         "position was re-read"):
            continue
        out.check(before[-1][2] == first[2],
                  f"{what}: servo {sid}: first goal {first[2]} ticks != re-read position "
                  f"{before[-1][2]} ticks")



def check_nothing_published(out: Outcome, items: Sequence[Any], what: str,
                            since: float | None = None) -> None:
    """``items`` (messages published in a window where the data was stale) must be empty."""
    if items and since is not None:
        first = min(x[2] if isinstance(x, tuple) else x.pub for x in items)
        what += f" (the first {first - since:+.3f} s into the window)"
    out.check(not items, f"{len(items)} {what} published while the data was stale")


def first_force_after(stack: FaultStack, since: float, timeout: float) -> float | None:
    """Seconds from ``since`` until every finger's force was published again (header stamps:
    when the driver published, not when this client, on the same loaded machine, got it)."""
    if not stack.wait_published(lambda: all(f.published(since) for f in stack.forces), since,
                                timeout):
        _missed(stack, since, [("finger_1/force", stack.forces[0]),
                               ("finger_2/force", stack.forces[1]),
                               ("finger_3/force", stack.forces[2])], "sensor link")
        return None
    return max(f.published(since)[0][2] for f in stack.forces) - since


def first_joints_after(stack: FaultStack, since: float, timeout: float) -> float | None:
    """Seconds from ``since`` until joint_states carried all six servos again (published)."""

    def complete() -> Joints | None:
        return next((j for j in stack.joints.published(since) if set(j.names) >= ALL_NAMES),
                    None)

    j = stack.wait_published(complete, since, timeout)
    if j is None:
        _missed(stack, since, [("joint_states", stack.joints)], "servo bus")
        return None
    _before_recovery(stack, since, j.pub)
    return j.pub - since


def _before_recovery(stack: FaultStack, since: float, until: float) -> None:
    """Describe, for the text of a recovery slower than its limit (:meth:`Outcome.recovered`),
    what was published before the complete joint_states: incomplete ones (a servo missing)
    or none at all (the driver not reconnected, or not publishing), and the servo bus's
    status then."""
    partial = [j for j in stack.joints.published(since, until) if not set(j.names) >= ALL_NAMES]
    parts = [f"{len(partial)} joint_states before it"]
    if partial:
        missing = sorted(ALL_NAMES - set(partial[-1].names))
        parts.append(f"the last at {partial[-1].pub - since:+.3f} s without {', '.join(missing)}")
    diags = [d for d in stack.diag.published(since, until) if d.name.endswith("servo bus")]
    parts += [f"servo bus at {d.pub - since:+.3f} s: '{d.message}'" for d in diags[-3:]]
    note_miss(" (" + "; ".join(parts) + ")")


def _missed(stack: FaultStack, since: float, series: Sequence[tuple[str, Any]],
            diag: str) -> None:
    """Describe, for the failure text, what the client had when data did not come back."""
    parts = []
    for name, ser in series:
        last = ser.last()
        if last is None:
            parts.append(f"{name}: nothing ever")
            continue
        pub, t = (last[2], last[0]) if isinstance(last, tuple) else (last.pub, last.t)
        parts.append(f"{name}: last stamped {pub - since:+.3f} s, received {t - since:+.3f} s")
    d = stack.diag_latest(diag)
    if d is not None:
        parts.append(f"{diag} at {d.pub - since:+.3f} s: '{d.message}' {d.values}")
    note_miss(" (" + "; ".join(parts) + ")")


def force_band(stack: FaultStack, since: float, until: float) -> list[tuple[float, float]]:
    """Each finger's (min, max) published force with a header stamp in [since, until]."""
    bands = []
    for series in stack.forces:
        series.caught_up(until)
        values = [v for _, v, _ in series.published(since, until)]
        bands.append((min(values), max(values)) if values else (math.nan, math.nan))
    return bands


def settle_forces(stack: FaultStack, forces: Sequence[float], out: Outcome,
                  tolerance: float = 0.15) -> list[tuple[float, float]]:
    """Set the simulated fingertip forces, let the filter settle, return the published band.

    Checks that the published forces match the simulated ones within ``tolerance`` (relative,
    at least 0.05 N): the shipped calibration is the simulated sensors' own.
    """
    stack.control("sensor_set_forces", forces=list(forces))
    time.sleep(0.5)
    t0 = time.monotonic()
    time.sleep(1.0)
    bands = force_band(stack, t0, time.monotonic())
    for i, ((lo, hi), true) in enumerate(zip(bands, forces, strict=True)):
        tol = max(0.05, tolerance * true)
        out.check(abs(lo - true) <= tol and abs(hi - true) <= tol,
                  f"finger_{i + 1}: published {lo:.3f}..{hi:.3f} N for a true {true} N")
    return bands



def memory_by_process(stack: FaultStack) -> dict[str, float]:
    """RSS of each node process [MiB] by its label (composed: hand_node, once)."""
    return {label: stack.rss_mb(k) for label, k in stack.processes().items() if stack.alive(k)}


def check_memory(stack: FaultStack, out: Outcome, before: dict[str, float],
                  limit_mb: float) -> None:
    after = memory_by_process(stack)
    for key, mb in before.items():
        grew = after.get(key, math.nan) - mb
        out.check(grew <= limit_mb, f"{key} grew by {grew:.1f} MiB (limit {limit_mb} MiB)")
    out.note("RSS " + ", ".join(f"{k} {before[k]:.0f}->{after.get(k, math.nan):.0f} MiB"
                                for k in before))
