"""A ROS client of the hand, run as a process on one host of the bed (or anywhere).

    python -m bricard_hand_driver.netbed.agent --dir DIR [--name NAME]

It does what another robot's stack does with the hand, over the public interface only: it
publishes palm commands, calls ``grasp``/``release``, sends the ``gripper_cmd`` action
(where ``control_msgs`` imports), and records ``joint_states``, the fingertip forces,
``grasp/state`` and ``/diagnostics``.  On start it prints one JSON line::

    {"control": "DIR/NAME.sock", "pid": 1234, "gripper_action": true}

then answers JSON-line commands on that Unix socket, one reply line per command (the
simulator's control protocol: ``{"ok": true, "result": ...}`` or ``{"ok": false, "error":
...}``; :func:`bricard_hand_driver.sim.core.send_control` speaks it).  A socket in the file
system reaches the process from any network namespace, so a test in the machine's own
namespace drives agents on every host of the bed.  Every wait is bounded by the command's
``timeout``.  Times are ``time.monotonic()``, the clock of the simulator's logs.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import signal
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from bricard_hand_msgs_py import names, qos
from bricard_hand_msgs_py.converters import joint_state

from ..stack.processes import SpinThreadCalls, wait_for
from .malformed import HEIGHT, MODE, TOPICS, BadCommand, malformed_commands, validity

try:  # the standard gripper action: a full ROS install has it, the PyPI wheels do not
    from control_msgs.action import GripperCommand
    from rclpy.action import ActionClient
except ImportError as exc:
    GripperCommand = None
    GRIPPER_MISSING = f"control_msgs is not importable here ({exc})"
else:
    GRIPPER_MISSING = ""

GRIPPER_ACTION = "gripper_cmd"
COMMAND_STATUS_SUFFIX = "commands"  # /diagnostics: a node's command counters end in this


class CommandError(RuntimeError):
    """A command that could not be carried out; its text goes back as the reply's error."""


def _wait(predicate: Callable[[], Any], timeout: float, what: str, poll: float = 0.01) -> Any:
    try:
        return wait_for(predicate, timeout, what, poll)
    except TimeoutError as exc:
        raise CommandError(str(exc)) from None


class Agent:
    """The client node and what it recorded; commands are its ``cmd_*`` methods."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self._lock = threading.Lock()
        self.joint_times: deque[float] = deque(maxlen=200_000)
        self.last_joints: dict[str, float] = {}
        self.force_times: deque[float] = deque(maxlen=200_000)
        self.forces = [0.0, 0.0, 0.0]
        self.grasp_states: list[tuple[float, str]] = []
        self.diagnostics: dict[str, dict[str, Any]] = {}
        self.diag_times: deque[float] = deque(maxlen=10_000)
        node.create_subscription(JointState, names.JOINT_STATES, self._on_joints, qos.STATE)
        for i, topic in enumerate(names.FINGER_FORCES):
            node.create_subscription(WrenchStamped, topic,
                                     lambda m, i=i: self._on_force(i, m), qos.STATE)
        node.create_subscription(String, names.GRASP_STATE, self._on_grasp_state, qos.LATCHED)
        node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, self._on_diagnostics,
                                 qos.DIAGNOSTICS)
        self.pubs = {
            HEIGHT: node.create_publisher(Float64, names.PALM_HEIGHT_CMD, qos.COMMAND),
            MODE: node.create_publisher(String, names.PALM_MODE_CMD, qos.COMMAND),
            names.SERVO_TARGETS: node.create_publisher(JointState, names.SERVO_TARGETS,
                                                       qos.COMMAND),
        }
        self.services = {s: node.create_client(Trigger, s)
                         for s in (names.GRASP, names.RELEASE, names.STOP)}
        self._param_clients: dict[str, Any] = {}
        self.gripper = (ActionClient(node, GripperCommand, GRIPPER_ACTION)
                        if GripperCommand is not None else None)
        self.calls = SpinThreadCalls(node)  # the action client's requests, on the spin thread

    # -- recording (executor thread) -----------------------------------------------------------
    def _on_joints(self, msg: JointState) -> None:
        with self._lock:
            self.joint_times.append(time.monotonic())
            self.last_joints = dict(zip(msg.name, msg.position, strict=False))

    def _on_force(self, finger: int, msg: WrenchStamped) -> None:
        with self._lock:
            self.force_times.append(time.monotonic())
            self.forces[finger] = msg.wrench.force.z

    def _on_grasp_state(self, msg: String) -> None:
        with self._lock:
            self.grasp_states.append((time.monotonic(), msg.data))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        with self._lock:
            self.diag_times.append(now)
            for status in msg.status:
                updates = self.diagnostics.get(status.name, {}).get("updates", 0) + 1
                self.diagnostics[status.name] = {
                    "t": now, "updates": updates, "level": int.from_bytes(status.level, "little")
                    if isinstance(status.level, bytes) else int(status.level),
                    "message": status.message,
                    "values": {kv.key: kv.value for kv in status.values}}

    # -- helpers -------------------------------------------------------------------------------
    def _grasp_state(self) -> str | None:
        with self._lock:
            return self.grasp_states[-1][1] if self.grasp_states else None

    def _joints_since(self, t: float) -> int:
        with self._lock:
            return sum(1 for x in reversed(self.joint_times) if x >= t)

    def command_counters(self) -> dict[str, dict[str, int]] | None:
        """The hand's command counters from /diagnostics (statuses named ``... commands``):
        ``accepted``, ``refused`` and each ``refused: <reason>``; None while none is seen."""
        with self._lock:
            found = {name: s["values"] for name, s in self.diagnostics.items()
                     if name.endswith(COMMAND_STATUS_SUFFIX)}
        if not found:
            return None
        out: dict[str, dict[str, int]] = {}
        for name, values in found.items():
            counts = {}
            for key, value in values.items():
                if key in ("accepted", "refused") or key.startswith("refused:"):
                    with contextlib.suppress(ValueError):
                        counts[key] = int(value)
            out[name] = counts
        return out

    def refused_total(self) -> int | None:
        counters = self.command_counters()
        if counters is None:
            return None
        return sum(c.get("refused", 0) for c in counters.values())

    def _call(self, client: Any, request: Any, timeout: float, what: str) -> Any:
        if not client.wait_for_service(timeout_sec=timeout):
            raise CommandError(f"{what}: no server after {timeout} s")
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            client.remove_pending_request(future)
            raise CommandError(f"{what}: no answer in {timeout} s")
        return future.result()

    # -- commands ------------------------------------------------------------------------------
    def cmd_ping(self, _c: dict[str, Any]) -> str:
        return "pong"

    def cmd_graph(self, _c: dict[str, Any]) -> dict[str, Any]:
        """The ROS graph as this host sees it: the other nodes, every topic with the nodes
        that publish and subscribe it, the service names."""
        me = self.node.get_fully_qualified_name()

        def fqn(ns: str, name: str) -> str:
            return f"{ns.rstrip('/')}/{name}"

        nodes = [fqn(ns, n) for n, ns in self.node.get_node_names_and_namespaces()]
        topics = {}
        for topic, _types in self.node.get_topic_names_and_types():
            topics[topic] = {
                "publishers": sorted(fqn(i.node_namespace, i.node_name)
                                     for i in self.node.get_publishers_info_by_topic(topic)),
                "subscribers": sorted(fqn(i.node_namespace, i.node_name)
                                      for i in self.node.get_subscriptions_info_by_topic(topic)),
            }
        return {"nodes": sorted(n for n in nodes if n != me), "topics": topics,
                "services": sorted(s for s, _ in self.node.get_service_names_and_types())}

    def cmd_set_params(self, c: dict[str, Any]) -> dict[str, Any]:
        """Set parameters ``values`` of node ``node`` (under the namespace), as ros2 param set."""
        key = f"{c['node']}/set_parameters"
        client = self._param_clients.get(key)
        if client is None:
            client = self.node.create_client(SetParameters, key)
            self._param_clients[key] = client
        request = SetParameters.Request(parameters=[
            Parameter(k, value=v).to_parameter_msg() for k, v in c["values"].items()])
        reply = self._call(client, request, float(c.get("timeout", 10.0)),
                           f"{c['node']}/set_parameters")
        return {"results": [{"successful": r.successful, "reason": r.reason}
                            for r in reply.results]}

    def cmd_get_params(self, c: dict[str, Any]) -> dict[str, Any]:
        """Values of parameters ``names`` of node ``node`` (under the namespace)."""
        key = f"{c['node']}/get_parameters"
        client = self._param_clients.get(key)
        if client is None:
            client = self.node.create_client(GetParameters, key)
            self._param_clients[key] = client
        wanted = [str(n) for n in c["names"]]
        reply = self._call(client, GetParameters.Request(names=wanted),
                           float(c.get("timeout", 10.0)), key)
        return {n: parameter_value_to_python(v) for n, v in zip(wanted, reply.values,
                                                                 strict=True)}

    def cmd_wait_hand(self, c: dict[str, Any]) -> dict[str, Any]:
        """Wait until the hand is there: fresh joint_states, every command matched, services
        (and the gripper action, where it exists) ready."""
        timeout = float(c.get("timeout", 30.0))
        t0 = time.monotonic()
        missing: list[str] = []

        def ready() -> bool:
            missing.clear()
            if self._joints_since(t0) < 2:
                missing.append("joint_states")
            missing.extend(t for t, p in self.pubs.items() if p.get_subscription_count() == 0)
            missing.extend(s for s, cl in self.services.items() if not cl.service_is_ready())
            if c.get("gripper") and self.gripper is not None and not self.gripper.server_is_ready():
                missing.append(GRIPPER_ACTION)
            return not missing

        try:
            _wait(ready, timeout, "the hand", poll=0.02)
        except CommandError as exc:
            raise CommandError(f"{exc}; missing: {', '.join(missing)}") from None
        return {"waited_s": time.monotonic() - t0}

    def cmd_height(self, c: dict[str, Any]) -> dict[str, float]:
        t = time.monotonic()
        self.pubs[HEIGHT].publish(Float64(data=float(c["value"])))
        return {"t": t}

    def cmd_mode(self, c: dict[str, Any]) -> dict[str, float]:
        t = time.monotonic()
        self.pubs[MODE].publish(String(data=str(c["value"])))
        return {"t": t}

    def cmd_targets(self, c: dict[str, Any]) -> dict[str, float]:
        t = time.monotonic()
        self.pubs[names.SERVO_TARGETS].publish(joint_state(c["names"], c["positions"]))
        return {"t": t}

    def cmd_heights(self, c: dict[str, Any]) -> dict[str, Any]:
        """Publish ``values`` on palm/height_cmd, ``period`` s apart; the send times."""
        period = float(c.get("period", 0.02))
        sent = []
        next_t = time.monotonic()
        for value in c["values"][:100_000]:
            now = time.monotonic()
            if next_t > now:
                time.sleep(next_t - now)
            sent.append(time.monotonic())
            self.pubs[HEIGHT].publish(Float64(data=float(value)))
            next_t += period
        return {"sent": sent}

    def cmd_trigger(self, c: dict[str, Any]) -> dict[str, Any]:
        """Call the Trigger service ``service`` (grasp, release, stop)."""
        service = str(c["service"])
        if service not in self.services:
            raise CommandError(f"service {service!r}: one of {', '.join(self.services)}")
        t0 = time.monotonic()
        reply = self._call(self.services[service], Trigger.Request(),
                           float(c.get("timeout", 10.0)), service)
        return {"success": bool(reply.success), "message": reply.message,
                "took_s": time.monotonic() - t0}

    def cmd_gripper(self, c: dict[str, Any]) -> dict[str, Any]:
        """Send one GripperCommand goal and wait for its result (or say why it cannot)."""
        if self.gripper is None:
            return {"available": False, "reason": GRIPPER_MISSING}
        timeout = float(c.get("timeout", 20.0))
        if not self.gripper.wait_for_server(timeout_sec=timeout):
            raise CommandError(f"{GRIPPER_ACTION}: no action server after {timeout} s")
        goal = GripperCommand.Goal()
        goal.command.position = float(c["position"])
        goal.command.max_effort = float(c.get("max_effort", 0.0))
        t0 = time.monotonic()
        done = threading.Event()
        sent = self.calls.call(lambda: self.gripper.send_goal_async(goal))
        sent.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            raise CommandError(f"{GRIPPER_ACTION}: goal not answered in {timeout} s")
        handle = sent.result()
        if not handle.accepted:
            return {"available": True, "accepted": False, "took_s": time.monotonic() - t0}
        done.clear()
        result_future = self.calls.call(handle.get_result_async)
        result_future.add_done_callback(lambda _f: done.set())
        if not done.wait(max(0.0, timeout - (time.monotonic() - t0))):
            raise CommandError(f"{GRIPPER_ACTION}: no result in {timeout} s")
        wrapped = result_future.result()
        r = wrapped.result
        return {"available": True, "accepted": True, "status": int(wrapped.status),
                "position": r.position, "effort": r.effort, "stalled": bool(r.stalled),
                "reached_goal": bool(r.reached_goal), "took_s": time.monotonic() - t0}

    def cmd_snapshot(self, _c: dict[str, Any]) -> dict[str, Any]:
        """What this host has heard from the hand so far."""
        with self._lock:
            return {
                "now": time.monotonic(),
                "joint_states": {"count": len(self.joint_times),
                                 "last_t": self.joint_times[-1] if self.joint_times else None,
                                 "positions": dict(self.last_joints)},
                "forces": {"count": len(self.force_times), "values": list(self.forces),
                           "last_t": self.force_times[-1] if self.force_times else None},
                "grasp_state": self.grasp_states[-1][1] if self.grasp_states else None,
                "grasp_states": list(self.grasp_states),
            }

    def cmd_wait_grasp_state(self, c: dict[str, Any]) -> dict[str, Any]:
        """Wait until grasp/state is one of ``states``, in a message that arrived at or after
        ``since`` (default: any); that state and when it came."""
        wanted = set(c["states"])
        since = float(c.get("since", float("-inf")))

        def arrived() -> tuple[float, str] | None:
            with self._lock:
                last = self.grasp_states[-1] if self.grasp_states else None
            return last if last is not None and last[0] >= since and last[1] in wanted else None

        t, state = _wait(arrived, float(c.get("timeout", 20.0)),
                         f"grasp/state in {sorted(wanted)} (now {self._grasp_state()})")
        return {"state": state, "t": t}

    def cmd_joint_state_times(self, c: dict[str, Any]) -> list[float]:
        """Arrival times of joint_states at this host since ``since``."""
        since = float(c.get("since", 0.0))
        with self._lock:
            return [t for t in self.joint_times if t >= since]

    def cmd_diagnostics(self, _c: dict[str, Any]) -> dict[str, Any]:
        """The newest status of each name on /diagnostics, and the command counters."""
        with self._lock:
            statuses = {k: dict(v) for k, v in self.diagnostics.items()}
            count = len(self.diag_times)
        return {"count": count, "statuses": statuses, "commands": self.command_counters()}

    def cmd_malformed(self, c: dict[str, Any]) -> dict[str, Any]:
        """Send ``n`` refused commands (:mod:`.malformed`, seeded) over the command topics.

        Flow control, so that every one reaches a node: where the hand counts its commands
        on /diagnostics, at most ``window`` are in flight (sent, not yet counted); otherwise
        they go out ``pace`` s apart on average (in bursts of ``window``).  The
        rotation over three topics keeps a window of up to ``3 * depth - 1`` inside every
        subscriber's history (depth 10).  Three waits of ``stall_timeout`` for the counters
        end the barrage early (commands the hand does not count): ``sent`` says how far."""
        n = int(c["n"])
        window = max(1, min(int(c.get("window", 27)), 3 * qos.COMMAND.depth - 1))
        stall_s = float(c.get("stall_timeout", 10.0))
        pace = float(c.get("pace", 0.001))
        valid = validity(c["height_limits"], c["presets"], c["servo_limits"])
        commands = malformed_commands(random.Random(int(c.get("seed", 18))), valid)
        counted0 = self._fresh_refused_total(stall_s)
        t0 = time.monotonic()
        sent = {t: 0 for t in TOPICS}
        stalls, total = 0, 0
        acked = Duration(seconds=stall_s)
        for k in range(n):
            if counted0 is not None:  # at most `window` sent and not yet counted
                def room(k: int = k) -> bool:
                    return k - ((self.refused_total() or 0) - counted0) < window
                if not room():
                    try:
                        _wait(room, stall_s, "the hand's refusal counters", poll=0.005)
                    except CommandError:
                        stalls += 1
                        if stalls >= 3:
                            break
            elif k % window == 0 and k:  # no counters: a pace the hand keeps up with
                time.sleep(window * pace)
            cmd = next(commands)
            self._publish_bad(cmd)
            sent[cmd.topic] += 1
            total += 1
        for pub in self.pubs.values():
            pub.wait_for_all_acked(acked)
        t_sent = time.monotonic()
        counted = None
        if counted0 is not None:
            with contextlib.suppress(CommandError):
                _wait(lambda: (self.refused_total() or 0) - counted0 >= total, stall_s,
                      "the last refusals to be counted", poll=0.02)
            counted = (self.refused_total() or 0) - counted0
        return {"sent": total, "by_topic": sent, "t0": t0, "t_sent": t_sent,
                "send_s": t_sent - t0, "counted_refused": counted, "stalls": stalls,
                "counters": self.command_counters()}

    def _fresh_refused_total(self, timeout: float) -> int | None:
        """The refusal count once every counters status arrived twice after this call (so
        refusals from before are in it); None when the hand publishes no counters."""
        _wait(lambda: self.diag_times, timeout, "/diagnostics")
        with self._lock:
            start = {name: s["updates"] for name, s in self.diagnostics.items()
                     if name.endswith(COMMAND_STATUS_SUFFIX)}

        def refreshed() -> bool:
            with self._lock:
                return all(self.diagnostics[n]["updates"] >= u + 2 for n, u in start.items())

        if start:
            _wait(refreshed, timeout, "fresh command counters on /diagnostics")
        return self.refused_total()

    def _publish_bad(self, cmd: BadCommand) -> None:
        if cmd.topic == HEIGHT:
            self.pubs[HEIGHT].publish(Float64(data=float(cmd.value)))  # type: ignore[arg-type]
        elif cmd.topic == MODE:
            self.pubs[MODE].publish(String(data=str(cmd.value)))
        else:
            msg = joint_state(cmd.names, cmd.positions,
                              cmd.velocities if cmd.velocities else None)
            self.pubs[names.SERVO_TARGETS].publish(msg)


def serve(agent: Agent, path: Path, stop: threading.Event) -> None:
    """Answer JSON-line commands on the Unix socket at ``path`` until ``stop`` is set."""
    with contextlib.suppress(FileNotFoundError):
        path.unlink()
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(str(path))
    server.listen(4)
    server.settimeout(0.2)
    try:
        while not stop.is_set():
            try:
                client, _ = server.accept()
            except TimeoutError:
                continue
            with client:
                _answer(agent, client)
    finally:
        server.close()
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _answer(agent: Agent, client: socket.socket) -> None:
    client.settimeout(10.0)
    buf = b""
    with contextlib.suppress(OSError):
        while not buf.endswith(b"\n") and len(buf) < 16 * 1024 * 1024:
            chunk = client.recv(65536)
            if not chunk:
                return
            buf += chunk
    try:
        cmd = json.loads(buf)
        handler = getattr(agent, f"cmd_{cmd.get('cmd')}", None)
        if handler is None:
            known = sorted(m[4:] for m in dir(agent) if m.startswith("cmd_"))
            raise CommandError(f"unknown command {cmd.get('cmd')!r}; known: {known}")
        reply = {"ok": True, "result": handler(cmd)}
    except Exception as exc:  # noqa: BLE001 - every failure goes back to the caller
        reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    with contextlib.suppress(OSError):
        client.settimeout(None)
        client.sendall(json.dumps(reply).encode() + b"\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", type=Path, required=True, help="where the control socket goes")
    parser.add_argument("--name", default="agent", help="node name and socket file name")
    parser.add_argument("--namespace", default=names.DEFAULT_NAMESPACE)
    args = parser.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(args.name, namespace=args.namespace, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    agent = Agent(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    path = args.dir / f"{args.name}.sock"
    try:
        server = threading.Thread(target=serve, args=(agent, path, stop), daemon=True)
        server.start()
        _wait(path.exists, 10.0, "the control socket")
        print(json.dumps({"control": str(path), "pid": os.getpid(),
                          "gripper_action": agent.gripper is not None}), flush=True)
        while not stop.wait(0.5):
            if not server.is_alive():
                return 1
        server.join(timeout=5.0)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    return 0


if __name__ == "__main__":
    sys.exit(main())
