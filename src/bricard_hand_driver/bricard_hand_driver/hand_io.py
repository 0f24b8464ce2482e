"""The hand's two serial links and the safety rules around them (no rclpy here).

:class:`HandIO` owns the Feetech bus and the fingertip sensor link and enforces what the
driver promises:

- activation writes every goal equal to the present position *before* torque goes on, so the
  hand never jumps; a servo found outside its configured limits refuses activation;
- a target outside a servo's configured limits is refused whole (never clamped); a valid one
  is written at once, or, while the bus cycle holds the bus for its read, the moment that
  read ends (checked again then; a stop or a lost bus drops it);
- every target set is counted once in :attr:`HandIO.commands`: accepted when it was written
  (or overtaken, in the same write, by a newer goal for the same servo), refused with the
  reason when it arrived, or dropped with the reason when it could not be written any more
  (the bus went away, the group was held, a stop came first); ``on_drop`` hears of drops;
- a servo whose feedback is lost gets no new goals, and its group (palm or fingers) is held:
  goals for any servo of that group are refused until it answers again;
- so is the group of a servo whose protection tripped (a status bit that is also in the
  servo's own unload condition, register 19, read at connect: overheat, overcurrent and
  overload from the factory; the servo has turned its torque off): the cycle that reads the
  bit holds that group where it is, and while the newest status byte from any servo of a
  group has a tripping bit, goals for that group are refused with the servo's name and the
  remedy (free it or let it cool, then call torque_enable); the other group's goals are
  still written.  Re-enabling torque clears the trip, and the status byte of the torque
  write's acknowledgement (or of the next read) without the bit lets the group's goals
  through again;
- a hold (stop, a lost or tripped servo's group, a reconnect) is the measured position
  clamped into the configured limits, so a servo forced past a limit is held at the limit,
  never beyond it;
- when the servo port vanishes the cycle keeps running, reconnects when it comes back, and
  re-reads positions (and makes them the goals) before writing anything else; what was read
  before the loss is marked stale (``fresh=False``) so it is never published as new.

The two links have separate locks, so that a goal write never waits for the sensor board
and the fingertip stream never waits for the servo bus: the ROS node runs
:meth:`read_servos` on its fixed-rate bus thread and :meth:`poll_sensor` on a thread that
wakes as the board's bytes arrive (each fingertip sample is published as it comes, not at the
next bus cycle).  :meth:`cycle` does both at once, for tests and simple callers.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

from bricard_hand_msgs_py import commands as reasons
from bricard_hand_msgs_py.commands import CommandCounter

from . import servo_trips
from .errors import ConfigurationError, HandError, HandTimeoutError, TransportError
from .feetech.bus import FeetechBus, Miss, ServoState
from .feetech.control_table import STS3215
from .feetech.units import rad_to_ticks
from .hand_config import GoalRejectedError, HandConfig
from .sensor.calibration import CalibrationConfig, TareResult
from .sensor.link import ForceSample, SensorLink


@dataclass(frozen=True, slots=True)
class HandIOSettings:
    servo_port: str
    sensor_port: str
    servo_baud: int = 1_000_000
    sensor_baud: int = 1_000_000
    retries: int = 2
    adapter_margin_s: float = 0.004
    stall_torque_nm: float = STS3215.stall_torque_nm  # effort = load fraction * this
    feedback_loss_cycles: int = 3  # consecutive misses after which a servo is "lost"
    reconnect_interval_s: float = 0.2
    sensor_stale_s: float = 0.1
    sensor_handshake_s: float = 3.5
    sensor_rate_hz: int | None = None  # the board's sample rate to set (None: its own)


class JointReading(NamedTuple):
    """One servo's state in SI units (a NamedTuple: six are built every bus cycle)."""

    name: str
    position: float  # rad
    velocity: float  # rad/s
    effort: float  # N m
    load: float  # fraction of full duty, signed
    voltage: float  # V
    temperature: float  # degC
    error: int  # status error byte
    fresh: bool  # read in this cycle


@dataclass(frozen=True, slots=True)
class ServoCycle:
    joints: tuple[JointReading, ...]  # only servos read at least once since (re)connect
    servo_connected: bool
    reconnected: bool  # the servo bus came back in this cycle


@dataclass(frozen=True, slots=True)
class SensorPoll:
    samples: tuple[ForceSample, ...]  # new fingertip samples since the last poll
    stale: bool


@dataclass(slots=True)
class IOStats:
    cycles: int = 0
    goal_writes: int = 0
    goals_rejected: int = 0
    servo_disconnects: int = 0
    servo_reconnects: int = 0
    last_error: str = ""
    lost_servos: set[str] = field(default_factory=set)


class HandIO:
    """Both links; one lock per link around the state that callbacks and threads share."""

    def __init__(
        self,
        settings: HandIOSettings,
        hand: HandConfig,
        calibration: CalibrationConfig,
        commands: CommandCounter | None = None,
        on_drop: Callable[[str, int], None] | None = None,
    ) -> None:
        self.settings = settings
        self.hand = hand
        self.calibration = calibration
        self.stats = IOStats()
        #: every target set given to set_targets, counted once (see the module docstring)
        self.commands = commands if commands is not None else CommandCounter()
        self._on_drop = on_drop  # (reason, how many) when accepted targets are given up
        self.bus: FeetechBus | None = None
        self.sensor: SensorLink | None = None
        self.sensor_problem = ""  # why the board was not there at configure ("" if it was)
        self.torque_on = False
        self.active = False
        self._lock = threading.RLock()  # the servo bus and everything about the servos
        self._sensor_lock = threading.Lock()  # the sensor link
        self._pending: dict[int, int] = {}  # goals accepted while the cycle held the bus
        self._pending_commands = 0  # how many target sets those goals came from
        self._pending_lock = threading.Lock()
        self._readings: dict[int, JointReading] = {}
        self._goals: dict[int, int] = {}
        self._servo_connected = False
        self._tripped_ids: frozenset[int] = frozenset()  # a tripping bit in the last cycle
        #: each servo's unload condition (register 19, read at connect): the status bits
        #: that turn its torque off
        self._unload: dict[int, int] = {}
        self._next_reconnect = 0.0
        self._last_sample: ForceSample | None = None  # the newest fingertip sample (tare)
        self._names = {s.servo_id: s.name for s in hand.servos}
        self._limits = {s.servo_id: (s.min_ticks, s.max_ticks) for s in hand.servos}
        self._groups = {
            s.servo_id: s.name.split("_")[0] for s in hand.servos
        }  # palm_1 -> "palm", finger_2 -> "finger"
        self._group_ids = {
            g: tuple(i for i in hand.ids if self._groups[i] == g) for g in self._groups.values()
        }  # "palm" -> (1, 2, 3)
        # The cycle's SYNC READs while a grasp runs: the fingers (the grasp's servos), then
        # the palm.  A goal that arrives during the first is written before the second.
        order = sorted(self._groups.values(), key=lambda g: g != "finger")
        self._read_groups = tuple(dict.fromkeys(
            tuple(i for i in hand.ids if self._groups[i] == g) for g in order))

    # -- lifecycle -------------------------------------------------------------------------
    def configure(self, now: float) -> None:
        """Open and check both links; raises HandError with what was wrong.

        A sensor board that is absent or silent does not stop the servos: ``sensor_problem``
        says why, and the link keeps reconnecting.  A board that answers with the wrong
        protocol or divider (ProtocolError, ConfigurationError) refuses the configuration.
        """
        s = self.settings
        bus = FeetechBus(
            s.servo_port, s.servo_baud, retries=s.retries, adapter_margin_s=s.adapter_margin_s
        )
        try:
            self._check_bus(bus)
        except HandError:
            bus.close()
            raise
        sensor = SensorLink(
            s.sensor_port,
            self.calibration,
            baudrate=s.sensor_baud,
            stale_after_s=s.sensor_stale_s,
            handshake_timeout_s=s.sensor_handshake_s,
            # Reconnect at the servo bus's pace (default 0.5 s / 0.25 s), so the board is back
            # well within 1 s of its port reappearing, even when a noisy line costs an INFO.
            reopen_interval_s=s.reconnect_interval_s,
            identify_interval_s=0.1,
            rate_hz=s.sensor_rate_hz,
        )
        self.sensor_problem = ""
        try:
            sensor.connect()
        except (TransportError, HandTimeoutError) as exc:
            # Absent or silent: the servos still work (a grasp needs the forces and faults on
            # a stale stream), and the link keeps reconnecting from poll.
            sensor.retry_later(now, str(exc))
            self.sensor_problem = str(exc)
        except HandError:  # a wrong protocol or divider: needs a human, refuse to start
            sensor.close()
            bus.close()
            raise
        self.bus, self.sensor = bus, sensor
        self._servo_connected = True

    def _check_bus(self, bus: FeetechBus) -> None:
        infos = bus.connect(self.hand.ids)
        self._unload = {sid: info.unload_condition for sid, info in infos.items()}
        problems = []
        for spec in self.hand.servos:
            info = infos[spec.servo_id]
            if info.multi_turn:
                continue
            if spec.min_ticks < info.min_angle_limit or spec.max_ticks > info.max_angle_limit:
                problems.append(
                    f"{spec.name} (id {spec.servo_id}): configured limits "
                    f"{spec.min_ticks}..{spec.max_ticks} ticks exceed the servo's own angle "
                    f"limits {info.min_angle_limit}..{info.max_angle_limit}"
                )
        if problems:
            raise ConfigurationError("; ".join(problems))

    def activate(self) -> None:
        """Hold every servo where it is, then enable torque: the hand never jumps."""
        with self._lock:
            bus = self._require_bus()
            states = bus.sync_read_state(self.hand.ids)
            missing = [self._names[i] for i, st in states.items() if isinstance(st, Miss)]
            if missing:
                raise HandError(f"cannot activate: no position from {', '.join(missing)}")
            outside = [
                f"{self._names[i]} at {st.position} ticks"
                for i, st in states.items()
                if isinstance(st, ServoState) and not self.hand.within_limits(i, st.position)
            ]
            if outside:
                raise HandError(
                    "cannot activate: servo(s) outside their configured limits ("
                    + ", ".join(outside)
                    + "); move them inside by hand with torque off"
                )
            self._update_readings(states)
            self._goals = {i: st.position for i, st in states.items()}  # type: ignore[union-attr]
            bus.sync_write_goals(self._goals)
            self.stats.goal_writes += 1
            bus.write_torque_enable(self.hand.ids, True)
            self.torque_on = True
            self.active = True

    def deactivate(self) -> None:
        with self._lock:
            self.active = False
            self.relax()

    def relax(self) -> None:
        """Torque off on every servo (best effort: the bus may be gone)."""
        with self._lock:
            self.torque_on = False
            if self.bus is not None and self._servo_connected:
                try:
                    self.bus.write_torque_enable(self.hand.ids, False)
                except HandError as exc:
                    self.stats.last_error = f"relax: {exc}"

    def disable_torque(self) -> None:
        """Relax every servo now (the torque_enable service); HandError if it cannot.

        Unlike :meth:`relax` (best effort, for shutdown) this refuses while the bus is
        disconnected, so a caller is never told the servos relaxed when they still hold.
        """
        with self._lock:
            if self.bus is None or not self._servo_connected:
                raise HandError("the servo bus is disconnected: torque unchanged, the servos "
                                "keep holding")
            self.torque_on = False  # from here on no goal is written, whatever happens below
            try:
                self.bus.write_torque_enable(self.hand.ids, False)
            except HandError as exc:
                if isinstance(exc, TransportError):
                    self._lost_bus(exc)  # the reconnect writes torque off again
                raise HandError(f"torque off may not have reached every servo: {exc}") from exc

    def enable_torque(self) -> None:
        """Goals to the present positions, then torque on (as activate, on a running hand)."""
        with self._lock:
            if not self.active:
                raise HandError("the driver is not active")
            self.activate()

    def cleanup(self) -> None:
        with self._lock, self._sensor_lock:
            self.active = False
            if self.bus is not None:
                self.bus.close()
            if self.sensor is not None:
                self.sensor.close()
            self.bus = self.sensor = None
            self._servo_connected = False
            self._readings.clear()

    def _require_bus(self) -> FeetechBus:
        if self.bus is None or not self._servo_connected:
            raise HandError("the servo bus is not connected")
        return self.bus

    # -- commands --------------------------------------------------------------------------
    def set_targets(self, targets: Mapping[str, float]) -> dict[int, int]:
        """Validate and write goal angles [rad] by servo name now; returns the goals accepted.

        Raises :class:`GoalRejectedError` (nothing written) for limits, unknown names, a relaxed or
        disconnected hand, or a group held by a servo whose feedback is lost or whose
        protection tripped (:meth:`_held`).  If the bus cycle is in the middle
        of its read (it holds the servo lock for a SYNC READ, longer when it retries a late
        reply), the goals are handed to it and written the moment the read ends, checked
        again then: a caller never waits for the bus, and the next cycle is not waited for.
        """
        try:
            goals = self.hand.goal_ticks(targets)
            self._refuse_if_held(goals)
        except GoalRejectedError as exc:
            self.stats.goals_rejected += 1
            self.commands.count_refusal(exc)
            raise
        if not self._lock.acquire(blocking=False):
            with self._pending_lock:
                self._pending.update(goals)  # newest wins, per servo
                self._pending_commands += 1
            return goals
        try:
            try:
                self._refuse_if_held(goals)  # again, under the lock
            except GoalRejectedError as exc:
                self.stats.goals_rejected += 1
                self.commands.count_refusal(exc)
                raise
            # Goals handed over just after the cycle's last flush go out with these (older
            # ones first in spirit: a newer goal for the same servo wins), never after them.
            pending, handed_over = self._take_pending()
            merged = {**pending, **goals}
            self._goals.update(merged)
            try:
                self._write_goals(merged)
            except GoalRejectedError as exc:
                self._dropped(exc.reason, handed_over + 1)
                raise
            self.commands.accept(handed_over + 1)
            return goals
        finally:
            self._lock.release()

    def _refuse_if_held(self, goals: Mapping[int, int]) -> None:
        """GoalRejectedError if these goals may not be written now (torque, bus, held group)."""
        if not self.active or not self.torque_on:
            raise GoalRejectedError("torque is off: enable it (torque_enable) first",
                                    reasons.TORQUE_OFF)
        if not self._servo_connected:
            raise GoalRejectedError("the servo bus is disconnected; waiting for it",
                                    reasons.LINK_DOWN, dropped=True)
        held = self._held({self._groups[i] for i in goals})
        if held is not None:
            raise held[1]

    def _held(self, groups: set[str]) -> tuple[set[str], GoalRejectedError] | None:
        """Which of ``groups`` are held, and the refusal for their goals; None if none is.

        A group is held while one of its servos has lost feedback (``feedback lost``), or
        while the newest status byte from one of its servos has a tripping bit (``tripped``,
        :meth:`tripping_bits`): that servo's protection has turned its torque off, and the
        others of its group must not move against a limp one (the three palm cables close
        one linkage).  Both are named when both hold groups; the reason is then the loss's.
        """
        lost_groups = groups & self._lost_groups()
        tripped = self._tripped(groups - lost_groups)
        if not lost_groups and not tripped:
            return None
        parts = []
        if lost_groups:
            lost = ", ".join(sorted(self.stats.lost_servos))
            parts.append(f"no feedback from {lost}: the {'/'.join(sorted(lost_groups))} group "
                         "is held")
        if tripped:
            parts.append(self._trip_text(tripped))
        reason = reasons.FEEDBACK_LOST if lost_groups else reasons.TRIPPED
        held_groups = lost_groups | {self._groups[i] for i in tripped}
        return held_groups, GoalRejectedError("; ".join(parts), reason)

    def _trip_text(self, tripped: Sequence[int]) -> str:
        """``"overload on palm_1: its protection turned its torque off, so the palm group is
        held; free it, then call torque_enable"``."""
        who = [self._names[i] for i in tripped]
        bits = self._tripping_bits_of(tripped)
        one = len(who) == 1
        names_text = who[0] if one else ", ".join(who[:-1]) + " and " + who[-1]
        held_text = "/".join(sorted({self._groups[i] for i in tripped}))
        its = "its" if one else "their"
        return (f"{servo_trips.bit_names(bits)} on {names_text}: {its} protection turned "
                f"{its} torque off, so the {held_text} group is held; "
                f"{servo_trips.remedy(bits, plural=not one)}")

    def tripping_bits(self, servo_id: int) -> int:
        """The bits of ``servo_id``'s newest status byte (:meth:`FeetechBus.status_byte`: the
        cycle's read, or the acknowledgement of a write such as torque_enable's) that are in
        its unload condition: while any is set, its torque is off (0 before connect)."""
        bus = self.bus
        if bus is None:
            return 0
        return bus.status_byte(servo_id) & self.unload_condition(servo_id)

    def _tripping_bits_of(self, ids: Iterable[int]) -> int:
        bits = 0
        for i in ids:
            bits |= self.tripping_bits(i)
        return bits

    def unload_condition(self, servo_id: int) -> int:
        """The status bits that turn ``servo_id``'s torque off, as read at connect."""
        return self._unload.get(servo_id, servo_trips.FACTORY_UNLOAD_CONDITION)

    def _lost_groups(self) -> set[str]:
        """The servo groups held because one of their servos lost feedback."""
        return {self._groups[i] for i, n in self._names.items() if n in self.stats.lost_servos}

    def _tripped(self, groups: set[str]) -> list[int]:
        """The servos of ``groups`` with a tripping bit, group by group."""
        if self.bus is None or not groups:
            return []
        return [i for g in sorted(groups) for i in self._group_ids[g] if self.tripping_bits(i)]

    def _take_pending(self) -> tuple[dict[int, int], int]:
        """The goals handed over during the read that may still be written, and how many
        target sets they stand for (servo lock); the target sets given up are counted."""
        with self._pending_lock:
            pending, self._pending = self._pending, {}
            handed_over, self._pending_commands = self._pending_commands, 0
        if not pending:
            return {}, 0
        # Each servo group on its own: goals of a group held by a lost or a tripped servo are
        # dropped, the other group's are still written (they were accepted from separate
        # commands).
        held = self._held({self._groups[i] for i in pending})
        writable = pending
        if held is not None:
            held_groups, refusal = held
            writable = {i: t for i, t in pending.items() if self._groups[i] not in held_groups}
            self.stats.goals_rejected += 1
            self.stats.last_error = f"goals refused after the read: {refusal}"
            if not writable:
                self._dropped(refusal.reason, handed_over)
                return {}, 0
        try:
            self._refuse_if_held(writable)  # torque off or the bus gone meanwhile
        except GoalRejectedError as exc:
            self.stats.goals_rejected += 1
            self.stats.last_error = f"goals refused after the read: {exc}"
            self._dropped(exc.reason, handed_over)
            return {}, 0
        # A target set whose group alone was held is not told apart from one of the group
        # still written (the goals are merged per servo): the handed-over sets count as
        # accepted once any of their goals is written.
        return writable, handed_over

    def _write_pending(self) -> None:
        """Write the goals handed over during the read (under the servo lock)."""
        pending, handed_over = self._take_pending()
        if not pending:
            return
        self._goals.update(pending)
        try:
            self._write_goals(pending)
        except GoalRejectedError as exc:  # the bus went away: _lost_bus has run
            self.stats.last_error = str(exc)
            self._dropped(exc.reason, handed_over)
            return
        self.commands.accept(handed_over)

    def _drop_pending(self, reason: str) -> None:
        """Give up the goals handed over during the read (a stop, a lost bus)."""
        with self._pending_lock:
            self._pending = {}
            handed_over, self._pending_commands = self._pending_commands, 0
        self._dropped(reason, handed_over)

    def _dropped(self, reason: str, n: int) -> None:
        """Count ``n`` accepted target sets as given up, and tell ``on_drop``."""
        if n <= 0:
            return
        self.commands.drop(reason, n)
        if self._on_drop is not None:
            self._on_drop(reason, n)

    def stop(self) -> bool:
        """Stop all motion now: every goal becomes the last measured position.

        Returns whether the hold reached the servos (False while the bus is disconnected or
        the torque is off; a reconnect holds the re-read positions anyway).  Never raises.
        """
        with self._lock:
            self._drop_pending(reasons.STOPPED)  # a stop supersedes every goal not yet written
            hold = self._hold(self._present_ticks())
            self._goals.update(hold)
            if not (self.active and self.torque_on and self._servo_connected):
                return False
            try:
                self._write_goals(hold)
            except (GoalRejectedError, ValueError) as exc:
                self.stats.last_error = f"stop: {exc}"
                return False
            return True

    def _hold(self, ticks: Mapping[int, int]) -> dict[int, int]:
        """Hold goals for measured positions, clamped into the configured limits."""
        out = {}
        for sid, t in ticks.items():
            low, high = self._limits[sid]
            out[sid] = min(max(t, low), high)
        return out

    def _present_ticks(self) -> dict[int, int]:
        return {i: rad_to_ticks(r.position) for i, r in self._readings.items()}

    def _write_goals(self, goals: Mapping[int, int]) -> None:
        bus = self._require_bus()
        try:
            bus.sync_write_goals(goals)
            self.stats.goal_writes += 1
        except TransportError as exc:
            self._lost_bus(exc)
            raise GoalRejectedError(f"servo bus write failed: {exc}", reasons.LINK_DOWN,
                                    dropped=True) from exc

    # -- the cycle -------------------------------------------------------------------------
    def read_servos(self, now: float, *, by_group: bool = False) -> ServoCycle:
        """One sync read of every servo (the bus cycle); reconnects a vanished bus.

        ``by_group``: one SYNC READ per servo group, fingers first, with the goals handed
        over meanwhile written after each (the driver asks for it while a grasp controller
        is active): a goal (a grasp's reaction to a contact) then waits for at most one
        group's replies, not all six.
        """
        with self._lock:
            self.stats.cycles += 1
            reconnected = False
            if self.bus is not None and not self._servo_connected and now >= self._next_reconnect:
                reconnected = self._try_reconnect(now)
            if self.bus is not None and self._servo_connected:
                try:
                    states = self._read_states(by_group)
                except TransportError as exc:
                    self._lost_bus(exc)
                    self._next_reconnect = now + self.settings.reconnect_interval_s
                else:
                    self._update_readings(states)
                    self._check_feedback()
                    self._check_trips()
            if self._servo_connected:
                self._write_pending()
            else:
                self._drop_pending(reasons.LINK_DOWN)
            return ServoCycle(
                joints=tuple(self._readings[i] for i in self.hand.ids if i in self._readings),
                servo_connected=self._servo_connected,
                reconnected=reconnected,
            )

    def _read_states(self, by_group: bool) -> dict[int, ServoState | Miss]:
        """The cycle's read of every servo, in one SYNC READ or one per group, and the goals
        handed over during a group's read written before the next group's (servo lock held).
        After the last read they wait for the feedback check, as in a one-read cycle: a goal
        never goes out just before the hold of a group whose servo was lost in that read."""
        bus = self.bus
        assert bus is not None
        groups = self._read_groups if by_group else (self.hand.ids,)
        states: dict[int, ServoState | Miss] = {}
        for k, ids in enumerate(groups):
            # Between two groups' reads, when every servo so far answered; otherwise, and
            # after the last read, read_servos writes them once the feedback check (and any
            # hold) has run.
            if k and not any(type(st) is Miss for st in states.values()):
                self._write_pending()
                if not self._servo_connected:  # the write found the bus gone
                    raise TransportError(self.stats.last_error)
            states.update(bus.sync_read_state(ids))
        return states

    def poll_sensor(self, now: float) -> SensorPoll:
        """The fingertip samples that arrived since the last poll; never blocks."""
        with self._sensor_lock:
            if self.sensor is None:
                return SensorPoll((), True)
            samples: list[ForceSample] = []
            try:
                samples = self.sensor.poll(now)
            except HandError as exc:
                self.stats.last_error = f"sensor: {exc}"
            if samples:
                self._last_sample = samples[-1]
            return SensorPoll(tuple(samples), self.sensor.is_stale(now))

    def wait_sensor(self, timeout_s: float) -> None:
        """Wait up to ``timeout_s`` for the board's next bytes (select, no lock held)."""
        sensor = self.sensor
        if sensor is None:
            time.sleep(timeout_s)
        else:
            sensor.wait_readable(timeout_s)

    def _update_readings(self, states: Mapping[int, ServoState | Miss]) -> None:
        torque = self.settings.stall_torque_nm
        for sid, st in states.items():
            if isinstance(st, ServoState):
                load = st.load_fraction
                self._readings[sid] = JointReading(
                    self._names[sid],
                    st.position_rad,
                    st.speed_rad_s,
                    load * torque,
                    load,
                    st.voltage_v,
                    float(st.temperature),
                    st.error,
                    True,
                )
            elif sid in self._readings:
                self._readings[sid] = self._readings[sid]._replace(velocity=0.0, fresh=False)

    def _check_feedback(self) -> None:
        """Servos missing too many reads in a row are lost; their group is held."""
        assert self.bus is not None
        misses = self.bus.consecutive_misses()
        if not self.stats.lost_servos and not any(misses.values()):
            return  # every servo answered and none was lost: the usual cycle
        limit = self.settings.feedback_loss_cycles
        for sid, name in self._names.items():
            lost = misses.get(sid, 0) >= limit
            if lost and name not in self.stats.lost_servos:
                self.stats.lost_servos.add(name)
                self.stats.last_error = f"feedback lost from {name}"
                group = self._groups[sid]
                hold = self._hold({
                    i: g
                    for i, g in self._present_ticks().items()
                    if self._groups[i] == group and i != sid
                })
                if hold and self.active and self.torque_on:
                    self._goals.update(hold)
                    try:
                        self.bus.sync_write_goals(hold)
                    except TransportError as exc:
                        self._lost_bus(exc)
            elif not lost:
                self.stats.lost_servos.discard(name)

    def _check_trips(self) -> None:
        """A servo whose newest status byte has newly a tripping bit holds its group.

        Its protection has turned its torque off: the group (the tripped servo too, in case
        its torque stayed on) is held at the measured positions, clamped, so that none of
        them goes on towards an older goal against a limp one; its goals are refused from
        here on (:meth:`_held`)."""
        bus = self.bus
        assert bus is not None
        tripped = frozenset(i for i in self.hand.ids if self.tripping_bits(i))
        new = tripped - self._tripped_ids
        self._tripped_ids = tripped
        if not new:
            return
        groups = {self._groups[i] for i in new}
        self.stats.last_error = (
            f"{servo_trips.bit_names(self._tripping_bits_of(new))} on "
            + ", ".join(self._names[i] for i in sorted(new))
            + f": the {'/'.join(sorted(groups))} group is held")
        hold = self._hold({
            i: t for i, t in self._present_ticks().items() if self._groups[i] in groups
        })
        if hold and self.active and self.torque_on:
            self._goals.update(hold)
            try:
                bus.sync_write_goals(hold)
            except TransportError as exc:
                self._lost_bus(exc)

    def _lost_bus(self, exc: Exception) -> None:
        if self._servo_connected:
            self.stats.servo_disconnects += 1
        self._servo_connected = False
        self._drop_pending(reasons.LINK_DOWN)  # nothing from before the outage is written after it
        self.stats.last_error = f"servo bus: {exc}"
        # What was read before the loss is no longer fresh: it must not be published as if
        # it had been read this cycle (joint_states, palm/state) while the port is gone.
        for sid, reading in self._readings.items():
            self._readings[sid] = reading._replace(velocity=0.0, fresh=False)
        if self.bus is not None:
            self.bus.close()

    def _try_reconnect(self, now: float) -> bool:
        """Reopen, re-check, re-read positions, hold them, and only then restore torque."""
        assert self.bus is not None
        self._next_reconnect = now + self.settings.reconnect_interval_s
        try:
            self.bus.reopen()
            self._check_bus(self.bus)
            states = self.bus.sync_read_state(self.hand.ids)
            if any(isinstance(st, Miss) for st in states.values()):
                raise HandError("not every servo answered after reconnecting")
            self._readings.clear()
            self._update_readings(states)
            positions = {i: st.position for i, st in states.items()}  # type: ignore[union-attr]
            self._goals = self._hold(positions)
            self._servo_connected = True
            if self.active and self.torque_on:
                self.bus.sync_write_goals(self._goals)
                self.bus.write_torque_enable(self.hand.ids, True)
            elif self.active:  # relaxed (or a relax that may not have reached every servo)
                self.bus.write_torque_enable(self.hand.ids, False)
        except (HandError, ValueError) as exc:
            self.stats.last_error = f"reconnect: {exc}"
            self._servo_connected = False
            self.bus.close()
            return False
        self.stats.servo_reconnects += 1
        self.stats.lost_servos.clear()
        return True

    # -- fingertip tare ----------------------------------------------------------------------
    def last_raw_forces(self, now: float) -> tuple[float, ...] | None:
        """The newest sample's raw forces [N] (before the tare), None while the stream is stale."""
        with self._sensor_lock:
            if self.sensor is None or self.sensor.is_stale(now) or self._last_sample is None:
                return None
            return self._last_sample.raw_n

    def start_tare(self) -> TareResult | None:
        """Zero the fingertips over the next ``tare_duration_s`` of samples (the caller has
        checked :func:`~.sensor.tare.tare_refusal`); returns the result it replaces, so that
        :meth:`tare_done` can tell when this one has ended."""
        with self._sensor_lock:
            if self.sensor is None:
                raise HandError("the sensor link is not configured")
            previous = self.sensor.calibrator.last_tare
            self.sensor.start_tare()
            return previous

    def tare_done(self, previous: TareResult | None) -> TareResult | None:
        """The result of the tare started after ``previous``, or None while it runs."""
        with self._sensor_lock:
            if self.sensor is None:
                return None
            calibrator = self.sensor.calibrator
            if calibrator.tare_in_progress or calibrator.last_tare is previous:
                return None
            return calibrator.last_tare

    def cancel_tare(self) -> None:
        """Drop a tare that did not end in time (the stream stalled): the old zero stays."""
        with self._sensor_lock:
            if self.sensor is not None:
                self.sensor.calibrator.cancel_tare()

    @property
    def tare_in_progress(self) -> bool:
        sensor = self.sensor
        return sensor is not None and sensor.calibrator.tare_in_progress

    def tare_offsets(self) -> tuple[float, ...]:
        """The zero [N] subtracted from each raw force now (configured ``tare_n`` until a tare)."""
        sensor = self.sensor
        if sensor is None:
            return tuple(s.tare_n for s in self.calibration.sensors)
        return sensor.calibrator.tare_offsets

    # -- diagnostics -------------------------------------------------------------------------
    def readings(self) -> dict[str, JointReading]:
        with self._lock:
            return {r.name: r for r in self._readings.values()}

    @property
    def servo_connected(self) -> bool:
        return self._servo_connected
