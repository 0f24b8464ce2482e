"""HandIO's fault rules, in-process against HardwareSim (no ROS): each fix the suite needed.

Fast and pinpointed companions of the end-to-end scenarios: stale readings after a servo-port
loss, a lost or a tripped servo holding its whole group, holds clamped into the limits, and
torque and stop requests that cannot reach the servos saying so.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest

from bricard_hand_driver.errors import HandError
from bricard_hand_driver.feetech.control_table import STS, ErrorBit
from bricard_hand_driver.hand_config import GoalRejectedError
from bricard_hand_driver.hand_io import HandIO, HandIOSettings, ServoCycle
from bricard_hand_driver.sensor_params import default_calibration
from bricard_hand_driver.sim.hardware_sim import HardwareSim
from bricard_hand_driver.stack.faults.fault_stack import INITIAL, configured_hand
from bricard_hand_msgs_py import commands as reasons


@pytest.fixture()
def rig() -> Iterator[tuple[HardwareSim, HandIO]]:
    hand = configured_hand()
    limits = {s.servo_id: (s.min_ticks, s.max_ticks) for s in hand.servos}
    with HardwareSim(servo_initial_positions=dict(INITIAL), servo_angle_limits=limits,
                     physics=False, control_socket=False) as sim:
        assert sim.sensor_port is not None
        # A 0.1 s reply margin (the driver's is 4 ms): these tests check HandIO's fault rules,
        # not its timing, and the simulator's threads share this process (and its GIL) with
        # the session's fault stack client, so on the loaded machine a reply can be 10 ms late
        # and a 10 ms margin made connect fail ("answers PING but not READ").
        io = HandIO(HandIOSettings(sim.servo_port, sim.sensor_port, adapter_margin_s=0.1,
                                   reconnect_interval_s=0.05), hand, default_calibration())
        io.configure(time.monotonic())
        io.activate()
        try:
            yield sim, io
        finally:
            io.cleanup()


def cycles(io: HandIO, n: int = 1, period: float = 0.005) -> ServoCycle:
    """``n`` bus cycles as the driver's bus thread runs them (``read_servos``)."""
    result = io.read_servos(time.monotonic())
    for _ in range(n - 1):
        time.sleep(period)
        result = io.read_servos(time.monotonic())
    return result


def test_readings_go_stale_when_the_servo_port_vanishes(
        rig: tuple[HardwareSim, HandIO]) -> None:
    sim, io = rig
    assert all(j.fresh for j in cycles(io, 3).joints)
    sim.command("unplug", port="servo")
    result = cycles(io, 3)
    assert not result.servo_connected
    assert result.joints and not any(j.fresh for j in result.joints)


def test_a_lost_servo_holds_its_whole_group(rig: tuple[HardwareSim, HandIO]) -> None:
    sim, io = rig
    sim.command("servo_silence", id=6, on=True)
    cycles(io, 6)
    assert "finger_3" in io.stats.lost_servos
    with pytest.raises(GoalRejectedError, match="finger group is held"):
        io.set_targets({"finger_1": 0.1})  # another finger alone: refused too
    assert io.set_targets({"palm_1": 0.0, "palm_2": 0.0, "palm_3": 0.0})  # palm still works
    sim.command("servo_silence", id=6, on=False)
    cycles(io, 2)
    assert not io.stats.lost_servos
    assert io.set_targets({"finger_1": 0.1})


def trip(sim: HardwareSim, io: HandIO, servo_id: int) -> None:
    """Hold servo ``servo_id`` past its overload torque until its protection trips, as an
    object in the way does: the simulator sets the overload bit and turns its torque off
    (protection time cut to 0.1 s); then one cycle reads the bit."""
    sim.command("servo_set_register", id=servo_id, address=STS.PROTECTION_TIME.address,
                value=10)
    stall = io.settings.stall_torque_nm
    sim.command("servo_external_torque", id=servo_id, nm=0.9 * stall)  # held, not moved
    deadline = time.monotonic() + 5.0
    try:
        while not sim.command("servo_state", id=servo_id)[0]["status"] & ErrorBit.OVERLOAD:
            assert time.monotonic() < deadline, "the servo never tripped"
            cycles(io)
            time.sleep(0.01)
    finally:
        sim.command("servo_external_torque", id=servo_id, nm=0.0)
    assert not sim.command("servo_state", id=servo_id)[0]["torque_enabled"]
    cycles(io)


def spy_writes(io: HandIO) -> list[dict[int, int]]:
    """Every goal write HandIO makes from now on (the goals of each SYNC WRITE)."""
    bus = io.bus
    assert bus is not None
    written: list[dict[int, int]] = []
    write = bus.sync_write_goals

    def spy(goals: Any, **kw: Any) -> Any:
        written.append(dict(goals))
        return write(goals, **kw)

    bus.sync_write_goals = spy  # type: ignore[method-assign]
    return written


def test_a_tripped_servo_holds_its_whole_group_until_torque_enable_clears_it(
        rig: tuple[HardwareSim, HandIO]) -> None:
    sim, io = rig
    present = {j.name: j.position for j in cycles(io).joints}
    trip(sim, io, 1)
    written = spy_writes(io)
    for targets in ({"palm_2": present["palm_2"]},  # a healthy palm servo alone: refused too
                    {n: present[n] for n in ("palm_1", "palm_2", "palm_3")}):
        with pytest.raises(GoalRejectedError) as info:
            io.set_targets(targets)
        assert info.value.reason == reasons.TRIPPED and info.value.key == "refused: tripped"
        message = str(info.value)
        for part in ("overload on palm_1", "its protection turned its torque off",
                     "the palm group is held", "free it, then call torque_enable"):
            assert part in message, message
    assert io.commands.get("refused: tripped") == 2 and io.commands.accepted == 0
    cycles(io, 3)  # nothing refused is written later either
    assert written == []
    finger = io.set_targets({"finger_1": present["finger_1"] + 0.1})  # fingers still open
    assert written == [finger]
    io.enable_torque()  # the write's acknowledgement already has the bit cleared
    assert not sim.command("servo_state", id=1)[0]["status"] & ErrorBit.OVERLOAD
    del written[:]
    palm = io.set_targets({"palm_2": present["palm_2"]})  # at once, before the next cycle
    assert palm and written[-1] == palm
    assert io.commands.get("refused: tripped") == 2 and io.commands.accepted == 2


def reconnect(sim: HardwareSim, io: HandIO) -> None:
    """Unplug and replug the servo port; cycle until HandIO has reconnected (and so read
    every servo's configuration again)."""
    sim.command("unplug", port="servo")
    cycles(io, 2)
    sim.command("replug", port="servo")
    deadline = time.monotonic() + 5.0
    while not cycles(io, period=0.01).reconnected:
        assert time.monotonic() < deadline, f"no reconnect: {io.stats.last_error}"
        time.sleep(0.01)


def test_the_trip_rule_follows_the_newest_status_byte_and_each_servos_unload_condition(
        rig: tuple[HardwareSim, HandIO]) -> None:
    sim, io = rig
    present = {j.name: j.position for j in cycles(io).joints}
    finger_1 = {"finger_1": present["finger_1"]}
    sim.command("servo_error_bits", id=5, set=int(ErrorBit.OVERLOAD | ErrorBit.OVERHEAT))
    sim.command("servo_error_bits", id=6, set=int(ErrorBit.OVERLOAD))
    assert io.set_targets(finger_1)  # not read yet: accepted
    cycles(io)
    with pytest.raises(GoalRejectedError,
                       match="overheat, overload on finger_2 and finger_3: their protection "
                             "turned their torque off, so the finger group is held; let them "
                             "cool, free them, then call torque_enable"):
        io.set_targets(finger_1)
    assert io.set_targets({"palm_1": present["palm_1"]})
    sim.command("servo_error_bits", id=5, clear=int(ErrorBit.OVERLOAD))  # overheat stays
    sim.command("servo_error_bits", id=6, clear=0xFF)
    cycles(io)
    with pytest.raises(GoalRejectedError, match="^overheat on finger_2: .*; let it cool, then "
                                                "call torque_enable$"):
        io.set_targets(finger_1)  # overheat is in the factory unload condition (0x2C)
    # A servo whose unload condition leaves overheat out keeps its torque when hot: read at
    # the next connect, its overheat bit no longer holds the group.
    sim.command("servo_set_register", id=5, address=STS.UNLOAD_CONDITION.address,
                value=int(ErrorBit.OVERLOAD))
    reconnect(sim, io)
    assert io.unload_condition(5) == ErrorBit.OVERLOAD and io.unload_condition(4) == 0x2C
    assert io.bus is not None and io.bus.status_byte(5) & ErrorBit.OVERHEAT
    assert io.set_targets(finger_1)
    assert io.commands.get("refused: tripped") == 2


def finger_goals(sim: HardwareSim, since: float) -> list[Any]:
    """The goals written to finger_1 and finger_2 (ids 4, 5) since ``since``."""
    time.sleep(0.05)  # the simulator logs what it has read
    return [g for g in sim.command("servo_goal_log", since=since) if g[1] in (4, 5)]


def fingers_blocked_short_of_a_far_goal(sim: HardwareSim, io: HandIO) -> int:
    """finger_1 and finger_2 sent to a far goal and pushed back harder than they can pull,
    as by an object; returns that goal [ticks]."""
    for sid in (4, 5):
        sim.command("servo_external_torque", id=sid, nm=-3.0)
    io.set_targets({"finger_1": 1.2, "finger_2": 1.2})
    cycles(io, 3)
    return io.hand.goal_ticks({"finger_1": 1.2})[4]


def test_a_lost_servo_holds_a_moving_group_where_it_is(
        rig: tuple[HardwareSim, HandIO]) -> None:
    sim, io = rig
    far = fingers_blocked_short_of_a_far_goal(sim, io)
    mark = time.monotonic()
    sim.command("servo_silence", id=6, on=True)
    cycles(io, 6)
    assert "finger_3" in io.stats.lost_servos
    holds = finger_goals(sim, mark)
    assert {g[1] for g in holds} == {4, 5}
    assert all(g[2] != far for g in holds)  # held where they are, short of their goal


def test_a_trip_holds_a_moving_group_where_it_is(rig: tuple[HardwareSim, HandIO]) -> None:
    sim, io = rig
    far = fingers_blocked_short_of_a_far_goal(sim, io)
    mark = time.monotonic()
    sim.command("servo_error_bits", id=6, set=int(ErrorBit.OVERLOAD))  # finger_3 trips
    cycles(io, 3)
    assert "overload on finger_3: the finger group is held" in io.stats.last_error
    holds = finger_goals(sim, mark)
    assert sorted(int(g[1]) for g in holds) == [4, 5]  # once, at the cycle that read the bit
    assert all(g[2] != far for g in holds)  # held where they are, short of their goal
    palm = [g for g in sim.command("servo_goal_log", since=mark) if g[1] in (1, 2, 3)]
    assert palm == []  # the other group keeps its goals


def test_holds_are_clamped_into_the_configured_limits(rig: tuple[HardwareSim, HandIO]) -> None:
    sim, io = rig
    limit = io.hand.by_name("palm_1").max_ticks
    io.set_targets({"palm_1": 3.0, "palm_2": 3.0, "palm_3": 3.0})
    deadline = time.monotonic() + 5.0
    while sim.command("servo_state", id=1)[0]["position_ticks"] < limit - 1:
        assert time.monotonic() < deadline
        cycles(io)
    sim.command("servo_external_torque", id=1, nm=3.0)  # above stall: back-driven past it
    while sim.command("servo_state", id=1)[0]["position_ticks"] <= limit + 5:
        assert time.monotonic() < deadline
        cycles(io)
    cycles(io)
    mark = time.monotonic()
    assert io.stop() is True  # no ValueError from the bus: the hold is the limit itself
    goals: list[Any] = []
    while not goals and time.monotonic() < mark + 2.0:  # the simulator logs what it has read
        time.sleep(0.02)
        goals = [g for g in sim.command("servo_goal_log", since=mark) if g[1] == 1]
    assert goals and goals[-1][2] == limit
    assert sim.command("servo_limit_violations")["count"] == 0


def test_torque_off_and_stop_refuse_while_disconnected(rig: tuple[HardwareSim, HandIO]) -> None:
    sim, io = rig
    sim.command("unplug", port="servo")
    assert io.stop() is False  # the bus does not know yet: the write fails, no exception
    cycles(io, 2)
    assert not io.servo_connected
    with pytest.raises(HandError, match="disconnected"):
        io.disable_torque()
    assert io.torque_on
    mark = time.monotonic()
    sim.command("replug", port="servo")
    deadline = time.monotonic() + 3.0
    while not cycles(io).reconnected:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    positions = {s["id"]: s["position_ticks"] for s in sim.command("servo_state")}
    goals = {g[1]: g[2] for g in sim.command("servo_goal_log", since=mark)}
    assert goals == positions  # torque was never really off: the reconnect holds them
    assert all(s["torque_enabled"] for s in sim.command("servo_state"))


def test_reconnect_enforces_a_relax_that_may_not_have_arrived(
        rig: tuple[HardwareSim, HandIO]) -> None:
    sim, io = rig
    io.relax()  # best effort (shutdown path): reached the servos here
    sim.command("servo_set_register", id=4, address=40, value=1)  # one servo still holding
    sim.command("unplug", port="servo")
    cycles(io, 2)
    sim.command("replug", port="servo")
    deadline = time.monotonic() + 3.0
    while not cycles(io).reconnected:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert not any(s["torque_enabled"] for s in sim.command("servo_state"))
