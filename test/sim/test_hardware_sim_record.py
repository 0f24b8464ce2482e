"""``hardware_sim --record``: the time-stamped fingertip force log the grasp bench reads."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from bricard_hand_driver.sim.hardware_sim import ForceRecorder, HardwareSim


class _Sink:
    def __init__(self) -> None:
        self.forces: list[tuple[float, ...]] = []

    def set_forces(self, forces: tuple[float, ...]) -> None:
        self.forces.append(tuple(forces))


class _World:
    now = 0.0


def test_recorder_passes_the_forces_on_and_logs_them_with_the_world_time() -> None:
    sink, world = _Sink(), _World()
    rec = ForceRecorder(sink)
    rec.world = world  # type: ignore[assignment]
    for k in range(5):
        world.now = 10.0 + 0.001 * k
        rec.set_forces((0.1 * k, 0.0, 0.2))
    assert sink.forces[-1] == pytest.approx((0.4, 0.0, 0.2))
    assert rec.command({"since": 10.0025}) == [
        pytest.approx([10.003, 0.3, 0.0, 0.2]), pytest.approx([10.004, 0.4, 0.0, 0.2]),
    ]
    assert len(rec.command({"clear": True})) == 5
    assert rec.command({}) == []


def test_a_query_while_another_thread_logs_reads_a_consistent_log() -> None:
    """The MuJoCo world logs from its stepping thread while the loop thread answers
    ``world_force_log``: without the recorder's lock the query raised "deque mutated during
    iteration" (a bench/mujoco_world.py run died on it)."""
    rec = ForceRecorder(None)
    rec.world = _World()  # type: ignore[assignment]
    for k in range(5_000):
        rec.set_forces((0.001 * k, 0.0, 0.0))
    done = threading.Event()

    def log() -> None:
        for k in range(60_000):
            rec.set_forces((0.001 * k, 0.0, 0.0))
        done.set()

    writer = threading.Thread(target=log)
    writer.start()
    try:
        while True:  # at least one query, however the threads are scheduled
            assert len(rec.command({})) >= 5_000
            if done.is_set():
                break
            time.sleep(0.001)  # as the loop thread does between commands: the writer runs
    finally:
        writer.join()
    assert len(rec.command({})) == 65_000


def test_record_flag_registers_the_logs(tmp_path: Path) -> None:
    plain = HardwareSim(directory=tmp_path / "a", control_socket=False)
    with pytest.raises(ValueError, match="unknown command"):
        plain.command("world_force_log")
    sim = HardwareSim(directory=tmp_path / "b", control_socket=False, record=True,
                      object_name="sphere_80")
    assert sim.command("world_force_log") == []
    assert sim.command("sensor_sent_log") == []
    assert sim.world is not None and sim.world.board is sim.force_recorder
