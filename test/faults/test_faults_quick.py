"""The quick fault subset (part of ``make test``): every scenario with short durations.

Each scenario runs against the whole stack (hardware_sim, driver, kinematics and, once
installed, grasp_controller) on both layouts (the ``fault_stack`` fixture's parameter:
``separate``, three processes, then ``composed``, hand_node); on composed the scenarios that
kill one node alone are skipped with the reason.  See ``docs/faults.md`` for what each must
show.
"""

from __future__ import annotations

import pytest

from .scenarios import QUICK, SCENARIOS, Scenario, run_scenario, selected
from .stackctl import ROOT, FaultStack


def test_docs_describe_every_scenario() -> None:
    """docs/faults.md lists every scenario by its key (bench/faults.py --docs prints the rows)."""
    text = (ROOT / "docs" / "faults.md").read_text()
    missing = [s.key for s in SCENARIOS if f"`{s.key}`" not in text]
    assert not missing, f"docs/faults.md does not describe {missing}"


@pytest.mark.parametrize("scenario", selected(quick=True), ids=lambda s: s.key)
def test_fault_is_survived(fault_stack: FaultStack, scenario: Scenario) -> None:
    out = run_scenario(fault_stack, scenario, QUICK)
    if out.skipped:
        pytest.skip(out.skipped)
    assert out.survived, out.report()


def test_no_goal_outside_the_configured_limits_ever(fault_stack: FaultStack) -> None:
    """Over the whole session, the simulator saw no goal outside the configured limits."""
    violations = fault_stack.violations()
    assert violations["count"] == 0, violations["recent"]
    assert violations["goals_total"] > 0
