"""Calibration chain, tare, filter, saturation, config, and fitting against the FSR model."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from bricard_hand_driver.errors import ConfigurationError
from bricard_hand_driver.sensor.calibration import (
    CalibrationConfig,
    Calibrator,
    SensorParams,
    adc_to_resistance,
    fit_power_law,
    force_from_adc,
)
from bricard_hand_driver.sensor.fsr_model import (
    DEFAULT_FINGERTIPS,
    Divider,
    FsrModel,
    FsrParams,
    bench_sweep,
    divider_counts,
    spread,
)

REPO = Path(__file__).resolve().parents[2]


def params(c: float = 0.0125, d: float = 1.35, **kw: Any) -> SensorParams:
    return SensorParams(name="finger_1", c=c, d=d, **kw)


def config(cutoff: float = 0.0, **kw: float) -> CalibrationConfig:
    sensors = tuple(
        SensorParams(name=f"finger_{i + 1}", c=m.c, d=m.d) for i, m in enumerate(DEFAULT_FINGERTIPS)
    )
    return CalibrationConfig(sensors=sensors, filter_cutoff_hz=cutoff, **kw)


def test_chain_inverts_the_model() -> None:
    model = FsrParams(c=0.0125, d=1.35, hysteresis=0.0, noise_lsb=0.0)
    fsr = FsrModel(model)
    for force in (0.3, 1.0, 4.0, 9.0, 14.0):
        counts = fsr.counts(force)  # unquantised: only float error remains
        got, sat = force_from_adc(counts, params())
        # only the film's 20 Mohm off-leak (parallel conductance) separates them
        assert got == pytest.approx(force, rel=1e-2) and not sat


def test_divider_arithmetic_by_hand() -> None:
    # 512 counts = 2.5 V: the FSR equals the fixed resistor
    assert adc_to_resistance(512, params()) == pytest.approx(10_000.0)
    assert adc_to_resistance(0, params()) == math.inf
    # FSR of 10 k -> 100 uS -> F = 0.0125 * 100**1.35
    assert force_from_adc(512, params())[0] == pytest.approx(0.0125 * 100**1.35)
    assert divider_counts(100.0, Divider()) == pytest.approx(512.0)


def test_zero_and_saturation() -> None:
    assert force_from_adc(0, params()) == (0.0, False)
    assert force_from_adc(1023, params()) == (15.0, True)  # ADC near the rail
    assert force_from_adc(800, params(f_max_n=5.0)) == (5.0, True)  # beyond f_max
    reading = Calibrator(config()).process(0.0, (0, 300, 1021), flags=0x01)
    assert reading.saturated == (True, False, True)  # channel 0 flagged by the board


def test_model_behaviour() -> None:
    m = FsrModel(FsrParams(c=0.0125, d=1.35, noise_lsb=0.0), rng=np.random.default_rng(1))
    assert m.adc(0.1) <= 1  # below the trigger force the film is open (> 10 Mohm)
    loading = [m.adc(f) for f in np.linspace(0.3, 14.0, 40)]
    assert loading == sorted(loading) and all(0 <= a <= 1023 for a in loading)
    assert FsrModel(m.params).adc(30.0) == FsrModel(m.params).adc(15.0)  # saturated
    up = FsrModel(m.params).adc(5.0)
    m.adc(10.0)
    down = m.adc(5.0)  # unloading branch: more conductive
    assert down > up
    a = [FsrModel(DEFAULT_FINGERTIPS[0], rng=np.random.default_rng(5)).adc(3.0) for _ in range(2)]
    assert a[0] == a[1]  # seeded


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_fit_recovers_model_parameters_within_5_percent(seed: int) -> None:
    rng = np.random.default_rng(seed)
    truth = spread(FsrParams(c=0.0125, d=1.35, noise_lsb=0.7), rng)
    rows = bench_sweep(FsrModel(truth, rng=rng), np.geomspace(0.3, 12.0, 25), samples_per_point=20)
    load = [r for r in rows if r.branch == "load"]
    fit = fit_power_law([r.force_n for r in load], [r.adc for r in load], params())
    assert fit.c == pytest.approx(truth.c, rel=0.05)
    assert fit.d == pytest.approx(truth.d, rel=0.05)
    assert fit.mean_error < 0.05


def test_fit_rejects_unusable_data() -> None:
    with pytest.raises(ValueError):
        fit_power_law([1.0, 2.0], [100, 200], params())
    with pytest.raises(ValueError):
        fit_power_law([1.0, 2.0, 3.0], [0, 200, 300], params())


def test_tare_and_its_refusal() -> None:
    cal = Calibrator(config(max_tare_n=1.0))
    counts = FsrModel(replace(DEFAULT_FINGERTIPS[0], noise_lsb=0.0)).counts(0.5)
    adc = (round(counts), 0, 0)
    preload = force_from_adc(adc[0], cal.config.sensors[0])[0]
    cal.start_tare(0.25)
    for i in range(200):  # 0.4 s at 500 Hz
        cal.process(i * 0.002, adc)
    assert cal.last_tare is not None and cal.last_tare.ok
    assert cal.tare_offsets[0] == pytest.approx(preload)
    assert cal.process(1.0, adc).forces_n[0] == pytest.approx(0.0, abs=1e-9)  # tared away
    assert cal.process(1.002, (adc[0] - 3, 0, 0)).forces_n[0] == 0.0  # never negative
    heavy = (600, 0, 0)
    cal.start_tare()
    for i in range(200):
        cal.process(2.0 + i * 0.002, heavy)
    assert cal.last_tare is not None and not cal.last_tare.ok
    assert "max_tare_n" in cal.last_tare.reason
    assert cal.tare_offsets[0] == pytest.approx(preload)  # kept the good one


def test_low_pass_step_response_uses_board_time() -> None:
    fc = 10.0
    cal = Calibrator(config(cutoff=fc))
    cal.process(0.0, (0, 0, 0))
    target = force_from_adc(400, cal.config.sensors[0])[0]
    tau = 1.0 / (2 * math.pi * fc)
    out = None
    t = 0.0
    while t < tau - 1e-9:
        t += 0.002
        out = cal.process(t, (400, 0, 0))
    assert out is not None
    expected = 1 - math.exp(-t / tau)
    assert out.forces_n[0] / target == pytest.approx(expected, rel=1e-6)
    cal.reset_filter()
    assert cal.process(10.0, (400, 0, 0)).forces_n[0] == pytest.approx(target)


def test_config_file_loads_and_matches_the_simulator() -> None:
    doc = yaml.safe_load((REPO / "config" / "sensors.yaml").read_text())
    cfg = CalibrationConfig.from_parameters(doc)
    for s, m in zip(cfg.sensors, DEFAULT_FINGERTIPS, strict=True):
        assert (s.c, s.d) == (m.c, m.d)
        assert s.divider_resistor_ohm == 10_000.0
    assert cfg.filter_cutoff_hz == 30.0
    again = CalibrationConfig.from_parameters(cfg.to_parameters())
    assert again == cfg
    ros_style = {"/**": {"ros__parameters": doc}}
    assert CalibrationConfig.from_parameters(ros_style) == cfg


def test_config_errors_are_precise() -> None:
    with pytest.raises(ConfigurationError, match=r"sensor.finger_2: missing \['d'\]"):
        CalibrationConfig.from_parameters(
            {"sensor.finger_1.c": 1.0, "sensor.finger_1.d": 1.0, "sensor.finger_2.c": 1.0,
             "sensor.finger_3.c": 1.0, "sensor.finger_3.d": 1.0}
        )
    with pytest.raises(ConfigurationError, match="c and d must be > 0"):
        params(c=-1.0)
    with pytest.raises(ConfigurationError, match="need 3 sensors"):
        CalibrationConfig(sensors=(params(),))
