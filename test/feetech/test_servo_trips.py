"""The servo-trip names come from the control table, and the pure modules load without pyserial."""

from __future__ import annotations

import subprocess
import sys

from bricard_hand_driver import servo_trips
from bricard_hand_driver.feetech.control_table import ErrorBit, error_names


def test_every_status_bit_has_one_name_in_prose_and_in_diagnostics() -> None:
    for bit in ErrorBit:
        assert servo_trips.BIT_NAMES[int(bit)] == error_names(int(bit))[0].replace("_", " ")
    assert servo_trips.bit_names(0x2C) == "overheat, overcurrent, overload"
    assert servo_trips.bit_names(0x30) == "overload, bits 0x10"


def test_the_factory_unload_condition_is_overheat_overcurrent_and_overload() -> None:
    assert servo_trips.FACTORY_UNLOAD_CONDITION == 0x2C
    assert servo_trips.remedy(0x24) == "let it cool, free it, then call torque_enable"
    assert servo_trips.remedy(0x10) == "call torque_enable"


def test_the_grasp_controller_and_the_trip_names_load_without_pyserial() -> None:
    # sys.modules["serial"] = None makes "import serial" fail, as on a machine without it.
    code = ("import sys; sys.modules['serial'] = None; "
            "import bricard_hand_driver.grasp.machine, bricard_hand_driver.servo_trips, "
            "bricard_hand_driver.feetech.codec; "
            "from bricard_hand_driver.feetech import STS, ErrorBit; print('ok')")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"
