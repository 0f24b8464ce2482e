"""What a fault scenario is and how one is run: durations, outcomes, the registry, the report.

:func:`scenario` registers a :class:`Scenario` (the families' modules use it as a
decorator); :func:`run_scenario` runs one with the checks every scenario shares; ``table``,
``docs_table`` and ``summary`` print the bench's table, the docs' table and its last line.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from .fault_stack import (
    FaultStack,
)

RECONNECT_LIMIT_S = 1.0  # the bar: reconnect within 1 s of the port reappearing
#: Edges of a "nothing may be published" window: messages are stamped when the driver's cycle
#: starts reading, up to a few ms before the read itself, so a window ends this much before
#: the fault's removal (and starts this much after its onset, for what was already read).
EDGE_S = 0.05


# -- durations ----------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Durations:
    """How long and how much: the quick subset (make test) or the full soak."""

    name: str
    corruption_s: float
    flood_s: float
    flood_hz: float
    malformed_n: int
    outages_s: tuple[float, ...]  # servo/sensor port unplug lengths, one replug each
    combined_s: float
    memory_limit_mb: float  # allowed RSS growth of a node over a flood
    #: the longest a new command may take to reach the bus once a fault is cleared [s]:
    #: generous in the tests (a pass/fail test must not hang on a timing a loaded machine
    #: misses), the bar of 100 ms in bench/faults.py, which measures it
    command_limit_s: float = 2.0
    #: how long a stop may take in the middle of a 1 kHz command flood [s], and the share of
    #: its rate before the flood that the bus cycle keeps during it: generous in the tests
    #: (a loaded host starves the driver and the suite alike), the bars in bench/faults.py
    flood_stop_limit_s: float = 3.0
    flood_bus_fraction: float = 0.0


QUICK = Durations("quick", corruption_s=10.0, flood_s=5.0, flood_hz=1000.0, malformed_n=1000,
                  outages_s=(0.6,), combined_s=6.0, memory_limit_mb=20.0)
FULL = Durations("full", corruption_s=60.0, flood_s=30.0, flood_hz=1000.0, malformed_n=10_000,
                 outages_s=(0.05, 0.6, 2.0), combined_s=60.0, memory_limit_mb=20.0,
                 flood_stop_limit_s=0.5, flood_bus_fraction=0.3)


# -- outcomes -----------------------------------------------------------------------------------
@dataclass
class Outcome:
    key: str
    fault: str
    survived: bool = False
    recovery_s: float | None = None
    commands_lost: int = 0
    limit_violations: int = 0
    failures: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    skipped: str | None = None
    elapsed_s: float = 0.0
    #: the slowest fresh command after the faults cleared, to the bus [s] (None: not measured)
    command_delay_s: float | None = None

    def check(self, ok: bool, message: str) -> bool:
        """Record ``message`` as a failure unless ``ok``; returns ``ok``."""
        if not ok:
            self.failures.append(message)
        return ok

    def recovered(self, seconds: float | None, limit: float | None = None, what: str = "") -> None:
        """Keep the worst recovery time; fail when it exceeds ``limit``."""
        context = take_miss()  # what the wait saw (a slow recovery's, or a miss's)
        if seconds is None:
            self.failures.append(f"{what}: never recovered{context}")
            return
        self.recovery_s = seconds if self.recovery_s is None else max(self.recovery_s, seconds)
        if limit is not None:
            self.check(seconds <= limit,
                       f"{what}: recovery took {seconds:.3f} s > {limit} s{context}")

    def note(self, text: str) -> None:
        self.notes.append(text)

    def report(self) -> str:
        lines = [f"{self.key}: {self.fault}"]
        lines += [f"  FAIL {f}" for f in self.failures]
        lines += [f"  note {n}" for n in self.notes]
        return "\n".join(lines)


Run = Callable[[FaultStack, Durations, Outcome], None]
#: What first_force_after / first_joints_after saw when they gave up (for the failure text).
_last_miss = [""]


def note_miss(text: str) -> None:
    """Keep what a wait for fresh data saw when it gave up, for the next failure text."""
    _last_miss[0] = text


def take_miss() -> str:
    text, _last_miss[0] = _last_miss[0], ""
    return text


@dataclass(frozen=True)
class Scenario:
    key: str
    fault: str  # the table's first column
    must: str  # what the stack must do, and how it is checked
    run: Run
    quick: bool = True  # part of the quick subset (make test)
    grasp: bool = False  # needs grasp_controller and the object world
    kills: tuple[str, ...] = ()  # nodes the scenario kills (and restarts) on purpose
    composed: str = ""  # why it does not apply to the composed layout (empty: it runs there)


SCENARIOS: list[Scenario] = []
#: A scenario that kills one node alone cannot run on hand_node, where the nodes share a
#: process; killing the driver there is killing hand_node, which the driver scenarios adapt to.
ADAPTED_KILLS = ("driver",)


def scenario(key: str, fault: str, must: str, *, quick: bool = True, grasp: bool = False,
             kills: tuple[str, ...] = (), composed: str = "") -> Callable[[Run], Run]:
    if kills and set(kills) - set(ADAPTED_KILLS) and not composed:
        raise ValueError(f"scenario {key} kills {kills} alone: say why it is skipped on the "
                         "composed layout (composed=...)")

    def register(fn: Run) -> Run:
        SCENARIOS.append(Scenario(key, fault, " ".join(must.split()), fn, quick, grasp, kills,
                                  " ".join(composed.split())))
        return fn

    return register



# -- running -------------------------------------------------------------------------------------
def run_scenario(stack: FaultStack, sc: Scenario, d: Durations) -> Outcome:
    """Run one scenario with the shared checks; the stack is restarted first if it is broken."""
    out = Outcome(sc.key, sc.fault)
    if stack.composed and sc.composed:
        out.skipped = f"composed layout: {sc.composed}"
        return out
    if stack.broken:
        stack.restart()
    elif stack.problems():
        stack.recover()
    t0 = time.monotonic()
    v0 = stack.violations()["count"]
    offsets = stack.log_offsets()
    try:
        sc.run(stack, d, out)
    except Exception:  # noqa: BLE001 - a scenario that raises is a failed scenario
        out.failures.append("scenario raised:\n" + traceback.format_exc(limit=6))
    finally:
        stack.clear_faults()
    if out.skipped:
        return out
    for key in sc.kills:
        if not stack.alive(key):
            out.failures.append(f"{stack.label(key)} was not restarted")
            stack.start_node(key)
    try:
        stack.wait_ready(8.0)
    except TimeoutError:
        out.failures.append("not back to normal 8 s after the fault: "
                            + "; ".join(stack.problems()))
        stack.broken = True
    logs = stack.new_log_text(offsets)
    for key, text in logs.items():
        for marker in ("Traceback", "bus cycle failed", "Exception in"):
            if marker in text:
                line = next(ln for ln in text.splitlines() if marker in ln)
                out.failures.append(f"{key} logged {marker!r}: {line.strip()[:200]}")
    violations = stack.violations()
    out.limit_violations = violations["count"] - v0
    out.check(out.limit_violations == 0,
              f"{out.limit_violations} goals outside the configured limits reached the servos: "
              f"{violations['recent'][-3:]}")
    out.elapsed_s = time.monotonic() - t0
    out.survived = not out.failures
    return out


def selected(quick: bool) -> list[Scenario]:
    return [s for s in SCENARIOS if s.quick or not quick]


def table(outcomes: Sequence[Outcome]) -> str:
    """The bench's table: fault, survived, recovery time, commands lost, limit violations."""
    rows = [("fault", "survived", "recovery [s]", "commands lost", "limit violations")]
    skipped = []
    for o in outcomes:
        if o.skipped:
            skipped.append(f"  skipped {o.key}: {o.skipped}")
            rows.append((o.fault, "skipped", "-", "-", "-"))
            continue
        rows.append((o.fault, "yes" if o.survived else "NO",
                     "-" if o.recovery_s is None else f"{o.recovery_s:.3f}",
                     str(o.commands_lost), str(o.limit_violations)))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    widths[0] = min(widths[0], 70)
    lines = []
    for k, row in enumerate(rows):
        cells = [row[0][:70].ljust(widths[0])] + [c.rjust(w) for c, w in
                                                   zip(row[1:], widths[1:], strict=True)]
        lines.append("  ".join(cells))
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines + skipped)


def docs_table() -> str:
    """The markdown table of docs/faults.md: every scenario, what it must do, when it runs."""
    lines = ["| key | fault | what the stack must do (and how it is checked) | runs in |",
             "|---|---|---|---|"]
    for s in SCENARIOS:
        where = "quick + soak" if s.quick else "soak"
        if s.grasp:
            where += " (grasp)"
        if s.composed:
            where += ", separate layout only"
        lines.append(f"| `{s.key}` | {s.fault} | {s.must} | {where} |")
    return "\n".join(lines)


def summary(outcomes: Sequence[Outcome], load: int = 0) -> str:
    """The bench's last line; ``load`` is the number of busy processes beside the run."""
    ran = [o for o in outcomes if not o.skipped]
    recoveries = [o.recovery_s for o in ran if o.recovery_s is not None]
    return (f"bench faults: scenarios={len(ran)} survived={sum(o.survived for o in ran)} "
            f"limit_violations={sum(o.limit_violations for o in ran)} "
            f"max_recovery_s={max(recoveries, default=0.0):.3f} load={load}")


__all__ = ["FULL", "QUICK", "SCENARIOS", "Durations", "Outcome", "Scenario", "run_scenario",
           "selected", "summary", "table"]
