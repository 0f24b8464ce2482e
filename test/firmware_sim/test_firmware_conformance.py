"""Conformance: the Python board (sim/sensor_board_sim.py) and the real sketch in simavr emit
the same bytes for the same ADC inputs and the same host commands at the same board times.

The firmware runs paused between events (``--fast --paused``), so every event happens at an
exact simulated instant; the Python board is driven at the same board times through a link
that only records.  Events sit between a slot's frame and the next tick, where the two agree
on the byte order too; inside the conversion window they differ in order only (see
``test_a_command_during_the_conversions_gets_the_same_answers``).
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import pytest
from conftest import BoardFactory, decode_all

from bricard_hand_driver.sensor import protocol as p
from bricard_hand_driver.sim.firmware_board import FirmwareBoard, PortDrain
from bricard_hand_driver.sim.pty_link import BITS_PER_BYTE
from bricard_hand_driver.sim.sensor_board_sim import SimulatedSensorBoard, boot_banner


class RecordingLink:
    """The part of PtyLink the Python board uses: wire timing, and the bytes in order."""

    baud = p.BAUD
    is_open = True

    def __init__(self) -> None:
        self.free_at = 0.0
        self.data = bytearray()

    def send(self, data: bytes, now: float, delay_s: float = 0.0) -> float:
        start = max(now + delay_s, self.free_at)
        self.free_at = start + len(data) * BITS_PER_BYTE / self.baud
        self.data += data
        return self.free_at


class FixedAdc:
    """Stands in for an FsrModel: the ADC code the test set, whatever the force."""

    def __init__(self, codes: list[int], channel: int) -> None:
        self.codes, self.channel = codes, channel

    def adc(self, _force: float) -> int:
        return self.codes[self.channel]

    def reset(self) -> None:
        pass


@dataclass(frozen=True)
class Event:
    t_us: int  # board time (the frames' t_us clock)
    codes: tuple[int, int, int] | None = None  # new ADC inputs from here on
    host_bytes: bytes = b""  # written by the host at t_us
    reset: bool = False


def run_python(codes0: Sequence[int], events: Sequence[Event], end_us: int) -> bytes:
    link = RecordingLink()
    board = SimulatedSensorBoard(link, seed=0)  # type: ignore[arg-type]
    codes = list(codes0)
    board.models = [FixedAdc(codes, ch) for ch in range(p.N_CHANNELS)]  # type: ignore[misc]
    origin = 0.0  # board time 0, in the Python board's clock
    board.tick(origin)
    for ev in events:
        at = origin + ev.t_us * 1e-6
        board.tick(at)
        if ev.codes is not None:
            codes[:] = ev.codes
        if ev.host_bytes:
            board.on_receive(ev.host_bytes, at + len(ev.host_bytes) * 10e-6)
        if ev.reset:
            board.reset(at)
            origin = at
    board.tick(origin + end_us * 1e-6)
    return bytes(link.data)



def run_firmware(
    board: FirmwareBoard, codes0: Sequence[int], events: Sequence[Event], end_us: int
) -> bytes:
    reader = PortDrain(board.sensor_port)  # opened before the boot: nothing is missed
    board.set_adc_codes(codes0)
    board.run_until(3000)  # boot (~0.7 ms), the timer, its first tick
    origin = board.timer_origin_us()  # the sketch's board time 0 in simulated time
    rx = board.status()["rx_bytes"]
    for ev in events:
        status = board.run_until(origin + ev.t_us)
        assert status["sim_us"] == pytest.approx(origin + ev.t_us, abs=0.5)
        if ev.codes is not None:
            board.set_adc_codes(ev.codes)
        if ev.host_bytes:
            reader.port.write(ev.host_bytes)
            rx += len(ev.host_bytes)
            deadline = time.monotonic() + 2.0
            while board.status()["rx_bytes"] < rx:  # in the harness before time goes on
                assert time.monotonic() < deadline
                time.sleep(0.001)
        if ev.reset:
            board.reset()
            board.run_until(board.status()["sim_us"] + 3000)  # boot, timer, first tick
            origin = board.timer_origin_us()
    board.run_until(origin + end_us)
    return reader.close()


def garbage_without_sync(n: int, seed: int) -> bytes:
    raw = np.random.default_rng(seed).integers(0, 256, n, dtype=np.uint8).tobytes()
    return bytes(b for b in raw if b != p.SYNC0)


def bad_crc(frame: bytes) -> bytes:
    return frame[:-1] + bytes([frame[-1] ^ 0xFF])


# Board times.  The sketch queues a slot's frame ~0.72 ms after its tick and acts on a
# command ~0.1-0.2 ms after its last byte (its own code runs).  At <= 500 Hz the events go
# between the two (tick + 1.2 to 2.5 ms), where both boards agree byte for byte.
COMMANDS = [
    Event(11_400, codes=(1019, 1020, 300), host_bytes=p.encode_identify()),
    Event(21_400, host_bytes=p.encode_set_rate(250)),  # from the slot after 22 000 on: 4 ms
    Event(32_000, codes=(0, 1, 1022), host_bytes=(
        p.encode_frame(p.FrameType.SET_RATE, b"\x05")  # BAD_LENGTH
        + p.encode_set_rate(5) + p.encode_set_rate(2000)  # BAD_VALUE twice
        + p.encode_frame(0x90)  # UNKNOWN_COMMAND
        + p.encode_frame(p.FrameType.IDENTIFY, b"\x00")  # BAD_LENGTH
    )),
    Event(40_000, host_bytes=(
        b"\xa5\x5a\x81\x09"  # LEN 9 > 8: an rx_error, the hunt restarts
        + bad_crc(p.encode_set_rate(100))  # an rx_error, no reply
        + p.encode_frame(p.FrameType.SAMPLE, bytes(13))  # a board type, LEN 13: rx_error
        + p.encode_frame(p.FrameType.ACK, bytes(8))  # a board type that fits: UNKNOWN
        + garbage_without_sync(60, seed=7)
        + b"\xa5\xa5\x5a\x82\x00" + p.encode_identify()[4:]  # A5 A5 5A still syncs: INFO
    )),
    Event(48_000, codes=(512, 600, 700), host_bytes=p.encode_set_rate(100)),  # 50 000, 60 000
    Event(61_500, host_bytes=p.encode_set_rate(10)),  # ticks 70 000 (old period), 170 000
    Event(72_000, codes=(1023, 0, 1020), host_bytes=p.encode_identify()),
    Event(172_500, codes=(5, 6, 7), host_bytes=p.encode_set_rate(700)),  # 270 000, +1428...
]
COMMANDS_END_US = 270_000 + 5 * 1428 + 1200  # the frame of tick 277 140 is out, no later tick

# At 1 kHz a command has to arrive early in the slot to be acted on before the next tick:
# inside the conversions, where the two boards order the reply and the sample differently.
FAST_COMMANDS = [
    Event(11_400, host_bytes=p.encode_set_rate(1000)),  # ticks 12 000 (old period), 13 000
    Event(19_800, codes=(9, 99, 999)),  # after the 19 000 conversions (the sketch reads the
    # inputs 0.2-0.6 ms after the tick, the Python board at the tick: keep changes outside)
    Event(20_100, host_bytes=p.encode_identify()),
    Event(30_100, host_bytes=p.encode_set_rate(500)),  # ticks 31 000 (old period), 33 000
]
FAST_END_US = 40_000


@pytest.fixture
def fast_board(make_board: BoardFactory) -> Iterator[FirmwareBoard]:
    yield make_board(fast=True, paused=True)


def split(frames: list[p.Frame]) -> tuple[list[p.Frame], list[p.Frame]]:
    samples = [f for f in frames if isinstance(f, p.SampleFrame)]
    return samples, [f for f in frames if not isinstance(f, p.SampleFrame)]


def test_same_banner_samples_and_answers_to_host_commands(fast_board: FirmwareBoard) -> None:
    codes0 = (0, 512, 1023)
    fw = run_firmware(fast_board, codes0, COMMANDS, COMMANDS_END_US)
    py = run_python(codes0, COMMANDS, COMMANDS_END_US)
    assert fw[: p.INFO_FRAME_LEN] == py[: p.INFO_FRAME_LEN] == boot_banner()
    fw_samples, fw_replies = split(decode_all(fw))
    py_samples, py_replies = split(decode_all(py))
    assert fw_replies == py_replies  # banner, INFO (with rx_errors), every ACK
    kinds = [type(f) for f in fw_replies]
    assert (kinds.count(p.BannerFrame), kinds.count(p.InfoFrame), kinds.count(p.AckFrame)) == (
        1, 3, 10)
    assert fw_replies[-2] == p.InfoFrame(p.DeviceInfo(rate_hz=10, period_us=100_000, rx_errors=3))
    assert fw_samples == py_samples  # seq, t_us, the three codes, the flags
    assert fw_samples[-1].t_us == 277_140 and {s.flags for s in fw_samples} == {0, 2, 4, 5}
    assert fw == py  # and byte for byte, in the same order


def test_a_reset_boots_both_the_same_way(fast_board: FirmwareBoard) -> None:
    events = [Event(7_300, codes=(10, 20, 30), reset=True), Event(5_300, codes=(40, 50, 60))]
    fw = run_firmware(fast_board, (1, 2, 3), events, 9_500)
    py = run_python((1, 2, 3), events, 9_500)
    assert fw == py
    assert fw.count(boot_banner()) == 2


def test_at_1khz_same_frames_but_the_sketch_replies_before_a_converting_sample(
    fast_board: FirmwareBoard,
) -> None:
    """A command acted on between a tick and its frame: the same frames, not the same order.

    The sketch writes a reply at once and a sample when its six conversions are done, so a
    reply to a command that completes during the conversions goes first.  The Python board
    queues the sample at the tick and the reply behind it.  The sketch's order is the one
    PROTOCOL.md section 3 describes (the frame is ready 624 us after the tick).
    """
    fw = run_firmware(fast_board, (100, 200, 300), FAST_COMMANDS, FAST_END_US)
    py = run_python((100, 200, 300), FAST_COMMANDS, FAST_END_US)
    fw_frames, py_frames = decode_all(fw), decode_all(py)
    assert split(fw_frames) == split(py_frames)
    t_us = [f.t_us for f in split(fw_frames)[0]]
    assert t_us[4:9] == [10_000, 12_000, 13_000, 14_000, 15_000]
    assert t_us[-5:] == [31_000, 33_000, 35_000, 37_000, 39_000]

    def reply_after(frames: list[p.Frame], reply: type) -> int | None:
        """t_us of the sample just before the first ``reply`` frame after the banner."""
        i = next(i for i, f in enumerate(frames) if isinstance(f, reply))
        before = [f for f in frames[:i] if isinstance(f, p.SampleFrame)]
        return before[-1].t_us if before else None

    assert reply_after(fw_frames, p.InfoFrame) == 19_000  # INFO, then the 20 000 sample
    assert reply_after(py_frames, p.InfoFrame) == 20_000  # the 20 000 sample, then INFO
