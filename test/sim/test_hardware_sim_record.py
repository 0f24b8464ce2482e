"""``hardware_sim --record``: the time-stamped fingertip force log the grasp bench reads."""

from __future__ import annotations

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


def test_record_flag_registers_the_logs(tmp_path: Path) -> None:
    plain = HardwareSim(directory=tmp_path / "a", control_socket=False)
    with pytest.raises(ValueError, match="unknown command"):
        plain.command("world_force_log")
    sim = HardwareSim(directory=tmp_path / "b", control_socket=False, record=True,
                      object_name="sphere_80")
    assert sim.command("world_force_log") == []
    assert sim.command("sensor_sent_log") == []
    assert sim.world is not None and sim.world.board is sim.force_recorder
