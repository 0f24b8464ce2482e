"""``hardware_sim``: the Bricard hand's hardware on pseudo-terminals.

It serves the Feetech servo bus and the Arduino sensor board on two ptys that speak the exact
byte protocols, so a driver opens them exactly as it opens the real USB devices.  On start it
prints exactly one JSON line, e.g.::

    {"servo_port": "/tmp/bricard-sim-x/servo", "sensor_port": "/tmp/bricard-sim-x/sensor",
     "control": "/tmp/bricard-sim-x/control.sock"}

then serves until SIGINT or SIGTERM.  ``control`` is a Unix socket taking JSON-line commands
(fault injection, placing objects); see :mod:`bricard_hand_driver.sim.core`.

The hand's physics (:mod:`.hand_world`: palm kinematics, tendon fingers, an object from the
catalogue) links the servos to the fingertip sensors: ``--object NAME`` puts an object in the
hand at start, ``--list-objects`` prints the catalogue.

``--sensor-firmware ELF`` serves the sensor port from the real sketch running in simavr
(:mod:`.firmware_board`, harness built by ``make -C firmware/sim``) instead of the Python model.

``--record`` keeps time-stamped logs for latency benchmarks: every change of the simulated
fingertip forces (control command ``world_force_log``) and every sample frame the board sent
(``sensor_sent_log``).  Off by default: the logs grow with the run.

Importable for tests: :class:`HardwareSim` is a context manager running the same loop in a
background thread.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import tempfile
import threading
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

from .core import SimCore
from .firmware_board import FirmwareBoard
from .hand_world import ForceSink, HandWorld, catalogue_table
from .objects import OBJECTS, get_object
from .pty_link import PtyLink
from .sensor_board_sim import SimulatedSensorBoard
from .servo_bus_sim import SimulatedServoBus


class ForceRecorder:
    """A :class:`~.hand_world.ForceSink` in front of the board that logs each force change.

    The world hands the fingertip forces on only when they change (by more than 1 mN), so
    the log is a step function: ``(time, f1, f2, f3)`` from that time until the next entry.
    ``time`` is the world's step time (``time.monotonic()`` of the simulator loop, the clock
    of ``servo_goal_log`` and ``sensor_sent_log``).  The MuJoCo world logs from its stepping
    thread while the loop thread answers ``world_force_log``: a lock keeps the query from
    reading the deque while an entry is appended (which would raise "deque mutated during
    iteration").
    """

    def __init__(self, sink: ForceSink | None, maxlen: int = 500_000) -> None:
        self.sink = sink
        self.world: HandWorld | None = None
        self.log: deque[tuple[float, float, float, float]] = deque(maxlen=maxlen)
        self._lock = threading.Lock()

    def set_forces(self, forces: Sequence[float]) -> None:
        now = self.world.now if self.world is not None else 0.0
        with self._lock:
            self.log.append((now, float(forces[0]), float(forces[1]), float(forces[2])))
        if self.sink is not None:
            self.sink.set_forces(forces)

    def command(self, cmd: dict[str, Any]) -> list[list[float]]:
        """``world_force_log``: entries with ``time >= since`` (oldest first); ``clear``."""
        since = float(cmd.get("since", float("-inf")))
        out = []
        with self._lock:
            for entry in reversed(self.log):  # from the newest end: a short query stays short
                if entry[0] < since:
                    break
                out.append(list(entry))
            if cmd.get("clear"):
                self.log.clear()
        out.reverse()
        return out


#: The worlds ``--physics`` chooses from: the planar one-link model (fast, the default) and
#: the MuJoCo hand (:mod:`.mujoco_world`; needs the ``mujoco`` package).
PHYSICS = ("planar", "mujoco")


def _world_kind(physics: bool | str) -> str | None:
    if physics is True:
        return "planar"
    if physics is False or physics is None:
        return None
    if physics not in PHYSICS:
        raise ValueError(f"physics {physics!r}: one of {', '.join(PHYSICS)}")
    return str(physics)


def _mujoco_world(servo_bus: SimulatedServoBus, sink: ForceSink | None, obj: Any,
                  geometry_params: dict[str, Any] | None) -> Any:
    """The MuJoCo world, imported only when asked for (the planar sim needs no mujoco)."""
    from .mjcf import default_spec
    from .mujoco_world import MujocoWorld

    spec = default_spec()
    if geometry_params:
        spec = spec.with_params(geometry_params)
    return MujocoWorld(servo_bus, sink, obj=obj, spec=spec)


class HardwareSim:
    """The simulated hand: servo bus + sensor board + world, on one event loop."""

    def __init__(
        self,
        *,
        servo_ids: Sequence[int] = (1, 2, 3, 4, 5, 6),
        servo_baud: int = 1_000_000,
        sensor: bool = True,
        sensor_baud: int = 1_000_000,
        sensor_rate_hz: float | None = None,
        directory: Path | None = None,
        seed: int = 0,
        control_socket: bool = True,
        servo_initial_positions: dict[int, int] | None = None,
        servo_return_delay_us: float | None = None,
        servo_echo: bool = False,
        servo_angle_limits: dict[int, tuple[int, int]] | None = None,
        object_name: str | None = None,
        physics: bool | str = True,
        sensor_firmware: Path | str | None = None,
        record: bool = False,
        geometry_params: dict[str, Any] | None = None,
        sensor_preload_n: Sequence[float] | None = None,
        servo_connected: Sequence[int] | None = None,
    ) -> None:
        if object_name is not None and not physics:
            raise ValueError("an object needs the hand physics (physics=True)")
        world_kind = _world_kind(physics)
        obj = None if object_name is None else get_object(object_name)  # before any resource
        self._tmpdir = None
        if directory is None:
            self._tmpdir = tempfile.TemporaryDirectory(prefix="bricard-sim-")
            directory = Path(self._tmpdir.name)
        self.directory = Path(directory)
        self.core = SimCore()
        self.servo_bus = SimulatedServoBus(
            PtyLink(self.directory / "servo", servo_baud), servo_ids=servo_ids, seed=seed,
            initial_positions=servo_initial_positions, return_delay_us=servo_return_delay_us,
            echo=servo_echo, angle_limits=servo_angle_limits,
        )
        self.servo_bus.register_commands(self.core)
        self.core.add_device(self.servo_bus)
        if servo_connected is not None:  # the other slots start unplugged
            for slot in range(len(self.servo_bus.servo_list)):
                self.servo_bus.connect(slot, slot in servo_connected)
        self.sensor_board: SimulatedSensorBoard | None = None
        self.firmware_board: FirmwareBoard | None = None
        if sensor and sensor_firmware is not None:  # the sketch itself, emulated
            if sensor_rate_hz is not None:
                raise ValueError("the firmware boots at its own rate (the host sets others)")
            if sensor_preload_n is not None:
                raise ValueError("a preload needs the Python sensor board (no --sensor-firmware)")
            self.firmware_board = FirmwareBoard(
                sensor_firmware, link=self.directory / "sensor",
                control=self.directory / "firmware.sock",
            )
            self.firmware_board.register_commands(self.core)
        elif sensor:
            kwargs: dict[str, Any] = {"seed": seed, "record_sends": record}
            if sensor_rate_hz is not None:
                kwargs["rate_hz"] = sensor_rate_hz
            self.sensor_board = SimulatedSensorBoard(
                PtyLink(self.directory / "sensor", sensor_baud), **kwargs
            )
            self.sensor_board.register_commands(self.core)
            self.core.add_device(self.sensor_board)
            if sensor_preload_n is not None:
                self.sensor_board.set_preload(sensor_preload_n)
        self.world: Any = None  # HandWorld, or MujocoWorld with physics="mujoco"
        self.force_recorder: ForceRecorder | None = None
        if world_kind is not None:
            sink: ForceSink | None = (
                self.sensor_board if self.firmware_board is None else self.firmware_board
            )
            if record:
                self.force_recorder = ForceRecorder(sink)
                sink = self.force_recorder
            if world_kind == "mujoco":
                self.world = _mujoco_world(self.servo_bus, sink, obj, geometry_params)
            else:
                if geometry_params:
                    raise ValueError("geometry parameters need the MuJoCo world "
                                     "(physics='mujoco')")
                self.world = HandWorld(self.servo_bus, sink, obj=obj)
            if self.force_recorder is not None:
                self.force_recorder.world = self.world
                self.core.register("world_force_log", self.force_recorder.command)
            self.world.register_commands(self.core)
            self.core.add_world(self.world)
        if control_socket:
            self.core.open_control_socket(self.directory / "control.sock")

    @property
    def servo_port(self) -> str:
        return str(self.servo_bus.link.path)

    @property
    def sensor_port(self) -> str | None:
        if self.firmware_board is not None:
            return self.firmware_board.sensor_port
        return None if self.sensor_board is None else str(self.sensor_board.link.path)

    @property
    def control_path(self) -> str | None:
        return None if self.core.control_path is None else str(self.core.control_path)

    def ports(self) -> dict[str, str | None]:
        return {
            "servo_port": self.servo_port,
            "sensor_port": self.sensor_port,
            "control": self.control_path,
        }

    def start(self) -> HardwareSim:
        if self.firmware_board is not None:
            self.firmware_board.start()
        self.core.start()
        if hasattr(self.world, "start"):  # the MuJoCo world steps on a thread of its own
            self.world.start()
        return self

    def stop(self) -> None:
        if hasattr(self.world, "stop"):
            self.world.stop()
        self.core.stop()
        if self.firmware_board is not None:
            self.firmware_board.stop()
        if self._tmpdir is not None:
            self._tmpdir.cleanup()
            self._tmpdir = None

    def call(self, fn: Any) -> Any:
        """Run ``fn`` on the simulator thread (thread-safe access for tests)."""
        return self.core.call(fn)

    def command(self, name: str, **args: Any) -> Any:
        """Run a control command in-process, as the control socket would."""
        return self.core.call(lambda: self.core.command({"cmd": name, **args}))

    # -- the world (thread-safe: each runs on the simulator thread) ----------------------------
    def _hand(self) -> Any:
        if self.world is None:
            raise RuntimeError("this simulator runs without the hand physics (physics=False)")
        return self.world

    def place_object(self, name: str, offset_xy_m: Sequence[float] = (0.0, 0.0)) -> dict[str, Any]:
        """Put catalogue object ``name`` in the hand (replacing any); returns its entry."""
        world = self._hand()
        return self.core.call(lambda: self._locked(lambda: world.place_object(name, offset_xy_m)))

    def remove_object(self) -> str | None:
        """Take the object out of the hand; returns its name (None if there was none)."""
        world = self._hand()
        return self.core.call(lambda: self._locked(world.remove_object))

    def slip_object(self, rate_m_s: float) -> None:
        """Let the object slide out at ``rate_m_s`` (0 stops the slip)."""
        world = self._hand()
        self.core.call(lambda: self._locked(lambda: world.slip_object(rate_m_s)))

    def world_state(self, **hold_kwargs: float) -> dict[str, Any]:
        """Palm, fingers, forces, contacts, object and hold verdict (:meth:`HandWorld.state`)."""
        world = self._hand()
        return self.core.call(lambda: self._locked(lambda: world.state(**hold_kwargs)))

    def _locked(self, fn: Any) -> Any:
        lock = getattr(self.world, "lock", None)  # the MuJoCo world steps on its own thread
        if lock is None:
            return fn()
        with lock:
            return fn()

    def __enter__(self) -> HardwareSim:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hardware_sim",
        description="Simulated Bricard hand hardware (Feetech servo bus + fingertip sensor "
        "board) on pseudo-terminals. Prints one JSON line with the port paths, then serves "
        "until SIGINT/SIGTERM.",
    )
    parser.add_argument("--servo-ids", default="1,2,3,4,5,6",
                        help="comma-separated servo IDs, one per slot; repeat an ID for servos "
                        "sharing it (their replies collide), e.g. 1,1,1,1,1,1 as from the factory")
    parser.add_argument("--connected", default=None, metavar="SLOTS",
                        help="slots (0-based positions in --servo-ids) plugged into the bus at "
                        "start, e.g. 0 (default: all); control command servo_connect plugs "
                        "the others in")
    parser.add_argument("--servo-baud", type=int, default=1_000_000)
    parser.add_argument("--sensor-baud", type=int, default=1_000_000)
    parser.add_argument(
        "--sensor-rate", type=int, default=None, help="frames/s (default: the firmware's)"
    )
    parser.add_argument("--no-sensor", action="store_true", help="serve the servo bus only")
    parser.add_argument("--sensor-firmware", type=Path, default=None, metavar="ELF",
                        help="run this build of the sketch in simavr for the sensor port "
                        "(make -C firmware/sim builds the harness and "
                        "firmware/sim/build/fingertips/bricard_fingertips.elf)")
    parser.add_argument("--dir", type=Path, default=None, help="where to put the port links")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--initial-positions", default="",
                        help="servo start positions in ticks, e.g. 1=1000,4=3000 (default 2048)")
    parser.add_argument("--return-delay-us", type=float, default=None,
                        help="servo return delay (sets register 7; default 0)")
    parser.add_argument("--echo", action="store_true", help="adapter echoes host bytes")
    parser.add_argument("--angle-limits", default="",
                        help="servo EEPROM angle limits in ticks, e.g. 1=92:4004,4=1918:3743 "
                        "(default 0:4095); give the driver's configured limits so the "
                        "simulator's limit_violations count means 'outside the configuration'")
    parser.add_argument("--object", default=None, metavar="NAME",
                        help="put this catalogue object in the hand at start (default: none)")
    parser.add_argument("--list-objects", action="store_true",
                        help="print the object catalogue and exit")
    parser.add_argument("--no-physics", action="store_true",
                        help="no hand physics: servos and fingertips stay unconnected")
    parser.add_argument("--physics", choices=PHYSICS, default="planar",
                        help="the world the servos move: the planar one-link model (fast, "
                        "default) or the MuJoCo hand (three phalanges per finger, the Bricard "
                        "palm, object dynamics; needs the mujoco package)")
    parser.add_argument("--geometry-param", action="append", default=[], metavar="KEY=VALUE",
                        help="override one hand geometry parameter of the MuJoCo model, e.g. "
                        "finger.phalanx_radius_m=0.009 (repeatable; a list as 0.05,0.04,0.03)")
    parser.add_argument("--preload", default=None, metavar="F1,F2,F3",
                        help="constant force on each fingertip sensor at rest [N], added to "
                        "the world's (a preloaded skin: what the driver's tare takes out)")
    parser.add_argument("--record", action="store_true",
                        help="log every fingertip force change (world_force_log) and every "
                        "sample frame sent (sensor_sent_log), for latency benchmarks")
    parser.add_argument("--nice", type=int, default=None, metavar="N",
                        help="run at scheduling niceness N (-20..19; below the current one "
                        "needs root or CAP_SYS_NICE, else a warning and the host's default): "
                        "the stand-in hardware then answers on time on a busy host, as a "
                        "servo or a board would, while the nodes under test share the CPU")
    return parser


AUTOGROUP = Path("/proc/self/autogroup")


def _set_niceness(nice: int) -> None:
    """Niceness of this process, before any thread starts (on Linux it is per thread, and
    threads inherit it); a warning, not an error, where the host does not allow it.

    With Linux's ``sched_autogroup`` the CPU is shared between sessions first and a thread's
    niceness counts only inside its session: a simulator that leads its own session (the
    harness starts every process so) sets its session's niceness too.  One started from a
    shell leaves the shell's session alone."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
        if os.getsid(0) == os.getpid() and AUTOGROUP.exists():
            AUTOGROUP.write_text(str(nice))
    except OSError as exc:
        print(f"hardware_sim: --nice {nice} not applied ({exc.strerror}): the simulator "
              f"runs at niceness {os.getpriority(os.PRIO_PROCESS, 0)}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.list_objects:
        print(catalogue_table())
        return 0
    if args.object is not None:
        try:
            get_object(args.object)
        except KeyError:
            print(f"hardware_sim: unknown --object {args.object!r}; valid names: "
                  f"{', '.join(OBJECTS)}", file=sys.stderr)
            return 2
        if args.no_physics:
            print("hardware_sim: --object needs the hand physics (drop --no-physics)",
                  file=sys.stderr)
            return 2
    try:
        ids = [int(x) for x in args.servo_ids.split(",") if x.strip()]
        starts = {int(k): int(v) for k, v in
                  (item.split("=") for item in args.initial_positions.split(",") if item.strip())}
        limits = {int(k): (int(v.split(":")[0]), int(v.split(":")[1])) for k, v in
                  (item.split("=") for item in args.angle_limits.split(",") if item.strip())}
    except (ValueError, IndexError):
        print(f"hardware_sim: --servo-ids must be integers, --initial-positions ID=ticks and "
              f"--angle-limits ID=MIN:MAX, got {args.servo_ids!r} / {args.initial_positions!r}"
              f" / {args.angle_limits!r}", file=sys.stderr)
        return 2
    try:
        geometry_params = _geometry_params(args.geometry_param)
    except ValueError as exc:
        print(f"hardware_sim: {exc}", file=sys.stderr)
        return 2
    if geometry_params and args.physics != "mujoco":
        print("hardware_sim: --geometry-param needs --physics mujoco", file=sys.stderr)
        return 2
    preload = None
    if args.preload is not None:
        try:
            preload = [float(x) for x in args.preload.split(",")]
        except ValueError:
            preload = []
        if len(preload) != 3 or not all(0.0 <= f < 1e3 for f in preload):
            print(f"hardware_sim: --preload takes three forces >= 0 N, one per fingertip "
                  f"(e.g. 0.5,0,0), got {args.preload!r}", file=sys.stderr)
            return 2
        if args.no_sensor or args.sensor_firmware is not None:
            print("hardware_sim: --preload needs the Python sensor board (no --no-sensor, no "
                  "--sensor-firmware)", file=sys.stderr)
            return 2
    connected = None
    if args.connected is not None:
        try:
            connected = [int(x) for x in args.connected.split(",") if x.strip()]
        except ValueError:
            connected = [-1]
        if not all(0 <= slot < len(ids) for slot in connected):
            print(f"hardware_sim: --connected takes slots 0..{len(ids) - 1} (positions in "
                  f"--servo-ids), got {args.connected!r}", file=sys.stderr)
            return 2
    if args.nice is not None:
        if not -20 <= args.nice <= 19:
            print(f"hardware_sim: --nice takes -20..19, got {args.nice}", file=sys.stderr)
            return 2
        _set_niceness(args.nice)
    if args.dir is not None:
        args.dir.mkdir(parents=True, exist_ok=True)
    try:
        sim = _build(args, ids, starts, limits, geometry_params, preload, connected)
    except ValueError as exc:  # a geometry MuJoCo refused, or a bad geometry parameter
        print(f"hardware_sim: {exc}", file=sys.stderr)
        return 2
    done = threading.Event()

    def _on_signal(_signum: int, _frame: FrameType | None) -> None:
        done.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    sim.start()
    print(json.dumps(sim.ports()), flush=True)
    try:
        while not done.wait(0.2):
            pass
    finally:
        sim.stop()
    return 0


def _geometry_params(items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` items: a number, or comma-separated numbers for a tuple."""
    values: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--geometry-param {item!r}: use KEY=VALUE, e.g. "
                             "finger.phalanx_radius_m=0.009")
        try:
            numbers = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise ValueError(f"--geometry-param {item!r}: the value must be a number or "
                             "comma-separated numbers") from None
        values[key.strip()] = numbers[0] if len(numbers) == 1 else numbers
    return values


def _build(args: argparse.Namespace, ids: list[int], starts: dict[int, int],
           limits: dict[int, tuple[int, int]], geometry_params: dict[str, Any],
           preload: list[float] | None, connected: list[int] | None) -> HardwareSim:
    return HardwareSim(
        servo_ids=ids,
        servo_baud=args.servo_baud,
        sensor=not args.no_sensor,
        sensor_baud=args.sensor_baud,
        sensor_rate_hz=args.sensor_rate,
        directory=args.dir,
        seed=args.seed,
        servo_initial_positions=starts,
        servo_return_delay_us=args.return_delay_us,
        servo_echo=args.echo,
        servo_angle_limits=limits,
        object_name=args.object,
        physics=False if args.no_physics else args.physics,
        sensor_firmware=args.sensor_firmware,
        record=args.record,
        geometry_params=geometry_params or None,
        sensor_preload_n=preload,
        servo_connected=connected,
    )


if __name__ == "__main__":
    sys.exit(main())
