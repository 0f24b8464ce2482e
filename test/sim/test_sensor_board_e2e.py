"""End to end over a pty: the simulated board (in a SimCore of its own) and SensorLink."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from bricard_hand_driver.errors import HandTimeoutError
from bricard_hand_driver.sensor import protocol as p
from bricard_hand_driver.sensor.calibration import CalibrationConfig
from bricard_hand_driver.sensor.link import BackgroundReader, ForceSample, LinkState, SensorLink
from bricard_hand_driver.sim.core import SimCore
from bricard_hand_driver.sim.pty_link import PtyLink
from bricard_hand_driver.sim.sensor_board_sim import SimulatedSensorBoard

REPO = Path(__file__).resolve().parents[2]
CONFIG = CalibrationConfig.from_parameters(
    yaml.safe_load((REPO / "config" / "sensors.yaml").read_text())
)


@pytest.fixture
def sim(tmp_path: Path) -> Iterator[tuple[SimCore, SimulatedSensorBoard]]:
    core = SimCore()
    board = SimulatedSensorBoard(PtyLink(tmp_path / "sensor", p.BAUD), seed=5)
    board.register_commands(core)
    core.add_device(board)
    core.start()
    yield core, board
    core.stop()


def cmd(core: SimCore, name: str, **args: object) -> Any:
    return core.call(lambda: core.command({"cmd": name, **args}))


def open_link(board: SimulatedSensorBoard, **kw: object) -> SensorLink:
    link = SensorLink(str(board.link.path), CONFIG, stale_after_s=0.05, **kw)  # type: ignore[arg-type]
    return link


def pump(
    link: SensorLink, until: Callable[[list[ForceSample]], bool], timeout_s: float = 2.0
) -> list[ForceSample]:
    """Poll until ``until(samples so far)``; fail at the deadline."""
    try:
        return link.read_until(until, timeout_s)
    except HandTimeoutError as exc:
        pytest.fail(str(exc))


def wait_for(condition: Callable[[], object], timeout_s: float = 2.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail("condition not met before the deadline")
        time.sleep(0.005)


def board_time_window(seconds: float) -> Callable[[list[ForceSample]], bool]:
    return lambda got: bool(got) and got[-1].board_time_s - got[0].board_time_s >= seconds


def test_calibrated_forces_match_the_simulated_force(
    sim: tuple[SimCore, SimulatedSensorBoard],
) -> None:
    core, board = sim
    with open_link(board) as link:
        link.connect(timeout_s=2.0)
        start = time.monotonic() + 0.05

        def ramp(t: float) -> tuple[float, float, float]:
            x = min(max(t - start, 0.0), 0.6) / 0.6  # 0 -> 1 over 0.6 s, then hold
            return (0.5 + 7.5 * x, 1.0 + 3.0 * x, 0.3 + 11.7 * x)

        core.call(lambda: setattr(board, "force_source", ramp))
        got = pump(link, lambda g: bool(g) and g[-1].host_time > start + 0.8, timeout_s=3.0)
        t0 = board.boot_time
        checked = 0
        for s in got:
            t = t0 + s.board_time_s
            if t < start + 0.02:  # before the ramp reached the filter
                continue
            truth = ramp(t - 1.0 / (2 * math.pi * CONFIG.filter_cutoff_hz))  # filter lag
            for f, want in zip(s.forces_n, truth, strict=True):
                assert f == pytest.approx(want, rel=0.05, abs=0.05)
            checked += 1
        assert checked > 300
        assert link.parser.stats.lost == link.parser.stats.crc_errors == 0


def test_banner_wait_trusts_nothing_before_it(sim: tuple[SimCore, SimulatedSensorBoard]) -> None:
    core, board = sim
    wait_for(lambda: cmd(core, "sensor_status")["frames_sent"] >= 5)  # the boot banner is gone
    with open_link(board, identify_after_s=math.inf) as link:  # never ask: wait for a banner
        link.open(time.monotonic())
        deadline = time.monotonic() + 0.15
        while time.monotonic() < deadline:
            link.wait_readable(0.02)
            assert link.poll(time.monotonic()) == []
        assert link.state is LinkState.CONNECTING
        assert link.parser.stats.untrusted_samples > 20
        cmd(core, "sensor_reset", boot_delay_s=0.05)  # e.g. the DTR reset of a real Nano
        got = pump(link, lambda g: len(g) >= 5)
        assert link.state is LinkState.STREAMING and link.stats.handshakes == 1
        assert got[0].seq < 3 and got[0].lost_before == got[0].seq
        assert [s.seq for s in got] == list(range(got[0].seq, got[0].seq + len(got)))


def test_port_vanishes_and_comes_back(sim: tuple[SimCore, SimulatedSensorBoard]) -> None:
    core, board = sim
    with open_link(board, reopen_interval_s=0.05) as link:
        link.connect(timeout_s=2.0)
        pump(link, lambda g: len(g) >= 10)
        cmd(core, "unplug", port="sensor")
        pump(link, lambda _g: link.state is LinkState.DISCONNECTED)
        assert link.is_stale(time.monotonic())
        time.sleep(0.1)  # stay unplugged across a few reopen attempts
        link.poll(time.monotonic())
        assert link.stats.open_failures >= 1
        cmd(core, "replug", port="sensor")
        got = pump(link, lambda g: len(g) >= 10, timeout_s=3.0)
        assert link.state is LinkState.STREAMING and not link.is_stale(time.monotonic())
        assert link.stats.disconnects == 1 and link.stats.handshakes == 2
        assert all(s.epoch == got[0].epoch for s in got)


def test_stale_detection_on_a_stalled_stream(sim: tuple[SimCore, SimulatedSensorBoard]) -> None:
    core, board = sim
    with open_link(board) as link:
        link.connect(timeout_s=2.0)
        pump(link, lambda g: len(g) >= 10)
        cmd(core, "sensor_stall", on=True)
        pump(link, lambda _g: link.is_stale(time.monotonic()))
        link.poll(time.monotonic())
        assert link.stats.stale_events == 1 and link.state is LinkState.STREAMING
        cmd(core, "sensor_stall", on=False)
        got = pump(link, lambda g: len(g) >= 1)
        assert got[0].lost_before > 10 and got[0].flags & p.SampleFlags.OVERRUN
        assert link.parser.stats.lost_on_board == link.parser.stats.lost > 10
        assert not link.is_stale(time.monotonic())


def test_reset_mid_stream_detected(sim: tuple[SimCore, SimulatedSensorBoard]) -> None:
    core, board = sim
    with open_link(board) as link:
        link.connect(timeout_s=2.0)
        before = pump(link, lambda g: len(g) >= 100)
        cmd(core, "sensor_reset")
        after = pump(link, lambda _g: link.parser.stats.resets == 1)
        after += pump(link, lambda g: len(g) >= 5)
        assert after[-1].epoch == before[-1].epoch + 1 and after[-1].seq < 50
        assert link.parser.stats.seq_restarts == 0
        pump(link, lambda g: len(g) >= 100)
        cmd(core, "sensor_set_forces", forces=[2.0, 2.0, 2.0])
        cmd(core, "sensor_reset", banner=False)  # the banner is lost: only the seq tells
        pump(link, lambda _g: link.parser.stats.resets == 2)
        assert link.parser.stats.seq_restarts == 1


def test_set_rate_identify_and_background_reader(
    sim: tuple[SimCore, SimulatedSensorBoard],
) -> None:
    _core, board = sim
    with open_link(board) as link:
        info = link.connect(timeout_s=2.0)
        assert (info.rate_hz, info.period_us, info.r_fixed_ohm) == (500, 2000, p.R_FIXED_OHM)
        ack = link.set_rate(1000)
        assert (ack.status, ack.period_us) == (p.AckStatus.OK, 1000)
        assert link.identify().rate_hz == 1000
        link.poll(time.monotonic())  # drop what was read while waiting: some is at 2 ms
        with BackgroundReader(link) as reader:
            got: list[ForceSample] = []
            deadline = time.monotonic() + 2.0
            while len(got) < 200 and time.monotonic() < deadline:
                time.sleep(0.02)  # the consumer's own pace; the reader thread does the waiting
                got += reader.drain()
        times = [s.board_time_s for s in got]
        steps = {round((b - a) * 1e6) for a, b in zip(times, times[1:], strict=False)}
        assert steps == {1000}


def test_corrupted_wire_never_yields_wrong_forces(
    sim: tuple[SimCore, SimulatedSensorBoard],
) -> None:
    core, board = sim
    cmd(core, "sensor_set_forces", forces=[3.0, 3.0, 3.0])
    with open_link(board) as link:
        link.connect(timeout_s=2.0)
        cmd(core, "sensor_corrupt", fraction=0.01)
        got = pump(link, board_time_window(0.5))
        stats = link.parser.stats
        assert stats.crc_errors + stats.length_errors > 0 and stats.lost > 0
        late = [s for s in got if s.board_time_s > got[0].board_time_s + 0.05]
        assert all(f == pytest.approx(3.0, rel=0.05) for s in late for f in s.forces_n)
