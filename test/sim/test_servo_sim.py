"""The simulated servo bus, byte-exact against the wiki vectors, without a pty or a loop."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from bricard_hand_driver.feetech import codec
from bricard_hand_driver.feetech.control_table import STS, ErrorBit
from bricard_hand_driver.sim.core import SimCore
from bricard_hand_driver.sim.pty_link import PtyLink, wire_time_s
from bricard_hand_driver.sim.servo_bus_sim import SimulatedServoBus


def h(text: str) -> bytes:
    return bytes.fromhex(text)


@dataclass
class FakeLink:
    """Records what the simulator sends, with PtyLink's timing arithmetic."""

    baud: int = 1_000_000
    path: Path = Path("/nonexistent/servo")
    sent: list[tuple[bytes, float]] = field(default_factory=list)  # (bytes, last byte due)
    free_at: float = 0.0

    def send(self, data: bytes, now: float, delay_s: float = 0.0) -> float:
        start = max(now + delay_s, self.free_at)
        self.free_at = start + wire_time_s(len(data), self.baud)
        self.sent.append((bytes(data), self.free_at))
        return self.free_at

    def take(self) -> bytes:
        out = b"".join(d for d, _ in self.sent)
        self.sent.clear()
        return out


def make(**kwargs: Any) -> tuple[SimulatedServoBus, FakeLink]:
    link = FakeLink()
    return SimulatedServoBus(link, **kwargs), link  # type: ignore[arg-type]


def test_ping_read_write_vectors() -> None:
    sim, link = make(initial_positions={1: 1304})
    sim.on_receive(h("FF FF 01 02 01 FB"), 1.0)
    assert link.take() == h("FF FF 01 02 00 FC")
    sim.on_receive(h("FF FF 01 04 02 38 02 BE"), 1.0)
    assert link.take() == h("FF FF 01 04 00 18 05 DD")
    sim.on_receive(h("FF FF 01 09 03 2A 00 08 00 00 E8 03 D5"), 1.0)
    assert link.take() == h("FF FF 01 02 00 FC")
    servo = sim.servo(1)
    assert servo.signed(42, 15) == 2048 and servo.signed(46, 15) == 1000
    sim.on_receive(h("FF FF 01 02 0A F2"), 1.0)  # RESET
    assert link.take() == h("FF FF 01 02 00 FC")


def test_sync_read_vector_and_order() -> None:
    sim, link = make(servo_ids=(1, 2), initial_positions={1: 2048, 2: 2047},
                     register_overrides={1: {14: 140}, 2: {14: 140}})
    for sid, volts, temp in ((1, 12.1, 30.0), (2, 11.9, 35.0)):
        servo = sim.servo(sid)
        servo.supply_voltage, servo.temperature, servo.ambient_c = volts, temp, temp
        servo.mark_dirty()
    sim.on_receive(h("FF FF FE 06 82 38 08 01 02 36"), 2.0)
    assert link.take() == h("FF FF 01 0A 00 00 08 00 00 00 00 79 1E 55"
                            "FF FF 02 0A 00 FF 07 00 00 00 00 77 23 53")
    sim.on_receive(codec.sync_read(0x38, 2, [2, 1]), 3.0)  # answered in the order listed
    assert [p.servo_id for p in codec.StatusParser().feed(link.take())] == [2, 1]


def test_sync_read_return_delays_and_wire_time() -> None:
    sim, link = make(return_delay_us=100)
    sim.on_receive(codec.sync_read(56, 8, [1, 2, 3]), 5.0)
    dues = [due for _, due in link.sent]
    per_reply = wire_time_s(14, 1_000_000)
    assert dues == pytest.approx([5.0 + k * (100e-6 + per_reply) + 100e-6 + per_reply
                                  for k in range(3)])


def test_broadcast_and_sync_write_do_not_reply() -> None:
    sim, link = make()
    sim.on_receive(h("FF FF FE 04 03 05 01 F4"), 1.0)  # broadcast WRITE ID := 1
    assert link.take() == b""
    assert [s.servo_id for s in sim.servo_list] == [1] * 6
    sim, link = make()
    sim.on_receive(h("FF FF FE 20 83 2A 06 01 00 08 00 00 E8 03 02 00 08 00 00 E8 03"
                     "03 00 08 00 00 E8 03 04 00 08 00 00 E8 03 58"), 1.0)
    assert link.take() == b""
    assert [(g.servo_id, g.ticks) for g in sim.goal_log] == [(i, 2048) for i in (1, 2, 3, 4)]
    sim.on_receive(codec.ping(codec.BROADCAST_ID), 1.0)  # only PING answers a broadcast
    assert len(codec.StatusParser().feed(link.take())) == 6


def test_reg_write_waits_for_action() -> None:
    sim, link = make()
    sim.on_receive(h("FF FF 01 09 04 2A 00 08 00 00 E8 03 D4"), 1.0)
    assert link.take() == h("FF FF 01 02 00 FC")
    assert sim.servo(1).read(64, 1) == b"\x01"  # async-write flag
    assert sim.goals_total == 0
    sim.on_receive(h("FF FF FE 02 05 FA"), 1.0)
    assert link.take() == b""
    assert sim.goals_total == 1 and sim.servo(1).read(64, 1) == b"\x00"


def test_response_status_level_zero() -> None:
    sim, link = make(register_overrides={1: {8: 0}})
    sim.on_receive(codec.write(1, 41, b"\x05"), 1.0)
    assert link.take() == b""
    sim.on_receive(codec.read(1, 41, 1), 1.0)
    assert link.take() == codec.encode_packet(1, 0, b"\x05")


def test_eeprom_lock_and_power_cycle() -> None:
    sim, _ = make()
    servo = sim.servo(1)
    sim.on_receive(codec.write(1, 11, b"\xb8\x0b"), 1.0)  # 3000 while locked
    assert servo.angle_limits == (0, 3000)
    sim.power_cycle()
    assert servo.angle_limits == (0, 4095)  # not saved
    sim.on_receive(codec.write(1, 55, b"\x00"), 1.0)
    sim.on_receive(codec.write(1, 11, b"\xb8\x0b"), 1.0)
    sim.power_cycle()
    assert servo.angle_limits == (0, 3000) and servo.memory[55] == 1


def test_goal_clamped_to_limits_and_violation_recorded() -> None:
    sim, _ = make(register_overrides={1: {9: 1000, 11: 3000}})
    sim.on_receive(codec.write(1, 42, b"\xac\x0d"), 1.0)  # 3500
    assert sim.limit_violations == 1 and sim.goal_log[-1].ticks == 3500
    assert sim.servo(1).target == 3000.0
    core = SimCore()
    sim.register_commands(core)
    assert core.command({"cmd": "servo_limit_violations"})["count"] == 1
    assert core.command({"cmd": "servo_goal_log"})[-1][1:] == [1, 3500]


def run(sim: SimulatedServoBus, start: float, seconds: float) -> float:
    t = start
    for _ in range(round(seconds * 1000)):
        t += 0.001
        sim.tick(t)
    return t


def test_motion_respects_speed_and_reaches_goal() -> None:
    sim, _ = make()
    t = run(sim, 0.0, 0.001)
    sim.on_receive(codec.write(1, 40, b"\x01"), t)
    sim.on_receive(codec.write(1, 42, (3048).to_bytes(2, "little") + b"\x00\x00"
                               + (1000).to_bytes(2, "little")), t)
    t = run(sim, t, 0.5)
    assert sim.is_moving(1)
    assert 2450 < sim.present_position_ticks(1) < 2560  # about 1000 steps/s
    t = run(sim, t, 1.0)
    assert sim.present_position_ticks(1) == 3048 and not sim.is_moving(1)
    assert sim.present_position_rad(1) == pytest.approx(1000 * 2 * 3.141592653589793 / 4096)


def test_stall_against_external_torque_then_overload() -> None:
    sim, link = make()
    t = run(sim, 0.0, 0.001)
    sim.on_receive(codec.write(1, 48, (500).to_bytes(2, "little")), t)  # torque limit 50 %
    sim.on_receive(codec.write(1, 40, b"\x01"), t)
    sim.on_receive(codec.write(1, 42, (3048).to_bytes(2, "little")), t)
    sim.servo(1).external_torque_nm = -1.5  # more than 50 % of 1.9 N m, opposing
    t = run(sim, t, 0.5)
    assert sim.servo(1).stalled and sim.present_position_ticks(1) < 2048
    link.take()
    sim.on_receive(codec.read(1, 60, 2), t)
    load = codec.decode_value(STS.PRESENT_LOAD, codec.StatusParser().feed(link.take())[0].data)
    assert load == 500
    t = run(sim, t, 2.1)
    assert sim.servo(1).status_byte == 0  # output capped at 50 %, below the overload torque
    sim.on_receive(codec.write(1, 48, (1000).to_bytes(2, "little")), t)
    sim.servo(1).external_torque_nm = -2.0
    t = run(sim, t, 1.9)
    assert sim.torque_enabled(1)
    t = run(sim, t, 0.2)  # protection time 2 s above 80 %: overload, torque off (unload)
    assert sim.servo(1).status_byte & ErrorBit.OVERLOAD and not sim.torque_enabled(1)
    sim.on_receive(codec.write(1, 40, b"\x01"), t)  # re-enabling clears it
    assert sim.servo(1).status_byte == 0


@pytest.mark.parametrize(("unload", "unloads"), [(0x2C, True), (0x20, False)])
def test_an_overheated_servo_unloads_when_its_unload_condition_says_so(
        unload: int, unloads: bool) -> None:
    """Overheat cuts torque only when the unload condition (19) has its bit; torque enabled
    while the servo is still hot goes off again, and stays on once it has cooled."""
    sim, link = make(register_overrides={1: {STS.UNLOAD_CONDITION.address: unload}})
    t = run(sim, 0.0, 0.001)
    sim.on_receive(codec.write(1, 40, b"\x01"), t)
    servo = sim.servo(1)
    servo.temperature = servo.ambient_c = 75.0  # above max_temperature (70 degC)
    t = run(sim, t, 0.01)
    assert servo.status_byte & ErrorBit.OVERHEAT
    assert sim.torque_enabled(1) is not unloads
    sim.on_receive(codec.write(1, 40, b"\x01"), t)
    t = run(sim, t, 0.01)
    assert sim.torque_enabled(1) is not unloads
    servo.temperature = servo.ambient_c = 40.0
    sim.on_receive(codec.write(1, 40, b"\x01"), t)
    t = run(sim, t, 0.01)
    assert servo.status_byte == 0 and sim.torque_enabled(1)


def test_fault_injection() -> None:
    sim, link = make(seed=3)
    sim.drop_replies(count=2)
    for _ in range(3):
        sim.on_receive(codec.ping(1), 1.0)
    assert len(link.sent) == 1
    link.take()
    sim.corrupt_replies(fraction=1.0)
    sim.on_receive(codec.read(1, 56, 8), 1.0)
    parser = codec.StatusParser()
    assert parser.feed(link.take()) == [] and parser.stats.checksum_errors >= 1
    sim.clear_faults()
    sim.silence(2)
    sim.on_receive(codec.sync_read(56, 2, [1, 2, 3]), 1.0)
    assert [p.servo_id for p in codec.StatusParser().feed(link.take())] == [1, 3]
    sim.set_error_bits(3, ErrorBit.OVERHEAT | ErrorBit.INPUT_VOLTAGE)
    sim.on_receive(codec.ping(3), 1.0)
    assert codec.StatusParser().feed(link.take())[0].error == 0x05
    sim.clear_error_bits(3)
    sim.on_receive(codec.ping(3), 1.0)
    assert codec.StatusParser().feed(link.take())[0].error == 0


def test_id_change_answers_from_new_id_and_reboot_is_silent() -> None:
    sim, link = make()
    sim.on_receive(codec.write(6, 5, b"\x09"), 1.0)
    assert codec.StatusParser().feed(link.take())[0].servo_id == 9
    sim.on_receive(codec.ping(9), 1.0)
    assert link.take() == codec.encode_packet(9, 0)
    sim.on_receive(codec.reboot(9), 1.0)  # not saved (locked): back to 6, silent for a while
    sim.on_receive(codec.ping(6), 1.5)
    assert link.take() == b""
    sim.on_receive(codec.ping(6), 3.0)
    assert link.take() == codec.encode_packet(6, 0)


def test_commands_and_world_api(tmp_path: Path) -> None:
    core = SimCore()
    sim = SimulatedServoBus(PtyLink(tmp_path / "servo", 1_000_000), initial_positions={2: 1000})
    sim.register_commands(core)
    assert sim.port_name == "servo"
    states = core.command({"cmd": "servo_state"})
    assert [s["id"] for s in states] == [1, 2, 3, 4, 5, 6]
    assert states[1]["position_ticks"] == 1000 and not states[1]["torque_enabled"]
    core.command({"cmd": "servo_external_torque", "id": 2, "nm": 0.5})
    assert sim.servo(2).external_torque_nm == 0.5
    core.command({"cmd": "servo_set_register", "id": 2, "address": 33, "value": 1})
    assert core.command({"cmd": "servo_get_register", "id": 2, "address": 33}) == 1
    assert core.command({"cmd": "servo_error_bits", "id": 2, "set": 0x20}) == 0x20
    assert core.command({"cmd": "servo_error_bits", "id": 2, "clear": 0x20}) == 0
    core.command({"cmd": "servo_drop", "fraction": 0.5})
    core.command({"cmd": "servo_corrupt", "count": 2})
    core.command({"cmd": "servo_silence", "id": 1, "on": True})
    core.command({"cmd": "servo_echo", "on": True})
    core.command({"cmd": "servo_clear_faults"})
    assert sim.drop_fraction == 0.0 and not sim.servo(1).silenced
    assert set(core.command({"cmd": "servo_stats"})) >= {"replies_sent", "replies_dropped"}
    assert sim.present_position_rad(2) == pytest.approx((1000 - 2048) * 2 * 3.14159265 / 4096)
