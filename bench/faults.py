"""Fault injection on the simulated hand: which faults the whole stack survives, and how fast.

Starts hardware_sim (servo EEPROM limits = the configured limits), the driver, the kinematics
node and (when installed) the grasp controller from install/, runs every scenario of
``test/faults/scenarios.py`` (the same code the tests run) and prints one row per fault:
survived, recovery time, commands lost, limit violations; failed checks and notes follow.
The last line is::

    bench faults: scenarios=N survived=N limit_violations=0 max_recovery_s=...

``--quick`` uses the short durations of ``make test`` (10 s of corruption instead of 60 s, a
5 s flood instead of 30 s, 10^3 malformed messages instead of 10^4).  Recovery times of
restarted nodes include the process start-up.  Exits 1 if a fault was not survived.

    .venv/bin/python bench/faults.py [--quick] [--only servo_replug,flood] [--verbose]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("BRICARD_WS", str(ROOT))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
sys.path.insert(0, str(ROOT / "test"))

from faults.scenarios import (  # noqa: E402
    FULL,
    QUICK,
    docs_table,
    run_scenario,
    selected,
    summary,
    table,
)
from faults.stackctl import FaultStack, sigterm_as_interrupt  # noqa: E402

from bricard_hand_driver.stack import isolate_ros_domain  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the short durations of make test")
    parser.add_argument("--only", default="", help="comma-separated scenario keys")
    parser.add_argument("--verbose", action="store_true", help="print every scenario's notes")
    parser.add_argument("--keep", action="store_true", help="keep the node logs (path printed)")
    parser.add_argument("--docs", action="store_true",
                        help="print the scenario table for docs/faults.md and exit")
    args = parser.parse_args()
    isolate_ros_domain()  # before any node starts
    if args.docs:
        print(docs_table())
        return 0
    durations = QUICK if args.quick else FULL
    chosen = selected(quick=args.quick)
    if args.only:
        keys = {k.strip() for k in args.only.split(",") if k.strip()}
        chosen = [s for s in selected(quick=False) if s.key in keys]
        unknown = keys - {s.key for s in chosen}
        if unknown:
            print(f"unknown scenarios: {sorted(unknown)}", file=sys.stderr)
            return 2
    tmp = None if args.keep else tempfile.TemporaryDirectory(prefix="bench-faults-")
    base = Path(tmp.name if tmp else tempfile.mkdtemp(prefix="bench-faults-"))
    stack = FaultStack(base)
    t0 = time.monotonic()
    outcomes = []
    with sigterm_as_interrupt():  # a terminated bench still stops its nodes
        try:
            stack.start()
            print(f"== {len(chosen)} scenarios, {durations.name} durations, stack up in "
                  f"{time.monotonic() - t0:.1f} s", flush=True)
            for sc in chosen:
                out = run_scenario(stack, sc, durations)
                outcomes.append(out)
                verdict = f"skipped: {out.skipped}" if out.skipped else (
                    "survived" if out.survived else "NOT SURVIVED")
                print(f"-- {sc.key}: {verdict} ({out.elapsed_s:.1f} s)", flush=True)
                for line in out.failures:
                    print(f"     FAIL {line}", flush=True)
                if args.verbose or out.failures:
                    for line in out.notes:
                        print(f"     note {line}", flush=True)
        finally:
            stack.stop()
            if tmp is None:
                print(f"logs kept in {base}")
            else:
                tmp.cleanup()
    print()
    print(table(outcomes))
    print(f"total {time.monotonic() - t0:.0f} s")
    print(summary(outcomes))
    ran = [o for o in outcomes if not o.skipped]
    return 0 if all(o.survived for o in ran) else 1


if __name__ == "__main__":
    sys.exit(main())
