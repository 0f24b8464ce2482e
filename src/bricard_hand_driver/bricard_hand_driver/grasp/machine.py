"""The grasp state machine: an Enum of states and a pure step function.

``step(machine, inputs, now) -> (machine, commands)`` never blocks, never reads a clock
(``now`` is monotonic seconds from the caller) and does no I/O: entry actions (the palm mode,
finger goals) come back as :class:`GraspCommands` for the node to publish.  Requests
(:func:`request_grasp`, :func:`request_release`, :func:`request_stop`) change the state at
once and their entry actions are returned by the next :func:`step`; a node calls ``step``
right after a request so they go out without waiting for its next cycle.  A request answers
with a :class:`~.refusal.Reply`: ``(accepted, message)``, and the reason code of a refusal
(``busy``, ``fault``, ``invalid``), which the node counts it under.

Every state is published for at least one step: a step executes at most one transition
(a fault may pre-empt any other).  States, transitions, thresholds and the reasons behind
them are documented in ``docs/grasp.md``.

Finger angles are handled internally as an *advance* ``a`` from the open angle towards the
closed one (``a = 0`` open, ``a = travel`` closed) so that either servo direction works;
every goal leaves the machine through :func:`_goal_angle`, which clamps it to the finger's
limits.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from enum import Enum, StrEnum
from typing import Any, NamedTuple, TypeVar

from bricard_hand_msgs_py import commands as reasons

from .. import servo_trips
from .params import GraspParams
from .refusal import Reply

_T = TypeVar("_T")
_FIELDS: dict[type, tuple[tuple[str, ...], frozenset[str]]] = {}


def replace(obj: _T, **changes: Any) -> _T:
    """``dataclasses.replace`` for the machine's frozen, slotted records without an
    ``__init__`` call: a step makes a dozen of them at up to 1 kHz, and the generic one was
    most of a step's time.  Unknown field names raise ``TypeError`` as there."""
    cls = type(obj)
    known = _FIELDS.get(cls)
    if known is None:
        names = tuple(f.name for f in fields(cls))  # type: ignore[arg-type]
        known = _FIELDS[cls] = (names, frozenset(names))
    names, allowed = known
    if not changes.keys() <= allowed:
        unknown = changes.keys() - allowed
        raise TypeError(f"{cls.__name__} has no field(s) {sorted(unknown)}")
    new = object.__new__(cls)
    for name in names:
        object.__setattr__(new, name, changes[name] if name in changes else getattr(obj, name))
    return new

__all__ = [
    "ACTIVE_STATES",
    "ContactKind",
    "DORMANT_STATES",
    "FingerInput",
    "FingerMode",
    "FingerTrack",
    "GraspCommands",
    "GraspController",
    "GraspInputs",
    "GraspMachine",
    "GraspState",
    "forget_readings",
    "initial_machine",
    "request_grasp",
    "request_release",
    "request_retarget",
    "request_stop",
    "step",
]

_MAX_DT_S = 0.1  # a step gap longer than this (a stalled node) is not integrated further
_MAX_SAMPLE_DT_S = 0.05  # nor is a force sample standing for longer than this
#: A stream timeout (servo, driver link, fingertip sensor) faults once it is still seen on a
#: step this long [s] after the first that saw it: the streams' limits are 150-250 ms, so
#: this adds little, and a step that ran late on a busy host judges nothing alone.
TIMEOUT_CONFIRM_S = 0.01
# Online stiffness estimate (see docs/grasp.md): a secant of force over present angle, taken
# only while the finger advances, over at least this much travel ...
_K_WINDOW_RAD = 0.01
# ... and this much force change (or, on a soft object, this much travel) so that sensor
# noise does not make the estimate.
_K_MIN_DF_N = 0.2
_K_LONG_WINDOW_RAD = 0.04
_K_SOFTEN = 0.5  # a softer measurement moves the estimate this fraction of the way
_SETTLED_LEAD_RAD = 0.004  # a settled finger's servo is within ~3 ticks of its goal
_FINGERS = range(3)



class GraspState(StrEnum):
    """States published on ``grasp/state`` (the value is the published string)."""

    IDLE = "idle"
    """No grasp; fingers wherever they were left (held, after a stop)."""
    PRESHAPING = "preshaping"
    """Palm mode commanded once, fingers opening; waits for open fingers and palm settle."""
    CLOSING = "closing"
    """Finger goals ramp towards closed until each finger touches or reaches its limit."""
    SQUEEZING = "squeezing"
    """Touching fingers ramp their force up to the target (no overshoot), then settle."""
    HOLDING = "holding"
    """Forces in band, goals still; watches for slip and loss."""
    RELEASING = "releasing"
    """Fingers commanded to their open angles."""
    EMPTY = "empty"
    """Closed limit reached with too few fingers touching: nothing to hold."""
    LOST = "lost"
    """Every finger's force vanished while squeezing or holding: the object is gone."""
    FAULT = "fault"
    """Stale sensor, silent servo, servo error bits or a phase timeout: fingers held still."""


#: States in which nothing runs: no finger is commanded and no fault is watched until a
#: request, so a controller may stop taking readings (:func:`forget_readings`).
DORMANT_STATES = frozenset({GraspState.IDLE, GraspState.EMPTY, GraspState.LOST})

#: States in which the machine commands the fingers and therefore watches for faults.
ACTIVE_STATES = frozenset(
    {
        GraspState.PRESHAPING,
        GraspState.CLOSING,
        GraspState.SQUEEZING,
        GraspState.HOLDING,
        GraspState.RELEASING,
    }
)
#: The ends of a closing in which the fingers stay closed where they are (on the object, or
#: at the closed limit): what a caller lifting the hand after a grasp may carry.
CLOSED_END_STATES = frozenset({GraspState.HOLDING, GraspState.EMPTY, GraspState.LOST})
_GRASP_ALLOWED_FROM = frozenset(
    {GraspState.IDLE, GraspState.EMPTY, GraspState.LOST, GraspState.FAULT, GraspState.RELEASING}
)


class FingerMode(Enum):
    """What one finger is doing inside the machine's state."""

    IDLE = "idle"
    APPROACH = "approach"  # closing ramp, looking for contact
    CONTACT = "contact"  # touched; holding the contact angle, waiting for the others
    LIMIT = "limit"  # reached its closed limit without touching
    SQUEEZE = "squeeze"  # force loop active
    SETTLED = "settled"  # force on target: goal kept still
    CEILING = "ceiling"  # cannot advance any further (advance, load or travel ceiling)


class ContactKind(StrEnum):
    """How a finger's contact was detected (named in the transition's reason)."""

    FORCE = "force"  # the fingertip force over the threshold (primary)
    LOAD = "load"  # the servo's load over its threshold (backup: a proximal contact)
    STALL = "stall"  # the servo stopped short of its goal (backup)


@dataclass(frozen=True, slots=True)
class FingerInput:
    """One finger's readings for this step.

    ``force_fresh`` says whether ``force_n`` is a new sensor sample since the last step (the
    contact count and the force loop only act on fresh samples).  ``angle_rad`` is the
    servo's present position (None if it did not answer); ``load`` its present load as a
    fraction of full torque (sign ignored); ``error_bits`` its status byte.

    ``responding``: the servo answered in the newest bus cycle the caller has seen, so a
    host that is merely late delivering the readings does not look like a silent servo.
    ``angle_fresh``: ``angle_rad`` and ``load`` are a new reading since the last step (the
    stall and load backups count fresh readings only); None means "same as responding".
    """

    force_n: float
    force_fresh: bool
    angle_rad: float | None
    load: float = 0.0
    responding: bool = True
    error_bits: int = 0
    angle_fresh: bool | None = None

    @property
    def fresh_angle(self) -> bool:
        fresh = self.responding if self.angle_fresh is None else self.angle_fresh
        return fresh and _finite(self.angle_rad)


@dataclass(frozen=True, slots=True)
class GraspInputs:
    """Everything the machine reads in one step: three fingers and two ages.

    ``sensor_age_s``: how old the stalest fingertip sample is, measured on the driver's clock
    (the newest bus cycle seen minus the newest cycle that carried that sample), so that a
    late delivery does not count as a stalled sensor.  ``link_age_s``: how long ago anything
    at all arrived from the driver, on the caller's clock.
    """

    fingers: tuple[FingerInput, FingerInput, FingerInput]
    sensor_age_s: float
    link_age_s: float = 0.0
    #: The measured palm height (palm/state L3) [m]; None when unknown (preshaping then
    #: waits ``palm_settle_s`` only).
    palm_height_m: float | None = None
    #: The three palm servos' status bytes: a palm servo that tripped (overload turns its
    #: torque off) no longer holds the palm's shape, so its error is a fault like a finger's.
    palm_error_bits: tuple[int, int, int] = (0, 0, 0)

    def __post_init__(self) -> None:
        if len(self.fingers) != 3:
            raise ValueError(f"GraspInputs needs three fingers, got {len(self.fingers)}")
        if len(self.palm_error_bits) != 3:
            raise ValueError(
                f"GraspInputs needs three palm error bytes, got {len(self.palm_error_bits)}")


@dataclass(frozen=True, slots=True)
class GraspCommands:
    """What a step asks the node to do.

    ``finger_goals`` are servo goal angles [rad], ``None`` meaning no new goal for that
    finger; every angle lies inside the finger's [open, closed] range.  ``palm_mode`` is a
    palm preset to command once, or None.  ``reason`` is set on the step that publishes a
    transition.
    """

    finger_goals: tuple[float | None, float | None, float | None]
    palm_mode: str | None
    state: str
    reason: str | None = None

    @property
    def has_goals(self) -> bool:
        return any(g is not None for g in self.finger_goals)


@dataclass(frozen=True, slots=True)
class FingerTrack:
    """The machine's memory of one finger."""

    mode: FingerMode = FingerMode.IDLE
    present_a: float | None = None  # last known present advance [rad]
    goal_a: float | None = None  # last commanded advance [rad]
    last_seen: float | None = None  # when the servo last answered [s]
    force_n: float = 0.0  # last fresh force sample [N]
    sample_t: float | None = None  # when the last fresh force sample arrived [s]
    sample_dt: float = 0.0  # time it covers: since the sample before it (bounded) [s]
    contact_count: int = 0
    contact_since: float | None = None  # the first of the fresh samples now over threshold
    load_count: int = 0
    contact_kind: ContactKind | None = None  # how the contact was detected
    contact_a: float | None = None
    had_force: bool = False  # force crossed the contact threshold during this grasp
    touched: bool = False  # a first touch was seen: approach at touch speed from now on
    angle_t: float | None = None  # when the last fresh servo reading arrived [s]
    angle_dt: float = 0.0  # time it covers: since the reading before it (bounded) [s]
    stall_ref_a: float = 0.0
    stall_s: float = 0.0  # time the fresh readings have shown no progress [s]
    setpoint_n: float = 0.0
    k_est: float = 0.0  # N per rad of servo angle
    k_ref_a: float | None = None
    k_ref_f: float = 0.0
    settle_since: float | None = None  # on target since [s]
    blocked_since: float | None = None  # held back by a ceiling while short, since [s]
    off_count: int = 0  # consecutive fresh samples without contact force while squeezing


#: Why a release ends in idle when every finger reached its open angle (the verdict a
#: gripper_cmd open goal succeeds on: a finger that springs back past the tolerance after it
#: must not turn that into an abort).
RELEASED_OPEN = "released: fingers open"


@dataclass(frozen=True, slots=True)
class GraspMachine:
    """The whole machine state (immutable; every step returns a new one)."""

    state: GraspState
    params: GraspParams
    since: float
    fingers: tuple[FingerTrack, FingerTrack, FingerTrack]
    reason: str = ""
    pending_entry: bool = False  # a request changed the state; its entry runs next step
    hold_on_entry: bool = False  # idle entered by stop: hold the present positions
    last_now: float | None = None
    palm_mode: str = "open"
    target_n: float = 0.0
    resqueezes: int = 0
    lost_since: float | None = None
    fault_active: bool = False  # the fault condition was still present at the last step
    fault_detail: str = ""  # what that condition was
    fault_in_servos: bool = False  # it involves a servo or the driver (not only the sensor)
    palm_ref_m: float | None = None  # the palm height last seen to move
    palm_still_since: float | None = None  # when it last moved (None: palm height unknown)
    timeout_seen_at: float | None = None  # the first step of a timeout not yet confirmed


# -- helpers -----------------------------------------------------------------------------------
def _advance(params: GraspParams, i: int, angle: float) -> float:
    """Servo angle -> advance from open (not clamped)."""
    return params.closing_signs[i] * (angle - params.open_angles_rad[i])


def _goal_angle(params: GraspParams, i: int, a: float) -> float:
    """Advance -> servo goal angle, clamped to the finger's [open, closed] range."""
    a = min(max(a, 0.0), params.travels_rad[i])
    angle = params.open_angles_rad[i] + params.closing_signs[i] * a
    low = min(params.open_angles_rad[i], params.closed_angles_rad[i])
    high = max(params.open_angles_rad[i], params.closed_angles_rad[i])
    return min(max(angle, low), high)


def _clamp_a(params: GraspParams, i: int, a: float) -> float:
    return min(max(a, 0.0), params.travels_rad[i])


def _finite(x: float | None) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def _servo_error(servo: str, bits: int) -> str:
    """The fault reason for a servo's error bits; a bit that trips a servo (in the factory
    unload condition: the driver reads each servo's own) says how to clear it."""
    reason = f"{servo} servo error 0x{bits:02X} ({servo_trips.bit_names(bits)})"
    tripping = bits & servo_trips.FACTORY_UNLOAD_CONDITION
    if tripping:
        reason += (f"; its {servo_trips.bit_names(tripping)} protection turns its torque off: "
                   f"{servo_trips.remedy(tripping)}")
    return reason


_NO_GOALS: tuple[None, None, None] = (None, None, None)
Goals = list[float | None]


def initial_machine(params: GraspParams | None = None, now: float = 0.0) -> GraspMachine:
    """A machine in ``idle`` that has seen nothing yet."""
    chosen = params if params is not None else GraspParams()
    return GraspMachine(
        state=GraspState.IDLE, params=chosen, since=now,
        fingers=(FingerTrack(), FingerTrack(), FingerTrack()),
        palm_mode=chosen.resolved_palm_mode(), target_n=chosen.target_force_n,
    )


def _set_fingers(m: GraspMachine, tracks: list[FingerTrack]) -> GraspMachine:
    return replace(m, fingers=(tracks[0], tracks[1], tracks[2]))


def _transition(m: GraspMachine, state: GraspState, now: float, reason: str) -> GraspMachine:
    # lost_since survives holding <-> squeezing: a re-squeeze must not restart the loss timer;
    # a timeout seen once is judged again in the new state, never confirmed by an old sighting
    return replace(
        m, state=state, since=now, reason=reason, pending_entry=False, hold_on_entry=False,
        timeout_seen_at=None,
    )


# -- requests ----------------------------------------------------------------------------------
def request_grasp(
    machine: GraspMachine, now: float, params: GraspParams | None = None
) -> tuple[GraspMachine, Reply]:
    """Start a grasp with ``params`` (default: the machine's); refused while one runs.

    Accepted from idle, empty, lost, releasing (the preshape opens the fingers anyway) and
    from fault once the fault condition has cleared.  The parameters are fixed for the
    whole grasp.
    """
    chosen = params if params is not None else machine.params
    try:
        chosen.validate()
    except ValueError as exc:
        return machine, Reply.refused(reasons.INVALID, f"grasp refused: invalid parameters: {exc}")
    if machine.state not in _GRASP_ALLOWED_FROM:
        running = machine.state.value
        return machine, Reply.refused(
            reasons.BUSY, f"grasp refused: a grasp is already running (state {running})")
    if machine.state is GraspState.FAULT and machine.fault_active:
        return machine, Reply.refused(
            reasons.FAULT, f"grasp refused: fault persists: {machine.fault_detail}")
    mode = chosen.resolved_palm_mode()
    tracks = []
    for i, track in enumerate(machine.fingers):
        present = track.present_a
        if present is not None and chosen is not machine.params:
            # re-express the last known position against the new limits
            old = machine.params
            angle = old.open_angles_rad[i] + old.closing_signs[i] * present
            present = _advance(chosen, i, angle)
        tracks.append(
            FingerTrack(
                present_a=present, last_seen=now if track.last_seen is None else track.last_seen
            )
        )
    after = replace(
        _transition(machine, GraspState.PRESHAPING, now, f"grasp requested: palm {mode}"),
        params=chosen,
        palm_mode=mode,
        target_n=chosen.target_force_n,
        resqueezes=0,
        fault_active=False,
        pending_entry=True,
    )
    return _set_fingers(after, tracks), Reply.accepted(f"grasp started: palm {mode}")


def request_release(machine: GraspMachine, now: float) -> tuple[GraspMachine, Reply]:
    """Open the fingers; refused only while a servo (or driver) fault is still present.

    A stale fingertip sensor alone does not stop the hand from opening: releasing needs no
    force sensing (and ignores the sensor), so the object can be let go while it is out.
    """
    if machine.state is GraspState.FAULT and machine.fault_active and machine.fault_in_servos:
        return machine, Reply.refused(
            reasons.FAULT, f"release refused: fault persists: {machine.fault_detail}")
    if machine.state is GraspState.RELEASING:
        return machine, Reply.accepted("already releasing")
    tracks = [
        replace(track, last_seen=now if track.last_seen is None else track.last_seen)
        for track in machine.fingers
    ]
    after = replace(
        _transition(
            machine, GraspState.RELEASING, now, f"release requested in {machine.state.value}"
        ),
        pending_entry=True,
        fault_active=False,
    )
    return _set_fingers(after, tracks), Reply.accepted("releasing")


def request_stop(machine: GraspMachine, now: float) -> tuple[GraspMachine, Reply]:
    """Stop all finger motion now: hold the present positions and go idle.

    While a fault condition persists the machine stays in fault (the fingers are already
    held there) so the fault is not hidden by the stop.  Never refused.
    """
    if machine.state is GraspState.FAULT and machine.fault_active:
        return machine, Reply.accepted(f"stopped; fault persists: {machine.fault_detail}")
    after = replace(
        _transition(machine, GraspState.IDLE, now, f"stop requested in {machine.state.value}"),
        pending_entry=True,
        hold_on_entry=True,
        fault_active=False,
    )
    return after, Reply.accepted(f"stopped in {machine.state.value}; fingers held")


def request_retarget(
    machine: GraspMachine, now: float, params: GraspParams
) -> tuple[GraspMachine, Reply]:
    """Squeeze the object in hand to ``params.target_force_n`` under ``params``' closed limit,
    without letting go (a new gripper_cmd goal while squeezing or holding).

    Accepted in squeezing and holding, when ``params`` keeps the open angles (the machine's
    finger positions are measured from them) and every finger is inside the new closed
    limit; otherwise the caller starts a new grasp.  Squeezing then runs again from the
    forces in hand: up or down to the new target, settling, holding.
    """
    try:
        params.validate()
    except ValueError as exc:
        return machine, Reply.refused(
            reasons.INVALID, f"new target refused: invalid parameters: {exc}")
    if machine.state not in (GraspState.SQUEEZING, GraspState.HOLDING):
        return machine, Reply.refused(
            reasons.INVALID, f"new target refused: nothing is held (state {machine.state.value})")
    if (
        params.open_angles_rad != machine.params.open_angles_rad
        or params.closing_signs != machine.params.closing_signs
    ):
        return machine, Reply.refused(
            reasons.INVALID, "new target refused: the open angles or closing directions changed")
    for i, track in enumerate(machine.fingers):
        limit = params.travels_rad[i] + params.limit_tolerance_rad
        if track.present_a is not None and track.present_a > limit:
            return machine, Reply.refused(
                reasons.OUT_OF_RANGE,
                f"new target refused: finger_{i + 1} is at {track.present_a:.3f} rad "
                f"from open, beyond the new closed limit {params.travels_rad[i]:.3f}",
            )
    target = params.target_force_n
    after = replace(
        _transition(
            machine,
            GraspState.SQUEEZING,
            now,
            f"new target {target:.2f} N in {machine.state.value}",
        ),
        params=params,
        target_n=target,
        resqueezes=0,
        pending_entry=True,
    )
    return after, Reply.accepted(f"squeezing to {target:.2f} N")


# -- observation and faults --------------------------------------------------------------------
def _observe(machine: GraspMachine, inputs: GraspInputs, now: float) -> GraspMachine:
    tracks = []
    for i, (track, reading) in enumerate(zip(machine.fingers, inputs.fingers, strict=True)):
        present, seen = track.present_a, track.last_seen
        angle_t, angle_dt = track.angle_t, track.angle_dt
        if reading.responding and _finite(reading.angle_rad):
            present = _advance(machine.params, i, float(reading.angle_rad))  # type: ignore[arg-type]
            seen = now
        if reading.fresh_angle:
            angle_dt = 0.0 if angle_t is None else min(max(now - angle_t, 0.0), _MAX_SAMPLE_DT_S)
            angle_t = now
        force, sample_t, sample_dt = track.force_n, track.sample_t, track.sample_dt
        if reading.force_fresh and _finite(reading.force_n):
            force = float(reading.force_n)
            # the loop integrates over the time a sample stands for, so its gains are per
            # second whatever the sample rate; a gap (stalled stream) is not integrated
            sample_dt = 0.0 if sample_t is None else min(max(now - sample_t, 0.0), _MAX_SAMPLE_DT_S)
            sample_t = now
        tracks.append(
            replace(
                track, present_a=present, last_seen=seen, force_n=force, sample_t=sample_t,
                sample_dt=sample_dt, angle_t=angle_t, angle_dt=angle_dt,
            )
        )
    return _set_fingers(machine, tracks)


def _observe_palm(machine: GraspMachine, inputs: GraspInputs, now: float) -> GraspMachine:
    """Track when the measured palm height last moved by more than the tolerance."""
    height = inputs.palm_height_m
    if not _finite(height):
        return machine
    assert height is not None
    if (
        machine.palm_ref_m is None
        or abs(height - machine.palm_ref_m) > machine.params.palm_still_tolerance_m
    ):
        return replace(machine, palm_ref_m=height, palm_still_since=now)
    return machine


def _palm_settled(machine: GraspMachine, now: float) -> bool:
    """The palm has had ``palm_settle_s`` and, where its height is known, has stopped moving
    for ``palm_still_s`` (a large palm move outlasts any fixed settle time on a busy host)."""
    params = machine.params
    if now - machine.since < params.palm_settle_s:
        return False
    if params.palm_still_s <= 0.0 or machine.palm_still_since is None:
        return True
    return now - machine.palm_still_since >= params.palm_still_s


def _fault_reason(
    machine: GraspMachine, inputs: GraspInputs, now: float, grasping: bool
) -> str | None:
    """What is wrong with the hand's readings now (an error or a timeout), or None."""
    found = _fault(machine, inputs, now, grasping)
    return None if found is None else found[0]


def _fault(
    machine: GraspMachine, inputs: GraspInputs, now: float, grasping: bool
) -> tuple[str, bool] | None:
    """``(reason, timed_out)`` for what is wrong with the readings now, or None: an error
    (a servo's error bits, a force that is not a number) or a stream silent too long.

    ``grasping``: what only a grasp needs counts too, the palm servos (a tripped one no
    longer holds the palm's shape) and the fingertip sensor; opening the fingers needs
    neither, so neither stops a release."""
    params = machine.params
    # While preshaping or releasing, a stream not seen at all yet (a node just started, its
    # subscriptions still being matched, or a controller taking readings again after sleeping,
    # forget_readings) is waited for, not a fault: closing needs every finger seen open
    # anyway, releasing waits for them to be seen open, and the preshape and release
    # timeouts catch a driver that never comes.
    waiting = machine.state in (GraspState.PRESHAPING, GraspState.RELEASING)
    for i, (track, reading) in enumerate(zip(machine.fingers, inputs.fingers, strict=True)):
        bits = int(reading.error_bits) & params.error_mask
        if bits:
            return _servo_error(f"finger_{i + 1}", bits), False
        if waiting and track.present_a is None:
            continue
        if track.last_seen is not None and now - track.last_seen > params.servo_timeout_s:
            return (
                f"finger_{i + 1} servo silent for {1000 * (now - track.last_seen):.0f} ms "
                f"(limit {1000 * params.servo_timeout_s:.0f} ms)"
            ), True
    link = inputs.link_age_s
    if not (waiting and link == math.inf) and (not _finite(link) or link > params.link_timeout_s):
        return (
            f"no readings from the driver for {1000 * link:.0f} ms "
            f"(limit {1000 * params.link_timeout_s:.0f} ms)"
        ), True
    if not grasping:
        return None
    for i, palm_bits in enumerate(inputs.palm_error_bits):
        bits = int(palm_bits) & params.error_mask
        if bits:
            return _servo_error(f"palm_{i + 1}", bits), False
    if not (waiting and inputs.sensor_age_s == math.inf):
        age = inputs.sensor_age_s
        if not _finite(age) or age > params.sensor_timeout_s:
            return (
                f"fingertip sensor stream stale for {1000 * age:.0f} ms "
                f"(limit {1000 * params.sensor_timeout_s:.0f} ms)"
            ), True
        for i, reading in enumerate(inputs.fingers):
            if reading.force_fresh and not _finite(reading.force_n):
                return f"finger_{i + 1} force reading {reading.force_n!r} is not a number", False
    return None


def _hold_present(m: GraspMachine) -> Goals:
    """Goals that hold every finger where it was last seen (never further)."""
    return [
        None if f.present_a is None else _goal_angle(m.params, i, f.present_a)
        for i, f in enumerate(m.fingers)
    ]


def _freeze_goals(m: GraspMachine) -> GraspMachine:
    tracks = [
        replace(f, goal_a=None if f.present_a is None else _clamp_a(m.params, i, f.present_a))
        for i, f in enumerate(m.fingers)
    ]
    return _set_fingers(m, tracks)


# -- entry actions -----------------------------------------------------------------------------
class Entry(NamedTuple):
    """A state just entered: the machine, its entry goals and its palm command."""

    machine: GraspMachine
    goals: Goals
    palm_mode: str | None


def _enter(machine: GraspMachine, now: float) -> Entry:
    """Entry actions of ``machine.state`` (already set): goals and a palm command."""
    params = machine.params
    goals: Goals = [None, None, None]
    palm: str | None = None
    state = machine.state
    if state is GraspState.PRESHAPING:
        palm = machine.palm_mode
        goals = [_goal_angle(params, i, 0.0) for i in _FINGERS]
        tracks = [replace(track, mode=FingerMode.IDLE, goal_a=0.0) for track in machine.fingers]
        machine = _set_fingers(machine, tracks)
    elif state is GraspState.CLOSING:
        tracks = []
        for i, track in enumerate(machine.fingers):
            start = _clamp_a(params, i, track.present_a if track.present_a is not None else 0.0)
            tracks.append(
                replace(
                    track, mode=FingerMode.APPROACH, goal_a=start, contact_count=0, load_count=0,
                    contact_since=None, contact_kind=None, contact_a=None, had_force=False,
                    touched=False, stall_ref_a=start, stall_s=0.0, k_est=0.0, k_ref_a=None,
                )
            )
            goals[i] = _goal_angle(params, i, start)
        machine = replace(_set_fingers(machine, tracks), lost_since=None)
    elif state is GraspState.SQUEEZING:
        tracks = []
        for track in machine.fingers:
            if track.mode in (FingerMode.CONTACT, FingerMode.SETTLED, FingerMode.SQUEEZE):
                track = replace(
                    track, mode=FingerMode.SQUEEZE,
                    setpoint_n=max(min(track.force_n, machine.target_n), 0.0),
                    k_est=track.k_est or params.contact_stiffness_n_per_rad,
                    k_ref_a=track.present_a, k_ref_f=track.force_n, settle_since=None,
                    blocked_since=None, off_count=0,
                )
            tracks.append(track)
        machine = _set_fingers(machine, tracks)
    elif state is GraspState.RELEASING:
        goals = [_goal_angle(params, i, 0.0) for i in _FINGERS]
        tracks = [replace(track, mode=FingerMode.IDLE, goal_a=0.0) for track in machine.fingers]
        machine = _set_fingers(machine, tracks)
    elif state in (GraspState.FAULT, GraspState.LOST) or (
        state is GraspState.IDLE and machine.hold_on_entry
    ):
        goals = _hold_present(machine)
        machine = _freeze_goals(machine)
        tracks = [replace(track, mode=FingerMode.IDLE) for track in machine.fingers]
        machine = _set_fingers(machine, tracks)
    return Entry(machine, goals, palm)


def _go(machine: GraspMachine, state: GraspState, now: float, reason: str) -> Entry:
    """Transition inside a step and run the new state's entry actions."""
    return _enter(_transition(machine, state, now, reason), now)


# -- phases ------------------------------------------------------------------------------------
class Phase(NamedTuple):
    """What one step of a state's logic returns."""

    machine: GraspMachine
    goals: Goals  # new finger goal angles, None where a finger keeps its goal
    palm_mode: str | None = None  # a palm preset to command (once per grasp)
    transitioned: bool = False  # the state changed: the step publishes it with its reason


def _leave(
    machine: GraspMachine,
    state: GraspState,
    now: float,
    reason: str,
    goals: Goals | None = None,
) -> Phase:
    """Go to ``state``: the goals this step set, overridden by the new state's entry goals."""
    entered = _go(machine, state, now, reason)
    merged = entered.goals if goals is None else _merge(goals, entered.goals)
    return Phase(entered.machine, merged, entered.palm_mode, True)


def _preshaping(machine: GraspMachine, inputs: GraspInputs, now: float) -> Phase:
    params = machine.params
    not_open = [
        i
        for i, track in enumerate(machine.fingers)
        if track.present_a is None or track.present_a > params.open_tolerance_rad
    ]
    elapsed = now - machine.since
    settled = _palm_settled(machine, now)
    # closing watches the fingertips from its first step: it starts once they have been seen
    sensed = inputs.sensor_age_s != math.inf
    if not not_open and settled and sensed:
        return _leave(machine, GraspState.CLOSING, now, "fingers open, palm settled")
    if elapsed > params.preshape_timeout_s:
        late = [f"finger_{i + 1} not open" for i in not_open]
        late += [] if settled else ["the palm still moving"]
        late += [] if sensed else ["no fingertip sample yet"]
        reason = f"preshape timeout: {', '.join(late)} after {params.preshape_timeout_s:g} s"
        return _leave(machine, GraspState.FAULT, now, reason)
    return Phase(machine, [None, None, None])


def _closing(machine: GraspMachine, inputs: GraspInputs, now: float, dt: float) -> Phase:
    params = machine.params
    goals: Goals = [None, None, None]
    tracks = list(machine.fingers)
    for i, track in enumerate(machine.fingers):
        if track.mode is not FingerMode.APPROACH or track.present_a is None:
            continue
        reading = inputs.fingers[i]
        present = track.present_a
        travel = params.travels_rad[i]
        count, since = track.contact_count, track.contact_since
        if reading.force_fresh:
            over = track.force_n >= params.contact_threshold_n
            count = count + 1 if over else 0
            since = (since if since is not None and count > 1 else now) if over else None
        # The backups judge fresh servo readings only: a gap in the readings (a loaded
        # host) is neither a load sample nor time spent not moving.
        fresh_angle = reading.fresh_angle
        load_count, stall_ref_a, stall_s = track.load_count, track.stall_ref_a, track.stall_s
        if fresh_angle:
            load_count = load_count + 1 if abs(reading.load) >= params.contact_load_threshold else 0
            if abs(present - stall_ref_a) > params.stall_tolerance_rad:
                stall_ref_a, stall_s = present, 0.0
            else:  # time covered by readings, not by the gaps between them
                stall_s += track.angle_dt
        goal = track.goal_a if track.goal_a is not None else present
        stalled = (
            fresh_angle
            and goal - present > params.stall_tolerance_rad
            and stall_s >= params.stall_time_s
        )
        # in this order of precedence: a confirmed force, the closed limit, the backups
        kind: ContactKind | None = None
        at_limit = False
        if (
            count >= params.contact_samples
            and since is not None
            and now - since >= params.contact_time_s
        ):
            kind = ContactKind.FORCE
        elif present >= travel - params.limit_tolerance_rad:
            at_limit = True
        elif load_count >= params.contact_samples:
            kind = ContactKind.LOAD
        elif stalled:
            kind = ContactKind.STALL
        if at_limit:
            hold = _clamp_a(params, i, present)
            tracks[i] = replace(
                track, mode=FingerMode.LIMIT, goal_a=hold, contact_count=count, contact_since=since
            )
            goals[i] = _goal_angle(params, i, hold)
        elif kind is not None:
            hold = _clamp_a(params, i, present)  # stop at the contact angle (no pushing on)
            tracks[i] = replace(
                track, mode=FingerMode.CONTACT, goal_a=hold, contact_a=hold, contact_kind=kind,
                contact_count=count, contact_since=since, load_count=load_count,
                had_force=kind is ContactKind.FORCE,
            )
            goals[i] = _goal_angle(params, i, hold)
        elif count > 0 and not track.touched:
            # the first sample over the threshold: stop where the finger is while the next
            # samples confirm it, so the confirmation delay does not push into the object;
            # from now on this finger closes at the touch speed only, and goes on closing
            # while later samples confirm: an object that gives way at the threshold holds
            # the force just around it, and a finger stopped at each crossing would wait
            # there until the closing timeout
            new_goal = min(goal, _clamp_a(params, i, present))
            tracks[i] = replace(
                track, goal_a=new_goal, contact_count=count, contact_since=since,
                load_count=load_count, stall_ref_a=present, stall_s=0.0, touched=True,
            )
            if new_goal != goal:
                goals[i] = _goal_angle(params, i, new_goal)
        else:
            # ramp on, but never more than max_goal_lead_rad ahead of the finger (a slow or
            # blocked servo must not wind the goal up) and never backwards
            speed = params.touch_speed_rad_s if track.touched else params.closing_speed_rad_s
            if inputs.sensor_age_s > params.sensor_pause_s:
                speed = 0.0  # no fresh fingertip reading: do not close blind
            new_goal = max(goal, min(goal + speed * dt, travel, present + params.max_goal_lead_rad))
            tracks[i] = replace(
                track, goal_a=new_goal, contact_count=count, contact_since=since,
                load_count=load_count, stall_ref_a=stall_ref_a, stall_s=stall_s,
            )
            if new_goal != goal:
                goals[i] = _goal_angle(params, i, new_goal)
    machine = _set_fingers(machine, tracks)
    modes = [track.mode for track in machine.fingers]
    if all(md in (FingerMode.CONTACT, FingerMode.LIMIT) for md in modes):
        touching = [i for i, md in enumerate(modes) if md is FingerMode.CONTACT]
        if len(touching) >= params.min_contact_fingers:
            kinds = ", ".join(
                f"finger_{i + 1}: {machine.fingers[i].contact_kind}" for i in touching
            )
            return _leave(machine, GraspState.SQUEEZING, now, f"contact ({kinds})", goals=goals)
        reason = (
            "closed limit reached with no contact"
            if not touching
            else f"closed limit reached with only {len(touching)} finger(s) touching "
            f"(min_contact_fingers={params.min_contact_fingers})"
        )
        return _leave(machine, GraspState.EMPTY, now, reason, goals=goals)
    if now - machine.since > params.closing_timeout_s:
        moving = ", ".join(
            f"finger_{i + 1}" for i, md in enumerate(modes) if md is FingerMode.APPROACH
        )
        reason = (
            f"closing timeout: {moving} neither touched nor reached the closed limit in "
            f"{params.closing_timeout_s:g} s"
        )
        return _leave(machine, GraspState.FAULT, now, reason, goals=goals)
    return Phase(machine, goals)


def _merge(first: Goals, second: Goals) -> Goals:
    return [b if b is not None else a for a, b in zip(first, second, strict=True)]


def _can_advance(p: GraspParams, i: int, f: FingerTrack, load: float) -> bool:
    ceiling = _advance_ceiling(p, i, f)
    return (f.goal_a or 0.0) < ceiling - 1e-9 and abs(load) < p.max_load


def _advance_ceiling(p: GraspParams, i: int, f: FingerTrack) -> float:
    contact = f.contact_a if f.contact_a is not None else 0.0
    return min(p.travels_rad[i], contact + p.max_squeeze_advance_rad)


def _update_stiffness(params: GraspParams, track: FingerTrack, present: float) -> FingerTrack:
    """Refresh ``k_est`` from this fresh sample: force change over present-angle change.

    Used conservatively: the estimate only ever matters as the divisor that turns a force
    error into goal speed, and an estimate that is too high only makes the loop slower, one
    that is too low makes it overshoot.  So a stiffer measurement is taken at once, a softer
    one only part of the way; measurements are taken on the loading branch only (while the
    finger advances), over at least ``_K_WINDOW_RAD`` and a force change above the sensor
    noise; the result is bounded to [k0/20, 20 k0].
    """
    force = track.force_n
    initial_k = params.contact_stiffness_n_per_rad
    stiffness = track.k_est or initial_k
    if track.k_ref_a is None or present < track.k_ref_a - _K_WINDOW_RAD:
        return replace(
            track, k_est=stiffness, k_ref_a=present, k_ref_f=force
        )  # new reference (or backed off)
    da, df = present - track.k_ref_a, force - track.k_ref_f
    if da < _K_WINDOW_RAD or (abs(df) < _K_MIN_DF_N and da < _K_LONG_WINDOW_RAD):
        return replace(track, k_est=stiffness)
    measured = df / da
    if measured > stiffness:
        stiffness = measured
    elif measured > 0.0:
        stiffness += _K_SOFTEN * (measured - stiffness)
    stiffness = min(max(stiffness, initial_k / 20.0), initial_k * 20.0)
    return replace(track, k_est=stiffness, k_ref_a=present, k_ref_f=force)


def _regulate(
    params: GraspParams, i: int, track: FingerTrack, reading: FingerInput, target: float, now: float
) -> tuple[FingerTrack, float | None]:
    """One force-loop update on a fresh sample: returns the track and a new goal (or None).

    Integral action on the goal, in physical units: the goal moves at
    ``force_gain_per_s * (setpoint - F_predicted) / k_est`` rad/s over the time the sample
    stands for, bounded to ``max_goal_rate_rad_s``; ``F_predicted = F + k_est * (goal -
    present)`` is the force once the servo has arrived.  Anti wind-up: the goal never runs more than
    ``max_goal_lead_rad`` ahead of (or behind) the present angle, the integration simply
    pauses there while the servo catches up; and never beyond the advance, travel or load
    ceilings.  A finger whose force is gone goes back to approaching.
    """
    force = track.force_n
    present = track.present_a if track.present_a is not None else (track.goal_a or 0.0)
    goal = track.goal_a if track.goal_a is not None else present
    off = track.off_count + 1 if force < params.lost_force_n else 0
    if off >= params.contact_samples:
        # contact lost while squeezing (it backed off too far, or the object moved): close
        # again, slowly, from where the finger is, instead of calling it a ceiling
        start = min(max(goal, present), present + params.max_goal_lead_rad)
        start = min(start, _advance_ceiling(params, i, track))
        updated = replace(
            track, mode=FingerMode.APPROACH, goal_a=start, touched=True, contact_count=0,
            off_count=0, settle_since=None, blocked_since=None, k_ref_a=None,
        )
        return updated, (start if abs(start - goal) > 1e-12 else None)
    track = _update_stiffness(params, track, present)
    stiffness = track.k_est
    # Regulate the force predicted at the goal, not the one measured: the servo still has
    # (goal - present) to go, and force and angle are read in the same bus cycle, so this
    # prediction is as late as the readings are and the loop does not wind up on servo lag
    # or on late readings.  The goal then approaches present + (setpoint - force) / k, which
    # with an exact k is the same point whatever the present angle; with a k on the high
    # side (how the estimate is kept) it gets there from below.
    error = track.setpoint_n - force - stiffness * (goal - present)
    rate = min(
        max(params.force_gain_per_s * error / stiffness, -params.max_goal_rate_rad_s),
        params.max_goal_rate_rad_s,
    )
    new_goal = goal + rate * track.sample_dt
    blocked = False
    if new_goal > goal:
        ceiling = _advance_ceiling(params, i, track)
        if abs(reading.load) >= params.max_load:
            ceiling = min(ceiling, goal)
        if new_goal >= ceiling:
            blocked = True
        new_goal = min(new_goal, max(goal, min(ceiling, present + params.max_goal_lead_rad)))
    elif new_goal < goal:
        new_goal = max(new_goal, min(goal, present - params.max_goal_lead_rad))
    new_goal = _clamp_a(params, i, new_goal)
    # On target, and the servo has arrived at the goal: a goal still ahead of a lagging servo
    # (or of late readings) would add force after the finger counts as settled.
    on_target = (
        abs(force - target) <= params.hold_tolerance_n
        and track.setpoint_n >= target
        and abs(new_goal - present) <= _SETTLED_LEAD_RAD
    )
    short = force < target - params.hold_tolerance_n
    settle_since = (
        (track.settle_since if track.settle_since is not None else now) if on_target else None
    )
    blocked_since = (
        (track.blocked_since if track.blocked_since is not None else now)
        if blocked and short
        else None
    )
    mode = track.mode
    if settle_since is not None and now - settle_since >= params.settle_time_s:
        mode = FingerMode.SETTLED
    elif blocked_since is not None and now - blocked_since >= params.settle_time_s:
        mode = FingerMode.CEILING
    updated = replace(
        track, mode=mode, goal_a=new_goal, settle_since=settle_since, blocked_since=blocked_since,
        off_count=off,
    )
    return updated, (new_goal if abs(new_goal - goal) > 1e-12 else None)


def _reapproach(
    params: GraspParams,
    i: int,
    track: FingerTrack,
    reading: FingerInput,
    target: float,
    now: float,
    dt: float,
    sensor_age: float,
) -> tuple[FingerTrack, float | None]:
    """A squeezing finger that lost contact closes again at the touch speed.

    Back to the force loop on ``contact_samples`` fresh samples over the threshold; at its
    advance ceiling without contact it counts as at its ceiling.
    """
    present = track.present_a if track.present_a is not None else (track.goal_a or 0.0)
    goal = track.goal_a if track.goal_a is not None else present
    count = track.contact_count
    if reading.force_fresh:
        count = count + 1 if track.force_n >= params.contact_threshold_n else 0
    if count >= params.contact_samples:
        updated = replace(
            track, mode=FingerMode.SQUEEZE, contact_count=0, off_count=0, had_force=True,
            setpoint_n=max(min(track.force_n, target), 0.0), k_ref_a=present,
            k_ref_f=track.force_n, settle_since=None, blocked_since=None,
        )
        return updated, None
    ceiling = _advance_ceiling(params, i, track)
    speed = 0.0 if sensor_age > params.sensor_pause_s else params.touch_speed_rad_s
    new_goal = max(goal, min(goal + speed * dt, ceiling, present + params.max_goal_lead_rad))
    new_goal = _clamp_a(params, i, new_goal)
    mode = track.mode
    blocked_since = track.blocked_since
    if new_goal >= ceiling - 1e-9 or abs(reading.load) >= params.max_load:
        blocked_since = blocked_since if blocked_since is not None else now
        if now - blocked_since >= params.settle_time_s:
            mode = FingerMode.CEILING
    else:
        blocked_since = None
    updated = replace(
        track, mode=mode, goal_a=new_goal, contact_count=count, blocked_since=blocked_since
    )
    return updated, (new_goal if abs(new_goal - goal) > 1e-12 else None)


def _lost_check(machine: GraspMachine, now: float) -> tuple[GraspMachine, bool]:
    """True when every finger's force has been gone for ``lost_time_s``."""
    params = machine.params
    if not any(track.had_force for track in machine.fingers):
        return machine, False  # contact was by load/stall only: force says nothing about loss
    if all(track.force_n < params.lost_force_n for track in machine.fingers):
        since = machine.lost_since if machine.lost_since is not None else now
        machine = replace(machine, lost_since=since)
        return machine, now - since >= params.lost_time_s
    return replace(machine, lost_since=None), False


def _forces(m: GraspMachine) -> str:
    return "/".join(f"{f.force_n:.2f}" for f in m.fingers)


_ACTIVE_MODES = (FingerMode.SQUEEZE, FingerMode.APPROACH)


def _squeezing(machine: GraspMachine, inputs: GraspInputs, now: float, dt: float) -> Phase:
    params = machine.params
    goals: Goals = [None, None, None]
    tracks = list(machine.fingers)
    for i, track in enumerate(machine.fingers):
        reading = inputs.fingers[i]
        if track.force_n >= params.contact_threshold_n and not track.had_force:
            track = replace(track, had_force=True)
        if track.mode is FingerMode.SQUEEZE:
            track = replace(
                track,
                setpoint_n=min(machine.target_n, track.setpoint_n + params.force_ramp_n_s * dt),
            )
            if reading.force_fresh:
                track, goal = _regulate(params, i, track, reading, machine.target_n, now)
                if goal is not None:
                    goals[i] = _goal_angle(params, i, goal)
        elif track.mode is FingerMode.APPROACH:
            track, goal = _reapproach(
                params, i, track, reading, machine.target_n, now, dt, inputs.sensor_age_s
            )
            if goal is not None:
                goals[i] = _goal_angle(params, i, goal)
        elif (
            track.mode in (FingerMode.SETTLED, FingerMode.CEILING)
            and reading.force_fresh
            and abs(track.force_n - machine.target_n) > params.hold_band_n
            and (track.mode is FingerMode.SETTLED or track.force_n > machine.target_n)
        ):
            # waiting for the others: act again only outside the band (hysteresis)
            track = replace(
                track, mode=FingerMode.SQUEEZE, settle_since=None, blocked_since=None,
                setpoint_n=machine.target_n, off_count=0,
            )
        tracks[i] = track
    machine = _set_fingers(machine, tracks)
    machine, lost = _lost_check(machine, now)
    timed_out = now - machine.since > params.squeeze_timeout_s
    if lost and machine.resqueezes == 0 and not timed_out and any(
        track.mode is FingerMode.APPROACH for track in machine.fingers
    ):
        # The first squeeze follows a touch that may have been the fingertips' impact: its
        # force can fall into the sensors' dead band with the object still between the
        # fingers.  So it is lost only once the fingers looking for it again have closed to
        # their advance ceiling (or the squeeze timed out) and found nothing.  A slip's
        # re-squeeze (the object was held) is lost on lost_time_s alone.
        lost = False
    if lost:
        reason = f"object lost while squeezing (forces {_forces(machine)} N)"
        return _leave(machine, GraspState.LOST, now, reason, goals=goals)
    active = [track for track in machine.fingers if track.mode in _ACTIVE_MODES]
    if not active:
        ceil = [
            i + 1 for i, track in enumerate(machine.fingers) if track.mode is FingerMode.CEILING
        ]
        note = f"; finger(s) {ceil} at their ceiling" if ceil else ""
        reason = f"holding at {_forces(machine)} N (target {machine.target_n:.2f} N){note}"
        return _leave(machine, GraspState.HOLDING, now, reason, goals=goals)
    if timed_out:
        entered = _go(
            machine,
            GraspState.HOLDING,
            now,
            f"squeeze timeout after {params.squeeze_timeout_s:g} s: holding at "
            f"{_forces(machine)} N (target {machine.target_n:.2f} N)",
        )
        tracks = [
            replace(
                track,
                mode=FingerMode.SETTLED if track.mode is FingerMode.SQUEEZE else FingerMode.CEILING,
            )
            if track.mode in _ACTIVE_MODES
            else track
            for track in entered.machine.fingers
        ]
        return Phase(
            _set_fingers(entered.machine, tracks),
            _merge(goals, entered.goals),
            entered.palm_mode,
            True,
        )
    return Phase(machine, goals)


def _holding(machine: GraspMachine, inputs: GraspInputs, now: float, dt: float) -> Phase:
    params = machine.params
    goals: Goals = [None, None, None]
    tracks = list(machine.fingers)
    slipping: list[int] = []
    for i, track in enumerate(machine.fingers):
        reading = inputs.fingers[i]
        if track.mode not in (FingerMode.SETTLED, FingerMode.CEILING, FingerMode.SQUEEZE):
            continue
        if not reading.force_fresh:
            continue
        if track.mode is FingerMode.SQUEEZE:
            # easing back after an over-force; settles again inside the tolerance
            track, goal = _regulate(
                params,
                i,
                replace(track, setpoint_n=machine.target_n),
                reading,
                machine.target_n,
                now,
            )
            if goal is not None:
                goals[i] = _goal_angle(params, i, goal)
            if track.mode is FingerMode.APPROACH:
                slipping.append(i)  # eased off the object: close again (squeezing)
        elif track.force_n > machine.target_n + params.hold_band_n:
            track = replace(
                track, mode=FingerMode.SQUEEZE, settle_since=None, blocked_since=None, off_count=0
            )
        elif track.force_n < machine.target_n - params.hold_band_n and _can_advance(
            params, i, track, reading.load
        ):
            slipping.append(i)
        tracks[i] = track
    machine = _set_fingers(machine, tracks)
    machine, lost = _lost_check(machine, now)
    if lost:
        reason = f"object lost while holding (forces {_forces(machine)} N)"
        return _leave(machine, GraspState.LOST, now, reason, goals=goals)
    if slipping:
        new_target = min(machine.target_n * params.slip_target_gain, params.max_force_n)
        names = ", ".join(f"finger_{i + 1}" for i in slipping)
        machine = replace(machine, target_n=new_target, resqueezes=machine.resqueezes + 1)
        reason = f"slip on {names} (forces {_forces(machine)} N): re-squeeze to {new_target:.2f} N"
        return _leave(machine, GraspState.SQUEEZING, now, reason, goals=goals)
    if params.hold_timeout_s > 0 and now - machine.since > params.hold_timeout_s:
        reason = f"hold timeout after {params.hold_timeout_s:g} s"
        return _leave(machine, GraspState.RELEASING, now, reason, goals=goals)
    return Phase(machine, goals)


def _releasing(machine: GraspMachine, now: float) -> Phase:
    params = machine.params
    if all(
        track.present_a is not None and track.present_a <= params.open_tolerance_rad
        for track in machine.fingers
    ):
        return _leave(machine, GraspState.IDLE, now, RELEASED_OPEN)
    if now - machine.since > params.release_timeout_s:
        reason = f"release timeout after {params.release_timeout_s:g} s: fingers not fully open"
        return _leave(machine, GraspState.IDLE, now, reason)
    return Phase(machine, [None, None, None])


def forget_readings(machine: GraspMachine) -> GraspMachine:
    """The machine with what it knew of the fingers and the palm forgotten.

    For a caller that stops taking readings while no grasp runs (an idle controller does no
    work per sample) and starts again at the next request: what it knew then is too old to
    judge a servo's silence by, or to hold a finger at.  Preshaping waits for fresh readings
    (and a stop holds nothing it has not seen), exactly as for a controller just started.
    """
    tracks = [
        replace(
            track, present_a=None, last_seen=None, force_n=0.0, sample_t=None, sample_dt=0.0,
            angle_t=None, angle_dt=0.0,
        )
        for track in machine.fingers
    ]
    return replace(
        _set_fingers(machine, tracks), last_now=None, palm_ref_m=None, palm_still_since=None
    )


# -- the step ----------------------------------------------------------------------------------
def step(
    machine: GraspMachine, inputs: GraspInputs, now: float
) -> tuple[GraspMachine, GraspCommands]:
    """Advance the machine to ``now`` with this step's ``inputs``."""
    dt = 0.0 if machine.last_now is None else min(max(now - machine.last_now, 0.0), _MAX_DT_S)
    machine = replace(_observe_palm(_observe(machine, inputs, now), inputs, now), last_now=now)
    goals: Goals = [None, None, None]
    palm: str | None = None
    announce = machine.pending_entry
    if machine.state in ACTIVE_STATES:
        found = _fault(machine, inputs, now, grasping=machine.state is not GraspState.RELEASING)
        fault = None if found is None else found[0]
        if found is not None and found[1]:
            # A timeout is a fault once a later step, TIMEOUT_CONFIRM_S on, still sees it.
            # A step that runs after its process was not scheduled (a busy host) finds every
            # stream old, with what arrived meanwhile still queued: rclpy's executor runs a
            # due timer before the subscriptions waiting beside it, and the driver's sensor
            # thread may not have read the board's bytes yet.  The next step has them.
            seen = machine.timeout_seen_at
            if seen is None or now - seen < TIMEOUT_CONFIRM_S:
                fault = None
            if seen is None:
                machine = replace(machine, timeout_seen_at=now)
        elif machine.timeout_seen_at is not None:
            machine = replace(machine, timeout_seen_at=None)
        if fault is not None:
            in_servos = _fault_reason(machine, inputs, now, grasping=False) is not None
            machine, goals, palm = _go(machine, GraspState.FAULT, now, fault)
            machine = replace(
                machine, fault_active=True, fault_detail=fault, fault_in_servos=in_servos
            )
            return machine, _commands(machine, goals, palm, True)
    elif machine.state is GraspState.FAULT:
        detail = _fault_reason(machine, inputs, now, grasping=True)
        in_servos = (
            detail is not None and _fault_reason(machine, inputs, now, grasping=False) is not None
        )
        machine = replace(
            machine,
            fault_active=detail is not None,
            fault_detail=detail or "",
            fault_in_servos=in_servos,
        )
    if machine.pending_entry:
        machine, goals, palm = _enter(replace(machine, pending_entry=False), now)
        return machine, _commands(machine, goals, palm, announce)
    changed = False
    if machine.state is GraspState.PRESHAPING:
        machine, goals, palm, changed = _preshaping(machine, inputs, now)
    elif machine.state is GraspState.CLOSING:
        machine, goals, palm, changed = _closing(machine, inputs, now, dt)
    elif machine.state is GraspState.SQUEEZING:
        machine, goals, palm, changed = _squeezing(machine, inputs, now, dt)
    elif machine.state is GraspState.HOLDING:
        machine, goals, palm, changed = _holding(machine, inputs, now, dt)
    elif machine.state is GraspState.RELEASING:
        machine, goals, palm, changed = _releasing(machine, now)
    return machine, _commands(machine, goals, palm, changed)


def _commands(m: GraspMachine, goals: Goals, palm: str | None, announce: bool) -> GraspCommands:
    return GraspCommands(
        finger_goals=(goals[0], goals[1], goals[2]),
        palm_mode=palm,
        state=m.state.value,
        reason=m.reason if announce else None,
    )


# -- the node's convenience wrapper ------------------------------------------------------------
class GraspController:
    """Holds the machine for the node: requests and steps, nothing else.

    ``params`` are the node's current parameters, used by the next :meth:`request_grasp`
    that does not pass its own; a running grasp keeps the parameters it started with.
    ``requests`` counts the accepted requests and ``last_request`` names the newest, so a
    caller that started a grasp (the gripper_cmd action) sees when another one takes over.
    """

    def __init__(self, params: GraspParams | None = None, now: float = 0.0) -> None:
        self.params = params if params is not None else GraspParams()
        self._m = initial_machine(self.params, now)
        self.requests = 0
        self.last_request = ""

    @property
    def machine(self) -> GraspMachine:
        return self._m

    @property
    def state(self) -> GraspState:
        return self._m.state

    def request_grasp(self, now: float, params: GraspParams | None = None) -> Reply:
        return self.apply(lambda m: request_grasp(m, now, params or self.params), "grasp")

    def request_release(self, now: float) -> Reply:
        return self.apply(lambda m: request_release(m, now), "release")

    def request_stop(self, now: float) -> Reply:
        return self.apply(lambda m: request_stop(m, now), "stop")

    def apply(
        self, request: Callable[[GraspMachine], tuple[GraspMachine, Reply]], what: str
    ) -> Reply:
        """Run a request (a pure ``machine -> (machine, reply)``); counted when accepted, as
        ``what``.  The reply unpacks to ``(accepted, message)`` and carries a refusal's
        reason code."""
        self._m, reply = request(self._m)
        if reply.ok:
            self.requests += 1
            self.last_request = what
        return reply

    def step(self, inputs: GraspInputs, now: float) -> GraspCommands:
        self._m, commands = step(self._m, inputs, now)
        return commands

    def forget_readings(self) -> None:
        """See :func:`forget_readings`."""
        self._m = forget_readings(self._m)
