"""Feetech STS/SCS serial-bus servos: pure codec and control tables, and a pyserial client.

The pyserial client (``FeetechBus``, ``BusSetupOperations``) is imported on first use, so
the pure modules (``feetech.control_table``, ``feetech.codec``) load without pyserial: the
grasp controller and the servo-trip names read the control table on machines that have no
serial port at all.
"""

from __future__ import annotations

import importlib
from typing import Any

from .control_table import (
    SCS,
    SCS_SERIES,
    STS,
    STS3215,
    STS_SERIES,
    ByteOrder,
    ErrorBit,
    Register,
    ServoModel,
    ServoSeries,
)

#: Names served by the pyserial side, and the module each comes from.
_LAZY = {
    "BusStats": ".bus", "FeetechBus": ".bus", "Miss": ".bus", "MissReason": ".bus",
    "ServoInfo": ".bus", "ServoState": ".bus",
    "BusSetupOperations": ".bus_setup", "Probe": ".bus_setup",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "SCS",
    "SCS_SERIES",
    "STS",
    "STS3215",
    "STS_SERIES",
    "BusSetupOperations",
    "BusStats",
    "ByteOrder",
    "ErrorBit",
    "FeetechBus",
    "Miss",
    "MissReason",
    "Probe",
    "Register",
    "ServoInfo",
    "ServoModel",
    "ServoSeries",
    "ServoState",
]
