"""One simulated hand for every fault scenario of this package (started once, ~10 s).

Package scope, not session: the stack must be gone before other test packages start their
own stacks in the same ROS domain and namespace (two drivers on one topic otherwise)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from .stackctl import FaultStack, sigterm_as_interrupt


@pytest.fixture(scope="package")
def fault_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FaultStack]:
    stack = FaultStack(tmp_path_factory.mktemp("faults"))
    with sigterm_as_interrupt():
        stack.start()
        try:
            yield stack
        finally:
            stack.stop()
