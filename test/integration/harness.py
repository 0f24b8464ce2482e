"""The integration tests' view of :mod:`bricard_hand_driver.stack`, rooted at this checkout."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("BRICARD_WS", str(Path(__file__).resolve().parents[2]))

from bricard_hand_driver.stack import (  # noqa: E402
    LAYOUTS,
    Process,
    ros_client_node,
    start_hand,
    start_node,
    start_sim,
    wait_for,
)

ros_test_node = ros_client_node

__all__ = ["LAYOUTS", "Process", "ros_test_node", "start_hand", "start_node", "start_sim",
           "wait_for"]
