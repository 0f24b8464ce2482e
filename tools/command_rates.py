"""How the hand keeps up with commands: command -> bus delay and CPU against the command rate.

Starts the fault suite's stack (``hardware_sim`` and the hand's nodes from install/, in
``--layout``), optionally with ``--load N`` busy processes beside it, and sends palm heights
(through the kinematics node) and finger target sets (straight to the driver) at each of
``--rates`` Hz a stream for ``--seconds``; prints, per rate, each node process's CPU [% of a
core] and the delays from each command's publish to its goal (or a newer one of its stream)
on the simulated bus: p50, p90, max, and how many reached it.  Rate 0 is the idle hand.
Nothing passes or fails: a node that takes commands more slowly than they come shows a delay
near its queue depth over the rate.  ``BRICARD_HAND_EXECUTOR`` chooses the nodes' executor.

    .venv/bin/python tools/command_rates.py [--layout composed] [--load 2]
        [--rates 0,50,100,200,300] [--seconds 3]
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

from bricard_hand_driver.stack import LAYOUTS, CpuLoad, prepare_environment  # noqa: E402
from bricard_hand_driver.stack.faults import FaultStack  # noqa: E402
from bricard_hand_driver.stack.faults.fault_stack import PALM_IDS  # noqa: E402
from bricard_hand_driver.stack.faults.streams import CommandStreams  # noqa: E402
from bricard_hand_msgs_py.runtime import executor_choice  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))  # profile_idle, beside this file
from profile_idle import cpu_seconds  # noqa: E402


def percentile(ordered: list[float], q: float) -> float:
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layout", choices=LAYOUTS, default="composed")
    parser.add_argument("--load", type=int, default=0, help="busy processes beside the hand")
    parser.add_argument("--rates", default="0,50,100,200,300",
                        help="comma-separated command rates [Hz a stream]; 0 = idle")
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    try:
        rates = [float(r) for r in args.rates.split(",")]
    except ValueError:
        parser.error(f"--rates {args.rates!r}: comma-separated numbers of Hz")
    if any(r < 0 or r > 2000 for r in rates):
        parser.error(f"--rates {args.rates!r}: each from 0 to 2000 Hz")
    prepare_environment()
    with tempfile.TemporaryDirectory(prefix="command-rates-") as tmp:
        stack = FaultStack(Path(tmp) / args.layout, layout=args.layout)
        stack.start()
        load = CpuLoad(args.load).start()
        try:
            keys = dict(stack.processes())
            print(f"layout {args.layout}, executor {executor_choice()}, load {args.load}; "
                  f"processes {', '.join(keys)}", flush=True)
            time.sleep(2.0)
            for rate in rates:
                measure(stack, keys, rate, args.seconds)
                time.sleep(1.0)
        finally:
            load.stop()
            stack.stop()
    return 0


def measure(stack: FaultStack, keys: dict[str, str], rate: float, seconds: float) -> None:
    """One rate: CPU per process over ``seconds``, then the delays of its commands."""
    cpu0 = {label: cpu_seconds(stack.pid(key)) for label, key in keys.items()}
    t0 = time.monotonic()
    streams = CommandStreams(stack, rate, steps=1000) if rate > 0 else None
    if streams is not None:
        streams.start()
    time.sleep(seconds)
    if streams is not None:
        streams.stop()
    wall = time.monotonic() - t0
    cpu = "  ".join(f"{label} {100 * (cpu_seconds(stack.pid(key)) - cpu0[label]) / wall:3.0f} %"
                    for label, key in keys.items())
    if streams is None:
        print(f"idle          cpu: {cpu}", flush=True)
        return
    time.sleep(1.5)  # the last commands' goals
    delays = sorted(d for d in streams.delays(stack.goals(since=t0 - 0.01), 1.0) if d is not None)
    sent = 2 * len(streams.sent[PALM_IDS[0]])
    if not delays:
        print(f"{rate:5g} Hz x2   cpu: {cpu}  | none of {sent} commands reached the bus")
        return
    print(f"{rate:5g} Hz x2   cpu: {cpu}  | command -> bus p50 {1e3 * percentile(delays, 0.5):5.1f}"
          f" p90 {1e3 * percentile(delays, 0.9):5.1f} max {1e3 * delays[-1]:5.1f} ms, "
          f"{len(delays)} of {sent} reached it", flush=True)


if __name__ == "__main__":
    sys.exit(main())
