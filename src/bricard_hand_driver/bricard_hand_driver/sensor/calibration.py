"""ADC counts to fingertip force in newtons, per sensor (pure: no clock, no I/O).

The chain, for one channel (``docs/sensors.md`` derives it)::

    code -> V = code / 2**bits * Vref            (ATmega328P: ADC = Vin * 1024 / Vref)
         -> R_fsr = R_fixed * (V_supply - V) / V  (FSR from the supply to the pin)
         -> G = 1e6 / R_fsr                        (microsiemens)
         -> F = c * G**d                           (per-sensor power law, fitted on the bench)
         -> clip at f_max_n (saturation), minus the tare, optional first-order low-pass

The tare is taken with the fingers open: the mean raw force over ``tare_duration_s`` of
board time becomes each sensor's zero.  Times are the board's sample timestamps, so the
filter's step is exact even when the host reads in bursts.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any, NamedTuple

import numpy as np

from ..errors import ConfigurationError
from .protocol import ADC_BITS, ADC_SAT_COUNTS, N_CHANNELS, R_FIXED_OHM, SAT_BITS, VREF_MV

FINGER_NAMES = ("finger_1", "finger_2", "finger_3")
_SAT_MASKS = tuple(int(bit) for bit in SAT_BITS)  # plain ints: an IntFlag & per frame is slow
MAX_TABLE_BITS = 16  # ADCs up to this resolution are calibrated by a look-up table
PARAM_PREFIX = "sensor"


@dataclass(frozen=True, slots=True)
class SensorParams:
    """One fingertip's calibration, as stored under ``sensor.<name>`` in the config."""

    name: str
    c: float  # N / uS**d
    d: float
    divider_resistor_ohm: float = float(R_FIXED_OHM)
    vref_v: float = VREF_MV / 1000.0
    supply_v: float = VREF_MV / 1000.0
    adc_bits: int = ADC_BITS
    f_max_n: float = 15.0  # readings above this are clipped and flagged saturated
    tare_n: float = 0.0  # subtracted from the raw force (replaced by a tare)

    def __post_init__(self) -> None:
        if not (self.c > 0 and self.d > 0):
            raise ConfigurationError(f"{self.name}: c and d must be > 0 (c={self.c}, d={self.d})")
        if not self.divider_resistor_ohm > 0:
            raise ConfigurationError(f"{self.name}: divider_resistor_ohm must be > 0")
        if not (self.vref_v > 0 and self.supply_v > 0):
            raise ConfigurationError(f"{self.name}: vref_v and supply_v must be > 0")
        if not self.f_max_n > 0:
            raise ConfigurationError(f"{self.name}: f_max_n must be > 0")


@dataclass(frozen=True, slots=True)
class CalibrationConfig:
    """All three fingertips plus the processing settings shared by them."""

    sensors: tuple[SensorParams, ...]
    filter_cutoff_hz: float = 0.0  # 0 = no low-pass
    tare_duration_s: float = 0.25
    max_tare_n: float = 1.0  # a larger zero means something touches the finger: refuse it

    def __post_init__(self) -> None:
        if len(self.sensors) != N_CHANNELS:
            raise ConfigurationError(f"need {N_CHANNELS} sensors, got {len(self.sensors)}")
        if self.filter_cutoff_hz < 0 or self.tare_duration_s <= 0 or self.max_tare_n < 0:
            raise ConfigurationError(
                "filter_cutoff_hz >= 0, tare_duration_s > 0 and max_tare_n >= 0 are required"
            )

    @classmethod
    def from_parameters(
        cls, params: Mapping[str, Any], prefix: str = PARAM_PREFIX
    ) -> CalibrationConfig:
        """Build from flat ROS parameter names (``sensor.finger_1.c``) or a nested dict."""
        flat = flatten(params)
        pre = f"{prefix}." if prefix else ""
        sensor_fields = {f.name for f in fields(SensorParams)} - {"name"}
        shared = {k: flat[pre + k] for k in sensor_fields if pre + k in flat}
        sensors = []
        for name in FINGER_NAMES:
            own = {
                k: flat[f"{pre}{name}.{k}"] for k in sensor_fields if f"{pre}{name}.{k}" in flat
            }
            merged = {**shared, **own}
            missing = {"c", "d"} - merged.keys()
            if missing:
                raise ConfigurationError(f"{pre}{name}: missing {sorted(missing)}")
            typed: dict[str, Any] = {
                k: (int(v) if k == "adc_bits" else float(v)) for k, v in merged.items()
            }
            sensors.append(SensorParams(name=name, **typed))
        top = {}
        for key in ("filter_cutoff_hz", "tare_duration_s", "max_tare_n"):
            if pre + key in flat:
                top[key] = float(flat[pre + key])
        return cls(sensors=tuple(sensors), **top)

    def to_parameters(self, prefix: str = PARAM_PREFIX) -> dict[str, Any]:
        """Flat ROS parameter names and values (the inverse of :meth:`from_parameters`)."""
        out: dict[str, Any] = {
            f"{prefix}.filter_cutoff_hz": self.filter_cutoff_hz,
            f"{prefix}.tare_duration_s": self.tare_duration_s,
            f"{prefix}.max_tare_n": self.max_tare_n,
        }
        for s in self.sensors:
            for f in fields(SensorParams):
                if f.name != "name":
                    out[f"{prefix}.{s.name}.{f.name}"] = getattr(s, f.name)
        return out


def flatten(params: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``; a ROS ``ros__parameters`` level is skipped."""
    out: dict[str, Any] = {}
    for key, value in params.items():
        if key == "ros__parameters" or key.startswith("/"):
            out.update(flatten(value, prefix) if isinstance(value, Mapping) else {})
            continue
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            out.update(flatten(value, name))
        else:
            out[name] = value
    return out


# -- the conversion chain -----------------------------------------------------------------------
def adc_to_resistance(code: float, p: SensorParams) -> float:
    """FSR resistance [ohm] for an ADC code; ``inf`` at code 0, 0 at or above the supply."""
    volts = code / (1 << p.adc_bits) * p.vref_v
    if volts <= 0:
        return math.inf
    if volts >= p.supply_v:
        return 0.0
    return p.divider_resistor_ohm * (p.supply_v - volts) / volts


def adc_to_conductance(code: float, p: SensorParams) -> float:
    """FSR conductance [uS] for an ADC code (``inf`` when the divider is shorted)."""
    r = adc_to_resistance(code, p)
    if r == 0.0:
        return math.inf
    return 1e6 / r


def force_from_adc(code: float, p: SensorParams) -> tuple[float, bool]:
    """Raw force [N] (before tare and filter) and whether it is saturated."""
    g = adc_to_conductance(code, p)
    if math.isinf(g):
        return p.f_max_n, True
    force = p.c * g**p.d if g > 0 else 0.0
    if force >= p.f_max_n or code >= ADC_SAT_COUNTS:
        return min(force, p.f_max_n), True
    return force, False


class ForceReading(NamedTuple):
    """One frame's three calibrated forces."""

    forces_n: tuple[float, ...]  # tared and filtered, never negative
    raw_n: tuple[float, ...]  # straight from the power law, clipped at f_max_n
    saturated: tuple[bool, ...]


@dataclass(frozen=True, slots=True)
class TareResult:
    ok: bool
    offsets_n: tuple[float, ...]
    reason: str = ""


@dataclass(slots=True)
class _TareRun:
    duration_s: float
    start_s: float | None = None
    sums: list[float] = field(default_factory=lambda: [0.0] * N_CHANNELS)
    count: int = 0
    saturated: bool = False


class Calibrator:
    """Applies a :class:`CalibrationConfig` to a stream of frames; holds tare and filter."""

    def __init__(self, config: CalibrationConfig) -> None:
        self.config = config
        self._tare = [s.tare_n for s in config.sensors]
        self._state: list[float] | None = None
        self._last_t: float | None = None
        self._tare_run: _TareRun | None = None
        self.last_tare: TareResult | None = None
        self._two_pi_fc = 2.0 * math.pi * config.filter_cutoff_hz
        # force_from_adc of every code the ADC can give, per channel: a frame is then three
        # look-ups instead of three power laws (a thousand frames a second).
        self._tables = tuple(
            tuple(force_from_adc(code, p) for code in range(1 << p.adc_bits))
            if p.adc_bits <= MAX_TABLE_BITS else ()
            for p in config.sensors
        )

    @property
    def tare_offsets(self) -> tuple[float, ...]:
        return tuple(self._tare)

    @property
    def tare_in_progress(self) -> bool:
        return self._tare_run is not None

    def start_tare(self, duration_s: float | None = None) -> None:
        """Average the next ``duration_s`` of board time into the zero (fingers open!)."""
        self._tare_run = _TareRun(duration_s or self.config.tare_duration_s)

    def cancel_tare(self) -> None:
        """Drop a tare in progress (its samples stopped coming): the old zero stays."""
        self._tare_run = None

    def reset_filter(self) -> None:
        """Forget the filter state (after a reset or a reconnect)."""
        self._state = None
        self._last_t = None

    def process(self, t_s: float, adc: Sequence[int], flags: int = 0) -> ForceReading:
        """Calibrate one frame taken at board time ``t_s``."""
        raw: list[float] = []
        sat: list[bool] = []
        for table, p, code, mask in zip(self._tables, self.config.sensors, adc, _SAT_MASKS,
                                        strict=True):
            force, saturated = table[code] if code < len(table) else force_from_adc(code, p)
            raw.append(force)
            sat.append(saturated or bool(flags & mask))
        if self._tare_run is not None:
            self._accumulate_tare(t_s, raw, sat)
        tared = [max(f - z, 0.0) for f, z in zip(raw, self._tare, strict=True)]
        forces = self._filter(t_s, tared)
        return ForceReading(tuple(forces), tuple(raw), tuple(sat))

    def _filter(self, t_s: float, x: list[float]) -> list[float]:
        if self._two_pi_fc <= 0:
            return x
        if self._state is None or self._last_t is None or t_s <= self._last_t:
            self._state = list(x)
        else:
            alpha = 1.0 - math.exp(-self._two_pi_fc * (t_s - self._last_t))
            self._state = [y + alpha * (v - y) for y, v in zip(self._state, x, strict=True)]
        self._last_t = t_s
        return list(self._state)

    def _accumulate_tare(self, t_s: float, raw: list[float], sat: list[bool]) -> None:
        run = self._tare_run
        assert run is not None
        if run.start_s is None:
            run.start_s = t_s
        for ch, f in enumerate(raw):
            run.sums[ch] += f
        run.count += 1
        run.saturated |= any(sat)
        if t_s - run.start_s < run.duration_s:
            return
        self._tare_run = None
        means = tuple(s / run.count for s in run.sums)
        worst = max(means)
        if run.saturated or worst > self.config.max_tare_n:
            reason = (
                "a sensor saturated during the tare"
                if run.saturated
                else f"zero of {worst:.3f} N exceeds max_tare_n {self.config.max_tare_n} N: "
                "is a finger touching something?"
            )
            self.last_tare = TareResult(False, means, reason)
            return
        self._tare = list(means)
        self.last_tare = TareResult(True, means)


# -- fitting (used by calibrate_fsr) ------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class PowerLawFit:
    """Result of fitting ``F = c * G**d`` to bench data."""

    c: float
    d: float
    n_points: int
    force_range_n: tuple[float, float]
    mean_error: float  # mean |relative error| of the fit on the fitted points
    max_error: float


def fit_power_law(
    forces_n: Sequence[float] | np.ndarray,
    adc: Sequence[float] | np.ndarray,
    params: SensorParams,
) -> PowerLawFit:
    """Least squares in log space (relative error): ``log F = log c + d log G``.

    Points with a zero ADC code or at saturation carry no information and must be filtered
    out by the caller; here they raise, so that a bad CSV is not silently fitted.
    """
    f = np.asarray(forces_n, dtype=float)
    codes = np.asarray(adc, dtype=float)
    if f.shape != codes.shape or f.size < 3:
        raise ValueError("need at least 3 (force, adc) pairs of equal length")
    g = np.array([adc_to_conductance(x, params) for x in codes])
    if np.any(f <= 0) or np.any(~np.isfinite(g)) or np.any(g <= 0):
        raise ValueError("forces must be > 0 and ADC codes strictly between 0 and full scale")
    lg, lf = np.log(g), np.log(f)
    if np.ptp(lg) <= 0:
        raise ValueError("all points have the same ADC reading: nothing to fit")
    d, log_c = np.polyfit(lg, lf, 1)
    c = float(np.exp(log_c))
    rel = np.abs(c * g**d / f - 1.0)
    return PowerLawFit(
        c, float(d), int(f.size), (float(f.min()), float(f.max())), float(rel.mean()),
        float(rel.max()),
    )


def with_fit(params: SensorParams, fit: PowerLawFit) -> SensorParams:
    return replace(params, c=fit.c, d=fit.d)
