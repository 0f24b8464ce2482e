"""Firmware in the loop: build the sketch and the simavr harness once, start emulated boards.

The build needs the Debian packages simavr, libsimavr-dev and libelf-dev (the harness) and
arduino-mk, arduino-core-avr (the sketch); the project's setup installs them.  Without them
these tests fail with the install hint: they never skip.
"""

from __future__ import annotations

import subprocess
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

from bricard_hand_driver.sensor import protocol as p
from bricard_hand_driver.sensor.calibration import CalibrationConfig
from bricard_hand_driver.sensor.parser import FrameDecoder
from bricard_hand_driver.sim.firmware_board import FirmwareBoard

REPO = Path(__file__).resolve().parents[2]
SIM_DIR = REPO / "firmware" / "sim"
SETUP_HINT = (
    "install the emulator and toolchain (the top-level Makefile's setup does it): "
    "apt-get install simavr libsimavr-dev libelf-dev arduino-mk arduino-core-avr"
)
CONFIG = CalibrationConfig.from_parameters(
    yaml.safe_load((REPO / "config" / "sensors.yaml").read_text())
)


@dataclass(frozen=True)
class Build:
    harness: Path
    elf: Path


@pytest.fixture(scope="session")
def firmware_build() -> Build:
    """``make -C firmware/sim``: the harness and the sketch's .elf in firmware/sim/build/."""
    try:
        result = subprocess.run(
            ["make", "-C", str(SIM_DIR), "-j2"], capture_output=True, text=True, timeout=300,
            check=False,
        )
    except FileNotFoundError:
        pytest.fail(f"make is missing: {SETUP_HINT}")
    if result.returncode != 0:
        pytest.fail(
            f"building the simavr harness or the sketch failed ({SETUP_HINT}):\n"
            f"{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
        )
    build = Build(SIM_DIR / "build" / "nano_sim",
                  SIM_DIR / "build" / "fingertips" / "bricard_fingertips.elf")
    for path in (build.harness, build.elf):
        if not path.is_file():
            pytest.fail(f"the build did not produce {path.relative_to(REPO)}")
    return build


BoardFactory = Callable[..., FirmwareBoard]


@pytest.fixture
def make_board(firmware_build: Build, tmp_path: Path) -> Iterator[BoardFactory]:
    """Start emulated boards (their files under tmp_path); all are stopped afterwards."""
    boards: list[FirmwareBoard] = []

    def factory(**kwargs: Any) -> FirmwareBoard:
        directory = tmp_path / f"board{len(boards)}"
        board = FirmwareBoard(firmware_build.elf, harness=firmware_build.harness,
                              directory=directory, **kwargs)
        boards.append(board)
        return board.start()

    yield factory
    for board in boards:
        board.stop()
        assert board.returncode == 0, "the harness did not exit cleanly on SIGTERM"


def decode_all(data: bytes) -> list[p.Frame]:
    """Every valid frame in ``data``, in stream order."""
    return [frame for frame, _crc in FrameDecoder().feed(data)]
