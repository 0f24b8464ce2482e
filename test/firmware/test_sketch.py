"""The Nano sketch builds with Debian's arduino-mk, fits the ATmega328P, and its codec and
command handling produce exactly the bytes of the Python protocol module and simulator.

The build needs /usr/share/arduino/Arduino.mk (packages arduino-mk and arduino-core-avr, which
the project's setup installs); without it these tests fail, they do not skip.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from bricard_hand_driver.sensor import protocol as p
from bricard_hand_driver.sim.sensor_board_sim import BoardConfig, BoardReceiver, handle_command

REPO = Path(__file__).resolve().parents[2]
SKETCH_DIR = REPO / "firmware" / "bricard_fingertips"
SKETCH = SKETCH_DIR / "bricard_fingertips.ino"
ARDUINO_MK = Path("/usr/share/arduino/Arduino.mk")
FLASH_BYTES = 30_720  # ATmega328P minus the Nano's 2 KiB bootloader section
RAM_BYTES = 2048
RAM_BUDGET = 1024  # static RAM we allow: the rest is stack and the serial rings' headroom
SETUP_HINT = (
    "run the project's setup (the top-level Makefile installs the Debian packages "
    "arduino-mk and arduino-core-avr: apt-get install arduino-mk arduino-core-avr)"
)


@pytest.fixture(scope="module")
def build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not ARDUINO_MK.is_file():
        pytest.fail(f"{ARDUINO_MK} is missing: {SETUP_HINT}")
    objdir = tmp_path_factory.mktemp("fingertips-build")
    result = subprocess.run(
        ["make", "-C", str(SKETCH_DIR), f"OBJDIR={objdir}", "-j2"],
        capture_output=True, text=True, timeout=300, check=False,
    )
    if result.returncode != 0:
        pytest.fail(f"sketch build failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}")
    (objdir / "build.log").write_text(result.stdout + result.stderr)
    return objdir


def test_sketch_compiles_and_fits(build: Path) -> None:
    elf, hexfile = build / "bricard_fingertips.elf", build / "bricard_fingertips.hex"
    assert elf.is_file() and hexfile.is_file()
    sizes = subprocess.run(
        ["avr-size", "-A", str(elf)], capture_output=True, text=True, check=True
    ).stdout
    section = {
        parts[0]: int(parts[1])
        for parts in (line.split() for line in sizes.splitlines())
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit()
    }
    flash = section[".text"] + section.get(".data", 0)
    ram = section.get(".data", 0) + section.get(".bss", 0)
    assert flash <= FLASH_BYTES, f"flash {flash} B > {FLASH_BYTES} B"
    assert ram <= RAM_BUDGET <= RAM_BYTES, f"static RAM {ram} B > budget {RAM_BUDGET} B"


def test_sketch_has_its_interrupts_and_no_warnings(build: Path) -> None:
    symbols = subprocess.run(
        ["avr-nm", str(build / "bricard_fingertips.elf")], capture_output=True, text=True,
        check=True,
    ).stdout
    assert "__vector_11" in symbols  # TIMER1_COMPA_vect on the ATmega328P
    assert "__vector_21" in symbols  # ADC_vect
    log = (build / "build.log").read_text()
    own = [line for line in log.splitlines() if "bricard_fingertips.ino:" in line]
    assert own == [], "\n".join(own)


# -- the sketch's portable half, compiled on the host --------------------------------------------
HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include SKETCH

static void hex(const uint8_t *b, uint8_t n) {
  for (uint8_t i = 0; i < n; i++) printf("%02x", b[i]);
  printf("\n");
}

int main(void) {
  char op[4];
  uint8_t out[BF_MAX_FRAME];
  bf_rx_t rx;
  memset(&rx, 0, sizeof rx);
  bf_config_t cfg = {BF_DEFAULT_RATE_HZ, (uint32_t)bf_period_ticks(BF_DEFAULT_RATE_HZ) * 4, 0};
  while (scanf("%3s", op) == 1) {
    if (op[0] == 'S') {
      unsigned seq, ovr; unsigned long t; unsigned a[3]; uint16_t adc[3];
      scanf("%u %lu %u %u %u %u", &seq, &t, &a[0], &a[1], &a[2], &ovr);
      for (int i = 0; i < 3; i++) adc[i] = (uint16_t)a[i];
      hex(out, bf_encode_sample(out, (uint16_t)seq, (uint32_t)t, adc, bf_sample_flags(adc, ovr)));
    } else if (op[0] == 'I') {
      unsigned type, rate, ovr, rxe; unsigned long period;
      scanf("%u %u %lu %u %u", &type, &rate, &period, &ovr, &rxe);
      hex(out, bf_encode_info(out, type, rate, period, ovr, rxe));
    } else if (op[0] == 'P') {
      unsigned rate;
      scanf("%u", &rate);
      printf("%u\n", bf_period_ticks((uint16_t)rate));
    } else if (op[0] == 'B') { /* one received byte */
      unsigned b;
      scanf("%x", &b);
      if (bf_rx_feed(&rx, (uint8_t)b)) {
        uint8_t n = bf_handle_command(&rx, &cfg, 7, out);
        cfg.new_ticks = 0;
        hex(out, n);
      }
    } else if (op[0] == 'E') {
      printf("errors %u rate %u period %lu\n", rx.errors, cfg.rate_hz,
             (unsigned long)cfg.period_us);
    }
  }
  return 0;
}
"""


@pytest.fixture(scope="module")
def harness(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cxx = shutil.which("g++") or shutil.which("c++")
    if cxx is None:
        pytest.fail(f"no host C++ compiler to check the sketch's codec: {SETUP_HINT} and g++")
    tmp = tmp_path_factory.mktemp("fingertips-host")
    src = tmp / "harness.cpp"
    src.write_text(HARNESS.replace("SKETCH", f'"{SKETCH}"'))
    exe = tmp / "harness"
    subprocess.run(
        [cxx, "-x", "c++", "-std=c++11", "-Wall", "-Wextra", "-Werror", "-Wno-unused-result",
         "-Wno-unused-function", str(src), "-o", str(exe)],
        check=True, capture_output=True, text=True,
    )
    return exe


def run(exe: Path, script: str) -> list[str]:
    done = subprocess.run([str(exe)], input=script, capture_output=True, text=True, check=True,
                          timeout=60)
    return done.stdout.splitlines()


def test_sample_and_info_frames_byte_identical(harness: Path) -> None:
    rng = np.random.default_rng(1)
    script, expected = [], []
    for _ in range(2000):
        seq, t = int(rng.integers(0, 1 << 16)), int(rng.integers(0, 1 << 32))
        adc = tuple(int(x) for x in rng.integers(0, 1024, 3))
        ovr = int(rng.integers(0, 2))
        script.append(f"S {seq} {t} {adc[0]} {adc[1]} {adc[2]} {ovr}")
        frame = p.SampleFrame(seq, t, adc, p.sample_flags(adc, overrun=bool(ovr)))  # type: ignore[arg-type]
        expected.append(p.encode_sample(frame).hex())
    for banner in (True, False):
        rate = int(rng.integers(p.MIN_RATE_HZ, p.MAX_RATE_HZ + 1))
        info = p.DeviceInfo(rate_hz=rate, period_us=p.period_us(rate), overruns=65535, rx_errors=3)
        script.append(f"I {2 if banner else 3} {rate} {p.period_us(rate)} 65535 3")
        expected.append(p.encode_info(info, banner=banner).hex())
    for rate in range(p.MIN_RATE_HZ, p.MAX_RATE_HZ + 1):
        script.append(f"P {rate}")
        expected.append(str(p.period_ticks(rate)))
    assert run(harness, "\n".join(script)) == expected


def test_command_handling_matches_the_simulator(harness: Path) -> None:
    """Valid, malformed and garbage command bytes: same replies, same error count."""
    rng = np.random.default_rng(2)
    chunks = [
        p.encode_identify(),
        p.encode_set_rate(1000),
        p.encode_set_rate(5),  # out of range
        p.encode_frame(p.FrameType.SET_RATE, b"\x01"),  # bad length
        p.encode_frame(p.FrameType.IDENTIFY, b"\x00"),  # bad length
        p.encode_frame(0x90, b"xyz"),  # unknown command
        b"\xa5\x5a\x81\x09" + bytes(12),  # too long for the receiver
        p.encode_set_rate(250)[:-1] + b"\x00",  # bad CRC
        b"\xa5\xa5\x5a\x82\x00\x60\xf5",  # doubled sync byte, then a valid identify
    ]
    stream = bytearray()
    for _ in range(300):
        stream += chunks[int(rng.integers(0, len(chunks)))]
        if rng.random() < 0.3:
            stream += rng.integers(0, 256, int(rng.integers(1, 20)), dtype=np.uint8).tobytes()
    stream += p.encode_set_rate(700)
    rx, cfg = BoardReceiver(), BoardConfig(p.DEFAULT_RATE_HZ, p.period_us(p.DEFAULT_RATE_HZ))
    expected = []
    for b in stream:
        if rx.feed(b):
            expected.append(handle_command(rx, cfg, 7).hex())
            cfg.new_ticks = 0
    expected.append(f"errors {rx.errors} rate {cfg.rate_hz} period {cfg.period_us}")
    got = run(harness, "\n".join(f"B {b:02x}" for b in stream) + "\nE\n")
    assert got == expected
    assert rx.errors > 0 and cfg.rate_hz == 700 and len(expected) > 100
