"""The simulated fingertip board, driven directly (no pty, no threads): bytes and timing."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from bricard_hand_driver.sensor import protocol as p
from bricard_hand_driver.sensor.fsr_model import FsrParams
from bricard_hand_driver.sensor.parser import ParsedSample, StreamParser
from bricard_hand_driver.sim.core import SimCore
from bricard_hand_driver.sim.sensor_board_sim import SimulatedSensorBoard, boot_banner


@dataclass
class FakeLink:
    """Records what the board queues: (time the last byte arrives, bytes)."""

    baud: int = p.BAUD
    is_open: bool = True
    sent: list[tuple[float, bytes]] = field(default_factory=list)
    _free_at: float = 0.0

    def send(self, data: bytes, now: float, delay_s: float = 0.0) -> float:
        start = max(now + delay_s, self._free_at)
        self._free_at = start + len(data) * 10 / self.baud
        self.sent.append((self._free_at, data))
        return self._free_at

    def wire(self) -> bytes:
        return b"".join(d for _, d in self.sent)


QUIET = tuple(FsrParams(c=m, d=1.3, noise_lsb=0.0) for m in (0.01, 0.02, 0.03))


def make(**kw: object) -> tuple[SimulatedSensorBoard, FakeLink]:
    link = FakeLink()
    board = SimulatedSensorBoard(link, seed=3, sensors=QUIET, **kw)  # type: ignore[arg-type]
    return board, link


def parse(data: bytes) -> list:
    return StreamParser().feed(data)


def samples(data: bytes) -> list[ParsedSample]:
    return [x for x in parse(data) if isinstance(x, ParsedSample)]


def test_boot_banner_then_frames_on_the_timer() -> None:
    board, link = make()
    board.tick(100.0)
    board.tick(100.0101)  # 10.1 ms: five 2 ms slots
    assert link.sent[0][1] == boot_banner() == p.encode_info(p.DeviceInfo(), banner=True)
    got = samples(link.wire())
    assert [(s.seq, s.t_us) for s in got] == [(k, 2000 * (k + 1)) for k in range(5)]
    # each frame leaves after its six conversions plus its own wire time
    first_due = link.sent[1][0]
    assert first_due == pytest.approx(100.002 + p.SAMPLE_READY_US * 1e-6 + 19e-5)


def test_forces_reach_the_adc_through_the_model() -> None:
    board, link = make()
    board.tick(0.0)
    board.set_forces([0.0, 2.0, 8.0])
    board.tick(0.004)
    adc = samples(link.wire())[-1].adc
    assert adc[0] <= 1 and 0 < adc[1] < adc[2] < 1020
    board.force_source = lambda t: (1.0, 1.0, 1.0) if t < 0.007 else (9.0, 9.0, 9.0)
    board.tick(0.008)
    last = samples(link.wire())[-2:]
    assert last[0].adc != last[1].adc


def test_set_rate_applies_from_the_next_slot_and_acks() -> None:
    board, link = make()
    board.tick(0.0)
    board.tick(0.0045)
    board.on_receive(p.encode_set_rate(1000), 0.0049)
    board.tick(0.0081)
    out = parse(link.wire())
    acks = [x for x in out if isinstance(x, p.AckFrame)]
    assert acks == [p.AckFrame(0x81, p.AckStatus.OK, 1000, 1000)]
    times = [s.t_us for s in out if isinstance(s, ParsedSample)]
    assert times == [2000, 4000, 6000, 7000, 8000]  # the 4..6 ms slot still used 2 ms


def test_identify_bad_commands_and_garbage() -> None:
    board, link = make()
    board.tick(0.0)
    board.on_receive(b"\x00\xff\xa5garbage" + p.encode_identify(), 0.001)
    board.on_receive(p.encode_set_rate(5) + p.encode_frame(0x90), 0.0012)
    board.on_receive(p.encode_set_rate(250)[:-1] + b"\x00", 0.0013)  # bad CRC: no reply
    replies = [x for x in parse(link.wire()) if not isinstance(x, ParsedSample)]
    assert isinstance(replies[1], p.InfoFrame) and replies[1].info.rx_errors == 0
    assert replies[2] == p.AckFrame(0x81, p.AckStatus.BAD_VALUE, 500, 2000)
    assert replies[3] == p.AckFrame(0x90, p.AckStatus.UNKNOWN_COMMAND, 500, 2000)
    assert len(replies) == 4 and board.status()["rx_errors"] == 1


def test_stall_drops_slots_and_flags_overrun() -> None:
    board, link = make()
    board.tick(0.0)
    board.tick(0.0041)
    board.set_stall(True)
    board.on_receive(p.encode_identify(), 0.005)  # waits in the RX ring
    board.tick(0.0101)
    n_before = len(link.sent)
    board.set_stall(False)
    board.tick(0.0121)
    got = samples(link.wire())
    resumed = got[-1]
    assert resumed.seq == 5 and resumed.lost_before == 3
    assert resumed.flags & p.SampleFlags.OVERRUN
    assert any(isinstance(p.decode_frame(d), p.InfoFrame) for _, d in link.sent[n_before:])
    assert board.stats.slots_overrun == 3


def test_drop_and_corrupt_are_seeded_and_counted() -> None:
    runs = []
    for _ in range(2):
        board, link = make()
        board.set_drop(0.1)
        board.set_corrupt(0.01)
        board.tick(0.0)
        board.tick(2.0)
        runs.append(link.wire())
        assert board.stats.frames_dropped > 50 and board.stats.bytes_corrupted > 100
    assert runs[0] == runs[1]
    parser = StreamParser(require_handshake=False)
    parser.feed(runs[0])
    assert parser.stats.lost > 50 and parser.stats.crc_errors > 0
    with pytest.raises(ValueError):
        board.set_drop(1.5)


def test_reset_and_power_cycle() -> None:
    board, link = make()
    board.tick(0.0)
    board.tick(0.0101)
    board.reset(0.011)
    board.tick(0.0151)
    parser = StreamParser()
    out = parser.feed(link.wire())
    assert parser.stats.resets == 1
    assert [s.seq for s in out if isinstance(s, ParsedSample)][-2:] == [0, 1]
    board.reset(0.016, banner=False)
    board.set_forces([5.0, 5.0, 5.0])  # else the new frames equal the old ones byte for byte
    board.tick(0.0201)
    parser.feed(link.wire()[len(link.wire()) - 2 * p.SAMPLE_FRAME_LEN:])
    assert parser.stats.seq_restarts == 1
    link.is_open = False  # unplugged: no power
    board.tick(0.03)
    n = len(link.sent)
    board.tick(0.05)
    assert len(link.sent) == n
    link.is_open = True
    board.tick(0.06)
    assert link.sent[n][1] == boot_banner() and board.stats.boots == 4


def test_boot_delay_keeps_the_board_silent() -> None:
    board, link = make(boot_delay_s=0.5)
    board.tick(0.0)
    board.on_receive(p.encode_identify(), 0.1)  # the bootloader eats it
    board.tick(0.49)
    assert [d for _, d in link.sent] == [boot_banner()]
    assert link.sent[0][0] > 0.5
    assert samples(link.wire()) == []


def test_control_commands_registered() -> None:
    core = SimCore()
    board, _link = make()
    board.register_commands(core)
    core.command({"cmd": "sensor_set_forces", "forces": [1, 2, 3]})
    core.command({"cmd": "sensor_corrupt", "fraction": 0.5})
    core.command({"cmd": "sensor_drop", "fraction": 0.25})
    core.command({"cmd": "sensor_stall", "on": True})
    status = core.command({"cmd": "sensor_status"})
    assert status["forces"] == [1.0, 2.0, 3.0] and status["stalled"]
    assert (status["corrupt_fraction"], status["drop_fraction"]) == (0.5, 0.25)
    core.command({"cmd": "sensor_reset", "banner": False, "boot_delay_s": 0.0})
    core.command({"cmd": "sensor_garbage", "n": 10})
    assert board.stats.garbage_bytes == 10
    with pytest.raises(ValueError, match="record_sends"):
        core.command({"cmd": "sensor_sent_log"})
