"""The hand physics inside hardware_sim, end to end over its ptys and its command line.

A real FeetechBus drives the servos and a real SensorLink reads the fingertip frames, as the
driver does; the simulator runs in this process (HardwareSim) or as ``hardware_sim``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from bricard_hand_driver.feetech import FeetechBus, ServoState
from bricard_hand_driver.feetech.units import rad_to_ticks
from bricard_hand_driver.sensor.calibration import CalibrationConfig
from bricard_hand_driver.sensor.link import ForceSample, SensorLink
from bricard_hand_driver.sim.core import send_control
from bricard_hand_driver.sim.hardware_sim import HardwareSim, main
from bricard_hand_driver.sim.objects import OBJECTS
from bricard_hand_driver.stack.processes import SIM_NICE, sim_args

REPO = Path(__file__).resolve().parents[2]
CALIBRATION = CalibrationConfig.from_parameters(
    yaml.safe_load((REPO / "config" / "sensors.yaml").read_text())
)
IDS = (1, 2, 3, 4, 5, 6)
FINGERS = (4, 5, 6)
PALM = (1, 2, 3)
CLOSED = rad_to_ticks(2.6)
MARGIN = 0.02  # the simulator shares this process and a loaded 2-core machine


class Hand:
    """The simulator plus the driver's two links to it."""

    def __init__(self, sim: HardwareSim) -> None:
        self.sim = sim
        assert sim.sensor_port is not None
        self.bus = FeetechBus(sim.servo_port, adapter_margin_s=MARGIN)
        self.bus.connect(IDS)
        self.bus.write_torque_enable(IDS, True)
        self.link = SensorLink(sim.sensor_port, CALIBRATION, stale_after_s=0.05)
        self.link.connect(timeout_s=2.0)
        self.samples: list[ForceSample] = []

    def close(self) -> None:
        self.link.close()
        self.bus.close()

    def pump(self, seconds: float) -> list[ForceSample]:
        """Read fingertip frames for ``seconds``; returns those read."""
        got: list[ForceSample] = []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.link.wait_readable(0.01)
            got += self.link.poll(time.monotonic())
        self.samples += got
        return got

    def states(self, ids: tuple[int, ...] = FINGERS) -> list[ServoState]:
        states = self.bus.sync_read_state(ids)
        assert all(isinstance(s, ServoState) for s in states.values()), states
        return [states[i] for i in ids]  # type: ignore[misc]


@pytest.fixture
def hand_with(request: pytest.FixtureRequest) -> Iterator[Hand]:
    with HardwareSim(object_name=request.param, seed=3) as sim:
        hand = Hand(sim)
        try:
            yield hand
        finally:
            hand.close()


def peak(samples: list[ForceSample]) -> float:
    return max(max(s.forces_n) for s in samples)


@pytest.mark.parametrize("hand_with", ["sphere_80"], indirect=True)
def test_closing_on_an_object_shows_on_the_fsrs_and_the_servo_load(hand_with: Hand) -> None:
    hand = hand_with
    assert hand.sim.world_state()["object"] == "sphere_80"
    hand.pump(0.1)
    assert peak(hand.samples) < 0.1 and all(abs(s.load) < 20 for s in hand.states())
    hand.bus.sync_write_goals(dict.fromkeys(FINGERS, CLOSED), speed=1500)  # 2.3 rad/s
    early = hand.pump(0.2)  # reaches about 0.45 rad; contact comes near 1.1 rad
    assert early and peak(early) < 0.1
    hand.pump(1.0)
    late = hand.pump(0.2)
    assert min(min(s.forces_n) for s in late) > 5.0  # every fingertip presses
    states = hand.states()
    # The load nears the torque limit (1000) as the servos slow into their stall, short of
    # the goal (the torque-speed curve makes the approach asymptotic).
    assert all(s.load > 600 for s in states)
    assert all(s.position < CLOSED - 300 for s in states)
    world = hand.sim.world_state()
    assert all(world["tip_contacts"]) and world["hold"]["holds"]
    # The force grew after contact: the samples rise from ~0 to the squeeze.
    forces = [s.forces_n[0] for s in hand.samples]
    first = next(i for i, f in enumerate(forces) if f > 0.5)
    assert max(forces[:first]) < 0.5 and forces[-1] > 5.0
    # Take the object away: the forces fall to zero and the fingers close freely.
    assert hand.sim.remove_object() == "sphere_80"
    hand.pump(0.4)
    after = hand.pump(0.1)
    assert peak(after) < 0.1
    assert all(abs(s.load) < 100 for s in hand.states())
    assert hand.sim.world_state()["contacts"] == [False, False, False]


@pytest.mark.parametrize("hand_with", [None], indirect=True)
def test_an_empty_hand_closes_without_force(hand_with: Hand) -> None:
    hand = hand_with
    hand.bus.sync_write_goals(dict.fromkeys(FINGERS, CLOSED))
    hand.pump(0.8)
    assert peak(hand.samples) < 0.1
    states = hand.states()
    assert all(abs(s.position - CLOSED) <= 1 for s in states)
    assert all(0 <= s.load < 100 for s in states)  # the finger springs only
    # Place an object into the closed fingers over the control socket: it meets them at once.
    assert hand.sim.control_path is not None
    send_control(hand.sim.control_path, {"cmd": "object_place", "name": "plush_toy"})
    hand.pump(0.3)
    assert peak(hand.samples) > 1.0


@pytest.mark.parametrize("hand_with", [None], indirect=True)
def test_palm_servo_moves_change_the_palm_height(hand_with: Hand) -> None:
    hand = hand_with
    control = hand.sim.control_path
    assert control is not None
    before = send_control(control, {"cmd": "world_state"})
    hand.bus.sync_write_goals(dict.fromkeys(PALM, rad_to_ticks(-1.0)))  # wind in: L1 shrinks
    deadline = time.monotonic() + 2.0
    while any(abs(s.position - rad_to_ticks(-1.0)) > 1 for s in hand.states(PALM)):
        assert time.monotonic() < deadline, "palm servos did not arrive"
        time.sleep(0.02)
    time.sleep(0.01)
    after = send_control(control, {"cmd": "world_state"})
    palm = hand.sim.world.palm if hand.sim.world is not None else None
    assert palm is not None
    assert after["palm_l3_m"] > before["palm_l3_m"] + 0.015  # the palm closes, rises
    assert after["palm_l3_m"] == pytest.approx(palm.height_from_l1(after["palm_l1_m"]))
    assert after["finger_base_radius_m"] < before["finger_base_radius_m"]


def test_list_objects_prints_the_catalogue(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--list-objects"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "stiffness" in lines[0] and [line.split()[0] for line in lines[1:]] == list(OBJECTS)


def test_an_unknown_object_exits_2_with_the_valid_names(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["--object", "anvil"]) == 2
    err = capsys.readouterr().err
    assert "anvil" in err and all(name in err for name in OBJECTS)
    with pytest.raises(KeyError, match="anvil"):
        HardwareSim(object_name="anvil", control_socket=False)


def test_the_command_line_places_an_object(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "bricard_hand_driver.sim.hardware_sim", "--object", "apple",
         "--no-sensor", "--dir", str(tmp_path)],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stdout is not None
        ports = json.loads(proc.stdout.readline())
        state = send_control(ports["control"], {"cmd": "world_state"})
        assert state["object"] == "apple" and state["object_info"]["size_m"] == 0.075
        assert send_control(ports["control"], {"cmd": "object_remove"}) == "apple"
        with pytest.raises(RuntimeError, match="known: sphere_160"):
            send_control(ports["control"], {"cmd": "object_place", "name": "anvil"})
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=5.0) == 0


def test_nice_sets_the_simulators_scheduling_niceness(tmp_path: Path) -> None:
    # a higher niceness is allowed to anyone (the harness asks for a lower one, as root)
    wanted = min(os.getpriority(os.PRIO_PROCESS, 0) + 3, 19)
    proc = subprocess.Popen(
        [sys.executable, "-m", "bricard_hand_driver.sim.hardware_sim", "--no-sensor",
         "--nice", str(wanted), "--dir", str(tmp_path)],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stdout is not None
        json.loads(proc.stdout.readline())
        assert os.getpriority(os.PRIO_PROCESS, proc.pid) == wanted
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=5.0) == 0


def test_a_niceness_out_of_range_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--nice", "30"]) == 2
    assert "--nice takes -20..19, got 30" in capsys.readouterr().err


def test_the_harness_raises_the_priority_of_the_light_simulators_only(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("BRICARD_SIM_PHYSICS", raising=False)
    nice = ("--nice", str(SIM_NICE))
    assert sim_args("--seed", "1")[-2:] == nice
    assert sim_args("--physics", "planar")[-2:] == nice
    assert "--nice" not in sim_args("--physics", "mujoco")
    assert "--nice" not in sim_args("--sensor-firmware", "fw.elf")
    assert sim_args("--nice", "0") == ("--nice", "0")
    monkeypatch.setenv("BRICARD_SIM_PHYSICS", "mujoco")
    assert sim_args() == ("--physics", "mujoco")
