"""HandIO's two links are independent: neither waits for the other's lock.

The driver reads the servos on its bus thread and the fingertip board on its sensor thread;
a fingertip sample must not wait behind a servo read (that would add a bus transaction to
every contact), and a goal must not wait behind the sensor board.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from bricard_hand_driver.hand_io import HandIO, HandIOSettings
from bricard_hand_driver.sensor_params import default_calibration
from bricard_hand_driver.sim.hardware_sim import HardwareSim
from bricard_hand_driver.stack.faults.fault_stack import INITIAL, configured_hand

from .test_hand_io_faults import rig  # noqa: F401 - the fixture


def _goals_of(sim: HardwareSim, servo_id: int, since: float, settle_s: float = 0.3) -> list[int]:
    """The goals the simulated servo received since ``since``, after its bytes have landed."""
    time.sleep(settle_s)  # the simulator logs what it has read off the pty by now
    return [int(g[2]) for g in sim.command("servo_goal_log", since=since) if int(g[1]) == servo_id]


def _while_held(lock: Any, call: Callable[[], Any]) -> Any:
    """Run ``call`` in this thread while another thread holds ``lock``; fail if it blocks."""
    held, release = threading.Event(), threading.Event()

    def holder() -> None:
        with lock:
            held.set()
            release.wait(10.0)

    thread = threading.Thread(target=holder, daemon=True)
    thread.start()
    assert held.wait(5.0)
    result: list[Any] = []
    worker = threading.Thread(target=lambda: result.append(call()), daemon=True)
    worker.start()
    worker.join(5.0)
    blocked = worker.is_alive()
    release.set()
    thread.join(5.0)
    worker.join(5.0)
    assert not blocked, "the call waited for the other link's lock"
    return result[0]


def test_fingertip_samples_do_not_wait_for_the_servo_bus(
        rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    _, io = rig
    deadline = time.monotonic() + 5.0
    samples: tuple[Any, ...] = ()
    while not samples and time.monotonic() < deadline:
        io.wait_sensor(0.01)
        samples = _while_held(io._lock, lambda: io.poll_sensor(time.monotonic())).samples
    assert samples, "no fingertip sample while the servo bus was busy"
    assert len(samples[-1].forces_n) == 3


def test_a_goal_does_not_wait_for_the_sensor_board(
        rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    _, io = rig
    io.read_servos(time.monotonic())
    present = {j.name: j.position for j in io.read_servos(time.monotonic()).joints}
    goals = _while_held(io._sensor_lock, lambda: io.set_targets({"finger_1": present["finger_1"]}))
    assert set(goals) == {4}


def test_the_driver_s_two_paths_read_servos_and_sensor_apart(
        rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    """The bus thread's ``read_servos`` is one cycle of every servo; the sensor thread's
    ``poll_sensor`` takes the board's samples on its own, whatever the bus does."""
    _, io = rig
    before = io.stats.cycles
    servos = io.read_servos(time.monotonic())
    assert io.stats.cycles == before + 1
    assert servos.servo_connected and all(j.fresh for j in servos.joints)
    assert len(servos.joints) == 6
    io.poll_sensor(time.monotonic())  # what arrived before
    io.wait_sensor(0.5)
    deadline = time.monotonic() + 5.0
    sensor = io.poll_sensor(time.monotonic())
    while not sensor.samples and time.monotonic() < deadline:  # a frame, however late
        io.wait_sensor(0.1)
        sensor = io.poll_sensor(time.monotonic())
    assert sensor.samples and not sensor.stale
    assert io.stats.cycles == before + 1  # polling the board is no bus cycle


def test_servos_work_without_the_sensor_board_and_forces_come_when_it_does() -> None:
    hand = configured_hand()
    limits = {s.servo_id: (s.min_ticks, s.max_ticks) for s in hand.servos}
    with HardwareSim(servo_initial_positions=dict(INITIAL), servo_angle_limits=limits,
                     physics=False, control_socket=False) as sim:
        assert sim.sensor_port is not None
        sim.command("unplug", port="sensor")
        # the rig's reply margin (test_hand_io_faults.rig): this checks the link rule, and the
        # simulator answers from this process's threads (a 10 ms margin failed at load 45)
        io = HandIO(HandIOSettings(sim.servo_port, sim.sensor_port, adapter_margin_s=0.1,
                                   reconnect_interval_s=0.05), hand, default_calibration())
        try:
            io.configure(time.monotonic())  # no board: not an error for the servos
            assert "sensor" in io.sensor_problem or sim.sensor_port in io.sensor_problem
            io.activate()
            present = {j.name: j.position for j in io.read_servos(time.monotonic()).joints}
            assert io.set_targets({"finger_1": present["finger_1"]})
            assert io.poll_sensor(time.monotonic()).stale
            sim.command("replug", port="sensor")
            deadline = time.monotonic() + 5.0
            samples: tuple[Any, ...] = ()
            while not samples:
                assert time.monotonic() < deadline, f"no samples: {io.sensor.stats}"
                io.wait_sensor(0.02)
                result = io.poll_sensor(time.monotonic())
                samples = () if result.stale else result.samples
        finally:
            io.cleanup()


def test_a_goal_during_the_servo_read_is_written_as_the_read_ends(
        rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    sim, io = rig
    present = {j.name: j.position for j in io.read_servos(time.monotonic()).joints}
    target = present["finger_2"] + 0.05
    mark = time.monotonic()
    # the cycle holds the servo lock: the call returns at once, nothing is written yet
    goals = _while_held(io._lock, lambda: io.set_targets({"finger_2": target}))
    assert set(goals) == {5}
    assert _goals_of(sim, 5, mark, 0.05) == []
    io.read_servos(time.monotonic())  # the read ends: the handed-over goal goes out
    assert _goals_of(sim, 5, mark) == [goals[5]]


def test_a_stop_drops_a_handed_over_goal(rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    sim, io = rig
    present = {j.name: j.position for j in io.read_servos(time.monotonic()).joints}
    mark = time.monotonic()
    goals = _while_held(io._lock,
                        lambda: io.set_targets({"finger_3": present["finger_3"] + 0.1}))
    assert io.stop()
    io.read_servos(time.monotonic())
    io.read_servos(time.monotonic())
    written = set(_goals_of(sim, 6, mark))
    assert goals[6] not in written, "the stop's hold was followed by the dropped goal"
    assert written, "the stop's hold was written"


def test_a_handed_over_goal_is_checked_again_when_written(
        rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    sim, io = rig
    present = {j.name: j.position for j in io.read_servos(time.monotonic()).joints}
    _while_held(io._lock, lambda: io.set_targets({"finger_1": present["finger_1"] + 0.1}))
    io.disable_torque()  # relaxed in between: the goal must not be written
    mark = time.monotonic()
    rejected = io.stats.goals_rejected
    io.read_servos(time.monotonic())
    assert _goals_of(sim, 4, mark) == []
    assert io.stats.goals_rejected == rejected + 1


def test_a_handed_over_goal_never_lands_after_a_newer_one(
        rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    """Handed over after the cycle's last flush, then a newer direct goal: one write, newest."""
    sim, io = rig
    present = {j.name: j.position for j in io.read_servos(time.monotonic()).joints}
    mark = time.monotonic()
    older = _while_held(io._lock, lambda: io.set_targets({"finger_2": present["finger_2"] + 0.1}))
    newer = io.set_targets({"finger_2": present["finger_2"] + 0.05})  # lock free: written now
    io.read_servos(time.monotonic())  # nothing left to flush
    written = _goals_of(sim, 5, mark)
    assert written == [newer[5]], f"older {older[5]}, newer {newer[5]}, written {written}"


def test_a_lost_group_drops_only_its_own_handed_over_goals(
        rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    sim, io = rig
    present = {j.name: j.position for j in io.read_servos(time.monotonic()).joints}
    held = threading.Event()
    release = threading.Event()

    def holder() -> None:
        with io._lock:
            held.set()
            release.wait(5.0)

    thread = threading.Thread(target=holder, daemon=True)
    thread.start()
    assert held.wait(5.0)
    palm = io.set_targets({"palm_1": present["palm_1"] + 0.05})  # both handed over
    io.set_targets({"finger_1": present["finger_1"] + 0.05})
    release.set()
    thread.join(5.0)
    io.stats.lost_servos.add("finger_3")  # the finger group loses feedback before the write
    mark = time.monotonic()
    io._lock.acquire()
    try:
        io._write_pending()
    finally:
        io._lock.release()
    assert _goals_of(sim, 1, mark) == [palm[1]], "the palm goal must still be written"
    assert _goals_of(sim, 4, mark, 0.0) == []


def _spy_bus(io: HandIO, during_first_read: Callable[[], Any] | None = None) -> list[Any]:
    """Record the bus calls of the cycle: ("read", ids) and ("write", servo ids); run
    ``during_first_read`` in another thread while the first read still holds the bus."""
    bus = io.bus
    assert bus is not None
    calls: list[Any] = []
    read, write = bus.sync_read_state, bus.sync_write_goals

    def spy_read(ids: Any, **kw: Any) -> Any:
        out = read(ids, **kw)
        calls.append(("read", tuple(ids)))
        if during_first_read is not None and len(calls) == 1:
            worker = threading.Thread(target=during_first_read, daemon=True)
            worker.start()
            worker.join(5.0)
        return out

    def spy_write(goals: Any, **kw: Any) -> Any:
        calls.append(("write", tuple(sorted(goals))))
        return write(goals, **kw)

    bus.sync_read_state = spy_read  # type: ignore[method-assign]
    bus.sync_write_goals = spy_write  # type: ignore[method-assign]
    return calls


def test_by_group_the_cycle_reads_fingers_then_palm_with_the_goal_between(
        rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    """A goal that arrives during the fingers' SYNC READ goes out before the palm's."""
    sim, io = rig
    present = {j.name: j.position for j in io.read_servos(time.monotonic()).joints}
    reaction = {"finger_2": present["finger_2"] + 0.05}
    calls = _spy_bus(io, lambda: io.set_targets(reaction))
    mark = time.monotonic()
    cycle = io.read_servos(time.monotonic(), by_group=True)  # as while a grasp runs
    assert calls == [("read", (4, 5, 6)), ("write", (5,)), ("read", (1, 2, 3))]
    assert len(cycle.joints) == 6 and all(j.fresh for j in cycle.joints)
    assert _goals_of(sim, 5, mark) == [io.hand.goal_ticks(reaction)[5]]


def test_otherwise_the_cycle_reads_all_six_servos_in_one_sync_read(
        rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    _, io = rig
    present = {j.name: j.position for j in io.read_servos(time.monotonic()).joints}
    io.set_targets({"finger_1": present["finger_1"]})  # targets alone do not split the read
    calls = _spy_bus(io)
    io.read_servos(time.monotonic())
    assert calls == [("read", (1, 2, 3, 4, 5, 6))]
