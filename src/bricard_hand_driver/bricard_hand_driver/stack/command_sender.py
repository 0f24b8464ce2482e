"""Palm heights and finger targets published at a fixed rate: the fault suite's command streams.

:func:`publish_streams` is the loop.  The fault suite runs it on a thread of its own process
for the slow streams, and in a process of its own (:class:`SenderProcess`) for the 1 kHz
flood.  A robot's flooding client is another process, and a flood sent from the suite's own
process measures the suite: its publishing loop holds the GIL that the thread spinning the
suite's client needs.  Under load, the stop's reply then waited 1.6 s in the suite after the
driver had answered it in 9 ms.

The child is ``python -m bricard_hand_driver.stack.command_sender PLAN`` (``PLAN`` is a
:class:`StreamPlan` as JSON).  It prints ``ready`` once both topics have a subscriber, sends
until a line arrives on its stdin, then prints what it sent as JSON and exits.  Times are
``time.monotonic()``, one clock for every process of the host.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from bricard_hand_msgs_py import names, qos

Sent = dict[int, list[tuple[float, int]]]  # stream id -> (publish time, expected goal ticks)


@dataclass(frozen=True)
class StreamPlan:
    """What to send: the k-th command of a stream is element ``k % len`` of its lists."""

    period_s: float
    heights: list[float]  # palm/height_cmd values
    palm_ticks: list[int]  # the goal each height gives the stream's palm servo
    finger_angles: list[float]  # servo/targets angle of the three finger servos
    finger_ticks: list[int]
    palm_id: int  # the servo whose goals the palm stream is judged by
    finger_id: int
    palm: bool = True
    fingers: bool = True


def publish_streams(plan: StreamPlan, height_pub: Any, targets_pub: Any,
                    stopped: Callable[[], bool], sent: Sent) -> None:
    """Publish until ``stopped()``, appending each command to ``sent`` as it goes out; a loop
    that falls a period behind starts afresh (a starved sender sends fewer commands, never a
    burst)."""
    targets = JointState()
    targets.name = list(names.FINGER_SERVOS)
    deadline = time.monotonic()
    i = 0
    n = len(plan.heights)
    while not stopped():
        k = i % n
        if plan.palm:
            t = time.monotonic()
            height_pub.publish(Float64(data=plan.heights[k]))
            sent[plan.palm_id].append((t, plan.palm_ticks[k]))
        if plan.fingers:
            targets.position = [plan.finger_angles[k]] * len(targets.name)
            t = time.monotonic()
            targets_pub.publish(targets)
            sent[plan.finger_id].append((t, plan.finger_ticks[k]))
        i += 1
        deadline += plan.period_s
        delay = deadline - time.monotonic()
        if delay < -plan.period_s:
            deadline = time.monotonic()
        elif delay > 0:
            time.sleep(delay)


class SenderProcess:
    """:func:`publish_streams` in a child process, in ``namespace`` on the caller's domain."""

    def __init__(self, plan: StreamPlan, namespace: str, ready_timeout: float = 60.0) -> None:
        self.sent: Sent = {plan.palm_id: [], plan.finger_id: []}
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        self._child = subprocess.Popen(  # noqa: S603 - this module, on this interpreter
            [sys.executable, "-m", __name__, json.dumps({"namespace": namespace,
                                                         "plan": asdict(plan)})],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env=env)
        line = self._readline(ready_timeout)
        if line.strip() != "ready":
            self._child.kill()
            _, err = self._child.communicate(timeout=10)
            raise RuntimeError(f"the command sender did not start (got {line!r}): {err}")

    def _readline(self, timeout: float) -> str:
        assert self._child.stdout is not None
        readable, _, _ = select.select([self._child.stdout], [], [], timeout)
        if not readable:
            self._child.kill()
            raise TimeoutError(f"the command sender did not answer within {timeout} s")
        return self._child.stdout.readline()

    def stop(self, timeout: float = 30.0) -> Sent:
        """End the sending; what was sent (also kept in ``sent``)."""
        if self._child.poll() is None:
            out, err = self._child.communicate("stop\n", timeout=timeout)
            if self._child.returncode != 0:
                raise RuntimeError(f"the command sender failed ({self._child.returncode}): {err}")
            self.sent = {int(k): [(t, int(v)) for t, v in rows]
                         for k, rows in json.loads(out).items()}
        return self.sent


def main() -> None:
    import rclpy

    spec = json.loads(sys.argv[1])
    plan = StreamPlan(**spec["plan"])
    rclpy.init()
    node = rclpy.create_node("bricard_command_sender", namespace=spec["namespace"])
    height_pub = node.create_publisher(Float64, names.PALM_HEIGHT_CMD, qos.COMMAND)
    targets_pub = node.create_publisher(JointState, names.SERVO_TARGETS, qos.COMMAND)
    while (plan.palm and height_pub.get_subscription_count() == 0) or (
            plan.fingers and targets_pub.get_subscription_count() == 0):
        time.sleep(0.02)
    stop = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.readline(), stop.set()), daemon=True).start()
    print("ready", flush=True)
    sent: Sent = {plan.palm_id: [], plan.finger_id: []}
    publish_streams(plan, height_pub, targets_pub, stop.is_set, sent)
    print(json.dumps(sent), flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
