"""The real fingertip sketch, emulated by simavr, as a sensor board on a pty (firmware in the loop).

:class:`FirmwareBoard` starts the C harness ``firmware/sim/build/nano_sim`` (built by
``make -C firmware/sim``; this module builds nothing) on the sketch's ``.elf``, reads the one
JSON line it prints, and drives the three analog inputs through its control socket.  The
driver opens :attr:`FirmwareBoard.sensor_port` exactly as it opens the Python model's pty
(:mod:`.sensor_board_sim`) or the real Nano: the bytes on it come from the sketch itself.

Forces become ADC inputs through the same physics as the Python board (:mod:`..sensor.fsr_model`:
power law, dead band, saturation, hysteresis, the divider), without the per-conversion noise
(the harness holds an input constant between two calls).  One simavr quirk is undone here:
its converter computes ``mV * 1023 // Vref`` where the ATmega328P datasheet's transfer is
``1024 * V / Vref`` (the Python model rounds that).  :meth:`FirmwareBoard.set_forces` and
:meth:`FirmwareBoard.set_adc_codes` therefore send the millivolts at which simavr yields the
datasheet's code (:func:`millivolts_for_code`), so both boards read the same counts for the
same force; :meth:`FirmwareBoard.set_millivolts` passes raw millivolts through.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import shutil
import socket
import subprocess
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
import serial

from ..sensor import protocol as p
from ..sensor.fsr_model import DEFAULT_FINGERTIPS, Divider, FsrModel, FsrParams, quantise

HARNESS_ENV = "BRICARD_NANO_SIM"
"""Environment variable naming the harness executable (overrides the repository's build)."""

SIMAVR_FULL_SCALE = 1023
"""simavr 1.6 scales an input by ``mv * 1023 // vref`` (truncating), not the datasheet's 1024."""


class FirmwareSimError(RuntimeError):
    """The harness is missing, did not start, or refused a control command."""


def repo_root() -> Path | None:
    """The work tree this (editable) package lives in, if it is one."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "firmware" / "sim" / "nano_sim.c").is_file():
            return parent
    return None


def find_harness() -> Path:
    """``$BRICARD_NANO_SIM``, else the repository's ``firmware/sim/build/nano_sim``, else PATH."""
    env = os.environ.get(HARNESS_ENV)
    if env:
        return Path(env)
    root = repo_root()
    if root is not None and (root / "firmware" / "sim" / "build" / "nano_sim").is_file():
        return root / "firmware" / "sim" / "build" / "nano_sim"
    found = shutil.which("nano_sim")
    if found:
        return Path(found)
    raise FirmwareSimError(
        "the simavr harness nano_sim is not built: run 'make -C firmware/sim' (needs the Debian "
        "packages simavr libsimavr-dev libelf-dev) or set " + HARNESS_ENV
    )


def default_firmware() -> Path | None:
    """The sketch as ``make -C firmware/sim`` builds it, if it is there."""
    root = repo_root()
    elf = None if root is None else root / "firmware/sim/build/fingertips/bricard_fingertips.elf"
    return elf if elf is not None and elf.is_file() else None


def code_for_millivolts(mv: int, vref_mv: int = p.VREF_MV) -> int:
    """The code simavr's ADC returns for an input of ``mv`` millivolts."""
    return min(max(mv, 0) * SIMAVR_FULL_SCALE // vref_mv, SIMAVR_FULL_SCALE)


def millivolts_for_code(code: int, vref_mv: int = p.VREF_MV) -> int:
    """The smallest whole millivolt input at which simavr returns ``code`` (0..1023).

    Always exists: one code spans 4.89 mV at 5 V.
    """
    if not 0 <= code <= p.ADC_MAX:
        raise ValueError(f"ADC code {code} outside 0..{p.ADC_MAX}")
    return -(-code * vref_mv // SIMAVR_FULL_SCALE)  # ceil


class PortDrain:
    """Reads a port on a thread, so the fast (faster than real time) harness never waits."""

    def __init__(self, path: str, baudrate: int = p.BAUD) -> None:
        self.port = serial.Serial(path, baudrate, timeout=0.02)
        self.data = bytearray()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.data += self.port.read(65536)

    def close(self) -> bytes:
        """Stop (after a last 50 ms of reading) and return everything read."""
        time.sleep(0.05)
        self._stop.set()
        self._thread.join()
        self.port.close()
        return bytes(self.data)


@dataclass(frozen=True)
class UartRecord:
    """What ``nano_sim --record`` logged, split by kind; times in simulated microseconds."""

    tx_us: np.ndarray  # when the sketch wrote each byte to UDR0
    tx: bytes
    rx_us: np.ndarray  # when each host byte entered the UART
    rx: bytes
    clock_us: np.ndarray  # each tick of the sample clock (TIMER1_COMPA): the slot instants

    @classmethod
    def load(cls, path: Path | str, freq_hz: int = 16_000_000) -> UartRecord:
        """Parse the harness's format: u64 LE ``(cycle << 10) | (kind << 8) | byte``."""
        raw = np.fromfile(path, dtype="<u8")
        kind = (raw >> np.uint64(8)) & np.uint64(3)
        us = (raw >> np.uint64(10)).astype(np.float64) * (1e6 / freq_hz)
        data = (raw & np.uint64(0xFF)).astype(np.uint8)
        tx, rx = kind == 0, kind == 1
        return cls(us[tx], data[tx].tobytes(), us[rx], data[rx].tobytes(), us[kind == 2])


class FirmwareBoard:
    """One emulated Nano running the sketch; a context manager.

    ``speed`` paces simulated time to the wall clock (1.0 = real time); ``fast`` runs as fast
    as the machine allows (the harness then waits for a slow reader instead of dropping).
    ``paused`` starts with simulated time stopped (:meth:`run` starts it), so a reader can
    open the port before the banner is sent.  ``link`` is a stable path for the pty (a
    symlink, like :class:`~.pty_link.PtyLink`), ``control`` the control socket's path.
    """

    port_name = "sensor"

    def __init__(
        self,
        firmware: Path | str,
        *,
        harness: Path | str | None = None,
        directory: Path | str | None = None,
        link: Path | str | None = None,
        control: Path | str | None = None,
        speed: float = 1.0,
        fast: bool = False,
        paused: bool = False,
        stop_at_us: float | None = None,
        record: Path | str | None = None,
        millivolts: Sequence[int] = (0, 0, 0),
        sensors: Sequence[FsrParams] = DEFAULT_FINGERTIPS,
        divider: Divider | None = None,
        extra_args: Sequence[str] = (),
        start_timeout_s: float = 10.0,
    ) -> None:
        if len(sensors) != p.N_CHANNELS:
            raise ValueError(f"need {p.N_CHANNELS} sensor models")
        self.firmware = Path(firmware)
        self.harness = Path(harness) if harness is not None else None
        self.directory = None if directory is None else Path(directory)
        self.link = None if link is None else Path(link)
        self.control = None if control is None else Path(control)
        self.speed = speed
        self.fast = fast
        self.paused = paused
        self.stop_at_us = stop_at_us
        self.record = None if record is None else Path(record)
        self.initial_mv = tuple(int(v) for v in millivolts)
        self.divider = divider if divider is not None else Divider()
        self.models = [FsrModel(s, self.divider) for s in sensors]
        self.extra_args = tuple(extra_args)
        self.start_timeout_s = start_timeout_s
        self.info: dict[str, Any] = {}
        self._proc: subprocess.Popen[str] | None = None
        self._returncode: int | None = None
        self._sock: socket.socket | None = None
        self._sock_file: IO[str] | None = None
        self._lock = threading.Lock()
        self._forces: tuple[float, ...] = (0.0,) * p.N_CHANNELS
        self._codes_sent: list[int] | None = None

    # -- life cycle ---------------------------------------------------------------------------
    def command_line(self) -> list[str]:
        """The harness invocation (for logs and for running it by hand)."""
        exe = self.harness if self.harness is not None else find_harness()
        args = [str(exe), "--exit-on-stdin-eof", "--mv", ",".join(map(str, self.initial_mv))]
        if self.directory is not None:
            args += ["--dir", str(self.directory)]
        if self.link is not None:
            args += ["--link", str(self.link)]
        if self.control is not None:
            args += ["--control", str(self.control)]
        if self.fast:
            args.append("--fast")
        else:
            args += ["--speed", repr(float(self.speed))]
        if self.paused:
            args.append("--paused")
        if self.stop_at_us:
            args += ["--stop-at-us", repr(float(self.stop_at_us))]
        if self.record is not None:
            args += ["--record", str(self.record)]
        return [*args, *self.extra_args, str(self.firmware)]

    def start(self) -> FirmwareBoard:
        """Start the harness and wait for its JSON line; raises :class:`FirmwareSimError`."""
        if self._proc is not None:
            return self
        if not self.firmware.is_file():
            raise FirmwareSimError(
                f"no firmware at {self.firmware}: build it with 'make -C firmware/sim'"
            )
        args = self.command_line()
        self._proc = subprocess.Popen(  # noqa: S603 - our own executable
            args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=None, text=True
        )
        assert self._proc.stdout is not None
        ready, _, _ = select.select([self._proc.stdout], [], [], self.start_timeout_s)
        line = self._proc.stdout.readline() if ready else ""
        if not line:
            self.stop()
            raise FirmwareSimError(f"the harness printed no JSON line: {' '.join(args)}")
        try:
            self.info = json.loads(line)
        except json.JSONDecodeError as exc:
            self.stop()
            raise FirmwareSimError(f"the harness printed {line!r}, not JSON") from exc
        return self

    def stop(self) -> None:
        """SIGTERM the harness and wait for it (it removes its link and socket); idempotent."""
        with self._lock:
            if self._sock is not None:
                with contextlib.suppress(OSError):
                    self._sock.close()
            self._sock = None
            self._sock_file = None
        proc, self._proc = self._proc, None
        if proc is None:
            return
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5.0)
        for stream in (proc.stdin, proc.stdout):
            if stream is not None:
                with contextlib.suppress(OSError):
                    stream.close()
        self._returncode = proc.returncode

    @property
    def returncode(self) -> int | None:
        """The harness's exit status once it has ended (0 after a clean stop)."""
        return self._returncode if self._proc is None else self._proc.poll()

    def __enter__(self) -> FirmwareBoard:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- where it is ------------------------------------------------------------------------------
    @property
    def sensor_port(self) -> str:
        """The path the driver opens (the stable link if there is one, else the pty)."""
        if "sensor_port" not in self.info and self.link is not None:
            return str(self.link)  # known before the start
        return str(self.info["sensor_port"])

    @property
    def control_path(self) -> str:
        return str(self.info["control"])

    def ports(self) -> dict[str, str]:
        return {"sensor_port": self.sensor_port, "control": self.control_path}

    # -- control ---------------------------------------------------------------------------------
    def command(self, line: str, timeout_s: float = 5.0) -> dict[str, Any]:
        """Send one control line, return the harness's JSON reply; raise if it refused."""
        with self._lock:
            if self._sock is None:
                sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                sock.settimeout(timeout_s)
                sock.connect(self.control_path)
                self._sock, self._sock_file = sock, sock.makefile("r", encoding="utf-8")
            assert self._sock_file is not None
            self._sock.settimeout(timeout_s)
            self._sock.sendall(line.encode() + b"\n")
            answer = self._sock_file.readline()
        if not answer:
            raise FirmwareSimError(f"the harness closed the control socket after {line!r}")
        reply: dict[str, Any] = json.loads(answer)
        if not reply.get("ok"):
            raise FirmwareSimError(f"{line!r}: {reply.get('error', 'refused')}")
        return reply

    def set_millivolts(self, mv: Sequence[float]) -> float:
        """The three analog inputs A0..A2 in millivolts, changed at one simulated instant.

        Returns that instant (simulated microseconds since reset).
        """
        if len(mv) != p.N_CHANNELS:
            raise ValueError(f"need {p.N_CHANNELS} voltages, got {len(mv)}")
        values = [max(0, round(v)) for v in mv]
        self._codes_sent = None  # set_forces must not skip its next change
        return float(self.command("adcs " + " ".join(map(str, values)))["sim_us"])

    def set_adc_codes(self, codes: Sequence[int]) -> float:
        """Inputs at which the emulated ADC reads exactly ``codes``; returns the instant."""
        return self.set_millivolts([millivolts_for_code(int(c), self.vref_mv) for c in codes])

    def codes_for_forces(self, forces: Sequence[float]) -> list[int]:
        """The datasheet ADC codes for these forces (advances the models' hysteresis)."""
        codes = []
        for model, force in zip(self.models, forces, strict=True):
            analog = model.counts(float(force)) + model.params.adc_offset_lsb
            codes.append(quantise(analog, self.divider))
        return codes

    def set_forces(self, forces: Sequence[float]) -> None:
        """Fingertip forces [N] through the FSR model and divider onto A0..A2.

        The hand physics calls this at up to 1 kHz: only a change of the ADC codes costs a
        round trip to the harness.
        """
        if len(forces) != p.N_CHANNELS:
            raise ValueError(f"need {p.N_CHANNELS} forces, got {len(forces)}")
        self._forces = tuple(float(f) for f in forces)
        codes = self.codes_for_forces(self._forces)
        if codes != self._codes_sent:
            self.set_adc_codes(codes)
            self._codes_sent = codes

    def timer_origin_us(self, boot_rate_hz: int = p.DEFAULT_RATE_HZ) -> float:
        """Simulated time [us] at which the sketch started its sample timer (board time 0).

        The first slot tick comes one boot period after it; subtract this from a simulated
        time to get the board time that the frames' ``t_us`` count.
        """
        deadline = time.monotonic() + 5.0
        while not (status := self.status())["clock_ticks"]:
            if status["state"] != "running" or time.monotonic() > deadline:
                raise FirmwareSimError(f"the sketch has not started its sample timer: {status}")
            time.sleep(0.002)
        return float(status["clock_first_us"]) - p.period_us(boot_rate_hz)

    @property
    def vref_mv(self) -> int:
        return round(self.divider.vref_v * 1000)

    @property
    def sensor_params(self) -> tuple[FsrParams, ...]:
        return tuple(m.params for m in self.models)

    def status(self) -> dict[str, Any]:
        """Simulated time (``sim_us``), byte counters, state, emulation speed."""
        return self.command("status")

    def pause(self) -> float:
        return float(self.command("pause")["sim_us"])

    def run(self) -> float:
        return float(self.command("run")["sim_us"])

    def set_speed(self, speed: float) -> None:
        self.command(f"speed {float(speed)!r}")

    def set_fast(self) -> None:
        self.command("fast")

    def stop_at(self, sim_us: float) -> None:
        """Pause when simulated time reaches ``sim_us`` (0: never)."""
        self.command(f"stop_at {float(sim_us)!r}")

    def reset(self) -> None:
        """Reset the MCU: the sketch boots again and sends its banner."""
        for model in self.models:
            model.reset()
        self._codes_sent = None
        self.command("reset")

    def run_until(self, sim_us: float, timeout_s: float = 60.0) -> dict[str, Any]:
        """Run to simulated time ``sim_us`` and pause there; returns the final status."""
        self.stop_at(sim_us)
        self.run()
        return self.wait_paused(timeout_s)

    def wait_paused(self, timeout_s: float = 60.0) -> dict[str, Any]:
        """Wait until the harness has paused (at its stop time); returns its status."""
        deadline = time.monotonic() + timeout_s
        while True:
            status = self.status()
            if status["state"] != "running":
                return status
            if time.monotonic() > deadline:
                raise FirmwareSimError(f"still running after {timeout_s} s: {status}")
            time.sleep(0.01)

    def register_commands(self, core: Any) -> None:
        """The Python board's control commands that make sense here, for hardware_sim."""
        core.register("sensor_set_forces", lambda c: self.set_forces(c["forces"]))
        core.register("sensor_set_millivolts", lambda c: self.set_millivolts(c["millivolts"]))
        core.register("sensor_reset", lambda _c: self.reset())
        core.register("sensor_status", lambda _c: {**self.status(), "forces": list(self._forces),
                                                    "firmware": str(self.firmware)})

