"""A simulated serial device on a pseudo-terminal, with a stable path and real wire timing.

The host opens ``link.path`` with pyserial exactly as it would open ``/dev/ttyUSB0``.  The path
is a symlink to the pty's slave side, so the simulator can make the device vanish (close the
pty, remove the link) and come back at the same path, as a USB adapter does when it is
unplugged and plugged in again.

Bytes the device sends are released at the pace of the configured baud rate (10 bit times per
byte, 8N1): a reply cannot reach the host before the wire could have carried it.  Bytes from
the host are stamped with the time their last bit would have arrived.
"""

from __future__ import annotations

import contextlib
import errno
import os
import pty
import tty
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

BITS_PER_BYTE = 10  # 8N1: start bit, 8 data bits, stop bit


def wire_time_s(n_bytes: int, baud: int) -> float:
    """Seconds the UART needs to carry ``n_bytes`` at ``baud`` (8N1)."""
    return n_bytes * BITS_PER_BYTE / baud


@dataclass(slots=True)
class LinkStats:
    """What crossed the link, for diagnostics and benchmarks."""

    bytes_in: int = 0
    bytes_out: int = 0
    bytes_dropped: int = 0  # written while nobody listened, or discarded by an unplug
    unplugs: int = 0


@dataclass(slots=True)
class _Pending:
    due: float
    data: bytes


@dataclass
class PtyLink:
    """One simulated serial device; single-threaded, driven by the simulator's event loop."""

    path: Path
    baud: int
    stats: LinkStats = field(default_factory=LinkStats)

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        self._master: int | None = None
        self._slave: int | None = None
        self._tx_queue: deque[_Pending] = deque()
        self._tx_free_at = 0.0  # when the simulated UART finishes the bytes already queued
        self._rx_free_at = 0.0

    # -- plug state ---------------------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return self._master is not None

    def open(self) -> None:
        """Create the pty and point ``path`` at it (atomically, so the host never sees a gap)."""
        if self._master is not None:
            return
        master, slave = pty.openpty()
        tty.setraw(slave)  # no echo, no line discipline, before anyone writes
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        tmp = self.path.with_name(self.path.name + ".tmp")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.path)
        self._tx_queue.clear()
        self._tx_free_at = self._rx_free_at = 0.0

    def close(self) -> None:
        """Make the device vanish: the host's open port gets an I/O error, the path disappears."""
        if self._master is None:
            return
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        self._master = self._slave = None
        self.stats.bytes_dropped += sum(len(p.data) for p in self._tx_queue)
        self._tx_queue.clear()

    def unplug(self) -> None:
        self.stats.unplugs += 1
        self.close()

    # -- event-loop interface -----------------------------------------------------------
    def fileno(self) -> int:
        if self._master is None:
            raise ValueError(f"{self.path} is unplugged")
        return self._master

    def receive(self, now: float) -> tuple[bytes, float]:
        """Read what the host wrote; returns (bytes, time the last byte finished arriving)."""
        if self._master is None:
            return b"", now
        try:
            data = os.read(self._master, 4096)
        except BlockingIOError:
            return b"", now
        except OSError as exc:  # EIO: no process has the slave open; nothing to read
            if exc.errno == errno.EIO:
                return b"", now
            raise
        self.stats.bytes_in += len(data)
        start = max(now, self._rx_free_at)
        self._rx_free_at = start + wire_time_s(len(data), self.baud)
        return data, self._rx_free_at

    def send(self, data: bytes, now: float, delay_s: float = 0.0) -> float:
        """Queue ``data`` to leave the device after ``delay_s``, paced at the baud rate.

        Returns the time its last byte reaches the host.
        """
        if self._master is None or not data:
            return now
        start = max(now + delay_s, self._tx_free_at)
        self._tx_free_at = start + wire_time_s(len(data), self.baud)
        self._tx_queue.append(_Pending(self._tx_free_at, bytes(data)))
        return self._tx_free_at

    def next_due(self) -> float | None:
        return self._tx_queue[0].due if self._tx_queue else None

    def flush_due(self, now: float) -> None:
        """Write every queued chunk whose wire time has elapsed."""
        while self._tx_queue and self._tx_queue[0].due <= now and self._master is not None:
            chunk = self._tx_queue.popleft().data
            try:
                written = os.write(self._master, chunk)
            except (BlockingIOError, OSError):
                written = 0  # nobody reading and the pty buffer is full: the bytes are lost
            self.stats.bytes_out += written
            self.stats.bytes_dropped += len(chunk) - written
