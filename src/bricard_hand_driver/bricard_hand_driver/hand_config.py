"""The hand's servos as the driver sees them: names, bus IDs and goal limits (pure).

The limits here are the last line of defence: a goal outside ``[min_angle, max_angle]`` is
refused, never clamped, so a wrong command shows up as an error instead of a quiet surprise.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

from bricard_hand_msgs_py import commands as reasons
from bricard_hand_msgs_py.commands import CommandRefusedError

from .feetech.units import STS_RESOLUTION, rad_to_ticks


class GoalRejectedError(CommandRefusedError):
    """A target that must not be written to the servos (with the reason it is counted
    under: ``out of range``, ``not finite``, ``unknown name``, ``link down``...)."""


@dataclass(frozen=True, slots=True)
class ServoSpec:
    """One servo: its public name, its bus ID and the goal range [rad] the driver allows."""

    name: str
    servo_id: int
    min_angle: float
    max_angle: float

    def __post_init__(self) -> None:
        if not 0 <= self.servo_id <= 253:
            raise ValueError(f"servo {self.name}: id {self.servo_id} outside 0..253")
        if not (math.isfinite(self.min_angle) and math.isfinite(self.max_angle)):
            raise ValueError(f"servo {self.name}: limits must be finite")
        if not self.min_angle < self.max_angle:
            raise ValueError(
                f"servo {self.name}: min_angle {self.min_angle} must be below max_angle "
                f"{self.max_angle}"
            )
        half_turn = math.pi
        if self.min_angle < -half_turn or self.max_angle > half_turn:
            raise ValueError(
                f"servo {self.name}: limits [{self.min_angle}, {self.max_angle}] rad exceed "
                f"one turn about the centre [-pi, pi]"
            )

    @property
    def min_ticks(self) -> int:
        return rad_to_ticks(self.min_angle)

    @property
    def max_ticks(self) -> int:
        return rad_to_ticks(self.max_angle)


@dataclass(frozen=True)
class HandConfig:
    """All servos of the hand, looked up by name or by ID."""

    servos: tuple[ServoSpec, ...]

    def __post_init__(self) -> None:
        names = [s.name for s in self.servos]
        ids = [s.servo_id for s in self.servos]
        if len(set(names)) != len(names):
            raise ValueError(f"servo names repeated: {names}")
        if len(set(ids)) != len(ids):
            raise ValueError(f"servo ids repeated: {ids}")

    @classmethod
    def from_lists(
        cls,
        names: Sequence[str],
        ids: Sequence[int],
        min_angles: Sequence[float],
        max_angles: Sequence[float],
    ) -> HandConfig:
        lengths = {len(names), len(ids), len(min_angles), len(max_angles)}
        if len(lengths) != 1:
            raise ValueError(
                f"servo lists differ in length: names {len(names)}, ids {len(ids)}, "
                f"min_angle {len(min_angles)}, max_angle {len(max_angles)}"
            )
        return cls(
            tuple(
                ServoSpec(n, int(i), float(lo), float(hi))
                for n, i, lo, hi in zip(names, ids, min_angles, max_angles, strict=True)
            )
        )

    @cached_property  # asked every bus cycle; the config never changes
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.servos)

    @cached_property
    def ids(self) -> tuple[int, ...]:
        return tuple(s.servo_id for s in self.servos)

    def by_name(self, name: str) -> ServoSpec:
        for s in self.servos:
            if s.name == name:
                return s
        raise KeyError(name)

    def goal_ticks(self, targets: Mapping[str, float]) -> dict[int, int]:
        """Goal angles [rad] by name -> goal ticks by ID; refuses the whole set on any error.

        All-or-nothing, so a palm command never moves one palm servo without the others.
        """
        problems: list[tuple[str, str]] = []  # (reason, text)
        goals: dict[int, int] = {}
        for name, angle in targets.items():
            try:
                spec = self.by_name(name)
            except KeyError:
                problems.append((reasons.UNKNOWN_NAME,
                                 f"unknown servo {name!r} (known: {', '.join(self.names)})"))
                continue
            if not math.isfinite(angle):
                problems.append((reasons.NOT_FINITE, f"{name}: goal {angle} is not finite"))
            elif not spec.min_angle <= angle <= spec.max_angle:
                problems.append((reasons.OUT_OF_RANGE,
                                 f"{name}: goal {angle:.4f} rad outside its limits "
                                 f"[{spec.min_angle:.4f}, {spec.max_angle:.4f}] rad"))
            else:
                # rounding is monotone, so a goal inside the limits stays inside in ticks
                goals[spec.servo_id] = rad_to_ticks(angle)
        if problems:
            raise GoalRejectedError("; ".join(text for _, text in problems), problems[0][0])
        return goals

    def within_limits(self, servo_id: int, ticks: int) -> bool:
        spec = next(s for s in self.servos if s.servo_id == servo_id)
        return spec.min_ticks <= ticks <= spec.max_ticks

    @staticmethod
    def resolution() -> int:
        return STS_RESOLUTION
