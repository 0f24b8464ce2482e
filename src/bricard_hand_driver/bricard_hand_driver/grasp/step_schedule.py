"""When the grasp controller steps, and which finger goals a step sends (pure, no clock).

The grasp node and the lockstep (``sim/lockstep.py``, the controller beside the MuJoCo world
on simulated time) both follow these rules, so that what the lockstep measures is what the
node does:

- a complete fingertip sample steps the controller at most once per ``sample_interval``; a
  force that crosses the contact threshold steps it at once (that step stops the closing
  ramp); either only in an active state (idle, empty, lost and fault step on the timer);
- the timer steps it when nothing has for a ``timer_period``;
- a step sends a finger's goal only when its servo step differs from the last one sent, and
  every goal after a change of state.

Times and intervals are in one unit of the caller's: the node's monotonic seconds, the
lockstep's whole ticks (exact, where seconds summed in floats would round).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from .machine import ACTIVE_STATES

#: The grasp node's step rates [Hz], its parameters' defaults: on fingertip samples at most
#: (``sample_step_rate``), and on its timer without samples (``step_rate``).
SAMPLE_STEP_RATE_HZ = 200.0
STEP_RATE_HZ = 100.0


class StepSchedule:
    """The stepping rules of one grasp controller (see the module)."""

    def __init__(self, sample_interval: float, timer_period: float,
                 quantize: Callable[[float], int], fingers: int = 3) -> None:
        self.sample_interval = sample_interval
        self.timer_period = timer_period
        self._quantize = quantize  # a goal [rad] to the servo step it writes
        self._fingers = fingers
        self._state: str | None = None  # the state of the last step
        self.forget()

    def forget(self) -> None:
        """Forget the last step and the goals sent: the next sample steps, every goal goes."""
        self.last_step = -math.inf
        self._sent: list[int | None] = [None] * self._fingers

    def sample_steps(self, now: float, *, complete: bool, touch: bool, state: str) -> bool:
        """Whether a fingertip sample taken at ``now`` steps the controller: ``complete``,
        it has every finger's force; ``touch``, a force crossed the contact threshold."""
        due = complete and now - self.last_step >= self.sample_interval
        return (due or touch) and state in ACTIVE_STATES

    def timer_steps(self, now: float) -> bool:
        """Whether the timer steps the controller at ``now``."""
        return now - self.last_step >= self.timer_period

    def stepped(self, now: float, state: str,
                finger_goals: Sequence[float | None]) -> list[tuple[int, float]]:
        """Record a step at ``now`` that left the controller in ``state``; returns the finger
        goals it sends, ``(finger index, goal [rad])``."""
        self.last_step = now
        if state != self._state:
            self._state = state
            self._sent = [None] * self._fingers  # a new state: every goal goes out
        sends = []
        for i, goal in enumerate(finger_goals):
            if goal is None or not math.isfinite(goal):
                continue
            step = self._quantize(goal)
            if step != self._sent[i]:
                self._sent[i] = step
                sends.append((i, goal))
        return sends
