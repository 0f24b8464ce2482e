"""A physical model of an RP-C7.6-ST fingertip FSR on the Nano's divider and ADC (pure).

The simulator turns simulated forces into ADC counts with it, and the calibration tests use
it as ground truth with known parameters.  What it models (``docs/sensors.md`` has the
sources and numbers):

- conductance follows a power law in force, ``F = c * G**d`` (G in microsiemens), with
  per-sensor ``c`` and ``d``;
- a turn-on dead band: below ``trigger_n`` the film is open (``r_off_ohm``);
- saturation: above ``saturation_n`` the conductance stops rising;
- hysteresis: on unloading the conductance is up to ``hysteresis`` higher than on loading
  at the same force, reached after ``hysteresis_span_n`` of unloading;
- the divider (FSR from the supply to the pin, fixed resistor to GND) and a 10-bit ADC with
  ``code = round(1024 * V / Vref)`` (ATmega328P datasheet), Gaussian noise and an offset,
  clipped to 0..1023.

Randomness comes only from the ``numpy.random.Generator`` passed in, so a seed reproduces a
run exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from .protocol import ADC_BITS, R_FIXED_OHM, VREF_MV


@dataclass(frozen=True, slots=True)
class Divider:
    """The voltage divider and ADC a sensor sits on."""

    r_fixed_ohm: float = float(R_FIXED_OHM)
    vref_v: float = VREF_MV / 1000.0
    supply_v: float = VREF_MV / 1000.0
    adc_bits: int = ADC_BITS

    @property
    def full_scale(self) -> int:
        """Counts per Vref: 1024 for a 10-bit ADC."""
        return 1 << self.adc_bits


@dataclass(frozen=True, slots=True)
class FsrParams:
    """One sensor's physics.  ``c`` in N / uS**d, ``d`` dimensionless."""

    c: float
    d: float
    trigger_n: float = 0.2
    r_off_ohm: float = 20e6
    saturation_n: float = 15.0
    hysteresis: float = 0.08
    hysteresis_span_n: float = 1.0
    noise_lsb: float = 0.5
    adc_offset_lsb: float = 0.0

    def __post_init__(self) -> None:
        if self.c <= 0 or self.d <= 0:
            raise ValueError(f"power law needs c > 0 and d > 0, got c={self.c}, d={self.d}")
        if self.saturation_n <= self.trigger_n:
            raise ValueError("saturation_n must be above trigger_n")


DEFAULT_FINGERTIPS: tuple[FsrParams, FsrParams, FsrParams] = (
    FsrParams(c=0.0125, d=1.35),
    FsrParams(c=0.0200, d=1.22),
    FsrParams(c=0.0090, d=1.45),
)
"""The simulated fingertips; ``config/sensors.yaml`` carries the same c and d (tested), so the
simulated hand reads true forces with the shipped calibration."""


def conductance_us(force_n: float, c: float, d: float) -> float:
    """Inverse of the power law: the conductance [uS] at which the sensor reads ``force_n``."""
    return (force_n / c) ** (1.0 / d) if force_n > 0 else 0.0


def divider_counts(conductance: float, divider: Divider) -> float:
    """Ideal (unquantised) ADC reading for an FSR of ``conductance`` [uS]."""
    if conductance <= 0:
        return 0.0
    r_fsr = 1e6 / conductance
    volts = divider.supply_v * divider.r_fixed_ohm / (divider.r_fixed_ohm + r_fsr)
    return volts / divider.vref_v * divider.full_scale


def quantise(counts: float, divider: Divider) -> int:
    """The ADC code for an analog value in counts: round, clip to the converter's range."""
    code = math.floor(counts + 0.5)
    return min(max(code, 0), divider.full_scale - 1)


class FsrModel:
    """One sensor + its divider + the ADC; stateful only for hysteresis."""

    def __init__(
        self,
        params: FsrParams,
        divider: Divider | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.params = params
        self.divider = divider if divider is not None else Divider()
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._unloading = 0.0  # 0 = on the loading branch, 1 = fully on the unloading branch
        self._last_force = 0.0

    def reset(self) -> None:
        self._unloading = 0.0
        self._last_force = 0.0

    def conductance(self, force_n: float) -> float:
        """Conductance [uS] under ``force_n``; advances the hysteresis state."""
        p = self.params
        force = max(force_n, 0.0)
        delta = force - self._last_force
        self._last_force = force
        self._unloading = min(max(self._unloading - delta / p.hysteresis_span_n, 0.0), 1.0)
        g_off = 1e6 / p.r_off_ohm
        if force < p.trigger_n:
            return g_off
        g = conductance_us(min(force, p.saturation_n), p.c, p.d)
        return g * (1.0 + p.hysteresis * self._unloading) + g_off

    def counts(self, force_n: float) -> float:
        """Analog reading in counts before noise and quantisation (advances hysteresis)."""
        return divider_counts(self.conductance(force_n), self.divider)

    def adc(self, force_n: float) -> int:
        """One ADC conversion under ``force_n``: noise, offset, quantisation, clipping."""
        p = self.params
        analog = self.counts(force_n) + p.adc_offset_lsb
        if p.noise_lsb > 0:
            analog += p.noise_lsb * float(self._rng.standard_normal())
        return quantise(analog, self.divider)


def spread(
    nominal: FsrParams,
    rng: np.random.Generator,
    *,
    c_sigma: float = 0.3,
    d_sigma: float = 0.08,
    d_range: tuple[float, float] = (1.0, 1.7),
) -> FsrParams:
    """A sensor drawn from the part-to-part spread around ``nominal`` (log-normal c, normal d).

    The spread reflects the refits in ``docs/sensors.md`` (two RP-C7.6 parts: d = 1.07, 1.51).
    """
    c = nominal.c * float(np.exp(c_sigma * rng.standard_normal()))
    d = float(np.clip(nominal.d * (1.0 + d_sigma * rng.standard_normal()), *d_range))
    return replace(nominal, c=c, d=d)


@dataclass(frozen=True, slots=True)
class BenchRow:
    """One reading of a calibration run: applied force, ADC code, loading or unloading."""

    force_n: float
    adc: int
    branch: str  # "load" or "unload"


def bench_sweep(
    model: FsrModel,
    forces_n: Sequence[float] | np.ndarray,
    *,
    samples_per_point: int = 20,
) -> list[BenchRow]:
    """A calibration run as done on the bench: static points up, then the same points down.

    Each point records ``samples_per_point`` conversions after the force has settled.
    """
    rows: list[BenchRow] = []
    up = sorted(float(f) for f in forces_n)
    model.reset()
    for branch, points in (("load", up), ("unload", up[::-1][1:])):
        for force in points:
            rows.extend(BenchRow(force, model.adc(force), branch) for _ in range(samples_per_point))
    return rows
