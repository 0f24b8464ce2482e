"""Every command from outside is counted once: accepted, refused or dropped, with the reason.

The counter itself, the reasons the cores give their refusals, and HandIO's accounting of
target sets that are handed over during a bus read and then written or given up.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest
from sensor_msgs.msg import JointState

from bricard_hand_driver.feetech.control_table import ErrorBit
from bricard_hand_driver.hand_config import GoalRejectedError
from bricard_hand_driver.hand_io import HandIO
from bricard_hand_driver.sim.hardware_sim import HardwareSim
from bricard_hand_driver.stack.faults.fault_stack import configured_hand, palm_workspace
from bricard_hand_kinematics.workspace import PalmCommandError
from bricard_hand_msgs_py import commands as reasons
from bricard_hand_msgs_py.commands import CommandCounter, CommandRefusedError, refusal_key
from bricard_hand_msgs_py.converters import targets_from_joint_state
from bricard_hand_msgs_py.diagnostics import StatusBuilder

from .test_hand_io_faults import cycles, rig  # noqa: F401 - the fixture


def test_the_counter_reports_accepted_the_total_and_each_reason() -> None:
    counter = CommandCounter(refused=(reasons.NOT_FINITE,), dropped=(reasons.LINK_DOWN,))
    assert dict(counter.items()) == {"accepted": 0, "refused": 0, "refused: not finite": 0,
                                     "dropped: link down": 0}
    counter.accept(3)
    counter.refuse(reasons.OUT_OF_RANGE)
    counter.drop(reasons.LINK_DOWN, 2)
    assert counter.count_refusal(ValueError("x")) == "refused: invalid"
    values = dict(counter.items())
    assert values["accepted"] == 3
    assert values["refused"] == 4  # every refusal and drop
    assert values["refused: out of range"] == 1 and values["dropped: link down"] == 2
    assert values["refused: invalid"] == 1 and values["refused: not finite"] == 0
    assert "last: refused: invalid" in counter.summary()


def test_the_counter_is_thread_safe() -> None:
    counter = CommandCounter()

    def work() -> None:
        for _ in range(5000):
            counter.accept()
            counter.refuse(reasons.EMPTY)

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert counter.accepted == 20_000 and counter.get("refused: empty") == 20_000


def test_the_status_has_integer_values_and_a_name_ending_in_commands() -> None:
    counter = CommandCounter(refused=(reasons.WRONG_LENGTH,))
    counter.refuse(reasons.WRONG_LENGTH)
    stat = StatusBuilder(name="driver: commands", hardware_id="bricard_hand")
    for key, value in counter.items():
        stat.add(key, value)
    values = {k: int(v) for k, v in stat.values}
    assert values == {"accepted": 0, "refused": 1, "refused: wrong length": 1}


def _joint_state(names: list[str], positions: list[float]) -> JointState:
    msg = JointState()
    msg.name, msg.position = names, positions
    return msg


@pytest.mark.parametrize(("names", "positions", "reason"), [
    ([], [], reasons.EMPTY),
    (["finger_1"], [0.1, 0.2], reasons.WRONG_LENGTH),
    (["thumb"], [0.1], reasons.UNKNOWN_NAME),
    (["finger_1", "finger_1"], [0.1, 0.1], reasons.REPEATED_NAME),
    (["finger_1"], [math.nan], reasons.NOT_FINITE),
])
def test_servo_targets_refusals_carry_their_reason(names: list[str], positions: list[float],
                                                   reason: str) -> None:
    hand = configured_hand()
    with pytest.raises(CommandRefusedError) as info:
        targets_from_joint_state(_joint_state(names, positions), hand.names)
    assert info.value.reason == reason and refusal_key(info.value) == f"refused: {reason}"


def test_limits_and_workspace_refusals_carry_their_reason() -> None:
    hand = configured_hand()
    with pytest.raises(GoalRejectedError) as info:
        hand.goal_ticks({"finger_1": 2.7})
    assert info.value.key == "refused: out of range"
    workspace = palm_workspace()
    for command, reason, call in (
        (5.0, reasons.OUT_OF_RANGE, workspace.servo_targets_for_height),
        (math.inf, reasons.NOT_FINITE, workspace.servo_targets_for_height),
        ("x", reasons.NOT_A_NUMBER, workspace.servo_targets_for_height),
        ("sideways", reasons.UNKNOWN_NAME, workspace.servo_targets_for_mode),
    ):
        with pytest.raises(PalmCommandError) as palm_info:
            call(command)
        assert palm_info.value.reason == reason, command


# -- HandIO: each target set counted once, whatever becomes of it -------------------------------
def _handed_over(io: HandIO, call: Callable[[], Any]) -> Any:
    """Run ``call`` while another thread holds the servo lock (a bus read in progress)."""
    held, release = threading.Event(), threading.Event()

    def holder() -> None:
        with io._lock:
            held.set()
            release.wait(5.0)

    thread = threading.Thread(target=holder, daemon=True)
    thread.start()
    assert held.wait(5.0)
    try:
        return call()
    finally:
        release.set()
        thread.join(5.0)


def test_written_and_refused_targets_are_counted(rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    _, io = rig
    present = {j.name: j.position for j in io.read_servos(time.monotonic()).joints}
    io.set_targets({"finger_1": present["finger_1"]})
    with pytest.raises(GoalRejectedError):
        io.set_targets({"finger_1": 2.7})
    assert io.commands.accepted == 1
    assert io.commands.get("refused: out of range") == 1


def test_handed_over_targets_are_accepted_when_written(rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    _, io = rig
    present = {j.name: j.position for j in io.read_servos(time.monotonic()).joints}
    for k in range(3):  # three during one read: one write, the newest per servo
        _handed_over(io, lambda k=k: io.set_targets({"finger_2": present["finger_2"] + 0.01 * k}))
    assert io.commands.accepted == 0  # not written yet
    io.read_servos(time.monotonic())
    assert io.commands.accepted == 3 and io.commands.refused == 0


def test_handed_over_targets_given_up_are_counted_as_dropped(
        rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    sim, io = rig
    drops: list[tuple[str, int]] = []
    io._on_drop = lambda reason, n: drops.append((reason, n))
    present = {j.name: j.position for j in io.read_servos(time.monotonic()).joints}
    _handed_over(io, lambda: io.set_targets({"finger_1": present["finger_1"]}))
    io.stop()  # a stop comes first
    assert io.commands.get("dropped: stopped") == 1
    _handed_over(io, lambda: io.set_targets({"finger_1": present["finger_1"]}))
    _handed_over(io, lambda: io.set_targets({"palm_1": present["palm_1"]}))
    sim.command("unplug", port="servo")
    cycles(io, 2)  # the read finds the port gone: nothing from before the outage is written
    assert not io.servo_connected
    assert io.commands.get("dropped: link down") == 2
    with pytest.raises(GoalRejectedError):
        io.set_targets({"finger_1": present["finger_1"]})  # while the link is down
    assert io.commands.get("dropped: link down") == 3
    assert drops == [(reasons.STOPPED, 1), (reasons.LINK_DOWN, 2)]
    assert io.commands.accepted == 0


def test_handed_over_targets_of_a_held_group_are_dropped(rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    _, io = rig
    present = {j.name: j.position for j in io.read_servos(time.monotonic()).joints}
    _handed_over(io, lambda: io.set_targets({"finger_1": present["finger_1"] + 0.05}))
    _handed_over(io, lambda: io.set_targets({"palm_1": present["palm_1"] + 0.05}))
    io.stats.lost_servos.add("palm_3")  # the palm loses feedback before the write
    with io._lock:
        io._write_pending()
    # one write carries the finger goal: both handed-over sets count as accepted (they are
    # merged per servo); only when nothing of them can be written are they dropped
    assert io.commands.accepted == 2
    io.stats.lost_servos.clear()
    _handed_over(io, lambda: io.set_targets({"palm_2": present["palm_2"]}))
    io.stats.lost_servos.add("palm_3")
    with io._lock:
        io._write_pending()
    assert io.commands.get("dropped: feedback lost") == 1 and io.commands.accepted == 2


def test_handed_over_targets_of_a_tripped_group_are_dropped(
        rig: tuple[HardwareSim, HandIO]) -> None:  # noqa: F811
    sim, io = rig
    present = {j.name: j.position for j in io.read_servos(time.monotonic()).joints}
    ticks = io.hand.goal_ticks(present)  # the positions: what a hold writes
    palm_targets = {n: present[n] + 0.05 for n in ("palm_1", "palm_2")}
    moved = io.hand.goal_ticks(palm_targets)
    _handed_over(io, lambda: io.set_targets({"finger_1": present["finger_1"] + 0.05}))
    _handed_over(io, lambda: io.set_targets({"palm_1": palm_targets["palm_1"]}))
    sim.command("servo_error_bits", id=3, set=int(ErrorBit.OVERLOAD))
    mark = time.monotonic()
    io.read_servos(time.monotonic())  # reads palm_3's overload bit, then writes what it may
    assert "overload on palm_3" in io.stats.last_error
    assert io.commands.accepted == 2  # one write carried the finger goal (merged per servo)
    sim.command("servo_error_bits", id=3, clear=0xFF)
    io.read_servos(time.monotonic())
    _handed_over(io, lambda: io.set_targets({"palm_2": palm_targets["palm_2"]}))  # accepted
    sim.command("servo_error_bits", id=3, set=int(ErrorBit.OVERLOAD))  # then palm_3 trips
    io.read_servos(time.monotonic())
    assert io.commands.get("dropped: tripped") == 1 and io.commands.accepted == 2
    time.sleep(0.05)  # the simulator logs what it has read
    goals = sim.command("servo_goal_log", since=mark)
    assert [int(g[1]) for g in goals if g[1] == 4] == [4]
    palm = [(int(g[1]), int(g[2])) for g in goals if g[1] in (1, 2, 3)]
    assert palm, "each trip holds the palm where it is"
    assert all(t == ticks[i] for i, t in palm), palm  # the holds, never the targets
    assert all(t != moved[i] for i, t in palm if i in moved), (palm, moved)
