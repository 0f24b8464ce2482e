"""The grasp before a mid-grasp fault is injected (``stack/faults/grasp.py``'s ``_grasp``): one
that ends in ``fault`` on its own is tried again and noted; any other end, or a fault every
time, is the grasp's failure, reported with its states."""

from __future__ import annotations

import time
from types import SimpleNamespace
from typing import Any

import pytest

from bricard_hand_driver.stack.faults import grasp as fault_grasp
from bricard_hand_driver.stack.faults.scenario import Outcome


class ScriptedStack:
    """Just what ``_grasp`` uses of a FaultStack: each grasp request ends in the next of
    ``ends``; a release goes idle."""

    grasp_srv, release_srv, grasp_stop_srv = "grasp", "release", "grasp_stop"

    def __init__(self, ends: list[str]) -> None:
        self.ends = list(ends)
        self.log: list[tuple[float, str]] = []
        self.grasps = 0
        self.grasp_states = SimpleNamespace(
            last=lambda: self.log[-1] if self.log else None,
            items=lambda since: [x for x in self.log if x[0] >= since])

    def control(self, cmd: str, **_args: Any) -> None:
        assert cmd == "object_place"

    def call(self, service: str, _request: Any) -> SimpleNamespace:
        now = time.monotonic()
        if service == self.grasp_srv:
            self.grasps += 1
            self.log += [(now, "preshaping"), (now + 1e-6, self.ends.pop(0))]
        else:
            self.log.append((now, "idle"))
        return SimpleNamespace(success=True, message="")


def test_a_grasp_that_faults_on_its_own_is_tried_again_and_noted() -> None:
    stack, out = ScriptedStack(["fault", "holding"]), Outcome("k", "f")
    t0 = fault_grasp._grasp(stack, out)  # type: ignore[arg-type]
    assert stack.grasps == 2 and t0 <= time.monotonic()
    assert len(out.notes) == 1 and "grasp 1 ended in fault before any fault" in out.notes[0]
    assert not out.failures


def test_a_fault_every_time_or_another_end_is_the_grasps_failure() -> None:
    stack = ScriptedStack(["fault"] * fault_grasp.PRE_FAULT_GRASPS)
    with pytest.raises(fault_grasp.GraspNotSteadyError, match="fault@"):
        fault_grasp._grasp(stack, Outcome("k", "f"))  # type: ignore[arg-type]
    assert stack.grasps == fault_grasp.PRE_FAULT_GRASPS
    stack = ScriptedStack(["empty", "holding"])
    with pytest.raises(fault_grasp.GraspNotSteadyError, match="empty@"):
        fault_grasp._grasp(stack, Outcome("k", "f"))  # type: ignore[arg-type]
    assert stack.grasps == 1  # not tried again: an empty grasp is the grasp's own quality
