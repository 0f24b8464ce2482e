"""Palm transmission: L1 <-> the three palm servos' goal angles (pure, no I/O).

Model (as we read the paper's section V): each M joint slides radially on a low-friction
guide rail and is pulled by one cable wound on its servo's spool.  With an inextensible,
taut cable on a single-layer spool of radius ``r``, for servo ``i``::

    L1 = l1_at_zero + direction_i * r * (angle_i - zero_offset_i)
    angle_i = zero_offset_i + direction_i * (L1 - l1_at_zero) / r

Angles are radians from the servo's centre tick 2048 (the driver converts to ticks at
4096 ticks/rev), so a servo reaches [-pi, pi - pi/2048] (:data:`SERVO_ANGLE_RANGE`).
``zero_offset_i`` absorbs each servo's mounting and cable-length calibration;
``direction_i`` (+1/-1) says which way it winds.  Cable
stretch, backlash and spool layering are not modelled: the spread of the three L1 estimates
from measured angles is the health signal for them.

Construction checks that the configured L1 limits are reachable inside every servo's angle
limits and that every angle inside the limits maps into the open palm workspace, so neither
direction can produce a value the kinematics would refuse.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from .bricard import BricardPalm

__all__ = ["SERVO_ANGLE_RANGE", "PalmTransmission", "ServoCalibration"]

SERVO_ANGLE_RANGE = (-math.pi, math.pi * 2047.0 / 2048.0)
"""What ticks 0..4095 reach around the centre tick 2048 [rad] (2 pi / 4096 per tick)."""

_TRANSMISSION_KEYS = ("link_length", "spool_radius", "l1_at_zero", "l1_min", "l1_max", "servos")
_SERVO_KEYS = ("zero_offset", "direction", "min_angle", "max_angle")


def _real(value: object, what: str) -> float:
    """``value`` as a finite float, or ValueError naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{what} must be a finite number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{what} must be a finite number, got {v!r}")
    return v


@dataclass(frozen=True, slots=True)
class ServoCalibration:
    """One palm servo: where its zero is, which way it winds, and how far it may turn."""

    name: str
    zero_offset: float
    direction: int
    min_angle: float
    max_angle: float

    def __post_init__(self) -> None:
        where = f"palm servo {self.name!r}"
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"palm servo name must be a non-empty string, got {self.name!r}")
        for attr in ("zero_offset", "min_angle", "max_angle"):
            object.__setattr__(self, attr, _real(getattr(self, attr), f"{where}: {attr} [rad]"))
        d = self.direction
        if isinstance(d, bool) or not isinstance(d, numbers.Real) or d not in (1, -1):
            raise ValueError(f"{where}: direction must be +1 or -1, got {d!r}")
        object.__setattr__(self, "direction", int(d))
        lo, hi = SERVO_ANGLE_RANGE
        if not lo <= self.min_angle < self.max_angle <= hi:
            raise ValueError(
                f"{where}: need {lo:.6f} <= min_angle < max_angle <= {hi:.6f} rad (one turn "
                f"around the centre tick), got min_angle={self.min_angle!r}, "
                f"max_angle={self.max_angle!r}"
            )

    def to_dict(self) -> dict[str, float | int]:
        """The servo's entries as written under ``palm.servos.<name>``."""
        return {
            "zero_offset": self.zero_offset,
            "direction": self.direction,
            "min_angle": self.min_angle,
            "max_angle": self.max_angle,
        }


@dataclass(frozen=True, slots=True)
class PalmTransmission:
    """Cable-and-spool mapping between the palm input L1 [m] and three servo angles [rad]."""

    link_length: float
    spool_radius: float
    l1_at_zero: float
    l1_min: float
    l1_max: float
    servos: tuple[ServoCalibration, ...]
    _palm: BricardPalm = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for attr in ("link_length", "spool_radius", "l1_at_zero", "l1_min", "l1_max"):
            object.__setattr__(self, attr, _real(getattr(self, attr), f"palm.{attr} [m]"))
        if self.spool_radius <= 0.0:
            raise ValueError(f"palm.spool_radius must be positive, got {self.spool_radius!r} m")
        palm = BricardPalm(self.link_length)  # validates link_length
        object.__setattr__(self, "_palm", palm)
        lo, hi = palm.l1_range
        if not lo < self.l1_min < self.l1_max < hi:
            raise ValueError(
                f"palm L1 limits must satisfy {lo} < l1_min < l1_max < {hi} m (inside the open "
                f"workspace of a palm with L = {self.link_length} m), got l1_min="
                f"{self.l1_min!r}, l1_max={self.l1_max!r}"
            )
        servos = tuple(self.servos)
        if len(servos) != 3 or not all(isinstance(s, ServoCalibration) for s in servos):
            raise ValueError(f"palm needs exactly 3 ServoCalibration entries, got {servos!r}")
        names = [s.name for s in servos]
        if len(set(names)) != 3:
            raise ValueError(f"palm servo names must be distinct, got {names}")
        object.__setattr__(self, "servos", servos)
        for s in servos:
            for l1 in (self.l1_min, self.l1_max):
                a = self._angle(s, l1)
                if not s.min_angle <= a <= s.max_angle:
                    raise ValueError(
                        f"palm servo {s.name!r}: L1 = {l1} m needs angle {a:.6f} rad, outside "
                        f"its limits [{s.min_angle}, {s.max_angle}] rad; widen the limits, "
                        f"or change spool_radius, l1_at_zero or zero_offset"
                    )
            for a in (s.min_angle, s.max_angle):
                l1 = self._l1(s, a)
                if not lo < l1 < hi:
                    raise ValueError(
                        f"palm servo {s.name!r}: angle limit {a} rad maps to L1 = {l1:.6f} m, "
                        f"outside the palm workspace ({lo}, {hi}) m; narrow the angle limits"
                    )

    # --- construction from parameters ---------------------------------------------------------

    @classmethod
    def from_dict(cls, config: Mapping[str, Any]) -> PalmTransmission:
        """Build from the mapping under ``palm:`` in ``config/palm.yaml`` (a plain dict).

        Accepts nested mappings (``{"servos": {"palm_1": {...}}}``), ROS-style dotted keys
        (``{"servos.palm_1.zero_offset": 0.0}``, as from ``get_parameters_by_prefix``) or the
        whole file (``{"palm": {...}}``).  Unknown and missing keys are errors, so a typo in a
        parameter file cannot pass silently.  Servo order is the mapping's order.
        """
        if not isinstance(config, Mapping):
            raise ValueError(f"palm config must be a mapping, got {type(config).__name__}")
        tree = _nest(config)
        if set(tree) == {"palm"} and isinstance(tree["palm"], Mapping):
            tree = dict(tree["palm"])
        _check_keys(tree, _TRANSMISSION_KEYS, "palm")
        servos_cfg = tree["servos"]
        if not isinstance(servos_cfg, Mapping) or len(servos_cfg) != 3:
            raise ValueError(
                "palm.servos must map exactly 3 servo names to their calibration, got "
                f"{servos_cfg!r}"
            )
        servos = []
        for name, cfg in servos_cfg.items():
            if not isinstance(cfg, Mapping):
                raise ValueError(f"palm.servos.{name} must be a mapping, got {cfg!r}")
            _check_keys(cfg, _SERVO_KEYS, f"palm.servos.{name}")
            servos.append(ServoCalibration(name=str(name), **{k: cfg[k] for k in _SERVO_KEYS}))
        return cls(
            link_length=tree["link_length"],
            spool_radius=tree["spool_radius"],
            l1_at_zero=tree["l1_at_zero"],
            l1_min=tree["l1_min"],
            l1_max=tree["l1_max"],
            servos=tuple(servos),
        )

    def to_dict(self) -> dict[str, Any]:
        """The nested mapping :meth:`from_dict` reads (without the ``palm:`` wrapper)."""
        return {
            "link_length": self.link_length,
            "spool_radius": self.spool_radius,
            "l1_at_zero": self.l1_at_zero,
            "l1_min": self.l1_min,
            "l1_max": self.l1_max,
            "servos": {s.name: s.to_dict() for s in self.servos},
        }

    # --- queries ------------------------------------------------------------------------------

    @property
    def palm(self) -> BricardPalm:
        """The linkage this transmission drives (same link length)."""
        return self._palm

    @property
    def l1_limits(self) -> tuple[float, float]:
        """Closed interval [l1_min, l1_max] [m] of L1 the servos may be commanded to."""
        return (self.l1_min, self.l1_max)

    @property
    def servo_names(self) -> tuple[str, ...]:
        """Servo names, in the order of every angle tuple here."""
        return tuple(s.name for s in self.servos)

    # --- the mapping --------------------------------------------------------------------------

    def _angle(self, s: ServoCalibration, l1: float) -> float:
        return s.zero_offset + s.direction * (l1 - self.l1_at_zero) / self.spool_radius

    def _l1(self, s: ServoCalibration, angle: float) -> float:
        return self.l1_at_zero + s.direction * self.spool_radius * (angle - s.zero_offset)

    def servo_angles_from_l1(self, l1: float) -> tuple[float, float, float]:
        """Goal angles [rad] of the three servos (order :attr:`servo_names`) for ``l1`` [m]."""
        if isinstance(l1, bool) or not isinstance(l1, numbers.Real):
            raise ValueError(
                f"l1 must be a number in [{self.l1_min}, {self.l1_max}] m, got "
                f"{type(l1).__name__} {l1!r}"
            )
        v = float(l1)
        if not self.l1_min <= v <= self.l1_max:  # also refuses NaN
            raise ValueError(
                f"l1 = {v!r} m is outside the palm transmission limits [{self.l1_min}, "
                f"{self.l1_max}] m"
            )
        a, b, c = (self._angle(s, v) for s in self.servos)
        return (a, b, c)

    def l1_from_servo_angles(
        self, angles: Sequence[float] | Mapping[str, float]
    ) -> tuple[float, float]:
        """(L1 estimate = mean of the three, spread = max - min) [m] from measured angles.

        ``angles`` is a sequence in :attr:`servo_names` order or a mapping by servo name.
        Each angle must be finite and inside its servo's limits; the estimate then always
        lies in the open palm workspace.
        """
        if isinstance(angles, Mapping):
            missing = [n for n in self.servo_names if n not in angles]
            if missing:
                raise ValueError(f"servo angles missing for {missing}; got {sorted(angles)}")
            values = [angles[n] for n in self.servo_names]
        elif isinstance(angles, (str, bytes)) or not isinstance(angles, Sequence):
            raise ValueError(
                f"servo angles must be a sequence of 3 numbers or a mapping by servo name, "
                f"got {type(angles).__name__} {angles!r}"
            )
        else:
            values = list(angles)
        if len(values) != 3:
            raise ValueError(f"expected 3 palm servo angles, got {len(values)}: {values!r}")
        l1s = []
        for s, raw in zip(self.servos, values, strict=True):
            a = _real(raw, f"angle of palm servo {s.name!r} [rad]")
            if not s.min_angle <= a <= s.max_angle:
                raise ValueError(
                    f"palm servo {s.name!r} angle {a!r} rad is outside its limits "
                    f"[{s.min_angle}, {s.max_angle}] rad"
                )
            l1s.append(self._l1(s, a))
        return (math.fsum(l1s) / 3.0, max(l1s) - min(l1s))


def _nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Expand ROS-style dotted keys into nested dicts (nested input passes through)."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        if not isinstance(key, str):
            raise ValueError(f"palm config keys must be strings, got {key!r}")
        node = out
        *parents, leaf = key.split(".")
        for part in parents:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ValueError(f"palm config key {key!r} conflicts with a value at {part!r}")
            node = child
        if isinstance(value, Mapping):
            existing = node.setdefault(leaf, {})
            if not isinstance(existing, dict):
                raise ValueError(f"palm config key {key!r} is both a value and a mapping")
            existing.update(_nest(value))
        else:
            if leaf in node:
                raise ValueError(f"palm config key {key!r} is given twice")
            node[leaf] = value
    return out


def _check_keys(cfg: Mapping[str, Any], expected: Sequence[str], where: str) -> None:
    """Exactly ``expected`` keys, or one error listing what is missing and what is unknown."""
    missing = [k for k in expected if k not in cfg]
    unknown = sorted(str(k) for k in cfg if k not in expected)
    if missing or unknown:
        parts = []
        if missing:
            parts.append(f"missing {', '.join(f'{where}.{k}' for k in missing)}")
        if unknown:
            parts.append(f"unknown {', '.join(f'{where}.{k}' for k in unknown)}")
        raise ValueError(f"palm config: {'; '.join(parts)} (expected keys: {', '.join(expected)})")
