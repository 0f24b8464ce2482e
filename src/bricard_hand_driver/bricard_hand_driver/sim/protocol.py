"""The paper's grasp test (section V) as the arm runs it: lift, hold, move along x, lower
(pure: the MuJoCo world runs it, and what it asks of a grip is computed without MuJoCo)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ProtocolSpec:
    """The paper's grasp test (section V): lift, hold, move along x, lower."""

    lift_m: float = 0.30
    hold_s: float = 3.0
    move_m: float = 0.20
    lift_s: float = 2.0  # each move is a minimum-jerk segment of this duration
    move_s: float = 1.5

    def __post_init__(self) -> None:
        for name in ("lift_m", "hold_s", "move_m", "lift_s", "move_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 10.0):
                raise ValueError(f"protocol {name}={v!r} must be a number in [0, 10]")
        if self.lift_s <= 0.0 or self.move_s <= 0.0:
            raise ValueError("protocol lift_s and move_s must be > 0")

    @property
    def peak_lift_accel_m_s2(self) -> float:
        """The lift's largest upward acceleration, which adds to gravity in what the grip's
        friction must carry: a minimum-jerk segment of length ``d`` over ``T`` peaks at
        ``10 / sqrt(3) * d / T^2``."""
        return 10.0 / math.sqrt(3.0) * self.lift_m / self.lift_s ** 2

    def segments(self) -> list[tuple[str, float, tuple[float, float, float]]]:
        """(phase, duration, displacement) in order."""
        return [
            ("lift", self.lift_s, (0.0, 0.0, self.lift_m)),
            ("hold", self.hold_s, (0.0, 0.0, 0.0)),
            ("move", self.move_s, (self.move_m, 0.0, 0.0)),
            ("lower", self.lift_s, (0.0, 0.0, -self.lift_m)),
        ]
