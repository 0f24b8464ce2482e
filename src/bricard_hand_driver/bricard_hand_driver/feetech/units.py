"""Raw Feetech register units to SI (REP 103) and back; pure arithmetic.

STS: 4096 steps per revolution, centre 2048, so ``angle_rad = (ticks - 2048) * 2 pi / 4096``.
Speed is taken as 1 step/s per unit; some firmware/Phase BIT2 settings use 50 steps/s per
unit (see docs/feetech.md, unconfirmed until measured), hence ``steps_per_unit``.
"""

from __future__ import annotations

import math

STS_RESOLUTION = 4096
STS_CENTRE = 2048
TWO_PI = 2.0 * math.pi


def ticks_to_rad(ticks: float, resolution: int = STS_RESOLUTION,
                 centre: int = STS_CENTRE) -> float:
    """Present/goal position in steps to radians about the servo's centre."""
    return (ticks - centre) * TWO_PI / resolution


def rad_to_ticks(angle_rad: float, resolution: int = STS_RESOLUTION,
                 centre: int = STS_CENTRE) -> int:
    """Radians about the centre to the nearest whole step (round half to even)."""
    return round(angle_rad * resolution / TWO_PI) + centre


def speed_to_rad_s(speed: float, resolution: int = STS_RESOLUTION,
                   steps_per_unit: float = 1.0) -> float:
    """Present/goal speed register value to rad/s."""
    return speed * steps_per_unit * TWO_PI / resolution


def rad_s_to_speed(rad_s: float, resolution: int = STS_RESOLUTION,
                   steps_per_unit: float = 1.0) -> int:
    return round(rad_s * resolution / (TWO_PI * steps_per_unit))


def load_to_fraction(load: int) -> float:
    """Present load (0.1 % of full duty, signed) to a fraction in -1..1."""
    return load / 1000.0


def fraction_to_load(fraction: float) -> int:
    return round(fraction * 1000.0)


def voltage_to_volts(raw: int) -> float:
    """Present voltage (0.1 V units) to volts."""
    return raw / 10.0


def volts_to_raw(volts: float) -> int:
    return round(volts * 10.0)


def current_to_amps(raw: int) -> float:
    """Present current (6.5 mA units) to amperes."""
    return raw * 0.0065


def acceleration_to_rad_s2(raw: int, resolution: int = STS_RESOLUTION) -> float:
    """Acceleration register (100 steps/s^2 units; 0 means the servo's maximum)."""
    return raw * 100.0 * TWO_PI / resolution
