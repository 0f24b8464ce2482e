"""Command -> bus latency, bus cycle rate and node CPU on the simulated hand.

Starts hardware_sim, the driver and the kinematics node from install/ (as ros2 run would),
publishes palm/height_cmd alternately between two heights, and times each command from the
publish call to the SYNC WRITE carrying it arriving at the simulator (the simulator stamps the
bytes on the same monotonic clock).  The bus cycle rate is counted from joint_states; CPU is
read from /proc for each node process over the measurement window.

    .venv/bin/python bench/latency.py [--commands 300]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("BRICARD_WS", str(ROOT))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from bricard_hand_driver.sim.core import send_control  # noqa: E402
from bricard_hand_driver.stack import (  # noqa: E402
    isolate_ros_domain,
    ros_client_node,
    start_node,
    start_sim,
    wait_for,
)
from bricard_hand_msgs_py import names, qos  # noqa: E402

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1)))]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--commands", type=int, default=300)
    parser.add_argument("--period", type=float, default=0.02, help="seconds between commands")
    args = parser.parse_args()
    isolate_ros_domain()  # before any node starts
    heights = (0.05, 0.06)
    with tempfile.TemporaryDirectory(prefix="bench-latency-") as tmp_name:
        tmp = Path(tmp_name)
        sim, ports = start_sim(tmp)
        params = {"servo_port": ports["servo_port"], "sensor_port": ports["sensor_port"]}
        driver = start_node(tmp, "bricard_hand_driver", "driver_node", params)
        kinematics = start_node(tmp, "bricard_hand_kinematics", "kinematics_node")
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
                time.sleep(1.0)
                cpu0 = {p: cpu_seconds(p.popen.pid) for p in (driver, kinematics)}
                wall0 = time.monotonic()
                n_stamps0 = len(stamps)
                sent: list[float] = []
                for i in range(args.commands):
                    sent.append(time.monotonic())
                    pub.publish(Float64(data=heights[i % 2]))
                    time.sleep(args.period)
                time.sleep(0.5)
                wall = time.monotonic() - wall0
                cycle_hz = (len(stamps) - n_stamps0) / wall
                cpu = {p: 100 * (cpu_seconds(p.popen.pid) - c) / wall for p, c in cpu0.items()}
                log = send_control(ports["control"], {"cmd": "servo_goal_log", "since": sent[0]})
        finally:
            for proc in (kinematics, driver, sim):
                proc.stop()
    writes = sorted(t for t, sid, _ in log if int(sid) == 1)
    latencies = []
    j = 0
    for t0 in sent:
        while j < len(writes) and writes[j] < t0:
            j += 1
        if j < len(writes):
            latencies.append((writes[j] - t0) * 1000)
    lost = len(sent) - len(latencies)
    p50, p99 = statistics.median(latencies), percentile(latencies, 99)
    print(f"commands sent {len(sent)}, reached the bus {len(latencies)} (lost {lost})")
    print(f"command -> bus latency: p50 {p50:.2f} ms, p99 {p99:.2f} ms, "
          f"max {max(latencies):.2f} ms")
    print(f"bus cycle: {cycle_hz:.1f} Hz measured against 200 Hz configured "
          f"({100 * cycle_hz / 200:.1f} %)")
    print(f"CPU: driver {cpu[driver]:.1f} %, kinematics {cpu[kinematics]:.1f} % of one core")
    print(
        f"bench latency: cmd_to_bus_ms_p50={p50:.3f} cmd_to_bus_ms_p99={p99:.3f} "
        f"cycle_hz={cycle_hz:.1f} driver_cpu_pct={cpu[driver]:.1f} "
        f"kinematics_cpu_pct={cpu[kinematics]:.1f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
