"""The calibrate_fsr tool on synthetic bench data from the FSR model with known c and d."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import yaml

from bricard_hand_driver.sensor.calibrate import main
from bricard_hand_driver.sensor.calibration import CalibrationConfig
from bricard_hand_driver.sensor.fsr_model import FsrModel, FsrParams, bench_sweep

TRUTH = {
    "finger_1": FsrParams(c=0.011, d=1.42, noise_lsb=0.7),
    "finger_2": FsrParams(c=0.024, d=1.15, noise_lsb=0.7),
    "finger_3": FsrParams(c=0.0075, d=1.55, noise_lsb=0.7),
}


def write_csv(path: Path, *, with_branch: bool, with_sensor: bool) -> None:
    rng = np.random.default_rng(11)
    with path.open("w", newline="") as fh:
        cols = ["force_n", "adc"] + (["branch"] if with_branch else []) + (
            ["sensor"] if with_sensor else []
        )
        writer = csv.writer(fh)
        writer.writerow(cols)
        for name, truth in TRUTH.items() if with_sensor else [("finger_1", TRUTH["finger_1"])]:
            rows = bench_sweep(FsrModel(truth, rng=rng), np.geomspace(0.2, 12.0, 20))
            for r in rows:
                writer.writerow(
                    [f"{r.force_n:.4f}", r.adc]
                    + ([r.branch] if with_branch else [])
                    + ([name] if with_sensor else [])
                )


def test_three_sensors_recovered(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bench.csv"
    write_csv(path, with_branch=True, with_sensor=True)
    assert main([str(path)]) == 0
    out = capsys.readouterr().out
    assert "hysteresis band" in out
    doc = yaml.safe_load(out)
    cfg = CalibrationConfig.from_parameters(doc)  # the block is directly loadable
    for s in cfg.sensors:
        assert s.c == pytest.approx(TRUTH[s.name].c, rel=0.05)
        assert s.d == pytest.approx(TRUTH[s.name].d, rel=0.05)


def test_branch_inferred_and_hysteresis_positive(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bench.csv"
    write_csv(path, with_branch=False, with_sensor=False)
    assert main([str(path), "--sensor", "finger_1"]) == 0
    out = capsys.readouterr().out
    block = yaml.safe_load(out)["/**"]["ros__parameters"]["sensor"]["finger_1"]
    assert block["c"] == pytest.approx(TRUTH["finger_1"].c, rel=0.05)
    assert block["d"] == pytest.approx(TRUTH["finger_1"].d, rel=0.05)
    line = next(x for x in out.splitlines() if "unloading branch" in x)
    assert "reads +" in line  # the unloading branch is more conductive


def test_bad_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("force,volts\n1,2\n")
    assert main([str(path)]) == 2
    assert "needs columns" in capsys.readouterr().err
    path.write_text("force_n,adc\n0.01,0\n0.05,0\n")
    assert main([str(path)]) == 2
    assert "usable loading points" in capsys.readouterr().err
    assert main([str(tmp_path / "missing.csv")]) == 2
