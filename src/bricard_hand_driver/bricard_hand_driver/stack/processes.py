"""Starting the whole stack as processes: the simulator, the nodes, a client node.

Nodes are started from a colcon install tree exactly as ``ros2 run`` starts them (the
executable in ``install/<pkg>/lib/<pkg>/``, after sourcing ``install/setup.sh``), with a
parameter file and ``-p`` overrides for the simulator's port paths.  Nothing happens at
import: the workspace root is looked up when a process is started (``BRICARD_WS``, else the
current directory), and the environment the stacks need is set by an explicit
:func:`~bricard_hand_driver.stack.environment.prepare_environment`.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import select
import signal
import subprocess
import threading
import time
import traceback
import weakref
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, TypeVar

#: The environment variable naming the workspace (the repository checkout with install/).
WS_ENV = "BRICARD_WS"


def workspace_root() -> Path:
    """The workspace the stacks are started from: ``BRICARD_WS``, else the current directory."""
    return Path(os.environ.get(WS_ENV) or Path.cwd()).resolve()


def install_dir() -> Path:
    """The workspace's colcon install tree."""
    return workspace_root() / "install"


NAMESPACE = "/bricard_hand"
T = TypeVar("T")


def executable(package: str, name: str) -> Path:
    """An installed node or tool, where ``ros2 run`` finds it; FileNotFoundError if absent."""
    path = install_dir() / package / "lib" / package / name
    if not path.is_file():
        raise FileNotFoundError(
            f"{path} is missing: build the workspace first (colcon build, or make test)"
        )
    return path


PR_SET_PDEATHSIG = 1


def _term_when_parent_dies() -> None:
    """In the child, before exec: SIGTERM it when the process that started it dies."""
    import ctypes

    ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


class Process:
    """A child process with its output in a log file; stopped with SIGINT, then harder.

    It runs in a session of its own (a Ctrl-C in the terminal reaches only the parent, which
    stops its children in order), so a parent killed outright would leave it running: the
    child asks Linux for a SIGTERM when that happens (``PR_SET_PDEATHSIG``; it survives the
    exec).  Linux sends it when the *thread* that started the child ends, so only children
    started from the main thread ask for it.
    """

    def __init__(self, cmd: Sequence[str], log: Path, stdout_pipe: bool = False) -> None:
        self.cmd = list(cmd)
        self.log_path = log
        self._log = log.open("wb")
        on_main_thread = threading.current_thread() is threading.main_thread()
        self.popen = subprocess.Popen(  # noqa: S603 - our own executables
            ["bash", "-c", '. "$0/setup.sh" && exec "$@"', str(install_dir()), *self.cmd],
            cwd=workspace_root(),
            stdout=subprocess.PIPE if stdout_pipe else self._log,
            stderr=self._log,
            start_new_session=True,
            preexec_fn=_term_when_parent_dies if on_main_thread else None,  # noqa: PLW1509
        )

    def read_json_line(self, timeout: float = 20.0) -> dict[str, Any]:
        assert self.popen.stdout is not None
        deadline = time.monotonic() + timeout
        buf = b""
        while not buf.endswith(b"\n"):
            left = deadline - time.monotonic()
            if left <= 0 or self.popen.poll() is not None:
                raise RuntimeError(f"no JSON line from {self.cmd[0]}: {self.log_text()[-4000:]}")
            ready, _, _ = select.select([self.popen.stdout], [], [], left)
            if ready:
                buf += os.read(self.popen.stdout.fileno(), 4096)
        return json.loads(buf)

    def alive(self) -> bool:
        return self.popen.poll() is None

    def signal(self, sig: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.popen.pid, sig)

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then SIGTERM, then SIGKILL; returns the exit code."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.popen.poll() is not None:
                break
            self.signal(sig)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.popen.wait(timeout)
        self._log.close()
        return self.popen.returncode

    def log_text(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")


#: Niceness of the simulated hardware the harness starts (``hardware_sim --nice``): a servo
#: or a board answers on time however busy the host is, so on a loaded machine the stand-in
#: must not be what is late (seen: a simulator starved for 2-55 ms at a time during the
#: malformed barrage at load 2 missed the driver's reply deadlines, and the driver rightly
#: declared every servo lost).  The nodes under test keep the default priority.  Not for
#: the MuJoCo world or the firmware emulator, whose stepping would take the CPU the nodes
#: need: the planar world and the Python board cost little.
SIM_NICE = -10


def sim_args(*args: str) -> tuple[str, ...]:
    """``args`` for hardware_sim with the harness's defaults: the physics from
    ``BRICARD_SIM_PHYSICS`` unless ``args`` choose one, and :data:`SIM_NICE` unless the
    simulator steps MuJoCo or emulates the firmware."""
    physics = os.environ.get("BRICARD_SIM_PHYSICS", "")
    if physics and "--physics" not in args and "--no-physics" not in args:
        args = ("--physics", physics, *args)
    chosen = args[args.index("--physics") + 1] if "--physics" in args[:-1] else "planar"
    heavy = chosen == "mujoco" or any(a.startswith("--sensor-firmware") for a in args)
    if not heavy and "--nice" not in args:
        args = (*args, "--nice", str(SIM_NICE))
    return args


def start_sim(tmp: Path, *args: str) -> tuple[Process, dict[str, Any]]:
    """``hardware_sim`` in ``tmp``; returns the process and its ports.

    ``BRICARD_SIM_PHYSICS=mujoco`` in the environment runs every stack started here (the
    integration tests, the benches) in the MuJoCo world unless ``args`` choose one.
    """
    args = sim_args(*args)
    sim = Process(
        [str(executable("bricard_hand_driver", "hardware_sim")), "--dir", str(tmp), *args],
        tmp / "hardware_sim.log",
        stdout_pipe=True,
    )
    return sim, sim.read_json_line()


def start_node(
    tmp: Path,
    package: str,
    name: str,
    params: dict[str, Any] | None = None,
    params_file: Path | None = None,
    namespace: str = NAMESPACE,
) -> Process:
    """Start an installed node in ``namespace`` (default the hand's) with ``params_file``
    (default the workspace's ``config/sim.yaml``) and ``params`` as ``-p`` overrides."""
    params_file = params_file or workspace_root() / "config" / "sim.yaml"
    cmd = [str(executable(package, name)), "--ros-args", "-r", f"__ns:={namespace}"]
    cmd += ["--params-file", str(params_file)]
    for key, value in (params or {}).items():
        cmd += ["-p", f"{key}:={json.dumps(value) if not isinstance(value, str) else value}"]
    stem = name if namespace == NAMESPACE else f"{namespace.strip('/').replace('/', '_')}_{name}"
    return Process(cmd, tmp / f"{stem}.log")


#: How the hand's nodes run: ``composed`` is ``hand_node`` (the three nodes in one process,
#: the grasp controller attached to the driver), ``separate`` the three executables.
LAYOUTS = ("composed", "separate")


def layouts_arg(text: str) -> list[str]:
    """An argparse type: a comma-separated list of ``LAYOUTS`` (benches run each in turn)."""
    import argparse

    layouts = [x.strip() for x in text.split(",") if x.strip()]
    unknown = [x for x in layouts if x not in LAYOUTS]
    if unknown or not layouts:
        raise argparse.ArgumentTypeError(
            f"{text!r}: comma-separated layouts, each one of {', '.join(LAYOUTS)}")
    return layouts


def start_hand(tmp: Path, ports: dict[str, Any], layout: str = "composed",
               params: dict[str, Any] | None = None, namespace: str = NAMESPACE,
               shared: dict[str, Any] | None = None) -> list[Process]:
    """The driver, kinematics node and grasp controller on the simulator's ``ports``, in
    ``layout``, in ``namespace``; the grasp controller's process last.  ``params`` go to the
    driver, ``shared`` to every node (e.g. the hand's ``prefix``)."""
    common = dict(shared or {})
    driver = {"servo_port": ports["servo_port"], "sensor_port": ports["sensor_port"],
              **common, **(params or {})}
    if layout == "composed":
        return [start_node(tmp, "bricard_hand_driver", "hand_node", driver,
                           namespace=namespace)]
    if layout != "separate":
        raise ValueError(f"layout {layout!r}: one of {', '.join(LAYOUTS)}")
    return [
        start_node(tmp, "bricard_hand_driver", "driver_node", driver, namespace=namespace),
        start_node(tmp, "bricard_hand_kinematics", "kinematics_node", common,
                   namespace=namespace),
        start_node(tmp, "bricard_hand_driver", "grasp_node", common, namespace=namespace),
    ]


def wait_for(predicate: Callable[[], T], timeout: float, what: str, poll: float = 0.01) -> T:
    """Poll ``predicate`` until it returns something truthy; fail naming ``what``."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll)


def until_ready(request: Callable[[], Any], timeout: float = 15.0, poll: float = 0.2) -> Any:
    """A Trigger ``request()`` made again while the grasp controller answers "try again
    shortly" (a controller that DDS has not yet matched with the driver, right after a
    start, refuses so); returns the first other reply, or the last after ``timeout``."""
    deadline = time.monotonic() + timeout
    reply = request()
    while not reply.success and "try again" in reply.message and time.monotonic() < deadline:
        time.sleep(poll)
        reply = request()
    return reply


def call_service(client: Any, request: Any, what: str, timeout: float = 20.0,
                 resend_after: float | None = None, poll: float = 0.01) -> Any:
    """The reply to ``request`` on ``client`` (waiting for the service first), within ``timeout``.

    ``resend_after``: for a request that may be made twice (a query, a parameter change, a
    stop), the seconds after which it is sent again while no reply came.  rmw_fastrtps drops
    a reply when the server has not matched the client's reply reader within 100 ms of the
    request ("client will not receive response"): on a loaded host a new client's first
    request can go unanswered, and the same request sent again, once discovery has finished,
    is answered.  A request that must not run twice (a grasp, a tare) is sent once."""
    deadline = time.monotonic() + timeout
    if not client.wait_for_service(timeout_sec=timeout):
        raise TimeoutError(f"{what}: {client.srv_name} not available after {timeout} s")
    while True:
        future = client.call_async(request)
        end = deadline if resend_after is None else min(deadline, time.monotonic() + resend_after)
        while not future.done() and time.monotonic() < end:
            time.sleep(poll)
        if future.done():
            return future.result()
        client.remove_pending_request(future)
        if time.monotonic() >= deadline:
            raise TimeoutError(f"timed out after {timeout} s waiting for {what}")


class TriggerClients:
    """std_srvs/Trigger clients of one node, made when the test stack starts and kept.

    A request that must not run twice (a grasp, a tare) is sent once (see
    :func:`call_service`), so it goes out on a client the server has discovered long before:
    the first reply to a client made just before its request is the one a loaded host drops."""

    def __init__(self, node: Any, *services: str) -> None:
        from std_srvs.srv import Trigger

        self._node, self._type = node, Trigger
        self._clients = {s: node.create_client(Trigger, s) for s in services}

    def call(self, service: str, timeout: float = 20.0) -> Any:
        """The reply of ``service`` (a client made now if it was not made at start)."""
        if service not in self._clients:
            self._clients[service] = self._node.create_client(self._type, service)
        return call_service(self._clients[service], self._type.Request(), f"{service} reply",
                            timeout)


class SpinThreadCalls:
    """Runs callables on the thread that spins ``node`` and returns their results.

    rclpy's ActionClient sends a goal (result, cancel) request first and registers the
    future that waits for its reply after: called from another thread than the one
    spinning, a reply the spinning thread takes in between is dropped ("Ignoring unexpected
    goal response") and the future never completes (seen: a goal to the in-process hand
    answered within that gap, and the test waited 20 s for nothing).  Called on the spinning
    thread, the request and the registration cannot be split."""

    def __init__(self, node: Any) -> None:
        self._queue: queue.SimpleQueue[tuple[Callable[[], Any], threading.Event, list[Any]]] = (
            queue.SimpleQueue())
        self._guard = node.create_guard_condition(self._run)

    def _run(self) -> None:
        while True:
            try:
                fn, done, box = self._queue.get_nowait()
            except queue.Empty:
                return
            try:
                box.append((True, fn()))
            except Exception as exc:  # noqa: BLE001 - raised again in the caller's thread
                box.append((False, exc))
            done.set()

    def call(self, fn: Callable[[], T], timeout: float = 10.0) -> T:
        """``fn()`` on the spinning thread; its exception is raised here."""
        done, box = threading.Event(), []
        self._queue.put((fn, done, box))
        self._guard.trigger()
        if not done.wait(timeout):
            raise TimeoutError(f"the spinning thread did not run a call within {timeout} s")
        ok, value = box[0]
        if not ok:
            raise value
        return value


_SPIN_CALLS: weakref.WeakKeyDictionary[Any, SpinThreadCalls] = weakref.WeakKeyDictionary()


def on_spin_thread(node: Any, fn: Callable[[], T], timeout: float = 10.0) -> T:
    """``fn()`` on the thread that spins ``node`` (one :class:`SpinThreadCalls` per node).

    For entities made and destroyed while the node spins: destroyed from another thread,
    one under a wait in progress makes rclpy raise ``InvalidHandle`` in the spinning thread
    (ros2/rclpy#1142)."""
    calls = _SPIN_CALLS.get(node)
    if calls is None:
        calls = _SPIN_CALLS[node] = SpinThreadCalls(node)
    return calls.call(fn, timeout)


@contextlib.contextmanager
def ros_client_node(name: str = "bricard_client", namespace: str = NAMESPACE,
                    executor_kind: str = "single") -> Iterator[Any]:
    """An rclpy node (in ``namespace``) spun in a background thread; yields it.

    ``executor_kind`` is one of ``bricard_hand_msgs_py.runtime.EXECUTORS``: ``single`` (rclpy's
    SingleThreadedExecutor, the default: action clients need its guard conditions) or
    ``events`` for a client that takes the hand's high-rate topics on a loaded host and must
    not be slower than the hand (on the SingleThreadedExecutor, the fault suite's client,
    taking joint_states, palm/state and three forces, fell 10 s behind them at load 2)."""
    import rclpy

    from bricard_hand_msgs_py.runtime import make_executor

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(name, namespace=namespace, context=context)
    executor = make_executor(executor_kind, context)
    executor.add_node(node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set() and context.ok():
            try:
                executor.spin_once(timeout_sec=0.1)
            except Exception:  # noqa: BLE001 - a failed callback must not end the spinning
                # Printed like an uncaught exception, but the node keeps spinning: a dead spin
                # thread would leave every later reply of the run unanswered.
                if context.ok() and not stop.is_set():
                    traceback.print_exc()

    thread = threading.Thread(target=spin, name=f"{name}-spin", daemon=True)
    thread.start()
    try:
        yield node
    finally:
        # The spin thread ends before the executor and the node go: shut down under a wait
        # in progress, its guard condition raised InvalidHandle in that thread.
        stop.set()
        thread.join(timeout=10)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
