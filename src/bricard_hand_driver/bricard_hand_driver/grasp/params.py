"""Grasp parameters: one frozen record, every field with a range, validated on construction.

The ``grasp_controller`` node declares one ROS parameter per field (:data:`PARAM_SPECS` gives
the range, unit and description for its descriptors) and validates a requested change by
building a new :class:`GraspParams` in its on-set-parameters hook: a bad value is refused with
the message of :class:`GraspParamsError` (a ``ValueError``), which names the field, the value
and the allowed range, and counted under the reason code it carries.

Angles are servo goal angles [rad] as the driver publishes them; ``open_angles_rad`` and
``closed_angles_rad`` are per finger, and closing moves from the open towards the closed angle
whichever way round they are (see ``docs/grasp.md``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

from bricard_hand_msgs_py import commands as reasons
from bricard_hand_msgs_py.commands import CommandRefusedError

__all__ = ["ALIASES", "FIELD_OF", "PALM_MODES", "PARAM_SPECS", "GraspParams", "GraspParamsError",
           "ParamSpec"]

#: Palm modes a grasp may ask for; ``auto`` picks one from ``object_size_m``.
PALM_MODES = ("closed", "half", "open", "auto")

Vec3 = tuple[float, float, float]


class GraspParamsError(CommandRefusedError):
    """Grasp parameters that are refused, with the reason a parameter set is counted under:
    ``wrong type``, ``wrong length``, ``not finite``, ``out of range``, ``unknown name``, or
    ``invalid`` (values that do not fit together)."""


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """Range and meaning of one grasp parameter (for validation and ROS descriptors)."""

    name: str
    low: float
    high: float
    unit: str
    description: str
    integer: bool = False


_TAU = 2.0 * math.pi

PARAM_SPECS: dict[str, ParamSpec] = {
    s.name: s
    for s in (
        ParamSpec("open_angles_rad", -_TAU, _TAU, "rad", "servo angle of each open finger"),
        ParamSpec("closed_angles_rad", -_TAU, _TAU, "rad",
                  "servo angle of each fully closed finger (the closed limit)"),
        ParamSpec("target_force_n", 0.2, 15.0, "N", "fingertip force to squeeze to and hold"),
        ParamSpec("max_force_n", 0.5, 20.0, "N",
                  "ceiling of the force target when slips raise it"),
        ParamSpec("contact_threshold_n", 0.05, 5.0, "N",
                  "calibrated force that counts as contact (RP-C7.6-ST triggers at 0.29 N)"),
        ParamSpec("contact_samples", 1, 50, "samples",
                  "consecutive fresh samples above the threshold that confirm contact",
                  integer=True),
        ParamSpec("contact_time_s", 0.0, 1.0, "s",
                  "and the time they must span, so a confirmation means the same at any "
                  "sample rate (a finger's sub-millisecond impact spike is no contact)"),
        ParamSpec("contact_load_threshold", 0.05, 1.0, "fraction",
                  "servo load (fraction of full torque) that counts as contact (backup)"),
        ParamSpec("stall_time_s", 0.02, 5.0, "s",
                  "a commanded finger not advancing this long counts as contact (backup)"),
        ParamSpec("stall_tolerance_rad", 0.0005, 0.2, "rad",
                  "movement smaller than this counts as not advancing"),
        ParamSpec("closing_speed_rad_s", 0.05, 10.0, "rad/s",
                  "speed of the closing ramp of the finger goals, until the first touch"),
        ParamSpec("touch_speed_rad_s", 0.01, 5.0, "rad/s",
                  "closing speed after a first touch, and when a squeezing finger lost contact"),
        ParamSpec("force_ramp_n_s", 0.1, 100.0, "N/s",
                  "rate at which the force setpoint rises from contact to the target"),
        ParamSpec("force_gain_per_s", 0.1, 50.0, "1/s",
                  "integral gain of the force loop: force error (per estimated stiffness) "
                  "turned into goal speed, per second whatever the sample rate"),
        ParamSpec("contact_stiffness_n_per_rad", 1.0, 1.0e5, "N/rad",
                  "initial estimate of fingertip force per servo radian after contact"),
        ParamSpec("max_goal_rate_rad_s", 0.005, 5.0, "rad/s",
                  "largest goal speed of the force loop (squeezing and easing)"),
        ParamSpec("max_goal_lead_rad", 0.002, 1.0, "rad",
                  "how far a goal may run ahead of (or, easing, behind) the present angle: "
                  "ramps and the force loop wait there for the servo and for fresh readings "
                  "(anti wind-up; bounds the blind advance on contact)"),
        ParamSpec("hold_tolerance_n", 0.01, 5.0, "N",
                  "force error inside which a finger counts as on target"),
        ParamSpec("hold_band_n", 0.02, 10.0, "N",
                  "force error beyond which a holding finger acts again (hysteresis)"),
        ParamSpec("settle_time_s", 0.0, 5.0, "s",
                  "time on target before a finger counts as settled (or blocked before it "
                  "counts as at its ceiling)"),
        ParamSpec("max_squeeze_advance_rad", 0.01, 3.0, "rad",
                  "ceiling on the goal advance beyond the contact angle"),
        ParamSpec("max_load", 0.05, 1.0, "fraction",
                  "servo load above which the goals no longer advance"),
        ParamSpec("slip_target_gain", 1.0, 2.0, "",
                  "factor on the force target at each re-squeeze after a slip"),
        ParamSpec("lost_force_n", 0.0, 5.0, "N",
                  "every finger below this force counts as the object gone"),
        ParamSpec("lost_time_s", 0.0, 5.0, "s", "how long the forces must stay gone"),
        ParamSpec("min_contact_fingers", 1, 3, "fingers",
                  "fingers that must touch for a grasp; fewer ends in empty", integer=True),
        ParamSpec("open_tolerance_rad", 0.001, 0.5, "rad",
                  "a finger this close to its open angle counts as open"),
        ParamSpec("limit_tolerance_rad", 0.001, 0.5, "rad",
                  "a finger this close to its closed angle counts at the closed limit"),
        ParamSpec("object_size_m", 0.0, 0.5, "m",
                  "size of the object to grasp, for palm_mode auto (0 = unknown)"),
        ParamSpec("auto_closed_max_size_m", 0.0, 0.5, "m",
                  "auto palm: objects up to this size use the closed palm"),
        ParamSpec("auto_half_max_size_m", 0.0, 0.5, "m",
                  "auto palm: objects up to this size use the half palm, larger ones open"),
        ParamSpec("palm_settle_s", 0.0, 10.0, "s", "time the palm needs to reach its mode"),
        ParamSpec("palm_still_s", 0.0, 5.0, "s", "after palm_settle_s, preshaping also waits "
                  "until palm/state has not moved for this long (0: time only)"),
        ParamSpec("palm_still_tolerance_m", 1e-5, 0.01, "m",
                  "a palm height change larger than this counts as moving"),
        ParamSpec("preshape_timeout_s", 0.1, 60.0, "s", "preshaping longer than this: fault"),
        ParamSpec("closing_timeout_s", 0.1, 120.0, "s", "closing longer than this: fault"),
        ParamSpec("squeeze_timeout_s", 0.1, 60.0, "s",
                  "squeezing longer than this: hold at the forces reached"),
        ParamSpec("hold_timeout_s", 0.0, 86400.0, "s",
                  "holding longer than this: release (0 = hold until told)"),
        ParamSpec("release_timeout_s", 0.1, 60.0, "s",
                  "releasing longer than this: idle even if not fully open"),
        ParamSpec("sensor_timeout_s", 0.005, 5.0, "s",
                  "fingertip sensor stream older than this: fault"),
        ParamSpec("sensor_pause_s", 0.0, 5.0, "s",
                  "fingertip sensor stream older than this: the closing ramps wait"),
        ParamSpec("link_timeout_s", 0.01, 10.0, "s",
                  "nothing at all from the driver for this long: fault"),
        ParamSpec("servo_timeout_s", 0.005, 5.0, "s",
                  "a finger servo silent longer than this: fault"),
        ParamSpec("error_mask", 0, 255, "bits",
                  "servo status bits that cause a fault (Feetech error byte)", integer=True),
    )
}

_VECTOR_FIELDS = ("open_angles_rad", "closed_angles_rad")


#: ROS parameter names of the grasp fields the README names; others keep their field
#: name (units in the descriptors).
ALIASES = {
    "target_force_n": "target_force",
    "contact_threshold_n": "contact_threshold",
    "closing_speed_rad_s": "close_speed",
    "object_size_m": "object_size",
    "preshape_timeout_s": "preshape_timeout",
    "closing_timeout_s": "closing_timeout",
    "squeeze_timeout_s": "squeeze_timeout",
    "hold_timeout_s": "hold_timeout",
    "release_timeout_s": "release_timeout",
    "sensor_timeout_s": "sensor_timeout",
    "servo_timeout_s": "servo_timeout",
}
#: GraspParams field of each aliased ROS parameter name.
FIELD_OF = {ros: field for field, ros in ALIASES.items()}


def _check_number(spec: ParamSpec, value: object, label: str) -> None:
    unit = f" {spec.unit}" if spec.unit else ""
    allowed = f"the allowed range [{spec.low:g}, {spec.high:g}]{unit}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise GraspParamsError(f"{label}={value!r} must be a number in {allowed}",
                               reasons.WRONG_TYPE)
    if spec.integer and not isinstance(value, int):
        raise GraspParamsError(f"{label}={value!r} must be an integer in {allowed}",
                               reasons.WRONG_TYPE)
    if not math.isfinite(value):
        raise GraspParamsError(f"{label}={value!r} is outside {allowed}", reasons.NOT_FINITE)
    if not spec.low <= value <= spec.high:
        raise GraspParamsError(f"{label}={value!r} is outside {allowed}", reasons.OUT_OF_RANGE)


@dataclass(frozen=True, slots=True)
class GraspParams:
    """Everything a grasp needs to know; see :data:`PARAM_SPECS` for ranges and meanings."""

    open_angles_rad: Vec3 = (0.0, 0.0, 0.0)
    closed_angles_rad: Vec3 = (2.6, 2.6, 2.6)
    target_force_n: float = 2.0
    max_force_n: float = 5.0
    contact_threshold_n: float = 0.3
    contact_samples: int = 3
    contact_time_s: float = 0.01
    contact_load_threshold: float = 0.4
    stall_time_s: float = 0.3
    stall_tolerance_rad: float = 0.01
    closing_speed_rad_s: float = 1.0
    touch_speed_rad_s: float = 0.15
    force_ramp_n_s: float = 8.0
    force_gain_per_s: float = 8.0
    contact_stiffness_n_per_rad: float = 40.0
    max_goal_rate_rad_s: float = 0.3
    max_goal_lead_rad: float = 0.03
    hold_tolerance_n: float = 0.08
    hold_band_n: float = 0.3
    settle_time_s: float = 0.1
    max_squeeze_advance_rad: float = 0.6
    max_load: float = 0.7
    slip_target_gain: float = 1.2
    lost_force_n: float = 0.1
    lost_time_s: float = 0.1
    min_contact_fingers: int = 2
    open_tolerance_rad: float = 0.05
    limit_tolerance_rad: float = 0.03
    palm_mode: str = "auto"
    object_size_m: float = 0.0
    auto_closed_max_size_m: float = 0.07
    auto_half_max_size_m: float = 0.14
    palm_settle_s: float = 0.5
    palm_still_s: float = 0.2
    palm_still_tolerance_m: float = 0.0005
    preshape_timeout_s: float = 3.0
    closing_timeout_s: float = 15.0
    squeeze_timeout_s: float = 3.0
    hold_timeout_s: float = 0.0
    release_timeout_s: float = 2.0
    sensor_timeout_s: float = 0.1
    sensor_pause_s: float = 0.03
    link_timeout_s: float = 0.5
    servo_timeout_s: float = 0.1
    error_mask: int = 0xFF

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise :class:`GraspParamsError` naming the field, the value and the allowed range."""
        for name, spec in PARAM_SPECS.items():
            value = getattr(self, name)
            if name in _VECTOR_FIELDS:
                if not isinstance(value, tuple) or len(value) != 3:
                    raise GraspParamsError(
                        f"{name}={value!r} must be three angles, one per finger",
                        reasons.WRONG_LENGTH if isinstance(value, tuple) else reasons.WRONG_TYPE)
                for i, v in enumerate(value):
                    _check_number(spec, v, f"{name}[{i}]")
            else:
                _check_number(spec, value, name)
        if self.palm_mode not in PALM_MODES:
            raise GraspParamsError(
                f"palm_mode={self.palm_mode!r} must be one of {', '.join(PALM_MODES)}",
                reasons.INVALID)
        for i, (o, c) in enumerate(zip(self.open_angles_rad, self.closed_angles_rad, strict=True)):
            if abs(c - o) < 0.1:
                raise GraspParamsError(
                    f"closed_angles_rad[{i}]={c!r} must be at least 0.1 rad away from "
                    f"open_angles_rad[{i}]={o!r}",
                    reasons.INVALID,
                )
        self._cross_checks()

    def _cross_checks(self) -> None:
        def need(ok: bool, message: str) -> None:
            if not ok:
                raise GraspParamsError(message, reasons.INVALID)  # they do not fit together

        need(
            self.contact_threshold_n < self.target_force_n,
            f"contact_threshold_n={self.contact_threshold_n!r} must be below "
            f"target_force_n={self.target_force_n!r}",
        )
        need(
            self.target_force_n <= self.max_force_n,
            f"max_force_n={self.max_force_n!r} must be at least "
            f"target_force_n={self.target_force_n!r}",
        )
        need(
            self.lost_force_n < self.contact_threshold_n,
            f"lost_force_n={self.lost_force_n!r} must be below "
            f"contact_threshold_n={self.contact_threshold_n!r}",
        )
        need(
            self.hold_tolerance_n < self.hold_band_n,
            f"hold_band_n={self.hold_band_n!r} must exceed "
            f"hold_tolerance_n={self.hold_tolerance_n!r} (the hysteresis)",
        )
        need(
            self.auto_closed_max_size_m <= self.auto_half_max_size_m,
            f"auto_half_max_size_m={self.auto_half_max_size_m!r} must be at least "
            f"auto_closed_max_size_m={self.auto_closed_max_size_m!r}",
        )
        need(
            self.palm_settle_s + self.palm_still_s < self.preshape_timeout_s,
            f"preshape_timeout_s={self.preshape_timeout_s!r} must exceed "
            f"palm_settle_s + palm_still_s = {self.palm_settle_s + self.palm_still_s!r}",
        )
        need(
            self.sensor_pause_s <= self.sensor_timeout_s,
            f"sensor_pause_s={self.sensor_pause_s!r} must not exceed "
            f"sensor_timeout_s={self.sensor_timeout_s!r}",
        )
        travel = max(self.travels_rad)
        needed = travel / self.closing_speed_rad_s + self.stall_time_s
        need(
            self.closing_timeout_s > needed,
            f"closing_timeout_s={self.closing_timeout_s!r} must exceed {needed:.3g} s, the time "
            f"the closing ramp needs for {travel:.3g} rad at "
            f"closing_speed_rad_s={self.closing_speed_rad_s!r} plus stall_time_s",
        )

    # -- derived ---------------------------------------------------------------------------
    @property
    def travels_rad(self) -> Vec3:
        """Distance from open to closed of each finger [rad] (always positive)."""
        o, c = self.open_angles_rad, self.closed_angles_rad
        return (abs(c[0] - o[0]), abs(c[1] - o[1]), abs(c[2] - o[2]))

    @property
    def closing_signs(self) -> tuple[int, int, int]:
        """+1 where closing increases the servo angle, -1 where it decreases it."""
        o, c = self.open_angles_rad, self.closed_angles_rad
        return tuple(1 if c[i] > o[i] else -1 for i in range(3))  # type: ignore[return-value]

    def resolved_palm_mode(self) -> str:
        """The palm mode to command: ``palm_mode``, or for ``auto`` one chosen by size.

        An unknown size (0) picks ``open``, the largest envelope.
        """
        if self.palm_mode != "auto":
            return self.palm_mode
        size = self.object_size_m
        if size <= 0.0:
            return "open"
        if size <= self.auto_closed_max_size_m:
            return "closed"
        if size <= self.auto_half_max_size_m:
            return "half"
        return "open"

    # -- construction helpers --------------------------------------------------------------
    def with_changes(self, **changes: Any) -> GraspParams:
        """A copy with ``changes`` applied (validated: raises :class:`GraspParamsError`)."""
        return replace(self, **_coerce(changes))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> GraspParams:
        """Build from ROS parameter values by name (lists become tuples; unknown names fail)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise GraspParamsError(f"unknown grasp parameter(s) {', '.join(unknown)}",
                                   reasons.UNKNOWN_NAME)
        return cls(**_coerce(dict(values)))

    @classmethod
    def from_ros_parameters(cls, values: Mapping[str, Any]) -> GraspParams:
        """Build from the grasp node's ROS parameter names (``target_force``, ...)."""
        return cls.from_mapping({FIELD_OF.get(k, k): v for k, v in values.items()})


def _coerce(values: dict[str, Any]) -> dict[str, Any]:
    out = dict(values)
    for name in _VECTOR_FIELDS:
        if name in out and isinstance(out[name], (list, tuple)):
            out[name] = tuple(out[name])
    for name, spec in PARAM_SPECS.items():
        # ROS hands a double parameter set from the shell as "2" an int: accept it as float.
        value = out.get(name)
        if not spec.integer and isinstance(value, int) and not isinstance(value, bool):
            out[name] = float(value)
    return out
