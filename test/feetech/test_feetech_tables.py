"""Control tables are consistent data; units convert as documented."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bricard_hand_driver.feetech import units
from bricard_hand_driver.feetech.control_table import (
    BAUD_CODES,
    MODELS,
    SCS_TABLE,
    STS,
    STS_TABLE,
    Access,
    Area,
    ControlTable,
    ErrorBit,
    baud_code,
    error_names,
)


@pytest.mark.parametrize("table", [STS_TABLE, SCS_TABLE], ids=lambda t: t.series)
def test_no_overlaps_or_duplicates(table: ControlTable) -> None:
    names = [r.name for r in table]
    assert len(names) == len(set(names))
    regs = sorted(table, key=lambda r: r.address)
    for before, after in zip(regs, regs[1:], strict=False):
        assert before.end <= after.address, f"{before.name} overlaps {after.name}"
    for reg in table:
        lo, hi = reg.value_range
        assert lo <= hi
        if reg.default is not None:
            assert lo <= reg.default <= hi, reg.name


def test_sts_addresses_from_the_wiki() -> None:
    assert (STS.GOAL_POSITION.address, STS.GOAL_POSITION.sign_bit) == (42, 15)
    assert (STS.PRESENT_LOAD.address, STS.PRESENT_LOAD.sign_bit) == (60, 10)
    assert (STS.POSITION_OFFSET.address, STS.POSITION_OFFSET.sign_bit) == (31, 11)
    assert (STS.LOCK.address, STS.TORQUE_ENABLE.address, STS.BYTE_ORDER.address) == (55, 40, 2)
    assert STS.PRESENT_POSITION.address == 56 and STS.PRESENT_TEMPERATURE.end == 64
    assert STS.ID.area is Area.EEPROM and STS.ID.access is Access.READ_WRITE
    assert STS_TABLE.covering(43) is STS.GOAL_POSITION
    assert STS_TABLE.covering(50) is None
    assert STS_TABLE.by_name("goal_speed") is STS.GOAL_SPEED
    assert MODELS[777].name == "STS3215"


def test_error_bits_follow_the_wiki_not_feetech_cli() -> None:
    assert ErrorBit.OVERLOAD == 0x20 and ErrorBit.OVERCURRENT == 0x08
    assert error_names(0x21) == ("input_voltage", "overload")
    assert error_names(0x10) == ("bit4",)


def test_baud_codes_are_the_primary_source() -> None:
    assert BAUD_CODES[5] == 76_800 and BAUD_CODES[7] == 38_400
    assert baud_code(1_000_000) == 0
    with pytest.raises(ValueError, match="19200"):
        baud_code(19_200)


def test_units() -> None:
    assert units.ticks_to_rad(2048) == 0.0
    assert units.ticks_to_rad(3072) == pytest.approx(math.pi / 2)
    assert units.ticks_to_rad(0) == pytest.approx(-math.pi)
    assert units.load_to_fraction(-500) == -0.5
    assert units.voltage_to_volts(74) == pytest.approx(7.4)
    assert units.speed_to_rad_s(4096) == pytest.approx(2 * math.pi)


@given(st.integers(-32767, 32767))
def test_ticks_round_trip(ticks: int) -> None:
    assert units.rad_to_ticks(units.ticks_to_rad(ticks)) == ticks
