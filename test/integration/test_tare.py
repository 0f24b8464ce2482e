"""The fingertip tare end to end: a preloaded simulated board, the driver's tare on start and
its ``tare`` service, on both layouts.

hardware_sim runs without the hand physics so that the test sets the fingertip forces itself
(``sensor_set_forces``); ``--preload`` adds a constant force to two sensors, as a tight skin
does.  After the tare on start the preloaded fingertips read about 0 N (within the board's
noise), a force at the contact threshold still reads at the contact threshold, and /diagnostics
carries the offsets.  The service is refused while a grasp runs and while a force is above
``max_tare_n``.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from std_msgs.msg import String
from std_srvs.srv import Trigger

from bricard_hand_driver.sim.core import send_control
from bricard_hand_driver.stack import (
    LAYOUTS,
    Process,
    TriggerClients,
    start_hand,
    start_sim,
    until_ready,
    wait_for,
)
from bricard_hand_driver.stack import ros_client_node as ros_test_node
from bricard_hand_msgs_py import names, qos

PRELOAD = (0.6, 0.0, 0.4)  # [N] finger_1 .. finger_3
CONTACT_THRESHOLD = 0.3  # the grasp controller's (config/sim.yaml)
MAX_TARE = 1.0  # sensor.max_tare_n (default)


@dataclass
class Hand:
    ports: dict[str, Any]
    procs: list[Process]
    node: Any
    forces: list[list[tuple[float, float]]] = field(default_factory=lambda: [[], [], []])
    stamped: list[list[tuple[float, float]]] = field(default_factory=lambda: [[], [], []])
    tare_status: list[tuple[float, Any]] = field(default_factory=list)
    states: list[str] = field(default_factory=list)
    triggers: Any = None  # TriggerClients, made at start

    def control(self, cmd: str, **args: Any) -> Any:
        return send_control(self.ports["control"], {"cmd": cmd, **args})

    def call(self, service: str) -> Trigger.Response:
        return self.triggers.call(service)

    def tare_values(self) -> dict[str, str]:
        return {kv.key: kv.value for kv in self.tare_status[-1][1].values}

    def offsets(self) -> list[float]:
        values = self.tare_values()
        return [float(values[f"{n}_offset_n"]) for n in names.FINGER_SERVOS]

    def wait_tare_note(self, words: str, since: float, timeout: float = 30.0) -> Any:
        return wait_for(
            lambda: next((st for t, st in reversed(self.tare_status)
                          if t >= since and words in st.message), None),
            timeout, f"'sensor tare' diagnostics saying {words!r}")

    def forces_over(self, seconds: float) -> list[list[float]]:
        """Every fingertip reading of the next ``seconds``."""
        start = time.monotonic()
        time.sleep(seconds)
        return [[f for t, f in series if t >= start] for series in self.forces]

    def settle_on(self, forces: tuple[float, float, float], count: int = 20
                  ) -> list[list[float]]:
        """Set the simulated fingertip forces; ``count`` readings of each fingertip taken
        (by the driver's stamps, on the host's clock) from 50 ms after the change on."""
        self.control("sensor_set_forces", forces=list(forces))
        after = time.time() + 0.05

        def taken() -> list[list[float]] | None:
            out = [[f for t, f in series if t > after] for series in self.stamped]
            return out if all(len(x) >= count for x in out) else None

        return [x[:count] for x in wait_for(taken, 20, f"{count} readings of {forces} N")]


def _watch(node: Any, hand: Hand) -> None:
    def on_force(i: int, msg: WrenchStamped) -> None:
        hand.forces[i].append((time.monotonic(), msg.wrench.force.z))
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        hand.stamped[i].append((stamp, msg.wrench.force.z))

    for i, topic in enumerate(names.FINGER_FORCES):
        node.create_subscription(WrenchStamped, topic, lambda m, i=i: on_force(i, m), qos.STATE)

    def diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith("sensor tare"):
                hand.tare_status.append((time.monotonic(), status))

    node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, diagnostics, qos.DIAGNOSTICS)
    node.create_subscription(String, names.GRASP_STATE, lambda m: hand.states.append(m.data),
                             qos.LATCHED)


@pytest.fixture(scope="module", params=LAYOUTS)
def hand(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
         ) -> Iterator[Hand]:
    tmp = tmp_path_factory.mktemp(f"tare-{request.param}")
    sim, ports = start_sim(tmp, "--no-physics", "--preload", ",".join(map(str, PRELOAD)))
    procs = start_hand(tmp, ports, request.param, {"diagnostics_rate": 5.0})
    with ros_test_node("test_tare") as node:
        h = Hand(ports, procs, node)
        h.triggers = TriggerClients(node, names.TARE, names.GRASP, names.RELEASE)
        _watch(node, h)
        try:
            wait_for(lambda: all(h.forces), 60, "fingertip forces from the driver")
            yield h
        finally:
            for proc in reversed(procs):
                proc.stop()
            sim.stop()


def test_the_tare_on_start_zeroes_the_preload(hand: Hand) -> None:
    status = hand.wait_tare_note("tare on start: tared", 0.0)
    offsets = hand.offsets()
    for offset, preload in zip(offsets, PRELOAD, strict=True):
        assert offset == pytest.approx(preload, abs=0.08), offsets
    assert status.level == DiagnosticStatus.OK
    readings = hand.forces_over(1.0)
    for series in readings:
        assert len(series) > 10  # a sample of the stream (a loaded host delivers fewer)
        assert abs(statistics.fmean(series)) < 0.03, readings
        assert max(series) < 0.1  # noise, not a preload


def test_contact_still_reads_at_the_threshold_after_the_tare(hand: Hand) -> None:
    hand.wait_tare_note("tared", 0.0)
    for pressed in (CONTACT_THRESHOLD + 0.05, CONTACT_THRESHOLD - 0.05, 1.5):
        readings = hand.settle_on((pressed, pressed, pressed))
        for i, series in enumerate(readings):
            mean = statistics.fmean(series)
            assert mean == pytest.approx(pressed, abs=0.04), (i, pressed, mean)
            assert (mean >= CONTACT_THRESHOLD) == (pressed > CONTACT_THRESHOLD)
    hand.settle_on((0.0, 0.0, 0.0))


def test_the_tare_is_refused_while_a_fingertip_is_pressed(hand: Hand) -> None:
    hand.settle_on((0.0, MAX_TARE + 0.5, 0.0))
    before = hand.offsets()
    reply = hand.call(names.TARE)
    assert not reply.success
    assert "finger_2 reads" in reply.message and "max_tare_n 1 N" in reply.message, reply.message
    hand.settle_on((0.0, 0.0, 0.0))
    assert hand.offsets() == before


RUNNING = ("preshaping", "closing", "squeezing", "holding", "releasing")


def _tare_unless_running(hand: Hand) -> Trigger.Response | None:
    """The tare service's reply, or None while it is refused as a running grasp."""
    reply = hand.call(names.TARE)
    return None if "a grasp is running" in reply.message else reply


def test_the_tare_is_refused_while_a_grasp_runs_and_works_after(hand: Hand) -> None:
    for _attempt in range(3):
        seen = len(hand.states)
        grasp = until_ready(lambda: hand.call(names.GRASP))
        assert grasp.success, grasp.message
        wait_for(lambda: hand.states[-1] in RUNNING, 20, "grasp/state of a running grasp")
        reply = hand.call(names.TARE)
        if all(state in RUNNING for state in hand.states[seen:]):
            break
        # the grasp ended (a loaded host can fault it on a late servo reading) before the
        # request arrived: that is not what this test asks about, start another one
        wait_for(lambda: hand.call(names.RELEASE).success, 20, "a release accepted", poll=0.2)
        wait_for(lambda: hand.states[-1] == "idle", 20, "grasp/state idle")
    else:
        pytest.fail(f"no grasp stayed running long enough for a tare request: {hand.states}")
    assert not reply.success and "a grasp is running" in reply.message, reply.message
    wait_for(lambda: hand.call(names.RELEASE).success, 20, "a release accepted", poll=0.2)
    wait_for(lambda: hand.states[-1] == "idle", 20, "grasp/state idle")
    since = time.monotonic()
    # The driver has a grasp/state subscription of its own: on a loaded host it can still
    # hold "releasing" after this test has seen "idle" (seen in the separate layout).
    reply = wait_for(lambda: _tare_unless_running(hand), 5,
                     "a tare the driver does not refuse as a running grasp", poll=0.1)
    assert reply.success and reply.message.startswith("tared: offsets"), reply.message
    hand.wait_tare_note("tare service: tared", since)
    for offset, preload in zip(hand.offsets(), PRELOAD, strict=True):
        assert offset == pytest.approx(preload, abs=0.08)
