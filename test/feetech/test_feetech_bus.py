"""FeetechBus against the simulated servo bus over a real pty (SimCore with only the bus)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from bricard_hand_driver.errors import (
    ConfigurationError,
    HandTimeoutError,
    TransportError,
)
from bricard_hand_driver.feetech import STS, ErrorBit, FeetechBus, Miss, MissReason, ServoState
from bricard_hand_driver.sim.core import SimCore, send_control
from bricard_hand_driver.sim.hardware_sim import HardwareSim
from bricard_hand_driver.sim.pty_link import PtyLink
from bricard_hand_driver.sim.servo_bus_sim import SimulatedServoBus

IDS = (1, 2, 3, 4, 5, 6)
# Generous adapter margin: the simulator shares this process (and its GIL) and a loaded 2-core
# machine; at 20 ms, scans and retries missed replies at a load of 10.
# Tests about deadlines themselves use the default.
MARGIN = 0.1


class Sim:
    """A running simulator with just the servo bus; ``call`` runs on its loop thread."""

    def __init__(self, directory: Path, baud: int = 1_000_000, **kwargs: Any) -> None:
        self.core = SimCore()
        self.bus = SimulatedServoBus(PtyLink(directory / "servo", baud), **kwargs)
        self.bus.register_commands(self.core)
        self.core.add_device(self.bus)
        self.path = str(directory / "servo")

    def call(self, fn: Callable[[], Any]) -> Any:
        return self.core.call(fn)

    def command(self, name: str, **args: Any) -> Any:
        return self.core.call(lambda: self.core.command({"cmd": name, **args}))


@pytest.fixture
def make_sim(tmp_path: Path) -> Iterator[Callable[..., Sim]]:
    started: list[Sim] = []

    def make(**kwargs: Any) -> Sim:
        sim = Sim(tmp_path / f"s{len(started)}", **kwargs)
        (tmp_path / f"s{len(started)}").mkdir()
        sim.core.start()
        started.append(sim)
        return sim

    yield make
    for sim in started:
        sim.core.stop()


@pytest.fixture
def sim(make_sim: Callable[..., Sim]) -> Sim:
    return make_sim()


@pytest.fixture
def bus(sim: Sim) -> Iterator[FeetechBus]:
    with FeetechBus(sim.path, adapter_margin_s=MARGIN) as client:
        yield client


def wait_until(predicate: Callable[[], bool], timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("condition not met before the deadline")
        time.sleep(0.01)


def test_ping_and_scan(bus: FeetechBus) -> None:
    assert bus.ping(1)
    assert not bus.ping(9, retries=0)
    assert bus.scan(range(0, 12)) == list(IDS)


def test_connect_reads_configuration(make_sim: Callable[..., Sim]) -> None:
    sim = make_sim(register_overrides={2: {31: -100}, 3: {9: 1000, 11: 3000}})
    with FeetechBus(sim.path, adapter_margin_s=MARGIN) as bus:
        infos = bus.connect(IDS)
    assert set(infos) == set(IDS)
    assert infos[1].model_name == "STS3215" and infos[1].firmware == (3, 10)
    assert infos[2].position_offset == -100
    assert (infos[3].min_angle_limit, infos[3].max_angle_limit) == (1000, 3000)
    assert infos[1].lock == 1 and infos[1].response_status_level == 1


def test_connect_refuses_duplicates_and_missing_in_one_error(make_sim: Callable[..., Sim]) -> None:
    sim = make_sim(servo_ids=(1, 2, 2, 3))
    with FeetechBus(sim.path, adapter_margin_s=MARGIN) as bus, \
            pytest.raises(ConfigurationError) as err:
        bus.connect((1, 2, 3, 4))
    text = str(err.value)
    assert "servo 2: duplicate ID" in text and "servo 4: missing" in text
    assert "servo 1" not in text and "servo 3" not in text


def test_connect_refuses_mixed_byte_order(make_sim: Callable[..., Sim]) -> None:
    sim = make_sim(register_overrides={4: {2: 1}})
    with FeetechBus(sim.path, adapter_margin_s=MARGIN) as bus, \
            pytest.raises(ConfigurationError, match="mixed byte orders"):
        bus.connect(IDS)


def test_read_write_registers(bus: FeetechBus) -> None:
    assert bus.read(1, STS.MODEL_NUMBER) == 777
    bus.write(2, STS.GOAL_SPEED, -1234)  # sign-magnitude on the wire, signed here
    assert bus.read(2, STS.GOAL_SPEED) == -1234
    assert bus.read_raw(2, STS.GOAL_SPEED.address, 2) == bytes((1234 & 0xFF, 0x80 | 1234 >> 8))
    bus.write(3, STS.ACCELERATION, 50)
    assert bus.read(3, STS.ACCELERATION) == 50
    with pytest.raises(ValueError, match="acceleration: 300 is outside 0..254"):
        bus.write(3, STS.ACCELERATION, 300)
    with pytest.raises(ValueError, match="read-only"):
        bus.write(3, STS.PRESENT_POSITION, 1)


def test_sync_write_and_read_six(sim: Sim, bus: FeetechBus) -> None:
    bus.connect(IDS)
    bus.write_torque_enable(IDS, True)
    goals = {sid: 2048 + 100 * sid for sid in IDS}
    bus.sync_write_goals(goals, speed=3000, acceleration=0)

    def arrived() -> bool:
        states = bus.sync_read_state(IDS)
        return all(isinstance(s, ServoState) and abs(s.position - goals[i]) <= 1
                   for i, s in states.items())

    wait_until(arrived)
    states = bus.sync_read_state(IDS)
    assert list(states) == list(IDS)
    assert all(isinstance(s, ServoState) and s.voltage == 74 and s.error == 0
               for s in states.values())
    log = sim.command("servo_goal_log")
    assert {(row[1], row[2]) for row in log} == set(goals.items())
    assert sim.command("servo_limit_violations")["count"] == 0


def test_goal_outside_limits_is_refused_by_the_client(make_sim: Callable[..., Sim]) -> None:
    sim = make_sim(register_overrides={1: {9: 1000, 11: 3000}})
    with FeetechBus(sim.path, adapter_margin_s=MARGIN) as bus:
        bus.connect(IDS)
        with pytest.raises(ValueError, match="servo 1: goal 3500 is outside"):
            bus.sync_write_goals({1: 3500, 2: 2048})
        assert bus.clamp_goal(1, 3500) == 3000
        bus.write_raw(1, STS.GOAL_POSITION.address, bytes((3500 & 0xFF, 3500 >> 8)))
    assert sim.command("servo_limit_violations")["count"] == 1  # the raw write is recorded


def test_silent_servo_inside_sync_read(sim: Sim, bus: FeetechBus) -> None:
    sim.command("servo_silence", id=3)
    sim.call(lambda: sim.bus.set_error_bits(5, ErrorBit.OVERLOAD))
    states = bus.sync_read_state(IDS, retries=0)
    assert states[3] == Miss(3, MissReason.TIMEOUT)
    assert all(isinstance(states[i], ServoState) for i in (1, 2, 4, 5, 6))
    five = states[5]
    assert isinstance(five, ServoState) and five.error_names == ("overload",)
    stats = bus.stats
    assert stats.consecutive_misses[3] == 1 and stats.total_misses[3] == 1
    assert stats.consecutive_misses[4] == 0
    assert bus.read_status(5) == ErrorBit.OVERLOAD


def test_corrupted_replies_are_counted_and_retried(sim: Sim, bus: FeetechBus) -> None:
    sim.command("servo_corrupt", count=1)
    assert bus.read(1, STS.MODEL_NUMBER) == 777
    sim.command("servo_corrupt", count=1)
    states = bus.sync_read_state(IDS)
    assert all(isinstance(s, ServoState) for s in states.values())
    stats = bus.stats
    assert stats.checksum_errors == 2 and stats.retries == 2
    assert sum(stats.total_misses.values()) == 0


def test_timeouts_are_bounded_and_short(sim: Sim) -> None:
    with FeetechBus(sim.path) as bus:  # the default margin
        sim.command("servo_drop", count=3)
        start = time.monotonic()
        with pytest.raises(HandTimeoutError, match="servo 1: no reply after 3 tries"):
            bus.read(1, STS.MODEL_NUMBER)
        assert time.monotonic() - start < 0.15  # three deadlines of a few ms, not 3 x 50 ms
        assert bus.stats.timeouts >= 3 and bus.stats.retries >= 2
        assert bus.read(1, STS.MODEL_NUMBER) == 777
        assert bus.stats.consecutive_misses[1] == 0 and bus.stats.total_misses[1] == 1


def test_reconnect_after_the_port_vanishes(sim: Sim, bus: FeetechBus) -> None:
    assert bus.ping(1)
    sim.command("unplug", port="servo")
    with pytest.raises(TransportError):
        for _ in range(3):  # the first write may still land in the dying pty
            bus.read(1, STS.MODEL_NUMBER)
    with pytest.raises(TransportError):
        bus.reopen()  # the path is gone
    sim.command("replug", port="servo")
    bus.reopen()
    assert bus.read(1, STS.MODEL_NUMBER) == 777


def test_eeprom_write_unlocks_verifies_relocks(sim: Sim, bus: FeetechBus) -> None:
    bus.connect(IDS)
    bus.write_eeprom(2, STS.MAX_ANGLE_LIMIT, 3500)
    assert bus.read(2, STS.LOCK) == 1
    assert bus.goal_limits(2) == (0, 3500)
    bus.write(3, STS.MAX_ANGLE_LIMIT, 3600)  # locked: takes effect, not saved
    assert bus.read(3, STS.MAX_ANGLE_LIMIT) == 3600
    sim.command("servo_power_cycle")
    assert bus.read(2, STS.MAX_ANGLE_LIMIT) == 3500
    assert bus.read(3, STS.MAX_ANGLE_LIMIT) == 4095
    bus.write_eeprom(1, STS.POSITION_OFFSET, -300)
    sim.command("servo_power_cycle")
    assert bus.read(1, STS.POSITION_OFFSET) == -300


def test_set_id(bus: FeetechBus) -> None:
    bus.set_id(6, 9)
    assert bus.ping(9) and not bus.ping(6, retries=0)
    with pytest.raises(ConfigurationError, match="ID 1 answers"):
        bus.set_id(9, 1)


def test_adapter_echo_is_detected_and_discarded(make_sim: Callable[..., Sim]) -> None:
    sim = make_sim(echo=True)
    with FeetechBus(sim.path, adapter_margin_s=MARGIN) as bus:
        assert bus.read(1, STS.MODEL_NUMBER) == 777
        bus.sync_write_goals({1: 2048})  # no reply, but an echo to flush before the next read
        states = bus.sync_read_state(IDS)
        assert all(isinstance(s, ServoState) for s in states.values())
        states = bus.cycle({2: 2048}, IDS)
        assert all(isinstance(s, ServoState) for s in states.values())
        for _ in range(20):  # a late echo of a SYNC WRITE must not pass for a reply
            bus.sync_write_goals({3: 2048})
            assert bus.read(1, STS.MODEL_NUMBER) == 777
        assert bus.echo is True and bus.stats.echoes_discarded >= 20
        assert bus.stats.protocol_errors == 0


def test_concurrent_callers_share_the_port(bus: FeetechBus) -> None:
    errors: list[BaseException] = []

    def reader() -> None:
        try:
            for _ in range(40):
                assert all(isinstance(s, ServoState) for s in bus.sync_read_state(IDS).values())
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    def writer() -> None:
        try:
            for _ in range(40):
                assert bus.read(4, STS.MODEL_NUMBER) == 777
                bus.sync_write_goals({1: 2048})
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=reader), threading.Thread(target=writer)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors


def test_deadlines_scale_with_the_baud_rate(make_sim: Callable[..., Sim]) -> None:
    sim = make_sim(baud=115_200)
    # 98 bytes take 8.5 ms, more than the default 4 ms margin: only a computed deadline works
    with FeetechBus(sim.path, 115_200, retries=1) as bus:
        states = bus.sync_read_state(IDS)
        assert all(isinstance(s, ServoState) for s in states.values())
        assert bus.read_raw(1, 0, 40)[3:5] == (777).to_bytes(2, "little")


def test_cycle_against_hardware_sim_with_control_socket() -> None:
    starts = {1: 1500, 6: 2500}
    with HardwareSim(sensor=False, servo_initial_positions=starts) as hw, \
            FeetechBus(hw.servo_port, adapter_margin_s=MARGIN) as bus:
        bus.connect(IDS)
        states = bus.cycle({}, IDS)
        assert [s.position for s in states.values() if isinstance(s, ServoState)] == [
            starts.get(i, 2048) for i in IDS]
        bus.write_torque_enable(IDS, True)
        bus.cycle({1: 1600, 6: 2400}, IDS)
        assert hw.control_path is not None
        log = send_control(hw.control_path, {"cmd": "servo_goal_log"})
        assert [row[1:] for row in log] == [[1, 1600], [6, 2400]]
        assert send_control(hw.control_path, {"cmd": "servo_limit_violations"})["count"] == 0
        state = send_control(hw.control_path, {"cmd": "servo_state", "id": 1})[0]
        assert state["torque_enabled"] and state["goal_ticks"] == 1600


def test_url_transport_without_file_descriptor() -> None:
    with FeetechBus("loop://", retries=0) as bus:  # loop:// hears exactly what we send
        assert not bus.ping(1)
        assert bus.echo is True and bus.stats.echoes_discarded == 1 and bus.stats.timeouts == 1


def test_missing_port_is_a_transport_error(tmp_path: Path) -> None:
    with pytest.raises(TransportError, match="cannot open servo port"):
        FeetechBus(str(tmp_path / "nothing"))


def test_a_late_reply_to_a_timed_out_ping_is_no_twin(tmp_path: Path) -> None:
    """A busy host: the reply to the first PING arrives only after the second PING went out,
    together with that one's reply.  Two replies to one PING would mean a duplicate ID; the
    bus looks again on a quiet line before it believes that (a real twin stays one)."""
    import os
    import pty
    import select

    from bricard_hand_driver.feetech import codec

    master, slave = pty.openpty()
    tty = os.ttyname(slave)
    reply = codec.encode_packet(1, 0)  # a status packet: ID 1, no error
    pings: list[bytes] = []
    stop = threading.Event()

    def responder() -> None:
        buffer = b""
        while not stop.is_set():
            if not select.select((master,), (), (), 0.05)[0]:
                continue
            buffer += os.read(master, 256)
            while (n := buffer.find(codec.ping(1))) >= 0:
                buffer = buffer[n + len(codec.ping(1)):]
                pings.append(codec.ping(1))
                if len(pings) == 2:  # the first PING's reply, late, and the second's
                    os.write(master, reply + reply)
                elif len(pings) > 2:
                    os.write(master, reply)

    thread = threading.Thread(target=responder, daemon=True)
    thread.start()
    try:
        with FeetechBus(tty, adapter_margin_s=MARGIN) as bus:
            bus.open()
            assert bus._ping_count(1) == (1, 0)
        assert len(pings) == 3
    finally:
        stop.set()
        thread.join(2.0)
        os.close(master)
        os.close(slave)
