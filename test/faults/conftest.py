"""One simulated hand for every fault scenario of the session (started once, ~10 s)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from .stackctl import FaultStack, sigterm_as_interrupt


@pytest.fixture(scope="session")
def fault_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FaultStack]:
    stack = FaultStack(tmp_path_factory.mktemp("faults"))
    with sigterm_as_interrupt():
        stack.start()
        try:
            yield stack
        finally:
            stack.stop()
