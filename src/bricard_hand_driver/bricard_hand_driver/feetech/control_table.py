"""Feetech control tables as typed data: one frozen record per register, one per series/model.

Sources: the Feetech wiki memory tables (``memory-sts.md``, ``memory-scscl.md``) and the
official SDKs (``FTServo_Python``, ``FTServo_Linux``), checked against LeRobot's Feetech
tables.  Register names are
constants (``STS.GOAL_POSITION``), never bare strings, so a typo fails at import time.  A test
asserts that no two registers of a table overlap and that no name repeats.

Nothing here does I/O; :mod:`.codec` turns values into bytes using these records.
"""

from __future__ import annotations

import enum
from collections.abc import Iterator
from dataclasses import dataclass, field


class Access(enum.Enum):
    """Who may write a register."""

    READ = "r"
    READ_WRITE = "rw"


class Area(enum.Enum):
    """Where a register lives: EEPROM survives power-off only while unlocked (addr 55 = 0)."""

    EEPROM = "eeprom"
    SRAM = "sram"
    FACTORY = "factory"  # read-only factory parameters (STS 80-86)


class ByteOrder(enum.Enum):
    """Byte order of multi-byte values; reported by the servo at address 2 ("END")."""

    LITTLE = 0  # STS / SMS / HLS
    BIG = 1  # SCS / SCSCL


@dataclass(frozen=True, slots=True)
class Register:
    """One field of a servo's memory.

    ``sign_bit`` is the bit that carries the direction of a sign-magnitude value (Feetech does
    not use two's complement); ``None`` means unsigned.  ``minimum``/``maximum`` default to
    what the field's encoding can hold.
    """

    name: str
    address: int
    size: int
    access: Access
    area: Area
    sign_bit: int | None = None
    unit: str = ""
    minimum: int | None = None
    maximum: int | None = None
    default: int | None = None
    confirmed: bool = True  # False: sources disagree, check on the bench (see docs/feetech.md)

    def __post_init__(self) -> None:
        if self.size not in (1, 2):
            raise ValueError(f"{self.name}: size must be 1 or 2 bytes, got {self.size}")
        if self.sign_bit is not None and not 0 < self.sign_bit < 8 * self.size:
            raise ValueError(f"{self.name}: sign bit {self.sign_bit} outside a "
                             f"{self.size}-byte field")

    @property
    def end(self) -> int:
        """First address after this register."""
        return self.address + self.size

    @property
    def value_range(self) -> tuple[int, int]:
        """Smallest and largest value that may be written (or read back) for this field."""
        if self.sign_bit is None:
            lo, hi = 0, (1 << (8 * self.size)) - 1
        else:
            hi = (1 << self.sign_bit) - 1
            lo = -hi
        return (lo if self.minimum is None else self.minimum,
                hi if self.maximum is None else self.maximum)

    @property
    def writable(self) -> bool:
        return self.access is Access.READ_WRITE


@dataclass(frozen=True, slots=True)
class ControlTable:
    """All registers of one servo series, looked up by name or address."""

    series: str
    registers: tuple[Register, ...]
    _by_name: dict[str, Register] = field(init=False, repr=False, compare=False)
    _by_address: dict[int, Register] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_by_name", {r.name: r for r in self.registers})
        object.__setattr__(self, "_by_address", {r.address: r for r in self.registers})

    def __iter__(self) -> Iterator[Register]:
        return iter(self.registers)

    def __len__(self) -> int:
        return len(self.registers)

    def by_name(self, name: str) -> Register:
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"{self.series} has no register {name!r}") from None

    def at(self, address: int) -> Register | None:
        """The register that starts at ``address``, if any."""
        return self._by_address.get(address)

    def covering(self, address: int) -> Register | None:
        """The register that contains ``address`` (also its high byte)."""
        reg = self._by_address.get(address)
        if reg is None:
            reg = self._by_address.get(address - 1)
            if reg is not None and reg.size < 2:
                reg = None
        return reg


def _table(series: str, namespace: type) -> ControlTable:
    regs = tuple(v for v in vars(namespace).values() if isinstance(v, Register))
    return ControlTable(series, tuple(sorted(regs, key=lambda r: r.address)))


_R, _RW = Access.READ, Access.READ_WRITE
_E, _S, _F = Area.EEPROM, Area.SRAM, Area.FACTORY


class STS:
    """STS/SMS half-duplex TTL series (STS3215 ...), little-endian (WIKI memory-sts)."""

    FIRMWARE_MAJOR = Register("firmware_major", 0, 1, _R, _E)
    FIRMWARE_MINOR = Register("firmware_minor", 1, 1, _R, _E)
    BYTE_ORDER = Register("byte_order", 2, 1, _R, _E, minimum=0, maximum=1, default=0)
    MODEL_NUMBER = Register("model_number", 3, 2, _R, _E)
    ID = Register("id", 5, 1, _RW, _E, minimum=0, maximum=253, default=1)
    BAUD_RATE = Register("baud_rate", 6, 1, _RW, _E, minimum=0, maximum=7, default=0)
    # Reserved on STS per the wiki, return delay on SMS; LeRobot writes it on STS3215.
    RETURN_DELAY = Register("return_delay", 7, 1, _RW, _E, unit="2us", maximum=254, default=0,
                            confirmed=False)
    RESPONSE_STATUS_LEVEL = Register("response_status_level", 8, 1, _RW, _E, maximum=1, default=1)
    MIN_ANGLE_LIMIT = Register("min_angle_limit", 9, 2, _RW, _E, unit="step", maximum=4094,
                               default=0)
    MAX_ANGLE_LIMIT = Register("max_angle_limit", 11, 2, _RW, _E, unit="step", maximum=4095,
                               default=4095)
    MAX_TEMPERATURE = Register("max_temperature", 13, 1, _RW, _E, unit="degC", maximum=100,
                               default=70)
    MAX_VOLTAGE = Register("max_voltage", 14, 1, _RW, _E, unit="0.1V", default=80)
    MIN_VOLTAGE = Register("min_voltage", 15, 1, _RW, _E, unit="0.1V", default=40)
    MAX_TORQUE = Register("max_torque", 16, 2, _RW, _E, unit="0.1%", maximum=1000, default=1000)
    PHASE = Register("phase", 18, 1, _RW, _E, unit="bits", default=0)
    UNLOAD_CONDITION = Register("unload_condition", 19, 1, _RW, _E, unit="error bits",
                                default=0x2C, confirmed=False)
    LED_ALARM_CONDITION = Register("led_alarm_condition", 20, 1, _RW, _E, unit="error bits",
                                   default=0x2F, confirmed=False)
    POSITION_P = Register("position_p", 21, 1, _RW, _E, default=32)
    POSITION_D = Register("position_d", 22, 1, _RW, _E, default=32)
    POSITION_I = Register("position_i", 23, 1, _RW, _E, default=0)
    MIN_STARTUP_TORQUE = Register("min_startup_torque", 24, 1, _RW, _E, unit="0.1%", default=16,
                                  confirmed=False)
    INTEGRAL_LIMIT = Register("integral_limit", 25, 1, _RW, _E, default=0, confirmed=False)
    CW_DEAD_BAND = Register("cw_dead_band", 26, 1, _RW, _E, unit="step", maximum=16, default=1)
    CCW_DEAD_BAND = Register("ccw_dead_band", 27, 1, _RW, _E, unit="step", maximum=16, default=1)
    PROTECTION_CURRENT = Register("protection_current", 28, 2, _RW, _E, unit="6.5mA",
                                  maximum=511, default=511)
    ANGULAR_RESOLUTION = Register("angular_resolution", 30, 1, _RW, _E, minimum=1, maximum=128,
                                  default=1)
    POSITION_OFFSET = Register("position_offset", 31, 2, _RW, _E, sign_bit=11, unit="step",
                               default=0)
    OPERATING_MODE = Register("operating_mode", 33, 1, _RW, _E, maximum=3, default=0)
    HOLDING_TORQUE = Register("holding_torque", 34, 1, _RW, _E, unit="%", maximum=100, default=20)
    PROTECTION_TIME = Register("protection_time", 35, 1, _RW, _E, unit="10ms", default=200)
    OVERLOAD_TORQUE = Register("overload_torque", 36, 1, _RW, _E, unit="%", maximum=100,
                               default=80)
    SPEED_P = Register("speed_p", 37, 1, _RW, _E, default=10)
    OVERCURRENT_PROTECTION_TIME = Register("overcurrent_protection_time", 38, 1, _RW, _E,
                                           unit="10ms", default=200)
    SPEED_I = Register("speed_i", 39, 1, _RW, _E, default=10)
    TORQUE_ENABLE = Register("torque_enable", 40, 1, _RW, _S, default=0)
    ACCELERATION = Register("acceleration", 41, 1, _RW, _S, unit="100step/s^2", maximum=254,
                            default=0)
    GOAL_POSITION = Register("goal_position", 42, 2, _RW, _S, sign_bit=15, unit="step", default=0)
    GOAL_PWM = Register("goal_pwm", 44, 2, _RW, _S, sign_bit=10, unit="0.1%", minimum=-1000,
                        maximum=1000, default=1000)
    GOAL_SPEED = Register("goal_speed", 46, 2, _RW, _S, sign_bit=15, unit="step/s", default=0,
                          confirmed=False)
    TORQUE_LIMIT = Register("torque_limit", 48, 2, _RW, _S, unit="0.1%", maximum=1000,
                            default=1000)
    LOCK = Register("lock", 55, 1, _RW, _S, maximum=1, default=1)
    PRESENT_POSITION = Register("present_position", 56, 2, _R, _S, sign_bit=15, unit="step")
    PRESENT_SPEED = Register("present_speed", 58, 2, _R, _S, sign_bit=15, unit="step/s")
    PRESENT_LOAD = Register("present_load", 60, 2, _R, _S, sign_bit=10, unit="0.1%")
    PRESENT_VOLTAGE = Register("present_voltage", 62, 1, _R, _S, unit="0.1V")
    PRESENT_TEMPERATURE = Register("present_temperature", 63, 1, _R, _S, unit="degC")
    ASYNC_WRITE_FLAG = Register("async_write_flag", 64, 1, _R, _S)
    STATUS = Register("status", 65, 1, _R, _S, unit="error bits")
    MOVING = Register("moving", 66, 1, _R, _S)
    CURRENT_GOAL_POSITION = Register("current_goal_position", 67, 2, _R, _S, sign_bit=15,
                                     unit="step", confirmed=False)
    PRESENT_CURRENT = Register("present_current", 69, 2, _R, _S, sign_bit=15, unit="6.5mA")
    MOVING_THRESHOLD = Register("moving_threshold", 80, 1, _R, _F, confirmed=False)
    DTS = Register("dts", 81, 1, _R, _F, confirmed=False)
    SPEED_UNIT_COEFFICIENT = Register("speed_unit_coefficient", 82, 1, _R, _F, confirmed=False)
    MIN_SPEED = Register("min_speed", 83, 1, _R, _F, confirmed=False)
    MAX_SPEED = Register("max_speed", 84, 1, _R, _F, confirmed=False)
    ACCELERATION_LIMIT = Register("acceleration_limit", 85, 1, _R, _F, confirmed=False)
    ACCELERATION_MULTIPLIER = Register("acceleration_multiplier", 86, 1, _R, _F, confirmed=False)


class SCS:
    """SCS/SCSCL series, big-endian, 1024 steps, no SYNC READ (WIKI memory-scscl); less used."""

    FIRMWARE_MAJOR = Register("firmware_major", 0, 1, _R, _E)
    FIRMWARE_MINOR = Register("firmware_minor", 1, 1, _R, _E)
    BYTE_ORDER = Register("byte_order", 2, 1, _R, _E, minimum=0, maximum=1, default=1)
    MODEL_NUMBER = Register("model_number", 3, 2, _R, _E)
    ID = Register("id", 5, 1, _RW, _E, minimum=0, maximum=253, default=1)
    BAUD_RATE = Register("baud_rate", 6, 1, _RW, _E, minimum=0, maximum=7, default=0)
    RETURN_DELAY = Register("return_delay", 7, 1, _RW, _E, unit="2us", maximum=254, default=0)
    RESPONSE_STATUS_LEVEL = Register("response_status_level", 8, 1, _RW, _E, maximum=1, default=1)
    MIN_ANGLE_LIMIT = Register("min_angle_limit", 9, 2, _RW, _E, unit="step", maximum=1022,
                               default=0)
    MAX_ANGLE_LIMIT = Register("max_angle_limit", 11, 2, _RW, _E, unit="step", maximum=1023,
                               default=1023)
    MAX_TEMPERATURE = Register("max_temperature", 13, 1, _RW, _E, unit="degC", maximum=100,
                               default=70)
    MAX_VOLTAGE = Register("max_voltage", 14, 1, _RW, _E, unit="0.1V")
    MIN_VOLTAGE = Register("min_voltage", 15, 1, _RW, _E, unit="0.1V")
    MAX_TORQUE = Register("max_torque", 16, 2, _RW, _E, unit="0.1%", maximum=1000, default=1000)
    TORQUE_ENABLE = Register("torque_enable", 40, 1, _RW, _S, maximum=1, default=0)
    GOAL_POSITION = Register("goal_position", 42, 2, _RW, _S, unit="step", maximum=1023)
    GOAL_TIME = Register("goal_time", 44, 2, _RW, _S, sign_bit=10, unit="ms")
    GOAL_SPEED = Register("goal_speed", 46, 2, _RW, _S, unit="step/s")
    LOCK = Register("lock", 48, 1, _RW, _S, maximum=1, default=1)
    PRESENT_POSITION = Register("present_position", 56, 2, _R, _S, unit="step")
    PRESENT_SPEED = Register("present_speed", 58, 2, _R, _S, sign_bit=15, unit="step/s")
    PRESENT_LOAD = Register("present_load", 60, 2, _R, _S, sign_bit=10, unit="0.1%")
    PRESENT_VOLTAGE = Register("present_voltage", 62, 1, _R, _S, unit="0.1V")
    PRESENT_TEMPERATURE = Register("present_temperature", 63, 1, _R, _S, unit="degC")
    MOVING = Register("moving", 66, 1, _R, _S)


STS_TABLE = _table("STS", STS)
SCS_TABLE = _table("SCS", SCS)


@dataclass(frozen=True, slots=True)
class ServoSeries:
    """What a client must know about a series before it talks to one."""

    name: str
    table: ControlTable
    byte_order: ByteOrder
    resolution: int  # encoder steps per revolution (or per range, for SCS)
    has_sync_read: bool
    lock: Register
    eeprom_end: int  # first address past the EEPROM area

    @property
    def centre(self) -> int:
        return self.resolution // 2


STS_SERIES = ServoSeries("STS", STS_TABLE, ByteOrder.LITTLE, 4096, True, STS.LOCK, 40)
SCS_SERIES = ServoSeries("SCS", SCS_TABLE, ByteOrder.BIG, 1024, False, SCS.LOCK, 40)


@dataclass(frozen=True, slots=True)
class ServoModel:
    """A model number (addr 3-4) and its series; numbers as LeRobot's MODEL_NUMBER_TABLE."""

    name: str
    model_number: int
    series: ServoSeries
    max_speed_steps_s: int  # no-load speed used by the simulator (ST3215 driver: 3400)
    stall_torque_nm: float  # at 7.4 V (datasheet 19.5 kg cm); used by the simulator


STS3215 = ServoModel("STS3215", 777, STS_SERIES, 3400, 1.9)
STS3250 = ServoModel("STS3250", 2825, STS_SERIES, 3400, 4.9)
SCS0009 = ServoModel("SCS0009", 1284, SCS_SERIES, 1000, 0.23)
MODELS: dict[int, ServoModel] = {m.model_number: m for m in (STS3215, STS3250, SCS0009)}


class ErrorBit(enum.IntFlag):
    """Status error byte = status register (65); names follow the wiki and the official SDK.

    (feetech-cli labels these bits differently; its labels disagree with Feetech's table.)
    """

    INPUT_VOLTAGE = 0x01
    ANGLE_SENSOR = 0x02
    OVERHEAT = 0x04
    OVERCURRENT = 0x08
    OVERLOAD = 0x20


#: The unload condition (register 19) Feetech servos leave the factory with: a status bit
#: in it also cuts the servo's torque.
FACTORY_UNLOAD_CONDITION = int(ErrorBit.OVERHEAT | ErrorBit.OVERCURRENT | ErrorBit.OVERLOAD)


def error_names(error_byte: int) -> tuple[str, ...]:
    """Names of the bits set in a status error byte; undefined bits come out as ``bitN``."""
    known = {int(member): str(member.name).lower() for member in ErrorBit}
    return tuple(known.get(1 << bit, f"bit{bit}") for bit in range(8) if error_byte >> bit & 1)


class TorqueMode(enum.IntEnum):
    """Values of torque enable (addr 40)."""

    OFF = 0
    ON = 1
    DAMPING = 2
    RECENTRE = 128  # current position becomes 2048 (STS firmware >= 3.10)


class OperatingMode(enum.IntEnum):
    """Values of operating mode (addr 33)."""

    POSITION = 0
    WHEEL = 1
    PWM = 2
    STEP = 3


class PhaseBit(enum.IntFlag):
    """Special-function bits of Phase (addr 18), WIKI memory-sts 3.1."""

    DRIVE_DIRECTION = 0x01
    SPEED_UNIT = 0x04  # 0: 0.732 rpm, 1: 0.0146 rpm  [UNCONFIRMED, bench]
    SPEED_ZERO_STOP = 0x08
    MULTI_TURN_FEEDBACK = 0x10
    FEEDBACK_DIRECTION = 0x80


BAUD_CODES: dict[int, int] = {
    0: 1_000_000,
    1: 500_000,
    2: 250_000,
    3: 128_000,
    4: 115_200,
    5: 76_800,
    6: 57_600,
    7: 38_400,
}


def baud_code(baud: int) -> int:
    """The baud-rate register value (addr 6) for ``baud``; ValueError if Feetech has none."""
    for code, rate in BAUD_CODES.items():
        if rate == baud:
            return code
    raise ValueError(f"baud rate {baud} has no Feetech code; known: {sorted(BAUD_CODES.values())}")
