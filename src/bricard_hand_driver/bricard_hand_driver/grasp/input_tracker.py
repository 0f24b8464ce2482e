"""What the grasp controller knows of the driver's readings, turned into machine inputs (pure).

The driver's readings reach the grasp controller one message (or one in-process sample) at a
time, late and in any order between topics.  :class:`InputTracker` keeps the newest of each
and turns them into one :class:`~.machine.GraspInputs` per step:

- **Freshness.** A force or an angle counts as fresh for the first step after it arrived, so
  the machine's contact counts and force loop act once per reading.
- **Ages on the driver's clock.** Every reading carries the stamp of the bus cycle (or board
  sample) that produced it.  The sensor age is the stamp of the cycle *before* the newest one
  seen minus the stamp of the freshest fingertip reading: a late delivery, or a driver cycle
  that ran late, is not a stalled sensor, and the rest of the newest cycle may still be on its
  way.  The freshest of the three fingertips counts, because one topic can be delivered well
  behind another of the same board frame.
- **Responding servos.** A finger servo does not respond when the newest bus cycle left it
  out (the driver reports fresh readings only), or when the bus cycles have stopped for
  ``JOINTS_SLACK_S`` while the forces still come.
- **Touch.** :meth:`add_forces` says when a force crosses the contact threshold, so the
  caller steps the machine on that sample at once.
- **Forgetting.** :meth:`forget` drops the readings (a controller that stops taking readings
  while no grasp runs starts again from "never seen"); the servos' error bits stay unless
  their source reports them with every cycle.

No rclpy, no I/O, no clock reads: every time is an argument.  Not thread-safe: the node calls
it under its lock.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

from .machine import FingerInput, GraspInputs

#: A finger servo counts as not responding (and the machine's servo_timeout runs) when the
#: driver's newest joint_states leaves it out (the driver publishes fresh readings only), or
#: when joint_states has stopped altogether: no newer than this behind the fingertip forces,
#: on the driver's clock.  Generous, because on a loaded host one topic can be delivered
#: tens of milliseconds behind another; a single silent servo is caught by the first rule.
JOINTS_SLACK_S = 0.25

N_FINGERS = 3
N_PALM_SERVOS = 3


def age(reference: float, stamp: float) -> float:
    """How much older ``stamp`` is than the reference cycle (inf: never seen)."""
    if math.isinf(stamp) or math.isinf(reference):
        return math.inf
    return max(reference - stamp, 0.0)


class InputTracker:
    """The newest readings of the three fingers, the palm and the driver's clock."""

    def __init__(self) -> None:
        # The servos' status bytes come from a slower source (diagnostics) than the readings
        # and are not forgotten with them: a standing error must not wait for its next report.
        self.error_bits = [0] * N_FINGERS
        self.palm_error_bits = [0] * N_PALM_SERVOS
        self.forget()

    def forget(self, errors: bool = False) -> None:
        """Drop every reading: sensor ages and servo freshness start from "never seen".

        The error bits only with ``errors`` (a source that reports them with every cycle);
        from a slower one they stay until its next report.
        """
        if errors:
            self.error_bits = [0] * N_FINGERS
            self.palm_error_bits = [0] * N_PALM_SERVOS
        n = N_FINGERS
        self.force = [math.nan] * n
        self.force_new = [False] * n
        self.angle: list[float | None] = [None] * n
        self.load = [0.0] * n
        self.angle_new = [False] * n
        # Driver-clock stamps of the newest two bus cycles seen, of the newest joint reading
        # and of each finger's newest force; arrival is the caller's clock (the link timeout).
        self.cycle_newest = self.cycle_previous = -math.inf
        self.stamp_joints = -math.inf
        self.missing = [True] * n  # absent from the newest joint reading: did not answer
        self.stamp_force = [-math.inf] * n
        self.arrival = -math.inf
        self.palm_height: float | None = None

    # -- readings ------------------------------------------------------------------------------
    def _cycle(self, stamp: float) -> float:
        """Note a driver-clock stamp; keeps the newest two cycles seen."""
        if stamp > self.cycle_newest:
            self.cycle_previous, self.cycle_newest = self.cycle_newest, stamp
        return stamp

    def add_forces(self, forces: Iterable[tuple[int, float, float]], arrival: float,
                   threshold_n: float) -> bool:
        """Fingertip forces ``(finger, force [N], stamp [s])`` arrived at ``arrival``.

        Returns whether one of them crossed ``threshold_n`` upwards (or is the first reading
        of that finger and already over it): the step that stops a closing ramp is due.
        """
        touch = False
        self.arrival = arrival
        for finger, force, stamp in forces:
            previous = self.force[finger]
            touch |= force >= threshold_n > previous or (
                math.isnan(previous) and force >= threshold_n
            )
            self.force[finger] = force
            self._cycle(stamp)
            self.stamp_force[finger] = max(self.stamp_force[finger], stamp)
            self.force_new[finger] = True
        return touch

    @property
    def sample_complete(self) -> bool:
        """Every finger has a force that no step has seen yet."""
        return all(self.force_new)

    def add_joints(self, stamp: float, fingers: Mapping[int, tuple[float, float]],
                   arrival: float) -> bool:
        """One bus cycle's finger readings ``{finger: (angle [rad], load fraction)}``.

        The fingers left out did not answer in that cycle.  A cycle older than one already
        seen is ignored (returns False).
        """
        self._cycle(stamp)
        self.arrival = arrival
        if stamp < self.stamp_joints:
            return False
        self.stamp_joints = stamp
        self.missing = [True] * N_FINGERS
        for finger, (angle, load) in fingers.items():
            self.angle[finger] = angle
            self.load[finger] = load
            self.angle_new[finger] = True
            self.missing[finger] = False
        return True

    def set_palm_height(self, height_m: float) -> None:
        """The measured palm height (palm/state L3); a value that is not finite is unknown."""
        self.palm_height = height_m if math.isfinite(height_m) else None

    def set_error_bits(self, finger: int, bits: int) -> None:
        """A finger servo's status error byte."""
        self.error_bits[finger] = bits

    def set_palm_error_bits(self, servo: int, bits: int) -> None:
        """A palm servo's status error byte (``servo`` 0..2: palm_1..palm_3)."""
        self.palm_error_bits[servo] = bits

    # -- the step --------------------------------------------------------------------------
    def take_inputs(self, now: float) -> GraspInputs:
        """The machine's inputs for a step at ``now``; the readings stop counting as fresh."""
        reference = (self.cycle_previous if self.cycle_previous > -math.inf
                     else self.cycle_newest)
        joints_flowing = age(reference, self.stamp_joints) <= JOINTS_SLACK_S
        fingers = tuple(
            FingerInput(
                force_n=self.force[i],
                force_fresh=self.force_new[i],
                angle_rad=self.angle[i],
                load=self.load[i],
                responding=joints_flowing and not self.missing[i],
                error_bits=self.error_bits[i],
                angle_fresh=self.angle_new[i],
            )
            for i in range(N_FINGERS)
        )
        self.force_new = [False] * N_FINGERS
        self.angle_new = [False] * N_FINGERS
        return GraspInputs(
            fingers,  # type: ignore[arg-type]
            # the freshest fingertip: the three come from one board frame, so one topic
            # delivered late (seen: 80 ms behind another) is not a stalled board
            sensor_age_s=age(reference, max(self.stamp_force)),
            link_age_s=now - self.arrival,
            palm_height_m=self.palm_height,
            palm_error_bits=tuple(self.palm_error_bits),  # type: ignore[arg-type]
        )
