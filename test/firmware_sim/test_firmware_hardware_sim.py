"""``hardware_sim --sensor-firmware``: the whole simulated hand with the real sketch on its
sensor port (the servo bus and the physics stay the Python ones)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import CONFIG, Build

from bricard_hand_driver.sensor import protocol as p
from bricard_hand_driver.sensor.link import SensorLink
from bricard_hand_driver.sim.firmware_board import HARNESS_ENV
from bricard_hand_driver.sim.hardware_sim import HardwareSim


def mean_forces(link: SensorLink, samples: int, timeout_s: float = 20.0) -> list[float]:
    """Each channel's mean force over the last half of the next ``samples`` samples.  A
    count, not a time window: the emulated AVR runs slower than real time on a loaded host
    (the firmware's rate is the emulator tests' and the benches' business)."""
    got = []
    deadline = time.monotonic() + timeout_s
    while len(got) < samples:
        assert time.monotonic() < deadline, f"{len(got)} of {samples} samples in {timeout_s} s"
        link.wait_readable(0.02)
        got += link.poll(time.monotonic())
    tail = got[len(got) // 2 :]
    return [sum(s.forces_n[ch] for s in tail) / len(tail) for ch in range(p.N_CHANNELS)]


def test_hardware_sim_serves_the_sensor_port_from_the_firmware(
    firmware_build: Build, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(HARNESS_ENV, str(firmware_build.harness))
    with HardwareSim(directory=tmp_path, sensor_firmware=firmware_build.elf) as sim:
        assert sim.sensor_board is None and sim.firmware_board is not None
        ports = sim.ports()
        assert ports["sensor_port"] == str(tmp_path / "sensor")
        assert Path(ports["sensor_port"]).resolve().parent == Path("/dev/pts")
        with SensorLink(ports["sensor_port"], CONFIG) as link:
            info = link.connect(timeout_s=3.0)
            assert info.firmware_version == p.FIRMWARE_VERSION
            sim.command("sensor_set_forces", forces=[2.0, 4.0, 6.0])
            for f, want in zip(mean_forces(link, 200), (2.0, 4.0, 6.0), strict=True):
                assert f == pytest.approx(want, rel=0.05, abs=0.05)
        status = sim.command("sensor_status")
        assert status["forces"] == [2.0, 4.0, 6.0] and status["tx_dropped"] == 0
    assert sim.firmware_board.returncode == 0
    assert not (tmp_path / "sensor").exists()


def test_hardware_sim_cli_with_sensor_firmware(
    firmware_build: Build, tmp_path: Path
) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "bricard_hand_driver.sim.hardware_sim", "--no-physics",
         "--dir", str(tmp_path), "--sensor-firmware", str(firmware_build.elf)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, HARNESS_ENV: str(firmware_build.harness)},
    )
    try:
        assert proc.stdout is not None
        ports = json.loads(proc.stdout.readline())
        assert ports["sensor_port"] == str(tmp_path / "sensor")
        with SensorLink(ports["sensor_port"], CONFIG) as link:
            assert link.connect(timeout_s=3.0).rate_hz == p.DEFAULT_RATE_HZ
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert out == ""
    assert not (tmp_path / "sensor").exists()
