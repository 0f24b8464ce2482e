"""Fingertip calibration parameters for the driver node, declared once with defaults.

The defaults are the simulated fingertips (``sensor/fsr_model.DEFAULT_FINGERTIPS``), which
``config/sensors.yaml`` also carries; a real hand's values come from ``calibrate_fsr``.
"""

from __future__ import annotations

from bricard_hand_msgs_py.params import Param

from .sensor.calibration import FINGER_NAMES, CalibrationConfig, SensorParams
from .sensor.fsr_model import DEFAULT_FINGERTIPS

_DESCRIPTIONS = {
    "filter_cutoff_hz": "first-order low-pass cut-off on the forces [Hz]; 0 = off",
    "tare_duration_s": "averaging window of a tare with the fingers open [s]",
    "max_tare_n": "a tare reading above this is refused: something touches the finger [N]",
    "c": "power-law gain: F = c * G^d with G in microsiemens [N/uS^d]",
    "d": "power-law exponent",
    "divider_resistor_ohm": "fixed divider resistor on the board [ohm]",
    "vref_v": "ADC reference voltage [V]",
    "supply_v": "divider supply voltage [V]",
    "adc_bits": "ADC resolution [bits]",
    "f_max_n": "readings above this are clipped and flagged saturated [N]",
    "tare_n": "zero subtracted until the first tare [N]",
}


def default_calibration() -> CalibrationConfig:
    return CalibrationConfig(
        sensors=tuple(
            SensorParams(name=name, c=fsr.c, d=fsr.d)
            for name, fsr in zip(FINGER_NAMES, DEFAULT_FINGERTIPS, strict=True)
        ),
        filter_cutoff_hz=30.0,
    )


def sensor_params() -> list[Param]:
    """Every ``sensor.*`` parameter, typed by its default."""
    return [
        Param(name, value, _DESCRIPTIONS[name.rsplit(".", 1)[-1]], read_only=True)
        for name, value in default_calibration().to_parameters().items()
    ]
