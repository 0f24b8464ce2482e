"""Feetech bus client over pyserial: one port, one lock, deadlines from the wire time.

Every transaction: drop stale input, write the request, then wait with ``select`` (never a
``timeout=0`` busy-poll) until the expected status packets arrived or a deadline computed
from the bytes on the wire, the servos' return delays and an adapter margin has passed.  A
:class:`~.codec.StatusParser` resynchronises on garbage, so a corrupted or missing reply in a
SYNC READ costs only that servo: the others' data and error bytes still arrive.  An adapter
that echoes the request (some half-duplex boards do) is detected and the echo discarded.

Errors follow :mod:`bricard_hand_driver.errors`: port trouble is :class:`TransportError`, a
reply that never came is :class:`HandTimeoutError`, a corrupted one that retries could not
repair is :class:`ProtocolError`.  Error bits in a status byte are data (the servo still
answers): they are returned (``ServoState.error``, :meth:`FeetechBus.read_status`) and kept in
:attr:`BusStats.last_error`, never raised.
"""

from __future__ import annotations

import contextlib
import enum
import os
import select
import struct
import termios
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple, TypeVar

import serial

from ..errors import (
    ConfigurationError,
    HandTimeoutError,
    ProtocolError,
    TransportError,
)
from . import codec
from .bus_setup import BusSetupOperations
from .codec import Instruction, StatusPacket
from .control_table import (
    FACTORY_UNLOAD_CONDITION,
    MODELS,
    STS,
    STS_SERIES,
    ByteOrder,
    ErrorBit,
    Register,
    ServoSeries,
    error_names,
)
from .units import load_to_fraction, speed_to_rad_s, ticks_to_rad, voltage_to_volts

T = TypeVar("T")
BITS_PER_BYTE = 10  # 8N1
STATE_ADDRESS = 56  # present position .. present temperature, one SYNC READ
STATE_LENGTH = 8
TWIN_QUIET_S = 0.05  # [s] of a quiet line before a retried PING's twin replies are believed
SLEEP_OVERSHOOT_S = 100e-6  # [s] how late a sleeping thread may wake (timer slack + wake-up)
DEAD_AFTER_MISSES = 3  # a servo missing this many cycles in a row is not retried in sync reads


class ServoState(NamedTuple):
    """Addresses 56-63 of one servo plus the status error byte of its reply (raw units).

    A NamedTuple, not a frozen dataclass: six are built every bus cycle, on the path
    between the last reply and the next request, and a tuple builds about 3x faster.
    """

    servo_id: int
    position: int  # steps, sign-magnitude decoded
    speed: int  # steps/s (see docs/feetech.md on the unit)
    load: int  # 0.1 % of full duty, signed
    voltage: int  # 0.1 V
    temperature: int  # degC
    error: int  # status error byte (ErrorBit)

    @property
    def position_rad(self) -> float:
        return ticks_to_rad(self.position)

    @property
    def speed_rad_s(self) -> float:
        return speed_to_rad_s(self.speed)

    @property
    def load_fraction(self) -> float:
        return load_to_fraction(self.load)

    @property
    def voltage_v(self) -> float:
        return voltage_to_volts(self.voltage)

    @property
    def error_names(self) -> tuple[str, ...]:
        return error_names(self.error)


class MissReason(enum.Enum):
    TIMEOUT = "timeout"  # nothing valid arrived from this servo before the deadline
    CHECKSUM = "checksum"  # bytes arrived but failed the checksum (counted, retried)


@dataclass(frozen=True, slots=True)
class Miss:
    """Marker in a sync-read result: this servo's reply did not arrive intact."""

    servo_id: int
    reason: MissReason


@dataclass(frozen=True, slots=True)
class ServoInfo:
    """What :meth:`FeetechBus.connect` read from one servo."""

    servo_id: int
    model_number: int
    model_name: str | None
    firmware: tuple[int, int]
    byte_order: ByteOrder
    operating_mode: int
    phase: int
    min_angle_limit: int
    max_angle_limit: int
    position_offset: int
    return_delay: int  # raw, 2 us units (unconfirmed on STS)
    response_status_level: int
    lock: int
    unload_condition: int  # the status bits that turn its torque off (register 19)

    @property
    def multi_turn(self) -> bool:
        return self.min_angle_limit == 0 and self.max_angle_limit == 0


@dataclass(slots=True)
class BusStats:
    """Counters for diagnostics; :attr:`FeetechBus.stats` returns a copy."""

    transactions: int = 0  # requests that expected replies (each attempt)
    packets_sent: int = 0
    replies: int = 0
    timeouts: int = 0  # attempts (per servo in a sync read) without a valid reply
    checksum_errors: int = 0
    protocol_errors: int = 0  # valid packets we did not ask for (wrong ID, length, duplicate)
    retries: int = 0
    echoes_discarded: int = 0
    bytes_discarded: int = 0
    consecutive_misses: dict[int, int] = field(default_factory=dict)
    total_misses: dict[int, int] = field(default_factory=dict)
    last_error: dict[int, int] = field(default_factory=dict)

    def copy(self) -> BusStats:
        return BusStats(self.transactions, self.packets_sent, self.replies, self.timeouts,
                        self.checksum_errors, self.protocol_errors, self.retries,
                        self.echoes_discarded, self.bytes_discarded,
                        dict(self.consecutive_misses), dict(self.total_misses),
                        dict(self.last_error))


@dataclass(slots=True)
class _Outcome:
    got: dict[int, Any]  # id -> the reply as the exchange's ``make`` built it
    checksum_errors: int
    extra: int  # valid packets beyond those asked for (duplicates / strangers)
    strangers: int = 0  # of those, packets from IDs not asked (late replies to earlier requests)


def _speed_raw(value: int) -> int:
    if not -32767 <= value <= 32767:
        raise ValueError(f"goal_speed: {value} is outside -32767..32767")
    return value if value >= 0 else (-value | 0x8000)


class FeetechBus(BusSetupOperations):
    """A Feetech STS (or SCS) bus behind one serial port; thread-safe (one lock).

    The cycle path (SYNC WRITE of goals, SYNC READ of state) and the connect checks live
    here; scanning, probing and EEPROM writes (IDs, limits) come from
    :class:`~.bus_setup.BusSetupOperations`.

    ``url`` is anything :func:`serial.serial_for_url` opens: a device path (opened
    exclusively), a simulator pty, ``loop://``, ``socket://``, ``spy://``.
    """

    def __init__(
        self,
        url: str,
        baud: int = 1_000_000,
        *,
        series: ServoSeries = STS_SERIES,
        retries: int = 2,
        adapter_margin_s: float = 0.004,
        return_delay_s: float = 0.0,
        echo: bool | None = None,
        open_port: bool = True,
    ) -> None:
        """``adapter_margin_s``: USB/bridge latency allowance added to every deadline.

        ``return_delay_s``: per-reply allowance (raised at connect to what the servos report).
        ``echo``: True/False if you know whether the adapter echoes TX; None detects it.
        """
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        self.url = url
        self.baud = baud
        self.series = series
        self.retries = retries
        self.adapter_margin_s = adapter_margin_s
        self.return_delay_s = return_delay_s
        self.echo = echo
        self._byte_s = BITS_PER_BYTE / baud
        self._lock = threading.Lock()
        self._port: serial.SerialBase | None = None
        self._fd: int | None = None
        self._parser = codec.StatusParser()
        self._stats = BusStats()
        self._info: dict[int, ServoInfo] = {}
        self._sync_read_cache: dict[tuple[int, int, tuple[int, ...]], bytes] = {}
        self._big = series.byte_order is ByteOrder.BIG
        # position, speed, load (raw 16-bit words), voltage, temperature: addresses 56-63
        self._state_struct = struct.Struct(">HHHBB" if self._big else "<HHHBB")
        # False whenever stale bytes may be waiting (deadline passed, stray packets, an echo
        # of a packet without reply): the next send flushes the input first.
        self._input_clean = False
        if open_port:
            self.open()

    # -- lifecycle -----------------------------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return self._port is not None

    def open(self) -> None:
        """Open the port; TransportError if it is missing, busy or not permitted."""
        with self._lock:
            self._open_unlocked()

    def _open_unlocked(self) -> None:
        if self._port is not None:
            return
        kwargs: dict[str, object] = {"baudrate": self.baud, "timeout": 0.1, "write_timeout": 1.0}
        if "://" not in self.url:
            kwargs["exclusive"] = True  # a second driver on the same bus would garble it
        try:
            port = serial.serial_for_url(self.url, **kwargs)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise TransportError(f"cannot open servo port {self.url}: {exc}") from exc
        fd: int | None = None
        try:
            fd = port.fileno()  # type: ignore[attr-defined]
        except (AttributeError, NotImplementedError, OSError, serial.SerialException):
            fd = None
        self._port, self._fd = port, fd
        self._parser.reset()
        self._input_clean = False

    def close(self) -> None:
        """Close the port (idempotent)."""
        with self._lock:
            self._close_unlocked()

    def _close_unlocked(self) -> None:
        port, self._port, self._fd = self._port, None, None
        if port is not None:
            with contextlib.suppress(Exception):
                port.close()

    def reopen(self) -> None:
        """Close and open again at the same URL (after the adapter was unplugged)."""
        with self._lock:
            self._close_unlocked()
            self._open_unlocked()

    def __enter__(self) -> FeetechBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def stats(self) -> BusStats:
        with self._lock:
            return self._stats.copy()

    def consecutive_misses(self) -> dict[int, int]:
        """Per servo, the reads it missed in a row (a copy): what a bus cycle checks, without
        copying all of :attr:`stats`."""
        with self._lock:
            return dict(self._stats.consecutive_misses)

    def status_byte(self, servo_id: int) -> int:
        """The status error byte of ``servo_id``'s newest reply, to whatever it answered (a
        SYNC READ, a WRITE's acknowledgement), 0 before its first.  Not under the bus lock: a
        caller never waits for a transaction in progress (one dict lookup)."""
        return self._stats.last_error.get(servo_id, 0)

    @property
    def servos(self) -> dict[int, ServoInfo]:
        """What the last :meth:`connect` found, by ID."""
        return dict(self._info)

    # -- raw I/O (lock held) --------------------------------------------------------------------
    def _fail(self, what: str, exc: BaseException) -> TransportError:
        self._close_unlocked()
        return TransportError(f"servo port {self.url}: {what} failed ({exc}); call reopen()")

    def _send(self, packet: bytes, *, reply: bool = False) -> None:
        """Write ``packet``; ``reply=True`` when the caller will read the answer itself."""
        port = self._port
        if port is None:
            raise TransportError(f"servo port {self.url} is not open; call open() or reopen()")
        fd = self._fd
        try:
            if fd is not None:
                if not self._input_clean:
                    termios.tcflush(fd, termios.TCIFLUSH)  # stale bytes of an earlier exchange
                written = os.write(fd, packet)
                if written < len(packet):
                    port.write(packet[written:])
            else:
                if not self._input_clean:
                    port.reset_input_buffer()
                port.write(packet)
        except (OSError, serial.SerialException, termios.error) as exc:
            raise self._fail("write", exc) from exc
        self._stats.packets_sent += 1
        self._input_clean = reply or self.echo is False

    def _receive(self, deadline: float) -> bytes:
        """Bytes that arrive before ``deadline``; once it has passed, only bytes already
        waiting (b"" when there are none).

        A thread that the host did not run until after the deadline (a busy robot computer)
        still takes a reply that arrived in time: counting it as a miss would hold a servo
        group for the host's load, not the servo's.
        """
        port = self._port
        if port is None:
            raise TransportError(f"servo port {self.url} is not open; call reopen()")
        remaining = max(deadline - time.monotonic(), 0.0)
        fd = self._fd
        if remaining == 0.0 and fd is None:
            return b""
        try:
            if fd is not None:
                ready, _, _ = select.select((fd,), (), (), remaining)
                if not ready:
                    return b""
                data = os.read(fd, 4096)
                if not data:
                    raise OSError("device reported data but returned none (unplugged?)")
                return data
            port.timeout = remaining
            return port.read(max(1, port.in_waiting))
        except BlockingIOError:
            return b""
        except (OSError, serial.SerialException) as exc:
            raise self._fail("read", exc) from exc

    def _exchange(self, request: bytes, ids: Sequence[int], data_len: int, *,
                  wait_full: bool = False, any_of: bool = False, prefix: bytes = b"",
                  make: Callable[[int, int, bytes], Any] = StatusPacket) -> _Outcome:
        """Send ``request``; collect one status packet of ``data_len`` bytes per ID in ``ids``.

        Each reply becomes ``make(id, error, data)`` as it arrives (the cycle decodes a
        servo's state there, while the later replies are still on the wire).

        Returns early when every ID answered, or (replies come in ID order) when the last
        one did.  ``wait_full`` listens until the deadline to catch duplicate answers;
        ``any_of`` expects one reply from any of ``ids``.  ``prefix`` (a packet without a
        reply, e.g. the cycle's SYNC WRITE) leaves in the same write, saving a syscall and a
        wake-up of the adapter.
        """
        stats = self._stats
        parser = self._parser
        parser.reset()
        parser.exact_len = data_len + 2
        n = 1 if any_of else len(ids)
        echo = self.echo
        if prefix:
            request = prefix + request  # what goes out (and what an adapter echoes)
        wire = len(request) * (2 if echo else 1) + n * (data_len + 6)
        sent = time.monotonic()
        deadline = sent + wire * self._byte_s + n * self.return_delay_s + self.adapter_margin_s
        self._send(request, reply=True)
        stats.transactions += 1
        if n > 1 and not wait_full:
            # The wire cannot deliver the first n-1 replies sooner than this: sleep through
            # them instead of waking once per reply, and take them in one read while the
            # last reply is still on the wire.
            early = (len(request) * (2 if echo else 1) + (n - 1) * (data_len + 6)) * self._byte_s
            wait = sent + early - SLEEP_OVERSHOOT_S - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        pending = set(ids)
        last = ids[-1]
        got: dict[int, Any] = {}
        last_error = stats.last_error
        extra = strangers = 0
        cksum_before = parser.stats.checksum_errors
        discarded_before = parser.stats.bytes_discarded
        # Echo handling.  Unknown (None): the reply stream may start with our request.  Known
        # (True): our request is somewhere ahead, possibly behind a late echo of an earlier
        # packet without reply; everything up to its end is ours, not the servos'.
        held: bytes | None = b"" if echo is not False else None
        while True:
            overdue = time.monotonic() >= deadline  # then what is waiting is all there is
            chunk = self._receive(deadline)
            final = not chunk or overdue
            if held is not None and (chunk or held):
                buf = held + chunk
                if echo:
                    found = buf.find(request)
                    if found < 0 and not final:
                        held = buf
                        continue
                    held = None
                    if found >= 0:
                        stats.bytes_discarded += found
                        stats.echoes_discarded += 1
                        chunk = buf[found + len(request):]
                    else:
                        chunk = buf
                else:
                    if len(buf) < len(request) and request.startswith(buf) and not final:
                        held = buf
                        continue
                    held = None
                    if buf.startswith(request):
                        chunk = buf[len(request):]
                        stats.echoes_discarded += 1
                        self.echo = True
                    else:
                        chunk = buf
            for sid, error, data in parser.feed_raw(chunk, final=final):
                if sid in pending:
                    pending.discard(sid)
                    got[sid] = make(sid, error, data)
                    last_error[sid] = error
                else:
                    extra += 1
                    strangers += sid not in ids
            if final:
                break
            if not wait_full and (not pending or last in got or (any_of and got)):
                break
            if n == 1 and not wait_full and parser.stats.checksum_errors > cksum_before:
                break  # the only reply was corrupted: retry now instead of waiting
        self._input_clean = not final and not extra and not parser.buffered
        cksum = parser.stats.checksum_errors - cksum_before
        stats.checksum_errors += cksum
        stats.bytes_discarded += parser.stats.bytes_discarded - discarded_before
        stats.protocol_errors += extra if not wait_full else 0
        stats.replies += len(got)
        return _Outcome(got, cksum, extra, strangers)

    def _record(self, servo_id: int, ok: bool) -> None:
        stats = self._stats
        if ok:
            stats.consecutive_misses[servo_id] = 0
        else:
            stats.consecutive_misses[servo_id] = stats.consecutive_misses.get(servo_id, 0) + 1
            stats.total_misses[servo_id] = stats.total_misses.get(servo_id, 0) + 1

    def _transact(self, request: bytes, servo_id: int, data_len: int,
                  accept_ids: Sequence[int] | None = None,
                  retries: int | None = None) -> StatusPacket:
        """One request, one reply, with bounded retries."""
        ids = tuple(accept_ids) if accept_ids else (servo_id,)
        attempts = (self.retries if retries is None else retries) + 1
        corrupted = False
        for attempt in range(attempts):
            if attempt:
                self._stats.retries += 1
            outcome = self._exchange(request, ids, data_len, any_of=len(ids) > 1)
            if outcome.got:
                self._record(servo_id, True)
                return next(iter(outcome.got.values()))
            corrupted = outcome.checksum_errors > 0
            if not corrupted:
                self._stats.timeouts += 1
        self._record(servo_id, False)
        if corrupted:
            raise ProtocolError(f"servo {servo_id}: corrupted reply after {attempts} tries")
        raise HandTimeoutError(f"servo {servo_id}: no reply after {attempts} tries")

    def _expects_reply(self, servo_id: int) -> bool:
        info = self._info.get(servo_id)
        return info is None or info.response_status_level >= 1

    # -- single-servo operations ---------------------------------------------------------------
    def ping(self, servo_id: int, *, retries: int | None = None) -> bool:
        """True if ``servo_id`` answers a PING."""
        request = codec.ping(servo_id)
        with self._lock:
            try:
                self._transact(request, servo_id, 0, retries=retries)
            except (HandTimeoutError, ProtocolError):
                return False
        return True

    def read_raw(self, servo_id: int, address: int, length: int) -> bytes:
        request = codec.read(servo_id, address, length)
        with self._lock:
            return self._transact(request, servo_id, length).data

    def read(self, servo_id: int, register: Register) -> int:
        """Read and decode one register (sign-magnitude, byte order of the series)."""
        data = self.read_raw(servo_id, register.address, register.size)
        return codec.decode_value(register, data, self.series.byte_order)

    def _write_unlocked(self, servo_id: int, address: int, data: bytes,
                        accept_ids: Sequence[int] | None = None) -> None:
        request = codec.write(servo_id, address, data)
        if servo_id == codec.BROADCAST_ID or not self._expects_reply(servo_id):
            self._send(request)
            return
        self._transact(request, servo_id, 0, accept_ids=accept_ids)

    def write_raw(self, servo_id: int, address: int, data: bytes) -> None:
        """WRITE bytes and wait for the acknowledgement (unless broadcast / status level 0)."""
        with self._lock:
            self._write_unlocked(servo_id, address, data)

    def write(self, servo_id: int, register: Register, value: int) -> None:
        """Encode and write one register; ValueError (naming it) if the value is out of range."""
        if not register.writable:
            raise ValueError(f"{register.name} is read-only")
        data = codec.encode_value(register, value, self.series.byte_order)
        self.write_raw(servo_id, register.address, data)

    def reg_write(self, servo_id: int, register: Register, value: int) -> None:
        """Buffer a write until :meth:`action`."""
        data = codec.encode_value(register, value, self.series.byte_order)
        request = codec.reg_write(servo_id, register.address, data)
        with self._lock:
            if not self._expects_reply(servo_id):
                self._send(request)
            else:
                self._transact(request, servo_id, 0)

    def action(self) -> None:
        """Broadcast ACTION: every servo runs its buffered REG WRITE (no reply)."""
        with self._lock:
            self._send(codec.action())

    def reboot(self, servo_id: int) -> None:
        """Restart a servo (no reply; it is silent for about 1.8 s)."""
        with self._lock:
            self._send(codec.reboot(servo_id))

    def read_status(self, servo_id: int) -> ErrorBit:
        """The status register (65), i.e. the error bits, as flags."""
        with self._lock:
            packet = self._transact(codec.read(servo_id, STS.STATUS.address, 1), servo_id, 1)
        return ErrorBit(packet.data[0] | packet.error)

    def write_torque_enable(self, ids: Iterable[int], on: bool) -> None:
        """Enable or relax every servo in ``ids``; tries all, then reports the ones that failed."""
        value = b"\x01" if on else b"\x00"
        failed: list[str] = []
        with self._lock:
            for sid in ids:
                try:
                    self._write_unlocked(sid, STS.TORQUE_ENABLE.address, value)
                except (HandTimeoutError, ProtocolError) as exc:
                    failed.append(str(exc))
        if failed:
            raise HandTimeoutError("torque enable not acknowledged: " + "; ".join(failed))

    # -- connect -------------------------------------------------------------------------------
    def _ping_once(self, servo_id: int) -> tuple[int, int]:
        """(valid replies, garbled) to one PING, listening for the whole reply window.

        ``garbled`` counts packets that failed their checksum, plus one when bytes arrived
        that formed no packet at all: what two servos answering at once leave on the line.
        A valid packet from another ID (a late reply to an earlier request) is neither.
        """
        discarded = self._stats.bytes_discarded
        outcome = self._exchange(codec.ping(servo_id), (servo_id,), 0, wait_full=True)
        garbage = self._stats.bytes_discarded > discarded
        replies = len(outcome.got) + outcome.extra - outcome.strangers
        return replies, outcome.checksum_errors + int(garbage)

    def _ping_count(self, servo_id: int) -> tuple[int, int]:
        """(valid replies, garbled) to one PING, retried while nothing at all answers."""
        for attempt in range(self.retries + 1):
            if attempt:
                self._stats.retries += 1
                self._drain()  # a late reply to the last try must not look like a twin
            replies, garbled = self._ping_once(servo_id)
            if attempt and (replies > 1 or garbled):
                # The last try's reply, later than the drain on a busy host, can join this
                # one's: a twin is a twin only on a line that has been quiet for a while.
                self._drain(quiet_s=TWIN_QUIET_S, limit_s=4 * TWIN_QUIET_S)
                replies, garbled = self._ping_once(servo_id)
            if replies or garbled:
                return replies, garbled
            self._stats.timeouts += 1
        return 0, 0

    def _drain(self, quiet_s: float | None = None, limit_s: float = 0.1) -> None:
        """Discard input until the line has been quiet for ``quiet_s`` (or ``limit_s``)."""
        quiet = self.adapter_margin_s * 2 if quiet_s is None else quiet_s
        end = time.monotonic() + limit_s
        while True:
            now = time.monotonic()
            if now >= end:
                break
            data = self._receive(min(now + quiet, end))
            if not data:
                break
            self._stats.bytes_discarded += len(data)
        self._input_clean = False

    def _read_info(self, servo_id: int) -> ServoInfo:
        block = self._transact(codec.read(servo_id, 0, 34), servo_id, 34).data
        lock = self._transact(codec.read(servo_id, STS.LOCK.address, 1), servo_id, 1).data[0]
        order = ByteOrder.BIG if block[STS.BYTE_ORDER.address] == 1 else ByteOrder.LITTLE
        table = self.series.table
        values = codec.decode_block(
            (table.by_name(n) for n in ("model_number", "min_angle_limit", "max_angle_limit")),
            0, block, order)
        by_name = {reg.name: v for reg, v in values.items()}
        offset_reg = STS.POSITION_OFFSET
        offset = codec.decode_value(offset_reg, block[31:33], order) \
            if self.series is STS_SERIES else 0
        model = MODELS.get(by_name["model_number"])
        return ServoInfo(
            servo_id=servo_id,
            model_number=by_name["model_number"],
            model_name=model.name if model else None,
            firmware=(block[0], block[1]),
            byte_order=order,
            operating_mode=block[STS.OPERATING_MODE.address],
            phase=block[STS.PHASE.address],
            min_angle_limit=by_name["min_angle_limit"],
            max_angle_limit=by_name["max_angle_limit"],
            position_offset=offset,
            return_delay=block[STS.RETURN_DELAY.address],
            response_status_level=block[STS.RESPONSE_STATUS_LEVEL.address],
            lock=lock,
            unload_condition=block[STS.UNLOAD_CONDITION.address]
            if self.series is STS_SERIES else FACTORY_UNLOAD_CONDITION,
        )

    def connect(self, expected_ids: Sequence[int]) -> dict[int, ServoInfo]:
        """Check the bus against the configuration; one ConfigurationError lists every problem.

        Per expected servo: exactly one reply to a PING (two replies or garbled bytes mean a
        duplicate ID), then firmware, model, byte order (2), phase (18), mode (33), angle
        limits (9/11), offset (31), return delay (7), status level (8), lock (55); and the
        unload condition (19), which says which faults turn its torque off.
        """
        if len(set(expected_ids)) != len(expected_ids):
            raise ConfigurationError(f"expected servo IDs repeat: {list(expected_ids)}")
        problems: list[str] = []
        infos: dict[int, ServoInfo] = {}
        with self._lock:
            if self._port is None:
                self._open_unlocked()
            self._info = {}
            for sid in expected_ids:
                replies, garbled = self._ping_count(sid)
                if replies == 0 and not garbled:
                    problems.append(f"servo {sid}: missing (no reply to PING)")
                    continue
                if replies > 1 or garbled:
                    problems.append(f"servo {sid}: duplicate ID ({replies} replies and {garbled} "
                                    "garbled packets to one PING)")
                    continue
                try:
                    infos[sid] = self._read_info(sid)
                except (HandTimeoutError, ProtocolError) as exc:
                    problems.append(f"servo {sid}: answers PING but not READ ({exc})")
            orders = {info.byte_order for info in infos.values()}
            if len(orders) > 1:
                listing = ", ".join(f"{sid}={info.byte_order.name.lower()}-endian"
                                    for sid, info in infos.items())
                problems.append(f"mixed byte orders on one bus: {listing}")
            elif orders and self.series.byte_order not in orders:
                (order,) = orders
                problems.append(f"servos report {order.name.lower()}-endian values but the bus "
                                f"is configured for the {self.series.name} series")
            if problems:
                raise ConfigurationError(f"servo bus {self.url} does not match the configuration:"
                                         "\n  - " + "\n  - ".join(problems))
            self._info = infos
            worst = max((info.return_delay for info in infos.values()), default=0) * 2e-6
            self.return_delay_s = max(self.return_delay_s, worst)
        return dict(infos)

    # -- the per-cycle hot path ----------------------------------------------------------------
    def goal_limits(self, servo_id: int) -> tuple[int, int] | None:
        """(min, max) goal ticks the servo accepts, if connect() read them (None: no limits)."""
        info = self._info.get(servo_id)
        if info is None or info.multi_turn:
            return None
        return info.min_angle_limit, info.max_angle_limit

    def clamp_goal(self, servo_id: int, ticks: int) -> int:
        limits = self.goal_limits(servo_id)
        if limits is None:
            return ticks
        return min(max(ticks, limits[0]), limits[1])

    def _goal_raw(self, servo_id: int, ticks: int) -> int:
        limits = self.goal_limits(servo_id)
        if limits is not None and not limits[0] <= ticks <= limits[1]:
            raise ValueError(f"servo {servo_id}: goal {ticks} is outside its angle limits "
                             f"{limits[0]}..{limits[1]}")
        if not -32767 <= ticks <= 32767:
            raise ValueError(f"goal_position: {ticks} is outside -32767..32767")
        return ticks if ticks >= 0 else (-ticks | 0x8000)

    def sync_write_goals(self, goals: Mapping[int, int], *,
                         speed: int | Mapping[int, int] | None = None,
                         acceleration: int | Mapping[int, int] | None = None) -> None:
        """One SYNC WRITE of goal positions (and optionally goal speed and acceleration).

        Raises ValueError (and sends nothing) if a goal is outside the servo's angle limits
        as read by :meth:`connect`: the servo would clamp it, we refuse it.
        """
        if not goals:
            return
        packet = self._goal_packet(goals, speed, acceleration)
        with self._lock:
            self._send(packet)

    def _goal_packet(self, goals: Mapping[int, int], speed: int | Mapping[int, int] | None,
                     acceleration: int | Mapping[int, int] | None) -> bytes:
        big = self._big
        start = 41 if acceleration is not None else 42
        length = 2 + (1 if acceleration is not None else 0) + (4 if speed is not None else 0)
        params = bytearray((start, length))
        for sid, ticks in goals.items():
            if not 0 <= sid <= codec.MAX_SERVO_ID:
                raise ValueError(f"servo id {sid} is outside 0..{codec.MAX_SERVO_ID}")
            raw = self._goal_raw(sid, ticks)
            params.append(sid)
            if acceleration is not None:
                acc = acceleration[sid] if isinstance(acceleration, Mapping) else acceleration
                if not 0 <= acc <= 254:
                    raise ValueError(f"acceleration: {acc} is outside 0..254")
                params.append(acc)
            params.extend((raw >> 8, raw & 0xFF) if big else (raw & 0xFF, raw >> 8))
            if speed is not None:
                spd = _speed_raw(speed[sid] if isinstance(speed, Mapping) else speed)
                params += b"\x00\x00"  # 44: PWM/"time", 0 as the official SDK writes it
                params.extend((spd >> 8, spd & 0xFF) if big else (spd & 0xFF, spd >> 8))
        params[0:0] = (codec.BROADCAST_ID, len(params) + 2, Instruction.SYNC_WRITE)
        params.append(~sum(params) & 0xFF)
        return codec.HEADER + params

    def sync_write(self, register: Register, values: Mapping[int, int]) -> None:
        """SYNC WRITE one register to several servos (no reply)."""
        order = self.series.byte_order
        packet = codec.sync_write(register.address, register.size,
                                  {sid: codec.encode_value(register, v, order)
                                   for sid, v in values.items()})
        with self._lock:
            self._send(packet)

    def sync_read_raw(self, address: int, length: int, ids: Sequence[int], *,
                      retries: int | None = None) -> dict[int, StatusPacket | Miss]:
        """SYNC READ: per ID its status packet or a :class:`Miss`; misses are retried.

        Servos that already missed :data:`DEAD_AFTER_MISSES` cycles in a row are not retried,
        so one dead servo costs one timeout per call, not one per retry.
        """
        return self._sync_read(address, length, ids, retries, b"", StatusPacket)

    def _sync_read(self, address: int, length: int, ids: Sequence[int], retries: int | None,
                   prefix: bytes, make: Callable[[int, int, bytes], T]) -> dict[int, T | Miss]:
        if not self.series.has_sync_read:
            raise ConfigurationError(f"the {self.series.name} series has no SYNC READ")
        ids = tuple(ids)
        if not ids:
            if prefix:
                with self._lock:
                    self._send(prefix)
            return {}
        attempts = (self.retries if retries is None else retries) + 1
        results: dict[int, T] = {}
        reasons: dict[int, MissReason] = {}
        remaining = ids
        stats = self._stats
        with self._lock:
            for attempt in range(attempts):
                if attempt:
                    stats.retries += 1
                key = (address, length, remaining)
                request = self._sync_read_cache.get(key)
                if request is None:
                    request = codec.sync_read(address, length, remaining)
                    if len(self._sync_read_cache) < 64:
                        self._sync_read_cache[key] = request
                outcome = self._exchange(request, remaining, length,
                                         prefix=b"" if attempt else prefix, make=make)
                if not attempt and len(outcome.got) == len(ids):  # every servo answered
                    consecutive = stats.consecutive_misses
                    for sid in ids:
                        consecutive[sid] = 0
                    return outcome.got
                results.update(outcome.got)
                missing = tuple(sid for sid in remaining if sid not in outcome.got)
                if not missing:
                    break
                reason = MissReason.CHECKSUM if outcome.checksum_errors else MissReason.TIMEOUT
                for sid in missing:
                    reasons[sid] = reason
                stats.timeouts += len(missing) if reason is MissReason.TIMEOUT else 0
                remaining = tuple(sid for sid in missing
                                  if stats.consecutive_misses.get(sid, 0) < DEAD_AFTER_MISSES)
                if not remaining:
                    break
            out: dict[int, T | Miss] = {}
            consecutive = stats.consecutive_misses
            for sid in ids:
                reply = results.get(sid)
                if reply is not None:
                    consecutive[sid] = 0
                    out[sid] = reply
                else:
                    self._record(sid, False)
                    out[sid] = Miss(sid, reasons[sid])
        return out

    def sync_read_state(self, ids: Sequence[int], *,
                        retries: int | None = None) -> dict[int, ServoState | Miss]:
        """Addresses 56-63 of every servo in one SYNC READ: per ID a ServoState or a Miss."""
        return self._sync_read(STATE_ADDRESS, STATE_LENGTH, ids, retries, b"", self._state_of)

    def cycle(self, goals: Mapping[int, int], ids: Sequence[int], *,
              speed: int | Mapping[int, int] | None = None,
              acceleration: int | Mapping[int, int] | None = None,
              retries: int | None = None) -> dict[int, ServoState | Miss]:
        """The driver's bus cycle: :meth:`sync_write_goals` then :meth:`sync_read_state`.

        Both packets leave in one write (one syscall, one adapter wake-up); the bytes on the
        wire are exactly those of the two calls.  A retry resends only the SYNC READ.
        """
        prefix = self._goal_packet(goals, speed, acceleration) if goals else b""
        return self._sync_read(STATE_ADDRESS, STATE_LENGTH, ids, retries, prefix, self._state_of)

    def _state_of(self, servo_id: int, error: int, data: bytes) -> ServoState:
        """One servo's reply to the state SYNC READ, decoded (the raw words are
        sign-magnitude: bit 15 for position and speed, bit 10 for load)."""
        pos, spd, load, volt, temp = self._state_struct.unpack(data)
        return ServoState(
            servo_id,
            -(pos & 0x7FFF) if pos & 0x8000 else pos,
            -(spd & 0x7FFF) if spd & 0x8000 else spd,
            -(load & 0x3FF) if load & 0x400 else load & 0x3FF,
            volt,
            temp,
            error,
        )
