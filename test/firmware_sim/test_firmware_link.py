"""The driver's SensorLink against the real sketch in simavr, at real-time speed over a pty."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIG, BoardFactory, Build

from bricard_hand_driver.errors import HandTimeoutError
from bricard_hand_driver.sensor import protocol as p
from bricard_hand_driver.sensor.link import ForceSample, LinkState, SensorLink
from bricard_hand_driver.sim.firmware_board import (
    FirmwareBoard,
    code_for_millivolts,
    millivolts_for_code,
)


def pump(
    link: SensorLink, until: Callable[[list[ForceSample]], bool], timeout_s: float = 3.0
) -> list[ForceSample]:
    """Poll until ``until(samples so far)``; fail at the deadline."""
    try:
        return link.read_until(until, timeout_s)
    except HandTimeoutError as exc:
        pytest.fail(str(exc))


def after(board_time_s: float, n: int) -> Callable[[list[ForceSample]], bool]:
    """At least ``n`` samples taken after ``board_time_s``."""
    return lambda got: sum(s.board_time_s > board_time_s for s in got) >= n


def connect(board: FirmwareBoard) -> SensorLink:
    link = SensorLink(board.sensor_port, CONFIG, stale_after_s=0.1)
    link.connect(timeout_s=3.0)
    return link


def test_simavr_adc_transfer_is_inverted_exactly() -> None:
    for code in range(p.ADC_MAX + 1):
        assert code_for_millivolts(millivolts_for_code(code)) == code


def test_sensor_link_reads_the_forces_set_on_the_control_channel(
    make_board: BoardFactory,
) -> None:
    board = make_board()
    with connect(board) as link:
        info = link.device_info
        assert info is not None and info.rate_hz == p.DEFAULT_RATE_HZ
        assert info.firmware_version == p.FIRMWARE_VERSION
        origin_us = board.timer_origin_us()
        # rising forces only: the FSR model's hysteresis would lift the unloading branch
        for forces in ((0.0, 0.0, 0.0), (0.5, 1.5, 2.0), (3.0, 4.0, 8.0), (6.0, 9.0, 12.0)):
            codes = board.codes_for_forces(forces)
            change_s = (board.set_adc_codes(codes) - origin_us) * 1e-6
            settled = change_s + 0.1  # the config's 30 Hz low-pass: 5 time constants
            got = [s for s in pump(link, after(settled, 20)) if s.board_time_s > settled]
            for s in got:
                assert s.adc == tuple(codes)  # the emulated ADC read the datasheet's code
                for f, want in zip(s.forces_n, forces, strict=True):
                    assert f == pytest.approx(want, rel=0.05, abs=0.05)
        stats = link.parser.stats
        assert stats.lost == stats.crc_errors == stats.bytes_skipped == 0
        assert link.identify().overruns == 0


def test_a_host_command_changes_the_rate(make_board: BoardFactory) -> None:
    board = make_board()
    with connect(board) as link:
        for rate in (1000, 100, 700):
            ack = link.set_rate(rate)
            assert ack.status is p.AckStatus.OK and ack.rate_hz == rate
            assert ack.period_us == p.period_us(rate)
            t_ack = pump(link, lambda g: bool(g))[-1].board_time_s
            got = pump(link, after(t_ack + 2 * ack.period_us * 1e-6, 30), timeout_s=5.0)
            steady = [s for s in got if s.board_time_s > t_ack + 2 * ack.period_us * 1e-6]
            steps = np.diff([s.board_time_s for s in steady]) * 1e6
            assert np.allclose(steps, ack.period_us, atol=1e-3), (rate, set(steps.round(3)))
            seqs = [s.seq for s in steady]
            assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
        info = link.identify()
        assert (info.rate_hz, info.period_us) == (700, p.period_us(700)) == (700, 1428)
        with pytest.raises(ValueError):
            link.set_rate(5)  # refused by the host before it reaches the board
        assert link.parser.stats.lost == 0


def test_garbage_sent_to_the_firmware_does_not_stop_the_stream(
    make_board: BoardFactory,
) -> None:
    board = make_board()
    with connect(board) as link:
        before = pump(link, lambda g: len(g) >= 20)
        garbage = np.random.default_rng(9).integers(0, 256, 4096, dtype=np.uint8).tobytes()
        garbage += b"\xa5\x5a\x82\x00"  # a command cut short: the next bytes complete it
        fd = os.open(board.sensor_port, os.O_WRONLY | os.O_NOCTTY)
        try:
            os.write(fd, garbage)  # 45 ms of wire time into the board's receiver
        finally:
            os.close(fd)
        got = pump(link, lambda g: len(g) >= 100)  # 0.2 s of board time past the garbage
        info = link.identify()  # the receiver resynchronises on a later command
        assert info.rx_errors > 0 and info.overruns == 0
        assert info.rate_hz == p.DEFAULT_RATE_HZ  # no random byte run made a valid command
        seqs = [s.seq for s in before + got]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
        assert all(s.lost_before == 0 and not s.flags & p.SampleFlags.OVERRUN for s in got)
        assert link.parser.stats.lost == 0


def test_a_reset_sends_the_banner_and_the_link_follows(make_board: BoardFactory) -> None:
    board = make_board()
    with connect(board) as link:
        first = pump(link, lambda g: len(g) >= 5)
        banners = link.parser.stats.banners  # 1 if the link saw the boot, else 0
        board.reset()
        got = pump(link, lambda g: any(s.epoch > first[0].epoch for s in g))
        new = [s for s in got if s.epoch > first[0].epoch]
        assert new[0].seq == 0 and new[0].board_time_s == pytest.approx(0.002)
        assert link.parser.stats.banners == banners + 1 and link.parser.stats.resets == 1
        assert link.state is LinkState.STREAMING


def test_simulated_time_follows_the_wall_clock(make_board: BoardFactory) -> None:
    board = make_board(speed=1.0)
    time.sleep(0.2)  # start-up
    for speed in (0.5, 1.0):
        board.set_speed(speed)
        before, w0 = board.status(), time.monotonic()
        time.sleep(0.5)
        after, w1 = board.status(), time.monotonic()
        ratio = (after["sim_us"] - before["sim_us"]) * 1e-6 / (w1 - w0)
        assert ratio < speed * 1.05  # never ahead of the wall clock
        # and not behind it, unless the machine could not keep up (it then says so)
        assert ratio > speed * 0.9 or after["lag_resets"] > before["lag_resets"], ratio


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_harness_prints_one_json_line_and_exits_cleanly(
    firmware_build: Build, tmp_path: Path, sig: signal.Signals
) -> None:
    proc = subprocess.Popen(
        [str(firmware_build.harness), "--dir", str(tmp_path), str(firmware_build.elf)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stdout is not None
        ports = json.loads(proc.stdout.readline())
        assert ports["sensor_port"] == str(tmp_path / "sensor")
        assert ports["control"] == str(tmp_path / "control.sock")
        assert Path(ports["sensor_port"]).resolve() == Path(ports["pty"])
        time.sleep(0.2)  # the sketch boots and streams (nobody reads: bytes pile up)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=5.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert out == ""  # nothing but the one JSON line on stdout, ever
    assert not (tmp_path / "sensor").exists() and not (tmp_path / "control.sock").exists()
