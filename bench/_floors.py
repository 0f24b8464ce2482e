"""Floors for the benches: what the same path costs with nothing of the hand in it.

Imported by ``bench/latency.py`` and ``bench/grasp.py`` (this file is not a bench:
``make bench`` skips names starting with ``_``), and run by them as a child process:

- **DDS hop**: a bare rclpy subscriber in its own process (``python bench/_floors.py
  hop ...``) timing Float64 messages that carry their send time, published from the bench's
  process with the same QoS as the hand's commands (:func:`measure_hop`);
- **bus write**: one SYNC WRITE of three goals from :class:`FeetechBus` to the simulator,
  from the call to the simulator's record of the goal (its wire time included), on the same
  simulator the hand then runs on (:func:`measure_bus_write`);
- **bare node CPU**: a bare rclpy node (``python bench/_floors.py publish ...``) publishing
  the topics the hand publishes, at the same rates, with reused messages (:func:`run_bare_node`).

Both child processes spin on the executor the hand's nodes spin on
(``bricard_hand_msgs_py.runtime``: rclpy's EventsExecutor, or what ``BRICARD_HAND_EXECUTOR``
chooses), so that a floor is never slower than the hand for a reason of its executor alone.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
NAMESPACE = "/bricard_hand"


def percentile(values: Sequence[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return math.nan
    return ordered[min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1)))]


def _child(args: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, str(Path(__file__).resolve()), *args],
                            stdout=subprocess.PIPE, text=True, cwd=ROOT, env=dict(os.environ))


def measure_hop(node: Any, count: int = 200, period_s: float = 0.02,
                topic: str = "bench_floor/hop") -> dict[str, float]:
    """p50/p99 [ms] of one publisher -> subscriber hop between two processes (COMMAND QoS)."""
    hops = hop_samples(node, count, period_s, topic)
    return {"p50": statistics.median(hops), "p99": percentile(hops, 99), "n": float(len(hops))}


def hop_samples(node: Any, count: int = 200, period_s: float = 0.02,
                topic: str = "bench_floor/hop") -> list[float]:
    """``count`` publisher -> subscriber hops [ms] between two processes (COMMAND QoS).

    ``node`` is the bench's client node (spun in its own thread); the subscriber is a fresh
    process.  Messages go out at ``period_s``, as the bench's commands do.
    """
    from std_msgs.msg import Float64

    from bricard_hand_driver.stack import on_spin_thread
    from bricard_hand_msgs_py import qos

    sub = _child(["hop", "--topic", topic, "--count", str(count)])
    try:
        assert sub.stdout is not None
        if sub.stdout.readline().strip() != "ready":
            raise RuntimeError("the floor subscriber did not start")
        pub = on_spin_thread(node, lambda: node.create_publisher(Float64, topic, qos.COMMAND))
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() == 0:
            if time.monotonic() > deadline:
                raise RuntimeError("the floor subscriber never matched")
            time.sleep(0.01)
        time.sleep(0.5)  # both sides matched (discovery is two-sided)
        for _ in range(count + 20):  # a few more than counted: none is lost to the tail
            pub.publish(Float64(data=time.monotonic()))
            time.sleep(period_s)
        out, _ = sub.communicate(timeout=60)
        on_spin_thread(node, lambda: node.destroy_publisher(pub))
    finally:
        if sub.poll() is None:
            sub.kill()
    return [float(h) for h in json.loads(out.strip().splitlines()[-1])["hops_ms"]]


def measure_bus_write(servo_port: str, control: str, ids: Sequence[int],
                      count: int = 100) -> dict[str, float]:
    """p50/p99 [ms] from ``sync_write_goals`` to the simulator's record of the goals.

    Torque stays off and every goal is the servo's present position: nothing moves.
    """
    from bricard_hand_driver.feetech import FeetechBus, ServoState
    from bricard_hand_driver.sim.core import send_control

    sent: list[float] = []
    with FeetechBus(servo_port) as bus:
        bus.connect(ids)
        states = bus.sync_read_state(ids)
        goals = {sid: st.position for sid, st in states.items() if isinstance(st, ServoState)}
        send_control(control, {"cmd": "servo_goal_log", "clear": True})
        for _ in range(count):
            sent.append(time.monotonic())
            bus.sync_write_goals(goals)
            time.sleep(0.01)
    time.sleep(0.1)
    log = send_control(control, {"cmd": "servo_goal_log", "since": sent[0]})
    arrived = sorted(t for t, sid, _ in log if int(sid) == ids[0])
    writes = []
    j = 0
    for t0 in sent:
        while j < len(arrived) and arrived[j] < t0:
            j += 1
        if j < len(arrived):
            writes.append(1000 * (arrived[j] - t0))
            j += 1
    return {"p50": statistics.median(writes), "p99": percentile(writes, 99),
            "n": float(len(writes))}


def run_bare_node(seconds: float, joint_rate: float, force_rate: float) -> float:
    """CPU [% of a core] of a bare rclpy node publishing joint_states (six joints) at
    ``joint_rate``, the three finger_N/force at ``force_rate`` and /diagnostics at 1 Hz,
    over ``seconds`` after it has started (its start-up is not counted)."""
    proc = _child(["publish", "--seconds", str(seconds), "--joint-rate", str(joint_rate),
                   "--force-rate", str(force_rate)])
    out, _ = proc.communicate(timeout=seconds + 120)
    return float(json.loads(out.strip().splitlines()[-1])["cpu_pct"])


# -- the child processes -----------------------------------------------------------------------
def _hop_main(args: argparse.Namespace) -> int:
    import rclpy
    from std_msgs.msg import Float64

    from bricard_hand_msgs_py import qos
    from bricard_hand_msgs_py.runtime import executor_choice, make_executor

    rclpy.init()
    node = rclpy.create_node("bench_floor_hop", namespace=NAMESPACE)
    executor = make_executor(executor_choice())
    executor.add_node(node)
    hops: list[float] = []

    def on_msg(msg: Float64) -> None:
        hops.append(1000 * (time.monotonic() - msg.data))

    node.create_subscription(Float64, args.topic, on_msg, qos.COMMAND)
    print("ready", flush=True)
    deadline = time.monotonic() + 120
    while len(hops) < args.count and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
    print(json.dumps({"hops_ms": hops[: args.count]}), flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def _publish_main(args: argparse.Namespace) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    from bricard_hand_msgs_py import names, qos
    from bricard_hand_msgs_py.runtime import executor_choice, make_executor

    rclpy.init()
    node = rclpy.create_node("bench_floor_publisher", namespace=NAMESPACE)
    joints = JointState(name=list(names.SERVO_NAMES), position=[0.0] * 6, velocity=[0.0] * 6,
                        effort=[0.0] * 6)
    forces = [WrenchStamped() for _ in names.FINGER_FORCES]
    diagnostics = DiagnosticArray(status=[DiagnosticStatus(name=f"servo {n}")
                                          for n in names.SERVO_NAMES])
    joint_pub = node.create_publisher(JointState, names.JOINT_STATES, qos.STATE)
    force_pubs = [node.create_publisher(WrenchStamped, t, qos.STATE) for t in names.FINGER_FORCES]
    diag_pub = node.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.DIAGNOSTICS)
    clock = node.get_clock()

    def stamp(header: Any) -> None:
        header.stamp.sec, header.stamp.nanosec = divmod(clock.now().nanoseconds, 1_000_000_000)

    def publish_joints() -> None:
        stamp(joints.header)
        joint_pub.publish(joints)

    def publish_forces() -> None:
        for msg, pub in zip(forces, force_pubs, strict=True):
            stamp(msg.header)
            pub.publish(msg)

    node.create_timer(1.0 / args.joint_rate, publish_joints)
    node.create_timer(1.0 / args.force_rate, publish_forces)
    node.create_timer(1.0, lambda: diag_pub.publish(diagnostics))
    executor = make_executor(executor_choice())
    executor.add_node(node)
    end = time.monotonic() + 2.0  # start-up and discovery, not counted
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
    cpu0, wall0 = time.process_time(), time.monotonic()
    end = wall0 + args.seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
    cpu = 100 * (time.process_time() - cpu0) / (time.monotonic() - wall0)
    print(json.dumps({"cpu_pct": cpu}), flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="what", required=True)
    hop = sub.add_parser("hop", help="the subscriber of the DDS hop floor")
    hop.add_argument("--topic", required=True)
    hop.add_argument("--count", type=int, default=200)
    pub = sub.add_parser("publish", help="the bare node of the CPU floor")
    pub.add_argument("--seconds", type=float, default=10.0)
    pub.add_argument("--joint-rate", type=float, default=200.0)
    pub.add_argument("--force-rate", type=float, default=250.0)
    args = parser.parse_args()
    return _hop_main(args) if args.what == "hop" else _publish_main(args)


if __name__ == "__main__":
    sys.exit(main())
