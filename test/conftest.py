"""Shared pytest setup: an isolated ROS 2 domain per test run, and the --run-slow flag."""

from __future__ import annotations

import os

import pytest

from bricard_hand_driver.stack import isolate_ros_domain

# One DDS domain per run, held by no other run, local traffic only, so parallel runs on a
# shared machine do not meet.
isolate_ros_domain()
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
# No Fast DDS shared memory: segments left by killed nodes break later discovery (stack.py).
os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--run-slow", action="store_true", help="also run long soak tests")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--run-slow"):
        return
    skip = pytest.mark.skip(reason="soak test: run with --run-slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
