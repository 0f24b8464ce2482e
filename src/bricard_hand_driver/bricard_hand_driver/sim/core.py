"""The simulator's event loop: devices on pty links, a physics tick, and a control socket.

Everything runs on one thread so that the simulated hardware is deterministic for a given
sequence of host bytes: the loop waits (``select``) for host bytes, for the next queued reply
to finish its wire time, or for the next physics tick, whichever comes first.

Devices (the servo bus, the sensor board) implement :class:`SimDevice`.  The world (the hand
physics, or a scripted force source) implements :class:`World`.  Tests in the same process
reach the simulator through :meth:`SimCore.call` (thread-safe); tests and tools in another
process send JSON lines to the control socket, each answered by one JSON line.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import queue
import select
import socket
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import Any, Protocol

from .pty_link import PtyLink

ControlHandler = Callable[[dict[str, Any]], Any]


class SimDevice(Protocol):
    """A simulated device behind one pty link."""

    link: PtyLink

    def on_receive(self, data: bytes, arrived_at: float) -> None:
        """Bytes from the host; ``arrived_at`` is when the last one finished on the wire."""

    def tick(self, now: float) -> None:
        """Advance the device's own clock (motion models, streaming)."""


class World(Protocol):
    """The physical world the devices sense and act on (hand physics or scripted forces)."""

    def step(self, now: float) -> None:
        """Advance the physics to ``now``."""


class SimCore:
    """Owns the links, runs the loop, dispatches control commands."""

    def __init__(self, tick_hz: float = 1000.0) -> None:
        self.devices: list[SimDevice] = []
        self.worlds: list[World] = []
        self._tick_s = 1.0 / tick_hz
        self._handlers: dict[str, ControlHandler] = {}
        self._calls: queue.SimpleQueue[tuple[Callable[[], Any], Future[Any]]] = queue.SimpleQueue()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._control_sock: socket.socket | None = None
        self._control_clients: dict[socket.socket, bytearray] = {}
        self.control_path: Path | None = None
        self.register("ping", lambda _cmd: "pong")
        self.register("unplug", self._cmd_unplug)
        self.register("replug", self._cmd_replug)

    # -- configuration ------------------------------------------------------------------
    def add_device(self, device: SimDevice) -> None:
        self.devices.append(device)

    def add_world(self, world: World) -> None:
        self.worlds.append(world)

    def register(self, name: str, handler: ControlHandler) -> None:
        """Expose ``handler`` as control command ``name`` (runs on the loop thread)."""
        self._handlers[name] = handler

    def open_control_socket(self, path: Path) -> None:
        """Listen for JSON-line commands on a Unix socket at ``path``."""
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.bind(str(path))
        sock.listen(4)
        sock.setblocking(False)
        self._control_sock, self.control_path = sock, path

    # -- running --------------------------------------------------------------------------
    def start(self) -> None:
        for device in self.devices:
            device.link.open()
        self._thread = threading.Thread(target=self._run, name="hardware-sim", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        os.write(self._wake_w, b"x")
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for device in self.devices:
            device.link.close()
        if self._control_sock is not None:
            self._control_sock.close()
            for client in self._control_clients:
                client.close()
            with contextlib.suppress(FileNotFoundError):
                if self.control_path is not None:
                    self.control_path.unlink()

    def call(self, fn: Callable[[], Any], timeout: float = 5.0) -> Any:
        """Run ``fn`` on the loop thread and return its result (for in-process tests)."""
        if self._thread is None or not self._thread.is_alive():
            return fn()
        future: Future[Any] = Future()
        self._calls.put((fn, future))
        os.write(self._wake_w, b"x")
        return future.result(timeout)

    def command(self, cmd: dict[str, Any]) -> Any:
        """Run one control command given as a dict with key ``cmd`` (on the loop thread)."""
        name = cmd.get("cmd")
        handler = self._handlers.get(str(name))
        if handler is None:
            raise ValueError(f"unknown command {name!r}; known: {sorted(self._handlers)}")
        return handler(cmd)

    # -- loop -------------------------------------------------------------------------------
    def _run(self) -> None:
        _precise_timers()
        next_tick = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            timeout = next_tick - now
            for device in self.devices:
                due = device.link.next_due()
                if due is not None:
                    timeout = min(timeout, due - now)
            by_fd: dict[int, Any] = {self._wake_r: self._wake_r}
            by_fd.update((d.link.fileno(), d) for d in self.devices if d.link.is_open)
            if self._control_sock is not None:
                by_fd[self._control_sock.fileno()] = self._control_sock
                by_fd.update((c.fileno(), c) for c in self._control_clients)
            try:
                ready_fds, _, _ = select.select(list(by_fd), [], [], max(timeout, 0.0))
            except OSError:  # a link was closed by a command between building and waiting
                ready_fds = []
            now = time.monotonic()
            for item in (by_fd[fd] for fd in ready_fds):
                if item is self._wake_r:
                    with contextlib.suppress(BlockingIOError):
                        os.read(self._wake_r, 4096)
                elif item is self._control_sock:
                    self._accept_control()
                elif isinstance(item, socket.socket):
                    self._read_control(item)
                else:
                    data, arrived = item.link.receive(now)
                    if data:
                        item.on_receive(data, arrived)
            self._run_calls()
            if now >= next_tick:
                for world in self.worlds:
                    world.step(now)
                for device in self.devices:
                    device.tick(now)
                next_tick += self._tick_s
                if next_tick < now:  # fell behind (loaded machine): do not try to catch up
                    next_tick = now + self._tick_s
            for device in self.devices:
                device.link.flush_due(time.monotonic())

    def _run_calls(self) -> None:
        while True:
            try:
                fn, future = self._calls.get_nowait()
            except queue.Empty:
                return
            try:
                future.set_result(fn())
            except Exception as exc:  # noqa: BLE001 - handed back to the caller
                future.set_exception(exc)

    # -- control socket ---------------------------------------------------------------------
    def _accept_control(self) -> None:
        assert self._control_sock is not None
        with contextlib.suppress(BlockingIOError):
            client, _ = self._control_sock.accept()
            client.setblocking(False)
            self._control_clients[client] = bytearray()

    def _read_control(self, client: socket.socket) -> None:
        try:
            data = client.recv(65536)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._control_clients.pop(client, None)
            client.close()
            return
        buf = self._control_clients[client]
        buf += data
        while b"\n" in buf:
            line, _, rest = bytes(buf).partition(b"\n")
            buf[:] = rest
            reply = self._dispatch_line(line)
            with contextlib.suppress(OSError):
                client.setblocking(True)
                client.sendall(json.dumps(reply).encode() + b"\n")
                client.setblocking(False)

    def _dispatch_line(self, line: bytes) -> dict[str, Any]:
        try:
            cmd = json.loads(line)
            if not isinstance(cmd, dict):
                raise ValueError("a command is a JSON object with key 'cmd'")
            return {"ok": True, "result": self.command(cmd)}
        except Exception as exc:  # noqa: BLE001 - reported to the client, the sim goes on
            return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}

    def _device_for_port(self, cmd: dict[str, Any]) -> SimDevice:
        port = cmd.get("port")
        for device in self.devices:
            if getattr(device, "port_name", None) == port:
                return device
        names = [getattr(d, "port_name", "?") for d in self.devices]
        raise ValueError(f"unknown port {port!r}; known: {names}")

    def _cmd_unplug(self, cmd: dict[str, Any]) -> None:
        self._device_for_port(cmd).link.unplug()

    def _cmd_replug(self, cmd: dict[str, Any]) -> None:
        self._device_for_port(cmd).link.open()


def _precise_timers() -> None:
    """Linux: 1 us timer slack for this thread (default 50 us), so replies leave when due."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None).prctl(29, 1000, 0, 0, 0)  # PR_SET_TIMERSLACK, nanoseconds


def send_control(path: Path | str, cmd: dict[str, Any], timeout: float = 5.0) -> Any:
    """Send one command to a running simulator's control socket; raise on its error."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(timeout)
        sock.connect(str(path))
        sock.sendall(json.dumps(cmd).encode() + b"\n")
        buf = b""
        while not buf.endswith(b"\n"):
            chunk = sock.recv(65536)
            if not chunk:
                raise ConnectionError("simulator closed the control socket")
            buf += chunk
    reply = json.loads(buf)
    if not reply.get("ok"):
        raise RuntimeError(reply.get("error", "simulator refused the command"))
    return reply.get("result")
