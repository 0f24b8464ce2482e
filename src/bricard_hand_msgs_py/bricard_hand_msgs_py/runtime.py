"""How every Bricard node process starts and stops (the one piece of boilerplate they share).

SIGINT and SIGTERM both end the spin loop, so the node's ``close`` runs (the driver relaxes
the servos) while the ROS context is still valid; rclpy's own handlers would invalidate the
context first.  The handler only sets a flag and wakes the executor (``Executor.wake``):
raising KeyboardInterrupt from it (the first version) could land inside rclpy's conversion of
an incoming message, where pybind11 turned it into a RuntimeError that skipped ``close``.

The executor is rclpy's EventsExecutor (``rclpy.experimental``, in Jazzy since 7.1.4): it
keeps its wait set and event queue in C++, where the SingleThreadedExecutor rebuilds a wait
set in Python for every callback; the hand's command and sensor topics cost a third of the
CPU per message so (``tools/profile_idle.py --commands 100``, CHANGELOG.md).  It runs no
coroutine service callbacks and no guard conditions in this rclpy, so no node uses them
(the driver's ``tare`` waits on a thread of its own, :mod:`bricard_hand_driver.driver_node`).
``BRICARD_HAND_EXECUTOR=single`` chooses rclpy's SingleThreadedExecutor instead, and an
rclpy without the EventsExecutor gets that one too; the executor in use is logged.

A node whose parameters make no valid hand raises ValueError while it is built: the process
logs ``refused to start: <the parameter and the reason>`` and exits with status 2.

Before rclpy starts, Fast DDS is asked for non-blocking sends, and a setting that can still
let a dead network peer stall the process is logged (:mod:`.dds_network`).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from types import FrameType
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .dds_network import BUILTIN_TRANSPORTS, blocking_send_risk, nonblocking_dds_send

#: The environment variable that chooses the executor: ``events`` (the default) or ``single``.
EXECUTOR_ENV = "BRICARD_HAND_EXECUTOR"
EXECUTORS = ("events", "single")


def executor_choice() -> str:
    """``events`` or ``single``, from :data:`EXECUTOR_ENV`; ValueError for anything else."""
    choice = os.environ.get(EXECUTOR_ENV, "").strip().lower() or EXECUTORS[0]
    if choice not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV}={choice!r}: allowed {', '.join(EXECUTORS)}")
    return choice


def make_executor(choice: str, context: Context | None = None) -> Executor:
    """rclpy's EventsExecutor for ``events`` (its SingleThreadedExecutor where this rclpy has
    none), the SingleThreadedExecutor for ``single``; on ``context`` (default: rclpy's)."""
    if choice == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            return SingleThreadedExecutor(context=context)
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def run_node(
    make_node: Callable[[], Node],
    args: list[str] | None = None,
    close: Callable[[Node], None] | None = None,
) -> None:
    """Init rclpy, build the node, spin until SIGINT/SIGTERM, then ``close`` it and shut down."""
    run_nodes([(make_node, close)], args)


def run_nodes(
    nodes: Sequence[tuple[Callable[[], Node], Callable[[Node], None] | None]],
    args: list[str] | None = None,
) -> None:
    """Several nodes in one process and one executor (rclpy's composition).

    ``nodes`` are (factory, close) pairs, built in order and closed in reverse, each close
    before any node is destroyed: the grasp controller stops before the driver relaxes.
    """
    try:
        choice = executor_choice()
    except ValueError as exc:
        print(f"refused to start: {exc}", file=sys.stderr)
        raise SystemExit(2) from exc
    stop = threading.Event()
    wake: list[Any] = []  # the executor, once it exists
    transports = nonblocking_dds_send()

    def request_stop(_signum: int, _frame: FrameType | None) -> None:
        stop.set()
        for executor in wake:
            executor.wake()

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    built: list[tuple[Node, Callable[[Node], None] | None]] = []
    refused: ValueError | None = None
    try:
        for make_node, close in nodes:
            try:
                built.append((make_node(), close))
            except ValueError as exc:  # a parameter no valid hand has: say which, and why
                refused = exc
                rclpy.logging.get_logger("bricard_hand").fatal(f"refused to start: {exc}")
                raise
        log = built[0][0].get_logger()
        if transports is not None:
            log.info(f"{BUILTIN_TRANSPORTS}={transports}: sends never wait for the network")
        if (risk := blocking_send_risk()) is not None:
            log.warning(risk)
        executor = make_executor(choice)
        log.info(f"executor: {type(executor).__name__} ({EXECUTOR_ENV}: "
                 f"{', '.join(EXECUTORS)})")
        wake.append(executor)
        for node, _ in built:
            executor.add_node(node)
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.5)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError:
        if refused is None:
            raise
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut cleanup
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        for node, close in reversed(built):
            if close is not None:
                close(node)
        for node, _ in reversed(built):
            node.destroy_node()
        rclpy.try_shutdown()
    if refused is not None:
        raise SystemExit(2)
