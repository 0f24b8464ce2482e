"""Where an idle hand spends its CPU: the stack on the simulator, sampled with py-spy.

Starts ``hardware_sim`` and the hand's nodes (``--layout composed``: ``hand_node``;
``separate``: the three executables) from install/, subscribes to joint_states and the three
fingertip forces (what a typical consumer reads), optionally sends ``--commands HZ`` palm
heights and finger target sets a second each (what a teleoperation client sends), waits
``--settle`` seconds, then samples
every node process with ``py-spy record --gil`` (the thread holding the GIL: Python at work)
for ``--seconds`` and prints, per process, its CPU share (from /proc) and where the samples
fell: by thread entry point, and by the innermost frame of the project's code or rclpy.

    .venv/bin/pip install py-spy   # not a dependency of the project
    .venv/bin/python tools/profile_idle.py [--layout composed] [--seconds 10] [--commands 100]

Needs permission to ptrace the nodes (root, or kernel.yama.ptrace_scope = 0).
"""

from __future__ import annotations

import argparse
import collections
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("BRICARD_WS", str(ROOT))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from bricard_hand_driver.stack import (  # noqa: E402
    LAYOUTS,
    isolate_ros_domain,
    ros_client_node,
    start_hand,
    start_sim,
    wait_for,
)
from bricard_hand_msgs_py import names, qos  # noqa: E402

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
OWN = ("bricard_hand_", "rclpy")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def _name(frame: str) -> str:
    """``Class.method (path/file.py:12)`` -> ``Class.method (file.py)``: lines merged."""
    func, _, where = frame.partition(" (")
    return f"{func} ({where.rsplit(':', 1)[0].rsplit('/', 1)[-1]})" if where else func


def send_commands(node: object, rate_hz: float, stop: threading.Event) -> None:
    """Palm heights and finger target sets at ``rate_hz`` each, sweeping their ranges."""
    heights = node.create_publisher(Float64, names.PALM_HEIGHT_CMD, qos.COMMAND)
    targets = node.create_publisher(JointState, names.SERVO_TARGETS, qos.COMMAND)
    msg = JointState(name=list(names.FINGER_SERVOS), position=[0.0] * 3)
    k = 0
    while not stop.wait(1.0 / rate_hz):
        phase = (k % 200) / 200
        heights.publish(Float64(data=0.055 + 0.02 * phase))
        msg.position = [0.5 + 0.5 * phase] * 3
        targets.publish(msg)
        k += 1


Shares = list[tuple[str, float]]


def summarise(raw: Path, top: int) -> tuple[Shares, Shares, Shares]:
    """py-spy raw output (``frame;frame;... count`` lines) -> the shares of each thread's
    entry point (the first project or rclpy frame), of each innermost project/rclpy
    function (with the library call it was in, if any), and of each innermost function of
    the project itself (who asked rclpy for the work)."""
    roots: collections.Counter[str] = collections.Counter()
    leaves: collections.Counter[str] = collections.Counter()
    callers: collections.Counter[str] = collections.Counter()
    total = 0
    for line in raw.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        if not n.isdigit():
            continue
        frames = stack.split(";")
        own = [f for f in frames if any(k in f for k in OWN)]
        root = _name(own[0]) if own else _name(frames[0])
        if root.startswith("run_node") or "spin" in root:
            root = "executor (rclpy spin)"
        roots[root] += int(n)
        key = _name(own[-1]) if own else _name(frames[-1])
        if own and own[-1] != frames[-1]:
            key = f"{key} -> {frames[-1].split(' (')[0]}"
        leaves[key] += int(n)
        project = [f for f in frames if OWN[0] in f]
        callers[_name(project[-1]) if project else "rclpy executor (no project frame)"] += int(n)
        total += int(n)
    if not total:
        return [], [], []
    return tuple([(k, v / total) for k, v in counter.most_common(top)]  # type: ignore[return-value]
                 for counter in (roots, leaves, callers))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layout", choices=LAYOUTS, default="composed")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--settle", type=float, default=3.0)
    parser.add_argument("--rate", type=int, default=200, help="py-spy samples per second")
    parser.add_argument("--top", type=int, default=15)
    parser.add_argument("--commands", type=float, default=0.0, metavar="HZ",
                        help="palm heights and finger target sets sent per second (0: none)")
    args = parser.parse_args()
    pyspy = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    if not Path(pyspy).exists():
        sys.exit("py-spy not found: .venv/bin/pip install py-spy")
    isolate_ros_domain()
    with tempfile.TemporaryDirectory(prefix="profile-idle-") as tmp_name:
        tmp = Path(tmp_name)
        sim, ports = start_sim(tmp)
        procs = start_hand(tmp, ports, args.layout)
        try:
            with ros_client_node("profile_idle") as node:
                seen = []
                node.create_subscription(JointState, names.JOINT_STATES,
                                         lambda _m: seen.append(1), qos.STATE)
                for topic in names.FINGER_FORCES:
                    node.create_subscription(WrenchStamped, topic, lambda _m: None, qos.STATE)
                wait_for(lambda: len(seen) > 10, 30, "joint_states")
                stop = threading.Event()
                if args.commands > 0:
                    threading.Thread(target=send_commands, args=(node, args.commands, stop),
                                     daemon=True).start()
                time.sleep(args.settle)
                spies = []
                cpu0 = {}
                for p in procs:
                    out = tmp / f"{p.cmd[0].rsplit('/', 1)[-1]}.raw"
                    cpu0[p] = cpu_seconds(p.popen.pid)
                    spies.append((p, out, subprocess.Popen(
                        [pyspy, "record", "--pid", str(p.popen.pid), "--duration",
                         str(int(args.seconds)), "--rate", str(args.rate), "--format", "raw",
                         "--output", str(out), "--nonblocking", "--gil"],
                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)))
                wall0 = time.monotonic()
                for _, _, spy in spies:
                    spy.wait(timeout=args.seconds + 60)
                wall = time.monotonic() - wall0
                cpu = {p: 100 * (cpu_seconds(p.popen.pid) - cpu0[p]) / wall for p in procs}
                stop.set()
        finally:
            for proc in (*reversed(procs), sim):
                proc.stop()
        load = os.getloadavg()
        commands = f", {args.commands:g} commands/s a stream" if args.commands else ""
        print(f"layout {args.layout}{commands}, load average "
              f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
        for p, out, spy in spies:
            name = p.cmd[0].rsplit("/", 1)[-1]
            print(f"\n{name}: {cpu[p]:.1f} % of a core over {wall:.1f} s "
                  "(py-spy samples without pausing it)")
            if not out.exists():
                err = spy.stderr.read().decode() if spy.stderr else ""
                print(f"  no samples: {err.strip()[-300:]}")
                continue
            roots, leaves, callers = summarise(out, args.top)
            print("  by thread (entry point):")
            for key, share in roots:
                print(f"    {100 * share:5.1f} %  {key}")
            print("  by function (innermost project or rclpy frame):")
            for key, share in leaves:
                print(f"    {100 * share:5.1f} %  {key}")
            print("  by project function (innermost frame of the hand's own code):")
            for key, share in callers:
                print(f"    {100 * share:5.1f} %  {key}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
