"""One simulated hand for every fault scenario of the session (started once, ~10 s)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from .stackctl import FaultStack


@pytest.fixture(scope="session")
def fault_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FaultStack]:
    stack = FaultStack(tmp_path_factory.mktemp("faults"))
    stack.start()
    try:
        yield stack
    finally:
        stack.stop()
