"""The seam between the driver and a controller in its process: plain data, no ROS (pure).

``hand_node`` runs the grasp controller (and the kinematics node) in the driver's process,
the way a ros2_control controller runs in the hardware's loop.  ros2_control's
``controller_interface`` gives a controller typed state and command interfaces and calls its
``update()`` from the hardware's loop; here the driver pushes each reading to the controller
as it is read (a contact must not wait for a loop period) and takes goals back:

- :meth:`HandController.on_sample` with every fingertip board sample, on the driver's sensor
  thread (a :class:`FingertipSample`);
- :meth:`HandController.on_cycle` after every bus cycle, on the driver's bus thread (a
  :class:`BusCycle`: each servo read in it, with its status error bits, and the palm height);
- :meth:`HandController.on_stop` on a hand-wide ``stop``, before the driver writes the hold,
  so no goal of the controller follows it;
- :meth:`ControllerHost.set_targets` takes :class:`ServoGoals` with the same checks and
  limits as a ``servo/targets`` message.

A controller receives readings only while it is active (``activate_controller``): an idle
grasp controller is deactivated and costs the driver nothing per sample.  Every record is
frozen and built fresh: a controller may keep it.  Stamps are the driver's ROS clock [s], as
in the header of the messages the same readings are published in.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True, slots=True)
class FingertipSample:
    """One board sample: the three calibrated fingertip forces."""

    stamp_s: float  # when the driver received it (the finger_N/force stamp)
    forces_n: tuple[float, ...]  # finger_1, finger_2, finger_3 [N]


@dataclass(frozen=True, slots=True)
class ServoReading:
    """One servo as read in a bus cycle."""

    name: str  # the servo's name (palm_1 .. finger_3), without the joint prefix
    position_rad: float
    effort_nm: float  # signed
    error_bits: int  # the status byte of its reply (0: no error)


@dataclass(frozen=True, slots=True)
class BusCycle:
    """One bus cycle: every servo that answered in it, and the palm it measured."""

    stamp_s: float  # when the cycle started reading (the joint_states stamp)
    servos: tuple[ServoReading, ...]  # only servos read in this cycle
    palm_height_m: float | None  # palm L3 from the measured palm servos; None: not measured


@dataclass(frozen=True, slots=True)
class ServoGoals:
    """Goal angles for some servos, by name."""

    names: tuple[str, ...]
    angles_rad: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.names) != len(self.angles_rad):
            raise ValueError(f"{len(self.names)} names but {len(self.angles_rad)} angles")

    @classmethod
    def of(cls, names: Sequence[str], angles_rad: Sequence[float]) -> ServoGoals:
        return cls(tuple(names), tuple(float(a) for a in angles_rad))


class HandController(Protocol):
    """What the driver calls on a controller in its process."""

    def on_sample(self, sample: FingertipSample) -> None:
        """A fingertip sample (sensor thread; while active)."""

    def on_cycle(self, cycle: BusCycle) -> None:
        """A bus cycle's readings (bus thread; while active)."""

    def on_stop(self) -> None:
        """A hand-wide stop, before the hold is written (whether active or not)."""

    def published_state(self) -> str:
        """The state it last published on grasp/state ('' if it publishes none).  Read by
        the driver's tare, which refuses while a grasp runs: in the same process it need
        not wait for the topic."""


class ControllerHost(Protocol):
    """What the driver offers a controller in its process."""

    @property
    def is_active(self) -> bool:
        """Goals can be written (the driver is configured and activated)."""

    def attach_controller(self, controller: HandController) -> None:
        """Call ``controller.on_stop`` on every hand-wide stop from now on."""

    def activate_controller(self, controller: HandController) -> None:
        """Hand ``controller`` every sample and cycle (a no-op if it is active already)."""

    def deactivate_controller(self, controller: HandController) -> None:
        """Stop handing it readings (a no-op if it is not active)."""

    def set_targets(self, goals: ServoGoals) -> None:
        """Apply goals now: refused with a log line and counted, as a servo/targets message
        would be, if wrong or not allowed."""
