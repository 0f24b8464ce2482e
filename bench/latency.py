"""Command -> bus latency, bus cycle rate and node CPU on the simulated hand, each against
its floor measured in the same run.

Starts hardware_sim and the hand's nodes from install/ (as ros2 run would), once per layout
(``--layouts composed,separate``: ``hand_node``, the three nodes in one process, and the
three executables; the grasp controller idles in both), and per layout measures:

- **command -> bus**: palm/height_cmd published alternately between two heights, each timed
  from the publish call to the SYNC WRITE carrying it arriving at the simulator (which stamps
  the bytes on the same monotonic clock);
- its **floor**: the DDS hops on that path (one in ``hand_node``, where the kinematics node
  hands its targets straight to the driver; two between three processes), each a bare rclpy
  publisher -> subscriber hop between two processes with the same QoS, measured while the
  hand runs, in ``--rounds`` rounds that alternate with the rounds of commands (so that a
  moment of a busy host falls on both alike), plus one SYNC WRITE of three goals into the
  same simulator, measured before the hand starts; ``cmd_to_bus_ratio_p50/p99`` = latency /
  floor at that percentile;
- the bus cycle rate, counted from joint_states;
- **CPU**: per node process from /proc while the commands stream, and while the hand idles
  (``--idle-seconds``, no command, this process subscribed to joint_states and the three
  fingertip forces), against a bare rclpy node publishing those topics at the same rates
  (``cpu_ratio``).

    .venv/bin/python bench/latency.py [--commands 300] [--layouts composed,separate]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from bricard_hand_driver.driver_node import DRIVER_PARAMS
from bricard_hand_driver.sim.core import send_control
from bricard_hand_driver.stack import (
    LAYOUTS,
    layouts_arg,
    prepare_environment,
    ros_client_node,
    start_hand,
    start_sim,
    wait_for,
)
from bricard_hand_msgs_py import names, qos

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _floors, beside this file
from _floors import hop_samples, measure_bus_write, percentile, run_bare_node  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


#: DDS hops between palm/height_cmd and the driver's goal write, per layout.
HOPS = {"composed": 1, "separate": 2}
FORCE_RATE = next(p.default for p in DRIVER_PARAMS if p.name == "force_rate")
CYCLE_RATE = next(p.default for p in DRIVER_PARAMS if p.name == "cycle_rate")


def measure(layout: str, args: argparse.Namespace) -> dict[str, Any]:
    """One layout's stack on a fresh simulator: latencies [ms], floors, cycle rate, CPU."""
    heights = (0.05, 0.06)
    with tempfile.TemporaryDirectory(prefix=f"bench-latency-{layout}-") as tmp_name:
        tmp = Path(tmp_name)
        sim, ports = start_sim(tmp)
        bus_write = measure_bus_write(ports["servo_port"], ports["control"], (1, 2, 3))
        procs = start_hand(tmp, ports, layout)
        try:
            with ros_client_node("bench_latency") as node:
                stamps: list[float] = []
                node.create_subscription(
                    JointState, names.JOINT_STATES, lambda _m: stamps.append(time.monotonic()),
                    qos.STATE,
                )
                pub = node.create_publisher(Float64, names.PALM_HEIGHT_CMD, qos.COMMAND)
                wait_for(lambda: len(stamps) > 10, 30, "joint_states")
                wait_for(lambda: pub.get_subscription_count() > 0, 10, "kinematics node")
                hops: list[float] = []
                sent: list[float] = []
                cpu = {_name(p): 0.0 for p in procs}  # CPU seconds, then % over the rounds
                wall = 0.0
                n_cycles = 0
                for r in range(args.rounds):  # floor and figure alternate, same conditions
                    hops += hop_samples(node, count=share(args.hops, args.rounds, r))
                    time.sleep(0.5)
                    cpu0 = {p: cpu_seconds(p.popen.pid) for p in procs}
                    wall0 = time.monotonic()
                    n_stamps0 = len(stamps)
                    for _ in range(share(args.commands, args.rounds, r)):
                        sent.append(time.monotonic())
                        pub.publish(Float64(data=heights[len(sent) % 2]))
                        time.sleep(args.period)
                    time.sleep(0.5)
                    wall += time.monotonic() - wall0
                    n_cycles += len(stamps) - n_stamps0
                    for p, c in cpu0.items():
                        cpu[_name(p)] += cpu_seconds(p.popen.pid) - c
                hop = {"p50": statistics.median(hops), "p99": percentile(hops, 99),
                       "n": float(len(hops))}
                cycle_hz = n_cycles / wall
                cpu = {k: 100 * v / wall for k, v in cpu.items()}
                log = send_control(ports["control"], {"cmd": "servo_goal_log", "since": sent[0]})
                subscribe_consumer(node, joints=False)
                time.sleep(1.0)  # the last palm move settles, the new subscriptions match
                idle0 = {p: cpu_seconds(p.popen.pid) for p in procs}
                wall0 = time.monotonic()
                time.sleep(args.idle_seconds)
                wall = time.monotonic() - wall0
                idle = {_name(p): 100 * (cpu_seconds(p.popen.pid) - c) / wall
                        for p, c in idle0.items()}
        finally:
            for proc in (*reversed(procs), sim):
                proc.stop()
    with ros_client_node("bench_latency_floor") as node:  # the same reader as for the hand
        subscribe_consumer(node)
        floor_cpu = run_bare_node(args.idle_seconds, CYCLE_RATE, FORCE_RATE)
    writes = sorted(t for t, sid, _ in log if int(sid) == 1)
    latencies = []
    j = 0
    for t0 in sent:
        while j < len(writes) and writes[j] < t0:
            j += 1
        if j < len(writes):
            latencies.append((writes[j] - t0) * 1000)
    hops = HOPS[layout]
    floor = {q: hops * hop[q] + bus_write[q] for q in ("p50", "p99")}
    return {"layout": layout, "sent": len(sent), "latencies": latencies, "cycle_hz": cycle_hz,
            "cpu": cpu, "idle_cpu": idle, "floor_cpu": floor_cpu, "hop": hop,
            "bus_write": bus_write, "hops": hops, "floor": floor}


def share(total: int, rounds: int, r: int) -> int:
    """Round ``r``'s part of ``total`` items split over ``rounds`` (the first ones take the
    remainder)."""
    return total // rounds + (1 if r < total % rounds else 0)


def subscribe_consumer(node: Any, joints: bool = True) -> None:
    """What a typical consumer reads, for the idle CPU windows: joint_states and the forces."""
    if joints:
        node.create_subscription(JointState, names.JOINT_STATES, lambda _m: None, qos.STATE)
    for topic in names.FINGER_FORCES:
        node.create_subscription(WrenchStamped, topic, lambda _m: None, qos.STATE)


def _name(proc: Any) -> str:
    return proc.cmd[0].rsplit("/", 1)[-1]


def report(r: dict[str, Any]) -> str:
    """Print one layout's figures; returns its key=value line."""
    lat = r["latencies"]
    p50, p99 = statistics.median(lat), percentile(lat, 99)
    cpu, idle = r["cpu"], r["idle_cpu"]
    floor, hop, write = r["floor"], r["hop"], r["bus_write"]
    ratio50, ratio99 = p50 / floor["p50"], p99 / floor["p99"]
    idle_total = sum(idle.values())
    cpu_ratio = idle_total / r["floor_cpu"]
    lay = r["layout"]
    print(f"[{lay}] commands sent {r['sent']}, reached the bus {len(lat)} "
          f"(lost {r['sent'] - len(lat)})")
    print(f"[{lay}] command -> bus latency: p50 {p50:.2f} ms, p99 {p99:.2f} ms, "
          f"max {max(lat):.2f} ms")
    print(f"[{lay}] floor: {r['hops']} DDS hop(s) (bare rclpy, two processes: p50 "
          f"{hop['p50']:.2f} ms, p99 {hop['p99']:.2f} ms) + one SYNC WRITE (p50 "
          f"{write['p50']:.2f} ms, p99 {write['p99']:.2f} ms) = p50 {floor['p50']:.2f} ms, "
          f"p99 {floor['p99']:.2f} ms; ratio p50 {ratio50:.2f}, p99 {ratio99:.2f}")
    print(f"[{lay}] bus cycle: {r['cycle_hz']:.1f} Hz measured against {CYCLE_RATE:.0f} Hz "
          f"configured ({100 * r['cycle_hz'] / CYCLE_RATE:.1f} %)")
    print(f"[{lay}] CPU while commanded: " + ", ".join(f"{k} {v:.1f} %" for k, v in cpu.items())
          + f" of one core (total {sum(cpu.values()):.1f} %)")
    print(f"[{lay}] CPU idle: " + ", ".join(f"{k} {v:.1f} %" for k, v in idle.items())
          + f" (total {idle_total:.1f} %) against a bare rclpy node publishing joint_states at "
          f"{CYCLE_RATE:.0f} Hz and three wrenches at {FORCE_RATE:.0f} Hz: "
          f"{r['floor_cpu']:.1f} %; ratio {cpu_ratio:.2f}")
    per_node = " ".join(f"{k.removesuffix('_node')}_cpu_pct={v:.1f}" for k, v in cpu.items())
    return (f"cmd_to_bus_ms_p50={p50:.3f} cmd_to_bus_ms_p99={p99:.3f} "
            f"floor_ms_p50={floor['p50']:.3f} floor_ms_p99={floor['p99']:.3f} "
            f"cmd_to_bus_ratio_p50={ratio50:.2f} cmd_to_bus_ratio_p99={ratio99:.2f} "
            f"cycle_hz={r['cycle_hz']:.1f} {per_node} cpu_pct_total={sum(cpu.values()):.1f} "
            f"idle_cpu_pct={idle_total:.1f} floor_cpu_pct={r['floor_cpu']:.1f} "
            f"cpu_ratio={cpu_ratio:.2f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--commands", type=int, default=300)
    parser.add_argument("--period", type=float, default=0.02, help="seconds between commands")
    parser.add_argument("--hops", type=int, default=200, help="messages timed for the DDS floor")
    parser.add_argument("--rounds", type=int, default=4,
                        help="alternating rounds of floor hops and commands")
    parser.add_argument("--idle-seconds", type=float, default=10.0,
                        help="CPU window of the idle hand (and of the bare node)")
    parser.add_argument("--layouts", type=layouts_arg, default="composed,separate",
                        help=f"comma-separated, one after the other: {', '.join(LAYOUTS)}; "
                        "the last line is the first one's")
    args = parser.parse_args()
    if not 1 <= args.rounds <= min(args.hops, args.commands):
        parser.error(f"--rounds {args.rounds}: from 1 to the fewer of --hops and --commands")
    prepare_environment(ROOT)  # before any node starts: the DDS set-up, a domain
    results = [measure(layout, args) for layout in args.layouts]
    lines = [report(r) for r in results]
    if len(results) == 2:
        a, b = (r["latencies"] for r in results)
        print(f"ratio {results[0]['layout']}/{results[1]['layout']}: "
              f"p50 {statistics.median(a) / statistics.median(b):.2f}, "
              f"p99 {percentile(a, 99) / percentile(b, 99):.2f}, CPU total "
              f"{sum(results[0]['cpu'].values()) / sum(results[1]['cpu'].values()):.2f}, idle "
              f"{sum(results[0]['idle_cpu'].values()) / sum(results[1]['idle_cpu'].values()):.2f}")
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    for r, line in zip(results[1:], lines[1:], strict=True):
        print(f"bench latency [{r['layout']}]: {line}")
    print(f"bench latency: {lines[0]} layout={results[0]['layout']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
