"""The host end of the fingertip board's serial link: open, handshake, stream, reconnect.

:class:`SensorLink` owns one pyserial port opened with ``serial_for_url`` (a device path, the
simulator's pty, ``loop://``, ``socket://``...).  Its core is :meth:`SensorLink.poll`, which
never blocks and takes ``now`` (``time.monotonic()`` seconds) so a driver node can call it
from a timer; everything else is built on it:

- opening asserts DTR, which resets a Nano: the link then waits for the boot banner and
  trusts no byte before it.  It pulses DTR itself (``reset_on_open``) so a board whose
  line was already asserted resets too.  A port without modem lines (pty, socket) or a board
  with auto-reset disabled never sends a banner, so the link sends IDENTIFY (at once where
  there is no DTR, after ``dtr_boot_wait_s`` where there is: bytes sent to the bootloader
  are garbage to it; ``identify_after_s`` overrides, ``math.inf`` never asks) and an INFO
  reply starts the trust instead;
- the banner's protocol version must match (:class:`ProtocolError` otherwise) and its
  divider resistor must agree with the calibration (:class:`ConfigurationError`);
- with ``rate_hz`` set, the link asks the board for that rate (SET_RATE) after every
  handshake, a reset's banner included, until the board's ACK reports it;
- samples are calibrated (:class:`Calibrator`) and returned as :class:`ForceSample`; late
  (reordered) frames are dropped, resets restart the filter;
- the stream is *stale* when no sample arrived for ``stale_after_s``;
- when the port vanishes (USB unplugged), the link closes it, retries every
  ``reopen_interval_s`` and handshakes again when it is back.

``poll`` never raises for transport trouble: it reports it through :attr:`state` and
:attr:`stats`.  The blocking helpers (:meth:`connect`, :meth:`set_rate`, :meth:`identify`,
:meth:`read`) raise :class:`TransportError` / :class:`HandTimeoutError`.
"""

from __future__ import annotations

import contextlib
import select
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, replace
from enum import StrEnum
from typing import Any, NamedTuple, Protocol, cast

import serial

from ..errors import ConfigurationError, HandTimeoutError, ProtocolError, TransportError
from . import protocol as p
from .calibration import CalibrationConfig, Calibrator
from .parser import ParsedSample, StreamParser


class SerialPort(Protocol):
    """The part of a pyserial port the link uses (what ``serial_for_url`` returns)."""

    dtr: bool
    rts: bool

    def open(self) -> None: ...
    def close(self) -> None: ...
    def read(self, size: int = 1) -> bytes: ...
    def write(self, data: bytes, /) -> int | None: ...
    def fileno(self) -> int: ...


SerialFactory = Callable[..., SerialPort]


class LinkState(StrEnum):
    CLOSED = "closed"  # not opened, or closed by the user
    CONNECTING = "connecting"  # port open, waiting for the banner or the identify reply
    STREAMING = "streaming"  # handshake done, samples are trusted
    DISCONNECTED = "disconnected"  # the port failed or vanished; reopening periodically


class ForceSample(NamedTuple):
    """One frame of calibrated fingertip forces."""

    host_time: float  # the ``now`` of the poll that returned it
    board_time_s: float  # the board's sample time, unwrapped, restarting at each reset
    seq: int
    epoch: int  # increments at every board reset seen
    forces_n: tuple[float, ...]  # calibrated, tared, filtered
    raw_n: tuple[float, ...]  # power law only
    adc: tuple[int, int, int]
    saturated: tuple[bool, ...]
    flags: int
    lost_before: int  # frames missing just before this one


@dataclass(slots=True)
class LinkStats:
    opens: int = 0
    open_failures: int = 0
    handshakes: int = 0
    handshake_timeouts: int = 0
    disconnects: int = 0
    identify_sent: int = 0
    stale_events: int = 0
    late_dropped: int = 0
    acks: int = 0
    rate_requests: int = 0  # SET_RATE sent for ``rate_hz``
    samples: int = 0
    last_error: str = ""


class SensorLink:
    """Fingertip board link; see the module docstring for the life cycle."""

    def __init__(
        self,
        url: str,
        calibration: CalibrationConfig,
        *,
        baudrate: int = p.BAUD,
        reset_on_open: bool = True,
        dtr_boot_wait_s: float = 2.0,
        identify_after_s: float | None = None,
        identify_interval_s: float = 0.25,
        handshake_timeout_s: float = 3.5,
        stale_after_s: float = 0.1,
        reopen_interval_s: float = 0.5,
        r_fixed_tolerance: float = 0.05,
        max_pending: int = 10_000,
        serial_factory: SerialFactory | None = None,
        rate_hz: int | None = None,
    ) -> None:
        """``rate_hz``: the sample rate to run the board at (None: whatever it boots with)."""
        if rate_hz is not None and not p.MIN_RATE_HZ <= rate_hz <= p.MAX_RATE_HZ:
            raise ValueError(f"rate {rate_hz} Hz outside {p.MIN_RATE_HZ}..{p.MAX_RATE_HZ}")
        self.rate_hz = rate_hz
        self._rate_asked_at = -float("inf")
        # The rate the board is known to run at, and the parser epoch it was learned in: a
        # reset since (a banner, or a sequence restart when the banner was lost) means the
        # board is back at its boot rate.
        self._board_rate: int | None = None
        self._board_rate_epoch = -1
        self.url = url
        self.calibration = calibration
        self.calibrator = Calibrator(calibration)
        self.baudrate = baudrate
        self.reset_on_open = reset_on_open
        self.dtr_boot_wait_s = dtr_boot_wait_s
        self.identify_after_s = identify_after_s
        self.identify_interval_s = identify_interval_s
        self.handshake_timeout_s = handshake_timeout_s
        self.stale_after_s = stale_after_s
        self.reopen_interval_s = reopen_interval_s
        self.r_fixed_tolerance = r_fixed_tolerance
        self.stats = LinkStats()
        self.parser = StreamParser(require_handshake=True)
        self.device_info: p.DeviceInfo | None = None
        self.last_ack: p.AckFrame | None = None
        self._factory = serial_factory or cast(SerialFactory, serial.serial_for_url)
        self._port: SerialPort | None = None
        self._state = LinkState.CLOSED
        self._pending: deque[ForceSample] = deque(maxlen=max_pending)
        self._acks: deque[p.AckFrame] = deque(maxlen=16)
        self._infos: deque[p.DeviceInfo] = deque(maxlen=4)
        self._epoch = -1
        self._last_sample_at: float | None = None
        self._streaming_since = 0.0
        self._stale = False
        self._dtr_assert_at: float | None = None
        self._next_identify: float | None = None
        self._handshake_deadline = 0.0
        self._next_reopen = 0.0

    # -- state -----------------------------------------------------------------------------------
    @property
    def state(self) -> LinkState:
        return self._state

    @property
    def is_streaming(self) -> bool:
        return self._state is LinkState.STREAMING

    def is_stale(self, now: float) -> bool:
        """True while streaming with no sample for ``stale_after_s`` (or never connected)."""
        if self._state is not LinkState.STREAMING:
            return True
        last = self._last_sample_at if self._last_sample_at is not None else self._streaming_since
        return now - last > self.stale_after_s

    def sample_age(self, now: float) -> float | None:
        return None if self._last_sample_at is None else now - self._last_sample_at

    def diagnostics(self, now: float) -> dict[str, Any]:
        """Flat key/values for a diagnostic_msgs status: state, age, every counter."""
        info = self.device_info
        age = self.sample_age(now)
        return {
            "state": self._state.value,
            "stale": self.is_stale(now),
            "sample_age_s": -1.0 if age is None else round(age, 4),
            "firmware": "" if info is None else ".".join(map(str, info.firmware_version)),
            "protocol": -1 if info is None else info.protocol_version,
            "rate_hz": -1 if info is None else info.rate_hz,
            **{f"link_{k}": v for k, v in asdict(self.stats).items()},
            **{f"parser_{k}": v for k, v in asdict(self.parser.stats).items()},
        }

    # -- life cycle ------------------------------------------------------------------------------
    def open(self, now: float) -> None:
        """Open the port and start the handshake (non-blocking); raises TransportError."""
        if self._port is not None:
            return
        try:
            port = self._factory(self.url, do_not_open=True, baudrate=self.baudrate, timeout=0)
            if not self.reset_on_open:
                with contextlib.suppress(OSError, serial.SerialException, ValueError):
                    port.dtr = False  # honoured at open by some drivers: keep the board running
                    port.rts = False
            port.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            self.stats.open_failures += 1
            self.stats.last_error = f"open {self.url}: {exc}"
            raise TransportError(f"cannot open sensor port {self.url}: {exc}") from exc
        self._port = port
        self.stats.opens += 1
        self.parser.restart()
        self._state = LinkState.CONNECTING
        self._handshake_deadline = now + self.handshake_timeout_s
        self._dtr_assert_at = None
        has_dtr = False
        if self.reset_on_open:
            try:
                port.dtr = False  # released here, asserted again in poll: the falling edge resets
                has_dtr = True
                self._dtr_assert_at = now + 0.05
            except (OSError, serial.SerialException, ValueError):
                has_dtr = False  # a pty or a socket: no modem lines, no reset
        after = self.identify_after_s
        if after is None:
            after = self.dtr_boot_wait_s if has_dtr else 0.0
        self._next_identify = now + after

    def close(self) -> None:
        """Close the port; idempotent.  A closed link stays closed until :meth:`open`."""
        self._close_port()
        self._state = LinkState.CLOSED

    def retry_later(self, now: float, reason: str) -> None:
        """Give up a failed :meth:`connect` for now: :meth:`poll` reopens and handshakes again
        every ``reopen_interval_s`` (an absent or silent board is not a reason to stop)."""
        self._close_port()
        self.stats.last_error = f"{self.url}: {reason}"
        self._state = LinkState.DISCONNECTED
        self._next_reopen = now + self.reopen_interval_s

    def __enter__(self) -> SensorLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the non-blocking core -------------------------------------------------------------------
    def poll(self, now: float) -> list[ForceSample]:
        """Read what has arrived, return the calibrated samples; never blocks.

        Raises :class:`ProtocolError` for a board speaking another protocol version and
        :class:`ConfigurationError` for a divider resistor that disagrees with the config
        (both need a human; the link closes).  Transport trouble only changes :attr:`state`.
        """
        out = list(self._pending)
        self._pending.clear()
        if self._state is LinkState.CLOSED:
            return out
        if self._state is LinkState.DISCONNECTED:
            if now < self._next_reopen:
                return out
            try:
                self.open(now)
            except TransportError:
                self._next_reopen = now + self.reopen_interval_s
                return out
        port = self._port
        assert port is not None
        try:
            if self._dtr_assert_at is not None and now >= self._dtr_assert_at:
                self._dtr_assert_at = None
                port.dtr = True
            data = bytearray()
            while True:
                chunk = port.read(65536)
                if not chunk:
                    break
                data += chunk
                if len(chunk) < 65536:
                    break
        except (serial.SerialException, OSError) as exc:
            self._lost(now, exc)
            return out
        if data:
            out.extend(self._consume(data, now))
        if self._state is LinkState.CONNECTING:
            self._drive_handshake(now)
        elif self._state is LinkState.STREAMING:
            self._drive_rate(now)
            stale = self.is_stale(now)
            if stale and not self._stale:
                self.stats.stale_events += 1
            self._stale = stale
        return out

    def fileno(self) -> int | None:
        """The port's file descriptor, to wait on with select (None for URL ports without)."""
        if self._port is None:
            return None
        try:
            return int(self._port.fileno())
        except (AttributeError, NotImplementedError, serial.SerialException, OSError):
            return None

    def wait_readable(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for bytes (select on the port; a short sleep without one)."""
        fd = self.fileno()
        if fd is None:
            time.sleep(max(min(timeout_s, 0.02), 0.0))
            return False
        try:
            ready, _, _ = select.select([fd], [], [], max(timeout_s, 0.0))
        except (OSError, ValueError):
            return True  # the fd died: let poll find out and reconnect
        return bool(ready)

    # -- blocking helpers ------------------------------------------------------------------------
    def connect(self, timeout_s: float | None = None) -> p.DeviceInfo:
        """Open and wait for the handshake; returns the board's banner/identify info."""
        self.open(time.monotonic())
        deadline = time.monotonic() + (timeout_s or self.handshake_timeout_s)
        self._wait_until(lambda: self._state is LinkState.STREAMING, deadline, "a banner")
        assert self.device_info is not None
        return self.device_info

    def read(self, timeout_s: float) -> list[ForceSample]:
        """Samples that arrived, waiting up to ``timeout_s`` for the first one."""
        deadline = time.monotonic() + timeout_s
        while True:
            now = time.monotonic()
            got = self.poll(now)
            if got or now >= deadline or self._state is LinkState.CLOSED:
                return got
            self.wait_readable(min(deadline - now, 0.05))

    def read_until(
        self, done: Callable[[list[ForceSample]], bool], timeout_s: float
    ) -> list[ForceSample]:
        """Samples until ``done(samples so far)``; HandTimeoutError (with the link's state and
        counters) at the deadline."""
        got: list[ForceSample] = []
        deadline = time.monotonic() + timeout_s
        while not done(got):
            if time.monotonic() > deadline:
                raise HandTimeoutError(
                    f"timed out after {timeout_s} s on {self.url}; state {self._state}, "
                    f"{self.stats}, {self.parser.stats}"
                )
            self.wait_readable(0.02)
            got += self.poll(time.monotonic())
        return got

    def samples(self, timeout_s: float = 1.0) -> Iterator[ForceSample]:
        """Yield samples for ever (until closed); HandTimeoutError after ``timeout_s`` silent."""
        while self._state is not LinkState.CLOSED:
            got = self.read(timeout_s)
            if not got and self._state is not LinkState.CLOSED:
                raise HandTimeoutError(f"no sensor sample for {timeout_s} s on {self.url}")
            yield from got

    def set_rate(self, rate_hz: int, timeout_s: float = 0.3, retries: int = 3) -> p.AckFrame:
        """Ask the board for ``rate_hz`` samples/s; returns its ACK (rate and real period)."""
        if not p.MIN_RATE_HZ <= rate_hz <= p.MAX_RATE_HZ:
            raise ValueError(f"rate {rate_hz} Hz outside {p.MIN_RATE_HZ}..{p.MAX_RATE_HZ}")
        ack = self._command(p.encode_set_rate(rate_hz), p.FrameType.SET_RATE, timeout_s, retries)
        if ack.status is not p.AckStatus.OK:
            raise ProtocolError(f"board refused rate {rate_hz} Hz: {ack.status.name}")
        return ack

    def identify(self, timeout_s: float = 0.3, retries: int = 3) -> p.DeviceInfo:
        """Ask the board for its INFO (versions, divider, rate, its own error counters)."""
        self._require_streaming()
        self._infos.clear()
        for _ in range(retries):
            self._write(p.encode_identify())
            self.stats.identify_sent += 1
            deadline = time.monotonic() + timeout_s
            with contextlib.suppress(HandTimeoutError):
                self._wait_until(lambda: bool(self._infos), deadline, "an INFO reply")
                return self._infos.popleft()
        raise HandTimeoutError(f"no INFO reply from the sensor board after {retries} tries")

    def start_tare(self, duration_s: float | None = None) -> None:
        """Zero the sensors over the next ``duration_s`` of samples (fingers open!)."""
        self.calibrator.start_tare(duration_s)

    # -- internals -------------------------------------------------------------------------------
    def _consume(self, data: bytearray, now: float) -> list[ForceSample]:
        out: list[ForceSample] = []
        for item in self.parser.feed(data):
            if type(item) is ParsedSample:
                if item.late:
                    self.stats.late_dropped += 1
                    continue
                if item.epoch != self._epoch:
                    self._epoch = item.epoch
                    self.calibrator.reset_filter()
                t_s = item.board_time_us * 1e-6
                reading = self.calibrator.process(t_s, item.adc, item.flags)
                out.append(
                    ForceSample(
                        now, t_s, item.seq, item.epoch, reading.forces_n, reading.raw_n,
                        item.adc, reading.saturated, item.flags, item.lost_before,
                    )
                )
            elif isinstance(item, p.BannerFrame | p.InfoFrame):
                self._check_device(item.info)
                self.device_info = item.info
                self._board_rate = item.info.rate_hz
                self._board_rate_epoch = self.parser.tracker.epoch
                if isinstance(item, p.InfoFrame):
                    self._infos.append(item.info)
                if self._state is LinkState.CONNECTING:
                    self._state = LinkState.STREAMING
                    self._streaming_since = now
                    self._last_sample_at = None
                    self._stale = False
                    self.stats.handshakes += 1
            elif isinstance(item, p.AckFrame):
                self.stats.acks += 1
                self.last_ack = item
                self._acks.append(item)
                if item.command == p.FrameType.SET_RATE and self.device_info is not None:
                    # every ACK carries the configuration in force after the command
                    self.device_info = replace(self.device_info, rate_hz=item.rate_hz,
                                               period_us=item.period_us)
                    self._board_rate = item.rate_hz
                    self._board_rate_epoch = self.parser.tracker.epoch
        if out:
            self._last_sample_at = now
            self.stats.samples += len(out)
        return out

    def _check_device(self, info: p.DeviceInfo) -> None:
        problem: HandTimeoutError | ProtocolError | ConfigurationError | None = None
        if info.magic != p.MAGIC or info.protocol_version != p.PROTOCOL_VERSION:
            problem = ProtocolError(
                f"sensor board on {self.url} speaks protocol {info.protocol_version} "
                f"(magic {info.magic!r}), this driver speaks {p.PROTOCOL_VERSION}: flash "
                "firmware/bricard_fingertips (see firmware/README.md)"
            )
        elif info.n_channels != p.N_CHANNELS or info.adc_bits != p.ADC_BITS:
            problem = ProtocolError(
                f"sensor board reports {info.n_channels} channels of {info.adc_bits} bits, "
                f"expected {p.N_CHANNELS} of {p.ADC_BITS}"
            )
        else:
            for s in self.calibration.sensors:
                rel = abs(s.divider_resistor_ohm - info.r_fixed_ohm) / info.r_fixed_ohm
                if rel > self.r_fixed_tolerance:
                    problem = ConfigurationError(
                        f"firmware was built for a {info.r_fixed_ohm} ohm divider, the config "
                        f"says {s.divider_resistor_ohm} ohm for {s.name}: fix one of them"
                    )
                    break
        if problem is not None:
            self.stats.last_error = str(problem)
            self.close()
            raise problem

    def _drive_handshake(self, now: float) -> None:
        if now >= self._handshake_deadline:
            self.stats.handshake_timeouts += 1
            self.stats.last_error = (
                f"no banner or INFO from {self.url} within {self.handshake_timeout_s} s"
            )
            self._close_port()
            self._state = LinkState.DISCONNECTED
            self._next_reopen = now + self.reopen_interval_s
            return
        if self._next_identify is not None and now >= self._next_identify:
            self._next_identify = now + self.identify_interval_s
            try:
                self._write(p.encode_identify())
                self.stats.identify_sent += 1
            except TransportError:
                pass  # _write already moved us to DISCONNECTED

    def _drive_rate(self, now: float) -> None:
        """Ask for ``rate_hz`` while the board runs at another rate (again every
        ``identify_interval_s`` until its ACK shows it; a reset starts over, whether its
        banner arrived or only the sequence restart shows it)."""
        if self.rate_hz is None:
            return
        if self._board_rate == self.rate_hz and self._board_rate_epoch == self.parser.tracker.epoch:
            return
        if now - self._rate_asked_at < self.identify_interval_s:
            return
        self._rate_asked_at = now
        try:
            self._write(p.encode_set_rate(self.rate_hz))
            self.stats.rate_requests += 1
        except TransportError:
            pass  # _write already moved us to DISCONNECTED

    def _command(
        self, frame: bytes, command: int, timeout_s: float, retries: int
    ) -> p.AckFrame:
        self._require_streaming()
        self._acks.clear()
        for _ in range(retries):
            self._write(frame)
            deadline = time.monotonic() + timeout_s
            found: list[p.AckFrame] = []

            def _acked(found: list[p.AckFrame] = found) -> bool:
                while self._acks:
                    ack = self._acks.popleft()
                    if ack.command == command:
                        found.append(ack)
                return bool(found)

            with contextlib.suppress(HandTimeoutError):
                self._wait_until(_acked, deadline, "an ACK")
                return found[0]
        raise HandTimeoutError(f"no ACK for command 0x{command:02X} after {retries} tries")

    def _wait_until(self, done: Callable[[], bool], deadline: float, what: str) -> None:
        while True:
            now = time.monotonic()
            self._pending.extend(self.poll(now))
            if done():
                return
            if self._state is LinkState.CLOSED:
                raise TransportError(f"sensor link {self.url} closed while waiting for {what}")
            if now >= deadline:
                raise HandTimeoutError(
                    f"no {what} from the sensor board on {self.url} "
                    f"(state {self._state.value}; {self.stats.last_error or 'no error'})"
                )
            self.wait_readable(min(deadline - now, 0.02))

    def _require_streaming(self) -> None:
        if self._state is not LinkState.STREAMING:
            raise TransportError(f"sensor link {self.url} is {self._state.value}, not streaming")

    def _write(self, data: bytes) -> None:
        if self._port is None:
            raise TransportError(f"sensor port {self.url} is not open")
        try:
            self._port.write(data)
        except (serial.SerialException, OSError) as exc:
            self._lost(time.monotonic(), exc)
            raise TransportError(f"write to sensor port {self.url} failed: {exc}") from exc

    def _lost(self, now: float, exc: BaseException) -> None:
        self.stats.disconnects += 1
        self.stats.last_error = f"{self.url}: {exc}"
        self._close_port()
        self._state = LinkState.DISCONNECTED
        self._next_reopen = now  # try at once; later failures back off by reopen_interval_s
        self.calibrator.reset_filter()

    def _close_port(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(Exception):
                port.close()


class BackgroundReader:
    """A thread that keeps reading ``link`` so bursts never pile up in the OS buffer.

    While it runs, use only :meth:`drain` and the link's read-only properties; the link's
    blocking helpers would race it.
    """

    def __init__(self, link: SensorLink, maxlen: int = 10_000) -> None:
        self.link = link
        self._samples: deque[ForceSample] = deque(maxlen=maxlen)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    def start(self) -> BackgroundReader:
        self._thread = threading.Thread(target=self._run, name="sensor-reader", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def drain(self) -> list[ForceSample]:
        """Everything read since the last call; re-raises the error that stopped the thread."""
        with self._lock:
            out = list(self._samples)
            self._samples.clear()
        if self.error is not None and not out:
            raise self.error
        return out

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                got = self.link.poll(time.monotonic())
            except Exception as exc:  # noqa: BLE001 - handed to drain()
                self.error = exc
                return
            if got:
                with self._lock:
                    self._samples.extend(got)
            self.link.wait_readable(0.02)

    def __enter__(self) -> BackgroundReader:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
