"""The fault suite's handle on the whole simulated hand: processes, recorders, sim control.

:class:`FaultStack` starts ``hardware_sim`` and the nodes from the colcon install tree (as
``ros2 run`` would, through :mod:`bricard_hand_driver.stack`), records every public output
with its arrival time on the shared monotonic clock (the simulator stamps its goal and reply
logs on the same clock), and offers the fault knobs of the simulator's control socket.

Two layouts (``bricard_hand_driver.stack.LAYOUTS``): ``separate`` runs ``driver_node``,
``kinematics_node`` and ``grasp_node`` as three processes; ``composed`` runs ``hand_node``, the
three nodes in one process (the grasp controller attached to the driver).  In composed, the
one process stands for every node key ("driver", "kinematics", "grasp"): ``alive``, ``pid``
and ``procs`` answer for it under each key, killing one key is killing the process (every key
is then expected down), ``start_node`` of any key restarts the whole process, and the shared
log is split back into the nodes' texts by logger name.

The simulated servos' EEPROM angle limits are set to the driver's configured limits
(``--angle-limits`` from ``config/sim.yaml``), so the simulator's ``limit_violations``
counter means exactly "a goal outside the configured limits reached a servo".
"""

from __future__ import annotations

import atexit
import contextlib
import math
import os
import re
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import SetBool, Trigger

from bricard_hand_driver.feetech.units import rad_to_ticks, ticks_to_rad
from bricard_hand_driver.hand_config import HandConfig
from bricard_hand_driver.sim.core import send_control
from bricard_hand_driver.stack.processes import (
    LAYOUTS,
    NAMESPACE,
    Process,
    call_service,
    ros_client_node,
    start_node,
    start_sim,
    wait_for,
    workspace_root,
)
from bricard_hand_kinematics.config import palm_from_params, palm_params
from bricard_hand_kinematics.workspace import PalmWorkspace
from bricard_hand_msgs_py import converters, names, qos
from bricard_hand_msgs_py.runtime import executor_choice

from . import cdr

#: Servos start away from their centres (inside the configured limits) to catch any jump.
INITIAL = {1: 1900, 2: 2200, 3: 2100, 4: 2000, 5: 2300, 6: 2100}
PALM_IDS = (1, 2, 3)
FINGER_IDS = (4, 5, 6)
ALL_NAMES = frozenset(names.SERVO_NAMES)
#: header.frame_id of every message the suite injects on a topic the stack also publishes,
#: so the recorders can tell the two apart.
INJECTED = "fault_injection"
DIAG_RATE_HZ = 5.0  # /diagnostics rate of the nodes under test (default 1 Hz)
SENSOR_STALE_S = 0.1  # the driver's sensor_stale_timeout (its default)
NODES = {
    "driver": ("bricard_hand_driver", "driver_node"),
    "kinematics": ("bricard_hand_kinematics", "kinematics_node"),
    "grasp": ("bricard_hand_driver", "grasp_node"),
}
NODE_NAMES = {"driver": names.DRIVER_NODE, "kinematics": names.KINEMATICS_NODE,
              "grasp": names.GRASP_NODE}
#: The composed layout's one executable (driver, kinematics and grasp controller in a process).
COMPOSED = ("bricard_hand_driver", "hand_node")
#: The logger of a ROS log line: ``[INFO] [1797207455.04] [bricard_hand.driver]: ...``.
LOG_LINE = re.compile(r"^\[[A-Z]+\] \[[0-9.]+\] \[(?:[^\]]*\.)?([\w]+)\]: ")
KEY_OF_NODE = {v: k for k, v in NODE_NAMES.items()}
#: The recorders' reader history.  The public STATE profile keeps 10 samples, 50 ms of
#: joint_states at 200 Hz: this client shares a process (and the GIL) with the 1 kHz command
#: threads, and when it was late by more than that, DDS overwrote samples the driver had
#: published, which then counted as "not published".  A deep reader queue (same reliability
#: and durability, so it matches the same publishers) keeps every sample for the recorders.
RECORD_DEPTH = 2000
RECORD = QoSProfile(history=qos.STATE.history, depth=RECORD_DEPTH,
                    reliability=qos.STATE.reliability, durability=qos.STATE.durability)
#: How long a check waits for this client to catch up with what was published (it only
#: waits that long when nothing is published at all, and the check then fails by itself).
CATCH_UP_S = 20.0
T = TypeVar("T")
RECORD_LATCHED = QoSProfile(history=qos.LATCHED.history, depth=100,
                            reliability=qos.LATCHED.reliability,
                            durability=qos.LATCHED.durability)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While active, SIGTERM raises KeyboardInterrupt in the main thread, so a terminated test
    session or bench still stops the nodes it started (they run in their own sessions)."""
    def interrupt(_signum: int, _frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, interrupt)
    except ValueError:  # not the main thread: leave it alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


# -- configuration --------------------------------------------------------------------------
def _flat(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict):
            out.update(_flat(value, name))
        else:
            out[name] = value
    return out


def sim_params(section: str) -> dict[str, Any]:
    """Flat parameter names and values of one section of config/sim.yaml (e.g. '/**/driver')."""
    data = yaml.safe_load((workspace_root() / "config" / "sim.yaml").read_text())
    return _flat(data.get(section, {}).get("ros__parameters", {}))


def configured_hand() -> HandConfig:
    """The servos and their goal limits exactly as the driver reads them from config/sim.yaml."""
    p = sim_params("/**/driver")
    return HandConfig.from_lists(p["servos.names"], p["servos.ids"], p["servos.min_angle"],
                                 p["servos.max_angle"])


def angle_limits_arg(hand: HandConfig) -> str:
    """hardware_sim --angle-limits value: the configured limits, in ticks."""
    return ",".join(f"{s.servo_id}={s.min_ticks}:{s.max_ticks}" for s in hand.servos)


def palm_workspace() -> PalmWorkspace:
    """The kinematics node's own workspace, built from the same parameter file."""
    values = {p.name: p.default for p in palm_params()}
    values.update({k: v for k, v in sim_params("/**").items() if k.startswith("palm.")})
    palm, transmission = palm_from_params(values)
    kin = sim_params("/**/kinematics")
    presets = {m: float(kin.get(f"presets.{m}", 0.07)) for m in names.PALM_MODES}
    return PalmWorkspace(palm, transmission, presets, float(kin.get("workspace_margin", 0.002)))


# -- recorders --------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Joints:
    t: float  # arrival at the client (monotonic)
    names: tuple[str, ...]
    positions: tuple[float, ...]
    velocities: tuple[float, ...]
    pub: float  # header stamp: when the driver published it (converted to monotonic)


def stamp_to_monotonic(stamp: Any) -> float:
    """A header stamp (ROS system time, CLOCK_REALTIME) on the monotonic clock of the logs."""
    return converters.stamp_seconds(stamp) - (time.time() - time.monotonic())


@dataclass(frozen=True, slots=True)
class Diag:
    t: float  # arrival at the client (monotonic)
    name: str
    level: int
    message: str
    values: dict[str, str]
    pub: float  # the array's header stamp: when the node collected the status (monotonic)


class Series:
    """Timestamped samples appended by the executor thread, read by the scenarios."""

    def __init__(self, maxlen: int = 60_000) -> None:
        self._items: deque[Any] = deque(maxlen=maxlen)
        self._lock = threading.Lock()

    def append(self, item: Any) -> None:
        with self._lock:
            self._items.append(item)

    def items(self, since: float = -math.inf, until: float = math.inf) -> list[Any]:
        """Samples whose arrival time (``x[0]`` or ``x.t``) lies in [since, until]."""
        with self._lock:
            items = list(self._items)
        return [x for x in items if since <= (x[0] if isinstance(x, tuple) else x.t) <= until]

    def published(self, since: float = -math.inf, until: float = math.inf) -> list[Any]:
        """Samples whose header stamp (``x[2]`` or ``x.pub``, monotonic) is in [since, until]:
        what the node published then, however late this client got it."""
        with self._lock:
            items = list(self._items)
        return [x for x in items if since <= (x[2] if isinstance(x, tuple) else x.pub) <= until]

    def last(self) -> Any | None:
        with self._lock:
            return self._items[-1] if self._items else None

    def caught_up(self, until: float, timeout: float = CATCH_UP_S) -> bool:
        """Wait until this client has received a sample stamped after ``until``: DDS delivers
        each publisher's samples in order, so every one stamped up to ``until`` is here then
        (the client can lag on the loaded machine; nothing is dropped, see RECORD_DEPTH)."""
        deadline = time.monotonic() + timeout
        while True:
            last = self.last()
            if last is not None and (last[2] if isinstance(last, tuple) else last.pub) >= until:
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)


# -- the stack --------------------------------------------------------------------------------
class FaultStack:
    """hardware_sim + driver + kinematics + grasp_controller + a client node,
    in ``layout`` ("separate": three processes, "composed": ``hand_node``)."""

    def __init__(self, base: Path, seed: int = 0, layout: str = "separate") -> None:
        if layout not in LAYOUTS:
            raise ValueError(f"layout {layout!r}: one of {', '.join(LAYOUTS)}")
        self.base = base
        self.seed = seed
        self.layout = layout
        self.hand = configured_hand()
        self.workspace = palm_workspace()
        self.runs = 0
        self.sim: Process | None = None
        self.ports: dict[str, Any] = {}
        self.procs: dict[str, Process] = {}
        self.all_procs: list[Process] = []
        self.expected_down: set[str] = set()
        self.joints = Series()
        self.palm = Series()
        self.forces = [Series(), Series(), Series()]
        self.diag = Series(maxlen=20_000)
        self.grasp_states = Series(maxlen=10_000)
        self._client: Any = None
        self._client_cm: Any = None
        self.broken = False

    # -- processes ------------------------------------------------------------------------------
    def start(self) -> None:
        """Start the simulator, the client node and every node; wait until all are working."""
        if self.runs == 0:
            atexit.register(self.stop)  # no orphaned nodes if the session ends abnormally
        self.runs += 1
        tmp = self.base / f"run{self.runs}"
        tmp.mkdir(parents=True, exist_ok=True)
        start = ",".join(f"{k}={v}" for k, v in INITIAL.items())
        self.sim, self.ports = start_sim(
            tmp, "--initial-positions", start, "--angle-limits", angle_limits_arg(self.hand),
            "--seed", str(self.seed),
        )
        self._start_client()
        if self.composed:
            self.start_node("driver")  # hand_node: every key at once
        else:
            for key in self.node_keys():
                self.start_node(key)
        self.wait_ready(60.0)
        self.wait_command_paths(60.0)
        self.broken = False

    @property
    def composed(self) -> bool:
        return self.layout == "composed"

    def node_keys(self) -> tuple[str, ...]:
        """The node keys of this stack: driver, kinematics and grasp."""
        return ("driver", "kinematics", "grasp")

    def start_node(self, key: str) -> Process:
        """(Re)start one node from the install tree with its own log file.

        In the composed layout every key is the one ``hand_node`` process: this starts it
        (with the driver's parameters) and binds it to every key."""
        if self.composed:
            (package, executable), keys = COMPOSED, self.node_keys()
            running = [k for k in keys if self.alive(k)]
            if running:
                raise RuntimeError(f"hand_node still runs ({key} asked to restart): kill it first")
        else:
            (package, executable), keys = NODES[key], (key,)
        params: dict[str, Any] = {"diagnostics_rate": DIAG_RATE_HZ}  # every node's
        if "driver" in keys:  # as stack.start_hand starts it
            params.update(servo_port=self.ports["servo_port"],
                          sensor_port=self.ports["sensor_port"])
        n = sum(1 for _ in self.base.glob(f"run*/{executable}-*/{executable}.log"))
        tmp = self.base / f"run{self.runs}" / f"{executable}-{n}"
        tmp.mkdir(parents=True, exist_ok=True)
        proc = start_node(tmp, package, executable, params)
        for k in keys:
            self.procs[k] = proc
            self.expected_down.discard(k)
        self.all_procs.append(proc)
        return proc

    def sharing(self, key: str) -> set[str]:
        """The node keys that run in ``key``'s process (``key`` itself included): killing it
        takes all of them down."""
        proc = self.procs.get(key)
        return {k for k, p in self.procs.items() if p is proc} | {key}

    def label(self, key: str) -> str:
        """How a node key's process is named in failure texts: the key, or hand_node."""
        return COMPOSED[1] if self.composed else key

    def processes(self) -> dict[str, str]:
        """One node key per running-or-not process, by its label (separate: each key;
        composed: {"hand_node": "driver"})."""
        out: dict[str, str] = {}
        for key, proc in self.procs.items():
            if all(self.procs[k] is not proc for k in out.values()):
                out[self.label(key)] = key
        return out

    def expect_down(self, key: str) -> None:
        """A scenario takes ``key`` down on purpose (with every node of its process)."""
        self.expected_down |= self.sharing(key)

    def stop(self) -> None:
        """Stop every node ever started here (a replaced one may still run), then the sim."""
        for proc in reversed(self.all_procs):
            with contextlib.suppress(Exception):
                proc.stop()  # returns at once for one already stopped
        self.procs.clear()
        self.all_procs.clear()
        if self._client_cm is not None:
            with contextlib.suppress(Exception):
                self._client_cm.__exit__(None, None, None)
            self._client_cm = self._client = None
        if self.sim is not None:
            with contextlib.suppress(Exception):
                self.sim.stop()
            self.sim = None

    def restart(self) -> None:
        """Everything from scratch (after a scenario left the stack broken)."""
        self.stop()
        self.start()

    def alive(self, key: str) -> bool:
        proc = self.procs.get(key)
        return proc is not None and proc.alive()

    def pid(self, key: str) -> int:
        return self.procs[key].popen.pid

    def rss_mb(self, key: str) -> float:
        """Resident memory of a node process [MiB] (the exec'd node keeps the Popen pid)."""
        with contextlib.suppress(OSError, ValueError):
            for line in Path(f"/proc/{self.pid(key)}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
        return math.nan

    def log_offsets(self) -> dict[Path, int]:
        """Current size of every node log (started so far), to read what follows."""
        out = {}
        for proc in self.all_procs:
            with contextlib.suppress(OSError):
                out[proc.log_path] = proc.log_path.stat().st_size
        return out

    def new_log_text(self, offsets: dict[Path, int]) -> dict[str, str]:
        """What each node wrote since ``offsets``, by node key (restarts concatenated).

        hand_node's one log is split by each line's logger (``[bricard_hand.driver]``...);
        lines without a node's logger (a Python traceback on stderr, rclpy's own loggers)
        are kept under "hand_node", so every line is in exactly one text."""
        out: dict[str, str] = {}
        for proc in self.all_procs:
            key = next((k for k, (_, exe) in NODES.items() if exe in proc.cmd[0]), None)
            with contextlib.suppress(OSError), proc.log_path.open("rb") as f:
                f.seek(offsets.get(proc.log_path, 0))
                text = f.read().decode(errors="replace")
            if key is not None:
                out[key] = out.get(key, "") + text
                continue
            for line in text.splitlines(keepends=True):
                m = LOG_LINE.match(line)
                owner = KEY_OF_NODE.get(m.group(1), COMPOSED[1]) if m else COMPOSED[1]
                out[owner] = out.get(owner, "") + line
        return out

    # -- the client node ------------------------------------------------------------------------
    def _start_client(self) -> None:
        # the hand's executor (rclpy's EventsExecutor unless BRICARD_HAND_EXECUTOR says
        # otherwise): this client takes every high-rate topic the hand publishes
        self._client_cm = ros_client_node(f"fault_suite_{os.getpid()}_{self.runs}",
                                          executor_kind=executor_choice())
        node = self._client = self._client_cm.__enter__()
        now = time.monotonic

        # The high-rate topics are taken serialized and read with cdr (a few us a message
        # instead of ~0.2 ms for a Python message object): a client that falls behind the
        # stack on a loaded machine judges nothing.
        read_joints, read_palm = cdr.reader(JointState), cdr.reader(JointState)

        def clock_offset() -> float:  # header stamps (system time) -> the monotonic clock
            return time.time() - time.monotonic()

        def on_joints(raw: bytes) -> None:
            stamp, frame, joint_names, positions, velocities = read_joints(raw)
            if frame != INJECTED:
                self.joints.append(Joints(now(), joint_names, positions, velocities,
                                          stamp - clock_offset()))

        def on_palm(raw: bytes) -> None:
            stamp, frame, _, positions, _ = read_palm(raw)
            if frame != INJECTED:
                self.palm.append((now(), positions, stamp - clock_offset()))

        def on_force(i: int, read: Any, raw: bytes) -> None:
            stamp, frame, force = read(raw)
            if frame != INJECTED:
                self.forces[i].append((now(), force, stamp - clock_offset()))

        def on_diag(m: DiagnosticArray) -> None:
            t = now()
            pub = stamp_to_monotonic(m.header.stamp)
            for st in m.status:
                level = st.level[0] if isinstance(st.level, bytes | bytearray) else int(st.level)
                self.diag.append(Diag(t, st.name, level, st.message,
                                      {kv.key: kv.value for kv in st.values}, pub))

        node.create_subscription(JointState, names.JOINT_STATES, on_joints, RECORD, raw=True)
        node.create_subscription(JointState, names.PALM_STATE, on_palm, RECORD, raw=True)
        node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diag, RECORD)
        for i, topic in enumerate(names.FINGER_FORCES):
            read = cdr.reader(WrenchStamped)
            node.create_subscription(
                WrenchStamped, topic, lambda raw, i=i, read=read: on_force(i, read, raw),
                RECORD, raw=True,
            )
        node.create_subscription(
            String, names.GRASP_STATE, lambda m: self.grasp_states.append((now(), m.data)),
            RECORD_LATCHED,
        )
        self.height_pub = node.create_publisher(Float64, names.PALM_HEIGHT_CMD, qos.COMMAND)
        self.mode_pub = node.create_publisher(String, names.PALM_MODE_CMD, qos.COMMAND)
        self.targets_pub = node.create_publisher(JointState, names.SERVO_TARGETS, qos.COMMAND)
        self.palm_state_pub = node.create_publisher(JointState, names.PALM_STATE, qos.STATE)
        self.joint_states_pub = node.create_publisher(JointState, names.JOINT_STATES, qos.STATE)
        self.force_pubs = [node.create_publisher(WrenchStamped, t, qos.STATE)
                           for t in names.FINGER_FORCES]
        self.torque = node.create_client(SetBool, names.TORQUE_ENABLE)
        self.stop_srv = node.create_client(Trigger, names.STOP)
        self.grasp_srv = node.create_client(Trigger, names.GRASP)
        self.release_srv = node.create_client(Trigger, names.RELEASE)
        self.grasp_stop_srv = node.create_client(Trigger, names.GRASP_STOP)
        self._param_clients: dict[tuple[str, str], Any] = {}

    @property
    def node(self) -> Any:
        return self._client

    def call(self, client: Any, request: Any, timeout: float = 10.0,
             resend_after: float | None = None) -> Any:
        """A service call; raises TimeoutError when there is no server or no reply
        (``resend_after``: a request that may be made twice, see ``call_service``)."""
        return call_service(client, request, f"a reply from {client.srv_name}", timeout,
                            resend_after, poll=0.002)

    def _param_client(self, key: str, kind: str) -> Any:
        srv = {"set": SetParameters, "get": GetParameters}[kind]
        client = self._param_clients.get((key, kind))
        if client is None:
            client = self.node.create_client(
                srv, f"{NAMESPACE}/{NODE_NAMES[key]}/{kind}_parameters")
            self._param_clients[(key, kind)] = client
        return client

    def set_param(self, key: str, name: str, value: Any) -> tuple[bool, str]:
        """Set one parameter of node ``key`` through its parameter service."""
        request = SetParameters.Request(parameters=[Parameter(name=name, value=param_value(value))])
        result = self.call(self._param_client(key, "set"), request, resend_after=2.0).results[0]
        return bool(result.successful), str(result.reason)

    def get_params(self, key: str, param_names: Sequence[str]) -> list[Any]:
        request = GetParameters.Request(names=list(param_names))
        reply = self.call(self._param_client(key, "get"), request, resend_after=2.0)
        return [from_param_value(v) for v in reply.values]

    # -- the simulator ---------------------------------------------------------------------------
    def control(self, cmd: str, **args: Any) -> Any:
        return send_control(self.ports["control"], {"cmd": cmd, **args}, timeout=10.0)

    def goals(self, since: float = -math.inf) -> list[tuple[float, int, int]]:
        return [(t, int(i), int(k)) for t, i, k in self.control("servo_goal_log", since=since)]

    def position_replies(self, since: float = -math.inf) -> list[tuple[float, int, int]]:
        return [(t, int(i), int(k)) for t, i, k in
                self.control("servo_position_log", since=since)]

    def servo_states(self) -> dict[int, dict[str, Any]]:
        return {s["id"]: s for s in self.control("servo_state")}

    def violations(self) -> dict[str, Any]:
        return self.control("servo_limit_violations")

    def clear_faults(self) -> None:
        """Every injected fault off; both ports plugged; the board without a boot delay."""
        for cmd, args in (
            ("servo_clear_faults", {}),
            ("replug", {"port": "servo"}),
            ("replug", {"port": "sensor"}),
            ("sensor_corrupt", {"fraction": 0.0}),
            ("sensor_drop", {"fraction": 0.0}),
            ("sensor_stall", {"on": False}),
        ):
            with contextlib.suppress(Exception):
                self.control(cmd, **args)

    # -- health -----------------------------------------------------------------------------------
    def joints_complete(self, since: float) -> Joints | None:
        """The first joint_states after ``since`` that carries all six servos."""
        for j in self.joints.items(since):
            if set(j.names) >= ALL_NAMES:
                return j
        return None

    def problems(self, window: float = 0.5) -> list[str]:
        """What is not normal right now (empty: healthy)."""
        out = []
        now = time.monotonic()
        for label, key in self.processes().items():
            if key not in self.expected_down and not self.alive(key):
                what = label if self.composed else f"{key} node"
                out.append(f"{what} is not running (exit {self.procs[key].popen.poll()})")
        if self.joints_complete(now - window) is None:
            out.append(f"no joint_states with all six servos in the last {window} s")
        for i, series in enumerate(self.forces):
            if not series.items(now - window):
                out.append(f"no finger_{i + 1}/force in the last {window} s")
        if self.alive("grasp"):
            last = self.grasp_states.last()
            if last is None or last[1] not in {"idle", "empty", "lost"}:
                out.append(f"grasp/state is {last[1] if last else 'unknown'}, not idle")
        return out

    def recover(self) -> None:
        """Back to normal without a restart if possible: faults off, the grasp released."""
        self.clear_faults()
        last = self.grasp_states.last()
        if self.alive("grasp") and last and last[1] not in {
                "idle", "empty", "lost"}:
            with contextlib.suppress(Exception):
                self.call(self.release_srv, Trigger.Request(), timeout=5.0)
        try:
            self.wait_ready(8.0)
        except TimeoutError:
            self.restart()

    def wait_ready(self, timeout: float) -> None:
        wait_for(lambda: not self.problems(), timeout,
                 "the stack to work (joint_states, forces, nodes)", poll=0.05)
        wait_for(lambda: self.height_pub.get_subscription_count() > 0, timeout,
                 "the kinematics node on palm/height_cmd")
        wait_for(lambda: self.targets_pub.get_subscription_count() > 0, timeout,
                 "the driver on servo/targets")

    def wait_command_paths(self, timeout: float) -> None:
        """Wait until a palm height (through the kinematics node) and a finger target reach
        the bus.  The client seeing every node is not enough: the kinematics node and the
        driver discover each other on their own, which took over 2 s at a load of 11 (the
        kinematics node then drops a command kept for the driver, as it should).  Each
        command asks for where the servos are, so nothing moves."""
        t0 = time.monotonic()

        def through() -> bool:
            palm = self.palm.last()
            states = self.servo_states()
            if palm is not None:
                self.height_pub.publish(Float64(data=float(palm[1][2])))
            finger = names.FINGER_SERVOS[0]
            self.targets_pub.publish(joint_state([finger], [angle_of(
                states[FINGER_IDS[0]]["position_ticks"])]))
            written = {g[1] for g in self.goals(since=t0)}
            return PALM_IDS[0] in written and FINGER_IDS[0] in written

        wait_for(through, timeout, "a palm and a finger command on the bus", poll=0.5)

    def wait_still(self, timeout: float = 5.0) -> dict[int, dict[str, Any]]:
        """Wait until no servo moves; returns their states."""
        states: dict[int, dict[str, Any]] = {}

        def still() -> bool:
            nonlocal states
            states = self.servo_states()
            return not any(s["moving"] for s in states.values())

        wait_for(still, timeout, "every servo at rest", poll=0.05)
        return states

    # -- diagnostics ------------------------------------------------------------------------------
    def diag_items(self, suffix: str, since: float = -math.inf,
                   until: float = math.inf) -> list[Diag]:
        """Statuses named ``*suffix`` collected (header stamp) in [since, until]."""
        return [d for d in self.diag.published(since, until) if d.name.endswith(suffix)]

    def diag_latest(self, suffix: str) -> Diag | None:
        items = [d for d in self.diag.items(time.monotonic() - 3.0) if d.name.endswith(suffix)]
        return items[-1] if items else None

    def command_counts(self, key: str, since: float, timeout: float = 5.0) -> dict[str, int]:
        """Node ``key``'s command counters (``accepted``, ``refused``, ``refused: <reason>``,
        ``dropped: <reason>``) from its first ``commands`` status collected after ``since``;
        TimeoutError if none arrives within ``timeout``."""
        name = f"{NODE_NAMES[key]}: commands"
        d = self.wait_diag(name, lambda x: x.name.endswith(name), since, timeout)
        if d is None:
            raise TimeoutError(f"no '{name}' status on /diagnostics within {timeout} s")
        return {k: int(v) for k, v in d.values.items()}

    def stack_clock(self) -> float:
        """The stamp of the newest message this client has from the stack (monotonic): how
        far the stack's own time has come, as far as this client knows (it can lag)."""
        stamps = [x.pub if isinstance(x, Joints | Diag) else x[2]
                  for x in (self.joints.last(), self.palm.last(), self.diag.last(),
                            *(f.last() for f in self.forces)) if x is not None]
        return max(stamps, default=-math.inf)

    def wait_published(self, predicate: Callable[[], T], since: float, timeout: float
                       ) -> T | None:
        """Wait for ``predicate`` (a check of what was published after ``since``, by stamp)
        to hold; None once the stack has published for ``timeout`` past ``since`` without it
        (the stack's time, :meth:`stack_clock`), or ``CATCH_UP_S`` after that on this
        client's clock at the latest.  A client that lags behind a loaded machine then waits
        for what the stack did instead of giving up on it."""
        hard = time.monotonic() + timeout + CATCH_UP_S
        while True:
            value = predicate()
            if value:
                return value
            if self.stack_clock() > since + timeout or time.monotonic() > hard:
                return None
            time.sleep(0.005)

    def wait_diag(self, suffix: str, predicate: Callable[[Diag], bool], since: float,
                  timeout: float) -> Diag | None:
        """The first status named ``*suffix`` collected after ``since`` (header stamp) for which
        ``predicate`` holds, waiting up to ``timeout`` for it to arrive."""
        deadline = time.monotonic() + timeout
        while True:
            for d in self.diag_items(suffix, since):
                if predicate(d):
                    return d
            if time.monotonic() > deadline:
                return None
            time.sleep(0.02)


# -- parameter values -----------------------------------------------------------------------------
def param_value(value: Any) -> ParameterValue:
    """A ParameterValue of the type Python gives ``value`` (lists by their first element)."""
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    if isinstance(value, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    if isinstance(value, str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    if isinstance(value, list) and value and isinstance(value[0], str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=value)
    if isinstance(value, list) and value and isinstance(value[0], float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=value)
    if isinstance(value, list):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER_ARRAY,
                              integer_array_value=[int(v) for v in value])
    raise TypeError(f"no ROS parameter type for {value!r}")


def from_param_value(v: ParameterValue) -> Any:
    t = v.type
    return {
        ParameterType.PARAMETER_BOOL: lambda: v.bool_value,
        ParameterType.PARAMETER_INTEGER: lambda: v.integer_value,
        ParameterType.PARAMETER_DOUBLE: lambda: v.double_value,
        ParameterType.PARAMETER_STRING: lambda: v.string_value,
        ParameterType.PARAMETER_DOUBLE_ARRAY: lambda: list(v.double_array_value),
        ParameterType.PARAMETER_INTEGER_ARRAY: lambda: list(v.integer_array_value),
        ParameterType.PARAMETER_STRING_ARRAY: lambda: list(v.string_array_value),
    }.get(t, lambda: None)()


# -- small helpers ----------------------------------------------------------------------------
def joint_state(names_: Iterable[str], positions: Iterable[float]) -> JointState:
    msg = JointState()
    msg.name = list(names_)
    msg.position = [float(p) for p in positions]
    return msg


def ticks_of(angle: float) -> int:
    return rad_to_ticks(angle)


def angle_of(ticks: int) -> float:
    return ticks_to_rad(ticks)
