"""Six simulated Feetech STS3215 servos behind one half-duplex bus, on a pty.

A Feetech client (ours, or the official ``scservo_sdk``) must not be able to tell this from
real servos: each servo has the full STS control-table memory, answers PING, READ, WRITE,
REG WRITE/ACTION, SYNC WRITE (no reply) and SYNC READ (replies in the order listed, each after
its return delay), honours the response status level, broadcast rules, the EEPROM lock and
the angle limits, and moves with speed and acceleration limits against an external torque
the world sets.  Replies leave at the baud-rate pace (:meth:`PtyLink.send`).

Modelled as the wiki describes; choices where it is silent (marked [SIM] in
``docs/feetech.md``): a WRITE to the ID answers from the new ID; with lock = 1 an EEPROM
write changes the working value but a reboot/power cycle restores the saved one; a goal
outside the angle limits is clamped (and counted in :attr:`limit_violations`); overload
(load above overload torque for the protection time) sets the overload bit and, when the
unload condition has that bit, turns torque off; re-enabling torque clears it.  An
overheat or an input voltage out of range turns torque off too when the unload condition
has its bit, for as long as it lasts (torque enabled while it does goes off again).

Servos sharing an ID (``servo_ids=(1, 1, ...)``, as they leave the factory) all act on a
request to it and all answer, a few bit times apart: the replies collide on the line
(:mod:`.bus_collision`).  A servo can be unplugged from the bus and plugged in again
(:meth:`SimulatedServoBus.connect`, control command ``servo_connect`` by slot, the servo's
position in ``servo_ids``): unplugged, it hears nothing and answers nothing, as when a new
hand is set up one servo at a time.

Single-threaded: the :class:`~.core.SimCore` loop calls :meth:`on_receive` and :meth:`tick`;
tests in another thread go through ``core.call`` or the control commands.
"""

from __future__ import annotations

import math
import random
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from ..feetech import codec
from ..feetech.codec import BROADCAST_ID, Instruction
from ..feetech.control_table import STS, STS3215, STS_TABLE, ErrorBit, ServoModel
from ..feetech.units import ticks_to_rad
from .bus_collision import collide
from .core import SimCore
from .pty_link import PtyLink, wire_time_s

MEMORY_SIZE = 128
_EEPROM_END = 40
_RAD_PER_STEP = 2.0 * math.pi / 4096.0


def _writable_mask() -> bytes:
    mask = bytearray(MEMORY_SIZE)
    for reg in STS_TABLE:
        if reg.writable:
            mask[reg.address:reg.end] = b"\x01" * reg.size
    return bytes(mask)


_WRITABLE = _writable_mask()
_ONES = tuple(b"\x01" * n for n in range(MEMORY_SIZE + 1))  # "all writable" slice compare


def _default_memory(model: ServoModel) -> bytearray:
    mem = bytearray(MEMORY_SIZE)
    for reg in STS_TABLE:
        if reg.default is not None:
            mem[reg.address:reg.end] = codec.encode_value(reg, reg.default)
    mem[STS.FIRMWARE_MAJOR.address] = 3
    mem[STS.FIRMWARE_MINOR.address] = 10
    mem[3:5] = model.model_number.to_bytes(2, "little")
    mem[STS.MAX_SPEED.address] = 68  # factory fields: plausible values, semantics unconfirmed
    mem[STS.MOVING_THRESHOLD.address] = 1
    return mem


@dataclass(frozen=True, slots=True)
class GoalRecord:
    """One goal position as written on the bus (before any clamping by the servo)."""

    time: float
    servo_id: int
    ticks: int


@dataclass(frozen=True, slots=True)
class PositionRecord:
    """A present position as it left in a reply (READ or SYNC READ covering address 56)."""

    time: float  # when the request arrived
    servo_id: int
    ticks: int  # signed, as in the reply before any injected corruption


@dataclass(slots=True)
class SimBusStats:
    packets_received: int = 0
    replies_sent: int = 0
    replies_dropped: int = 0
    replies_corrupted: int = 0
    collisions: int = 0  # requests that two or more servos sharing an ID answered at once
    eeprom_writes: int = 0  # WRITE / REG WRITE packets to the EEPROM area or to the lock (55)


class SimulatedServo:
    """One STS servo: control-table memory plus a motion model."""

    def __init__(self, servo_id: int, *, position: float = 2048.0,
                 model: ServoModel = STS3215, supply_voltage: float = 7.4,
                 ambient_c: float = 25.0, rng: random.Random | None = None) -> None:
        self.model = model
        self.memory = _default_memory(model)
        self.memory[STS.ID.address] = servo_id
        self.saved = bytearray(self.memory[:_EEPROM_END])  # what survives a power cycle
        self.actual = float(position)  # mechanical position in steps (present + offset)
        self.velocity = 0.0  # steps/s
        self.target = float(position)
        self.external_torque_nm = 0.0  # set by the world; + pushes towards larger ticks
        self.motor_torque_nm = 0.0
        self.temperature = ambient_c
        self.ambient_c = ambient_c
        self.supply_voltage = supply_voltage
        self.silenced = False
        self.connected = True  # on the bus (unplugged: hears and answers nothing)
        self.injected_errors = 0
        self.model_errors = 0
        self.stalled = False
        self.boot_until = 0.0
        self.reg_write: tuple[int, bytes] | None = None
        self._last_step: float | None = None
        self._overload_since: float | None = None
        self._rng = rng or random.Random(servo_id)
        self._dirty = True  # something a motion step depends on changed (skip idle steps)
        self._present_dirty = True  # present-value registers (56-70) need repacking
        # A physics world moving the shaft (see "Shaft moved by a physics world" below).
        self.shaft_driven = False
        self._ref = self._ref_v = 0.0
        self._shaft_last: float | None = None
        self.set_goal_register(round(position))
        self._sync_present()

    # -- identity and registers ----------------------------------------------------------------
    @property
    def servo_id(self) -> int:
        return self.memory[STS.ID.address]

    @property
    def big_endian(self) -> bool:
        return self.memory[STS.BYTE_ORDER.address] == 1

    def u16(self, address: int) -> int:
        lo, hi = self.memory[address], self.memory[address + 1]
        return (lo << 8 | hi) if self.big_endian else (hi << 8 | lo)

    def put16(self, address: int, raw: int) -> None:
        raw &= 0xFFFF
        if self.big_endian:
            self.memory[address], self.memory[address + 1] = raw >> 8, raw & 0xFF
        else:
            self.memory[address], self.memory[address + 1] = raw & 0xFF, raw >> 8

    def signed(self, address: int, sign_bit: int) -> int:
        return codec.decode_sign_magnitude(self.u16(address), sign_bit)

    def set_register(self, address: int, value: int, *, persist: bool = True) -> None:
        """Set a register by value, bypassing access rules (test setup, world overrides)."""
        reg = STS_TABLE.at(address)
        if reg is None:
            raise ValueError(f"no STS register starts at address {address}")
        if reg.size == 1:
            self.memory[address] = codec.to_raw(reg, value)
        else:
            self.put16(address, codec.to_raw(reg, value))
        self.mark_dirty()
        if persist and address < _EEPROM_END:
            self.saved[address:reg.end] = self.memory[address:reg.end]
        if reg is STS.GOAL_POSITION:
            self._apply_goal()
        if reg is STS.POSITION_OFFSET:
            self._sync_present()

    def get_register(self, address: int) -> int:
        reg = STS_TABLE.at(address)
        if reg is None:
            raise ValueError(f"no STS register starts at address {address}")
        self._sync_present()
        raw = self.memory[address] if reg.size == 1 else self.u16(address)
        return codec.from_raw(reg, raw)

    def set_goal_register(self, ticks: int) -> None:
        self.put16(STS.GOAL_POSITION.address, codec.encode_sign_magnitude(ticks, 15))
        self._apply_goal()

    @property
    def offset(self) -> int:
        return self.signed(STS.POSITION_OFFSET.address, 11)

    @property
    def angle_limits(self) -> tuple[int, int]:
        return self.u16(STS.MIN_ANGLE_LIMIT.address), self.u16(STS.MAX_ANGLE_LIMIT.address)

    @property
    def torque_enabled(self) -> bool:
        return self.memory[STS.TORQUE_ENABLE.address] == 1

    @property
    def present_position(self) -> int:
        return round(self.actual - self.offset)

    @property
    def moving(self) -> bool:
        if self._present_dirty:
            self._sync_present()
        return self.memory[STS.MOVING.address] == 1

    @property
    def status_byte(self) -> int:
        return (self.model_errors | self.injected_errors) & 0xFF

    def goal_outside_limits(self, ticks: int) -> bool:
        lo, hi = self.angle_limits
        if lo == 0 and hi == 0:  # multi-turn mode: no limits
            return False
        return not lo <= ticks <= hi

    def _apply_goal(self) -> None:
        goal = self.signed(STS.GOAL_POSITION.address, 15)
        lo, hi = self.angle_limits
        if not (lo == 0 and hi == 0):
            goal = min(max(goal, lo), hi)  # the servo clamps to its limits
        self.target = float(goal + self.offset)

    # -- memory access from the bus ------------------------------------------------------------
    def mark_dirty(self) -> None:
        """Call after changing state from outside (errors, torque, registers)."""
        self._dirty = self._present_dirty = True

    def read(self, address: int, length: int) -> bytes:
        if self._present_dirty and address < 71 and address + length > 56:
            self._sync_present()
        data = bytes(self.memory[address:address + length])
        return data + bytes(length - len(data))  # past the table: zeros

    def write(self, address: int, data: bytes, now: float) -> list[int]:
        """Apply a WRITE; returns goal positions written (signed ticks) for the log."""
        end = min(address + len(data), MEMORY_SIZE)
        data = data[:end - address]
        mem = self.memory
        self._dirty = self._present_dirty = True
        if _WRITABLE[address:end] == _ONES[end - address]:
            if address == 42 and end == 44:  # hot path: goal position only
                mem[42:44] = data
                self._apply_goal()
                return [self.signed(42, 15)]
            old_torque = mem[40]
            mem[address:end] = data
        else:
            old_torque = mem[40]
            for i, byte in enumerate(data):
                if _WRITABLE[address + i]:
                    mem[address + i] = byte
        goals: list[int] = []
        if address < _EEPROM_END:
            if mem[STS.LOCK.address] == 0:
                top = min(end, _EEPROM_END)
                self.saved[address:top] = mem[address:top]
            if address <= 32 and end > 31:
                self._apply_goal()
                self._sync_present()
            if address <= 12 and end > 9:
                self._apply_goal()
        if address <= 40 < end:
            self._torque_written(old_torque, mem[40])
        if address <= 43 and end > 42:
            self._apply_goal()
            goals.append(self.signed(42, 15))
        return goals

    def _torque_written(self, old: int, new: int) -> None:
        if new == 128:  # recentre: the current position becomes 2048
            offset = round(self.actual) - 2048
            offset = max(-2047, min(2047, offset))
            self.put16(31, codec.encode_sign_magnitude(offset, 11))
            self.saved[31:33] = self.memory[31:33]
            self.memory[40] = old
            self.set_goal_register(self.present_position)
            return
        if new == 1 and old != 1:
            self.model_errors &= ~ErrorBit.OVERLOAD
            self._overload_since = None
            self.velocity = 0.0
        if new not in (0, 1, 2):
            self.memory[40] = old

    def power_cycle(self, now: float, boot_time_s: float = 0.0) -> None:
        """Reload EEPROM from what was saved, reset SRAM; silent for ``boot_time_s``."""
        fresh = _default_memory(self.model)
        fresh[:_EEPROM_END] = self.saved
        self.memory[:] = fresh
        self.mark_dirty()
        self.velocity = 0.0
        self.model_errors = 0
        self.reg_write = None
        self.boot_until = now + boot_time_s
        self.set_goal_register(self.present_position)
        self._sync_present()

    # -- motion model --------------------------------------------------------------------------
    def step(self, now: float) -> None:
        if self.shaft_driven:
            return  # the world moves the shaft and calls drive_shaft (below)
        last = self._last_step
        self._last_step = now
        if last is None:
            return
        dt = now - last
        if dt <= 0.0:
            return
        if dt > 0.05:
            dt = 0.05  # the loop stalled (loaded machine): do not jump
        mem = self.memory
        ext = self.external_torque_nm
        if (not self._dirty and ext == 0.0 and self.velocity == 0.0
                and self.motor_torque_nm == 0.0 and (self.actual == self.target or mem[40] != 1)
                and abs(self.temperature - self.ambient_c) < 0.05):
            return  # at rest: nothing changes (keeps the 1 kHz tick cheap)
        self._dirty = False
        stall = self.model.stall_torque_nm
        limit_frac = min(self.u16(48), 1000) / 1000.0
        available = limit_frac * stall
        torque_on = mem[40] == 1 and mem[33] == 0
        if not torque_on:
            # Free (or damped) shaft: the external torque back-drives it.
            v = 0.0 if ext == 0.0 else math.copysign(
                min(abs(ext) / stall, 1.0) * self.model.max_speed_steps_s * 0.5, ext)
            if mem[40] == 2:
                v *= 0.2
            self.velocity = v
            self.actual += v * dt
            self.motor_torque_nm = 0.0
            self.stalled = False
        else:
            err = self.target - self.actual
            speed_raw = self.signed(46, 15)
            vmax = abs(speed_raw) or self.model.max_speed_steps_s
            vmax = min(vmax, self.model.max_speed_steps_s)
            accel = mem[41] * 100.0 or 20000.0
            v = self.velocity
            v_des = math.copysign(min(vmax, math.sqrt(2.0 * accel * abs(err))), err)
            if ext * err < 0.0 and available > 0.0:  # linear torque-speed curve
                v_des *= max(0.0, 1.0 - abs(ext) / available)
            dv = max(-accel * dt, min(accel * dt, v_des - v))
            v += dv
            demand = -ext + math.copysign(0.05 * stall * abs(v) / vmax, v) if v else -ext
            if abs(ext) > available:  # the world wins: stalled, slowly back-driven
                v = math.copysign(self.model.max_speed_steps_s * 0.1 * (abs(ext) - available)
                                  / stall, ext)
                self.stalled = True
            else:
                self.stalled = False
            new = self.actual + v * dt
            arrived = (err > 0.0 and new >= self.target) or (err < 0.0 and new <= self.target) or (
                abs(err) < 0.5 and abs(v) < accel * dt)
            if arrived and not self.stalled:
                new, v = self.target, 0.0
            self.actual = new
            self.velocity = v
            self.motor_torque_nm = max(-available, min(available, demand))
            self._check_overload(now, abs(self.motor_torque_nm) / stall if stall else 0.0)
        heat = (self.motor_torque_nm / stall) ** 2 * 30.0  # degC above ambient at full load
        self.temperature += (self.ambient_c + heat - self.temperature) * min(dt / 60.0, 1.0)
        self._update_model_errors()
        self._sync_present()

    # -- Shaft moved by a physics world (hardware_sim --physics mujoco) -----------------------
    # The world owns the shaft's dynamics (inertia, gear friction, the tendon or cable on the
    # spool); the servo stays the controller: its goal, speed and acceleration registers make a
    # position reference, its position loop and motor turn that into a torque, limited by the
    # torque limit register and the motor's torque-speed line.  The world applies the torque,
    # integrates, and hands the shaft's angle and speed back on the next call; present
    # position, speed, load and current then come from the world's shaft.
    SHAFT_KP_NM_PER_RAD = 60.0  # position loop: stall torque at ~0.03 rad (~20 ticks) of error
    SHAFT_KD_NM_S_PER_RAD = 1.2  # about critically damped on the world's ~0.005 kg m^2 shaft
    SHAFT_REF_LEAD_STEPS = 200.0  # the reference never runs further than this ahead of the shaft

    def attach_shaft(self, actual_steps: float) -> None:
        """Hand the shaft to a world; it starts at ``actual_steps`` (mechanical ticks)."""
        self.shaft_driven = True
        self.actual = float(actual_steps)
        self._ref, self._ref_v = self.actual, 0.0
        self.velocity = 0.0
        self._shaft_last = None
        self.mark_dirty()

    def drive_shaft(self, now: float, actual_steps: float, velocity_steps_s: float) -> float:
        """The motor torque [N m, + towards larger ticks] for the shaft at this angle and speed.

        Called by the world once per physics step with the shaft's state; updates the present
        registers, the overload protection and the thermal model as :meth:`step` does.
        """
        last = self._shaft_last
        self._shaft_last = now
        dt = 0.0 if last is None else min(max(now - last, 0.0), 0.05)
        self.actual, self.velocity = float(actual_steps), float(velocity_steps_s)
        mem = self.memory
        stall = self.model.stall_torque_nm
        vmax_model = self.model.max_speed_steps_s
        if mem[40] != 1 or mem[33] != 0:  # torque off (0), damped (2), or wheel/PWM modes
            self._ref, self._ref_v = self.actual, 0.0
            torque = -0.2 * self.SHAFT_KD_NM_S_PER_RAD * self.velocity * _RAD_PER_STEP \
                if mem[40] == 2 else 0.0
            self.stalled = False
        else:
            speed_raw = self.signed(46, 15)
            vmax = min(abs(speed_raw) or vmax_model, vmax_model)
            accel = mem[41] * 100.0 or 20000.0
            err = self.target - self._ref
            v_des = math.copysign(min(vmax, math.sqrt(2.0 * accel * abs(err))), err)
            self._ref_v += max(-accel * dt, min(accel * dt, v_des - self._ref_v))
            ref = self._ref + self._ref_v * dt
            if (err > 0.0 and ref >= self.target) or (err < 0.0 and ref <= self.target):
                ref, self._ref_v = self.target, 0.0
            lead = self.SHAFT_REF_LEAD_STEPS
            self._ref = min(max(ref, self.actual - lead), self.actual + lead)
            available = min(self.u16(48), 1000) / 1000.0 * stall
            torque = (self.SHAFT_KP_NM_PER_RAD * (self._ref - self.actual)
                      + self.SHAFT_KD_NM_S_PER_RAD * (self._ref_v - self.velocity)) * _RAD_PER_STEP
            # The motor's torque-speed line: less torque the faster it already turns that way.
            if torque * self.velocity > 0.0:
                available *= max(0.0, 1.0 - abs(self.velocity) / vmax_model)
            self.stalled = abs(torque) > available and abs(self.velocity) < 0.02 * vmax_model
            torque = max(-available, min(available, torque))
            self._check_overload(now, abs(torque) / stall if stall else 0.0)
        self.motor_torque_nm = torque
        heat = (torque / stall) ** 2 * 30.0
        self.temperature += (self.ambient_c + heat - self.temperature) * min(dt / 60.0, 1.0)
        self._update_model_errors()
        # Repacked when the bus reads them (read, moving): a physics step is 1 ms, a bus
        # cycle several, and packing every step was most of the world's Python time.
        self._present_dirty = True
        return torque

    def _check_overload(self, now: float, load_frac: float) -> None:
        mem = self.memory
        if load_frac * 100.0 > mem[36]:
            if self._overload_since is None:
                self._overload_since = now
            elif now - self._overload_since >= mem[35] * 0.01:
                self.model_errors |= ErrorBit.OVERLOAD
                if mem[19] & ErrorBit.OVERLOAD:
                    mem[40] = 0
        else:
            self._overload_since = None

    def _update_model_errors(self) -> None:
        mem = self.memory
        errors = self.model_errors & ErrorBit.OVERLOAD
        volts10 = round(self.supply_voltage * 10.0)
        if not mem[15] <= volts10 <= mem[14]:
            errors |= ErrorBit.INPUT_VOLTAGE
        if self.temperature > mem[13]:
            errors |= ErrorBit.OVERHEAT
        self.model_errors = errors
        if errors & mem[19] & (ErrorBit.OVERHEAT | ErrorBit.INPUT_VOLTAGE) and mem[40] in (1, 2):
            mem[40] = 0  # unloaded (overload unloads in _check_overload)

    def _sync_present(self) -> None:
        self._present_dirty = False
        mem = self.memory
        pos = round(self.actual - self.offset)
        pos = max(-32767, min(32767, pos))
        self.put16(56, pos if pos >= 0 else (-pos | 0x8000))
        spd = max(-32767, min(32767, round(self.velocity)))
        self.put16(58, spd if spd >= 0 else (-spd | 0x8000))
        stall = self.model.stall_torque_nm
        load = max(-1000, min(1000, round(self.motor_torque_nm / stall * 1000.0)))
        self.put16(60, load if load >= 0 else (-load | 0x400))
        mem[62] = max(0, min(255, round(self.supply_voltage * 10.0)))
        mem[63] = max(0, min(255, round(self.temperature)))
        mem[64] = 1 if self.reg_write is not None else 0
        mem[65] = self.status_byte
        target_present = round(self.target - self.offset)
        # A physics world's shaft is never exactly still: under a tick per second is still.
        turning = abs(self.velocity) >= 1.0 if self.shaft_driven else self.velocity != 0.0
        moving = turning or abs(self.actual - self.target) >= 1.0
        mem[66] = 1 if moving and mem[40] == 1 else 0
        tp = max(-32767, min(32767, target_present))
        self.put16(67, tp if tp >= 0 else (-tp | 0x8000))
        amps = abs(self.motor_torque_nm) / stall * 2.7 if stall else 0.0  # ~2.7 A at stall
        cur = min(32767, round(amps / 0.0065))
        self.put16(69, cur if self.motor_torque_nm >= 0 else cur | 0x8000)


def _newer(log: deque[Any], since: float) -> list[Any]:
    """Records of a time-ordered log with ``time >= since``, oldest first.

    Walks from the newest end, so polling a full 100 000-record log for the last few records
    costs only those: a control query must not stall the simulator's loop (and with it the
    servos' replies).
    """
    out = []
    for record in reversed(log):
        if record.time < since:
            break
        out.append(record)
    out.reverse()
    return out


class SimulatedServoBus:
    """The servo bus device for :class:`~.core.SimCore`: servos, timing, fault injection."""

    port_name = "servo"

    def __init__(
        self,
        link: PtyLink,
        servo_ids: Iterable[int] = (1, 2, 3, 4, 5, 6),
        seed: int = 0,
        *,
        initial_positions: Mapping[int, int] | None = None,
        return_delay_us: float | None = None,
        echo: bool = False,
        register_overrides: Mapping[int, Mapping[int, int]] | None = None,
        supply_voltage: float = 7.4,
        reboot_time_s: float = 1.8,
        goal_log_size: int = 100_000,
        model: ServoModel = STS3215,
        angle_limits: Mapping[int, tuple[int, int]] | None = None,
    ) -> None:
        """``angle_limits``: per ID the EEPROM (min, max) angle limits [ticks] (default 0..4095).

        Set them to the driver's configured goal limits and :attr:`limit_violations` counts
        exactly the goals outside those limits.
        """
        self.link = link
        self._rng = random.Random(seed)
        positions = dict(initial_positions or {})
        self.servo_list: list[SimulatedServo] = [
            SimulatedServo(i, position=positions.get(i, 2048), model=model,
                           supply_voltage=supply_voltage, rng=random.Random(seed * 1000 + i))
            for i in servo_ids
        ]
        for servo_id, (low, high) in (angle_limits or {}).items():
            if not 0 <= low < high <= 4095:
                raise ValueError(f"servo {servo_id}: angle limits {low}:{high} outside 0..4095")
            for servo in self.servo_list:
                if servo.servo_id == servo_id:
                    servo.set_register(STS.MIN_ANGLE_LIMIT.address, low)
                    servo.set_register(STS.MAX_ANGLE_LIMIT.address, high)
        for servo_id, regs in (register_overrides or {}).items():
            for servo in self.servo_list:
                if servo.servo_id == servo_id:
                    for address, value in regs.items():
                        servo.set_register(address, value)
        if return_delay_us is not None:
            for servo in self.servo_list:
                servo.set_register(STS.RETURN_DELAY.address, max(0, min(254,
                                   round(return_delay_us / 2.0))))
        self.echo = echo
        self.reboot_time_s = reboot_time_s
        self.parser = codec.InstructionParser()
        self.stats = SimBusStats()
        self.goal_log: deque[GoalRecord] = deque(maxlen=goal_log_size)
        self.goals_total = 0
        self.limit_violations = 0
        self.violation_log: deque[GoalRecord] = deque(maxlen=1000)
        self.position_log: deque[PositionRecord] = deque(maxlen=goal_log_size)
        self.drop_next = 0
        self.drop_fraction = 0.0
        self.corrupt_next = 0
        self.corrupt_fraction = 0.0
        self._by_id: dict[int, list[SimulatedServo]] = {}
        self._reindex()

    # -- lookup / world API ------------------------------------------------------------------
    def _reindex(self) -> None:
        by_id: dict[int, list[SimulatedServo]] = {}
        for servo in self.servo_list:
            if servo.connected:
                by_id.setdefault(servo.servo_id, []).append(servo)
        self._by_id = by_id

    def connect(self, slot: int, on: bool = True) -> None:
        """Plug the servo in ``slot`` (its index in ``servo_ids``) into the bus, or unplug it."""
        if not 0 <= slot < len(self.servo_list):
            raise ValueError(f"no servo slot {slot}: slots 0..{len(self.servo_list) - 1}")
        self.servo_list[slot].connected = bool(on)
        self._reindex()

    def slots(self) -> list[dict[str, Any]]:
        """Every servo by slot, plugged in or not: ID, lock, angle limits, saved EEPROM ID."""
        return [
            {"slot": i, "id": s.servo_id, "saved_id": s.saved[STS.ID.address],
             "connected": s.connected, "lock": s.memory[STS.LOCK.address],
             "angle_limits": list(s.angle_limits), "position_ticks": s.present_position}
            for i, s in enumerate(self.servo_list)
        ]

    @property
    def servos(self) -> dict[int, SimulatedServo]:
        """Servos by current ID (the first one, if an ID is duplicated)."""
        return {i: s[0] for i, s in self._by_id.items()}

    def servo(self, servo_id: int) -> SimulatedServo:
        try:
            return self._by_id[servo_id][0]
        except KeyError:
            raise KeyError(f"no simulated servo with id {servo_id}; have {sorted(self._by_id)}"
                           ) from None

    def present_position_ticks(self, servo_id: int) -> int:
        return self.servo(servo_id).present_position

    def present_position_rad(self, servo_id: int) -> float:
        return ticks_to_rad(self.servo(servo_id).actual - self.servo(servo_id).offset)

    def is_moving(self, servo_id: int) -> bool:
        return self.servo(servo_id).moving

    def torque_enabled(self, servo_id: int) -> bool:
        return self.servo(servo_id).torque_enabled

    def set_external_torque(self, servo_id: int, torque_nm: float) -> None:
        self.servo(servo_id).external_torque_nm = float(torque_nm)

    def power_cycle(self, now: float | None = None) -> None:
        for servo in self.servo_list:
            servo.power_cycle(now if now is not None else 0.0)
        self._reindex()

    # -- fault injection -----------------------------------------------------------------------
    def drop_replies(self, count: int = 0, fraction: float | None = None) -> None:
        """Drop the next ``count`` replies, and (if given) a random ``fraction`` of all."""
        self.drop_next = int(count)
        if fraction is not None:
            self.drop_fraction = float(fraction)

    def corrupt_replies(self, count: int = 0, fraction: float | None = None) -> None:
        """Flip one bit after the header in the next ``count`` / a ``fraction`` of replies."""
        self.corrupt_next = int(count)
        if fraction is not None:
            self.corrupt_fraction = float(fraction)

    def silence(self, servo_id: int, silent: bool = True) -> None:
        for servo in self._by_id.get(servo_id, []):
            servo.silenced = silent

    def set_error_bits(self, servo_id: int, bits: int) -> int:
        servo = self.servo(servo_id)
        servo.injected_errors |= bits
        servo.mark_dirty()
        return servo.status_byte

    def clear_error_bits(self, servo_id: int, bits: int = 0xFF) -> int:
        servo = self.servo(servo_id)
        servo.injected_errors &= ~bits
        servo.model_errors &= ~bits
        servo.mark_dirty()
        return servo.status_byte

    def clear_faults(self) -> None:
        self.drop_next = self.corrupt_next = 0
        self.drop_fraction = self.corrupt_fraction = 0.0
        for servo in self.servo_list:
            servo.silenced = False
            servo.injected_errors = 0
            servo.mark_dirty()

    # -- SimDevice ----------------------------------------------------------------------------
    def tick(self, now: float) -> None:
        for servo in self.servo_list:
            servo.step(now)

    def on_receive(self, data: bytes, arrived_at: float) -> None:
        if self.echo:  # a half-duplex adapter that hears its own TX
            self.link.send(data, arrived_at - wire_time_s(len(data), self.link.baud))
        for packet in self.parser.feed(data):
            self.stats.packets_received += 1
            self._handle(packet, arrived_at)

    def _handle(self, packet: codec.InstructionPacket, now: float) -> None:
        instr = packet.instruction
        params = packet.params
        if instr == Instruction.SYNC_READ:
            self._sync_read(params, now)
            return
        if instr == Instruction.SYNC_WRITE:
            try:
                address, chunks = codec.parse_sync_write(params)
            except ValueError:
                return
            if not chunks:
                return
            for servo_id, chunk in chunks.items():
                for servo in self._by_id.get(servo_id, ()):
                    if servo.boot_until <= now:
                        self._log_goals(servo, servo.write(address, chunk, now), now)
            if address <= 5 < address + len(next(iter(chunks.values()))):
                self._reindex()
            return
        broadcast = packet.servo_id == BROADCAST_ID
        targets = ([s for s in self.servo_list if s.connected] if broadcast
                   else self._by_id.get(packet.servo_id, ()))
        reindex = False
        replies: list[tuple[SimulatedServo, bytes]] = []  # servos sharing an ID answer together
        if instr in (Instruction.WRITE, Instruction.REG_WRITE) and params and (
                params[0] < _EEPROM_END or params[0] == STS.LOCK.address):
            self.stats.eeprom_writes += 1  # the EEPROM area or its lock (55)
        for servo in list(targets):
            if servo.boot_until > now:
                continue
            reply: bytes | None = None
            if instr == Instruction.PING:
                reply = b""
            elif instr == Instruction.READ:
                if broadcast or len(params) != 2:
                    continue
                reply = servo.read(params[0], params[1])
            elif instr == Instruction.WRITE:
                if len(params) < 2:
                    continue
                old_id = servo.servo_id
                self._log_goals(servo, servo.write(params[0], params[1:], now), now)
                reindex |= servo.servo_id != old_id
                reply = b""
            elif instr == Instruction.REG_WRITE:
                if len(params) < 2:
                    continue
                servo.reg_write = (params[0], bytes(params[1:]))
                servo.mark_dirty()
                reply = b""
            elif instr == Instruction.ACTION:
                if servo.reg_write is not None:
                    address, data = servo.reg_write
                    servo.reg_write = None
                    servo.mark_dirty()
                    old_id = servo.servo_id
                    self._log_goals(servo, servo.write(address, data, now), now)
                    reindex |= servo.servo_id != old_id
                reply = b""
            elif instr == Instruction.REBOOT:
                servo.power_cycle(now, self.reboot_time_s)
                reindex = True
                continue  # no reply
            elif instr == Instruction.RESET:
                reply = b""
            elif instr in (Instruction.RECOVERY, Instruction.BACKUP):
                if servo.memory[STS.LOCK.address] == 0 and instr == Instruction.RECOVERY:
                    self._factory_restore(servo)
                reply = b""
            elif instr == Instruction.OFFSET_CALIBRATION:
                middle = 2048 if len(params) < 2 else params[0] | params[1] << 8
                offset = max(-2047, min(2047, round(servo.actual) - middle))
                servo.set_register(STS.POSITION_OFFSET.address, offset)
                servo.set_goal_register(servo.present_position)
                reply = b""
            else:
                continue  # unknown instruction: a real servo stays silent
            answer = instr in (Instruction.PING, Instruction.READ) or (
                not broadcast and servo.memory[STS.RESPONSE_STATUS_LEVEL.address] >= 1)
            if instr == Instruction.PING or (answer and not broadcast):
                replies.append((servo, reply))
        if len(replies) > 1 and not broadcast:
            self._collide(replies, now)
        else:  # one servo (or a broadcast PING: each in turn, as this model always answered it)
            for servo, reply in replies:
                sent = self._reply(servo, reply, now)
                if sent and instr == Instruction.READ:
                    self._log_position(servo, params[0], params[1], now)
        if reindex:
            self._reindex()

    def _collide(self, replies: list[tuple[SimulatedServo, bytes]], now: float) -> None:
        """Several servos sharing an ID answer one request at once."""
        baud = self.link.baud
        first = min(s.memory[7] for s, _ in replies) * 2e-6
        overlapping: list[tuple[int, bytes]] = []
        for servo, data in replies:
            packet = self._status_packet(servo, data)
            if packet is None:
                continue
            # each servo reacts a little differently (its own clock): a few bit times apart
            skew = (servo.memory[7] * 2e-6 - first) * baud + self._rng.uniform(0.5, 4.0)
            overlapping.append((round(skew) if overlapping else 0, packet))
        if len(overlapping) > 1:
            self.stats.collisions += 1
        if overlapping:
            self.link.send(collide(overlapping), now, first)

    def _factory_restore(self, servo: SimulatedServo) -> None:
        keep_id = servo.servo_id
        fresh = _default_memory(servo.model)
        fresh[STS.ID.address] = keep_id
        servo.memory[:_EEPROM_END] = fresh[:_EEPROM_END]
        servo.saved[:] = fresh[:_EEPROM_END]
        servo.set_goal_register(servo.present_position)

    def _sync_read(self, params: bytes, now: float) -> None:
        if len(params) < 3:
            return
        address, length = params[0], params[1]
        by_id = self._by_id
        link = self.link
        burst = bytearray()
        t = now
        for servo_id in params[2:]:
            sharing = [s for s in by_id.get(servo_id, ()) if s.boot_until <= now]
            if len(sharing) > 1:  # they all answer in this one slot: the replies collide
                if burst:
                    t = link.send(bytes(burst), t)
                    burst.clear()
                t = self._collide_at(sharing, address, length, t)
                continue
            for servo in sharing:
                packet = self._status_packet(servo, servo.read(address, length))
                if packet is None:
                    continue
                if address <= 56 and address + length >= 58:
                    self.position_log.append(PositionRecord(now, servo.servo_id,
                                                            servo.signed(56, 15)))
                delay = servo.memory[7] * 2e-6
                if delay == 0.0:
                    burst += packet  # back-to-back: one chunk, released when its last byte is due
                else:
                    if burst:
                        t = link.send(bytes(burst), t)
                        burst.clear()
                    t = link.send(packet, t, delay)
        if burst:
            link.send(bytes(burst), t)

    def _collide_at(self, sharing: list[SimulatedServo], address: int, length: int,
                    t: float) -> float:
        packets = [p for p in (self._status_packet(s, s.read(address, length)) for s in sharing)
                   if p is not None]
        if not packets:
            return t
        self.stats.collisions += len(packets) > 1
        overlapping = [(0 if i == 0 else round(self._rng.uniform(0.5, 4.0)), p)
                       for i, p in enumerate(packets)]
        return self.link.send(collide(overlapping), t, sharing[0].memory[7] * 2e-6)

    def _status_packet(self, servo: SimulatedServo, data: bytes) -> bytes | None:
        """The reply bytes after fault injection, or None when it is not sent."""
        if servo.silenced:
            return None
        if self.drop_next > 0:
            self.drop_next -= 1
            self.stats.replies_dropped += 1
            return None
        if self.drop_fraction and self._rng.random() < self.drop_fraction:
            self.stats.replies_dropped += 1
            return None
        mem = servo.memory
        servo_id = mem[5]
        err = (servo.model_errors | servo.injected_errors) & 0x7F
        n = len(data) + 2
        packet = bytearray((0xFF, 0xFF, servo_id, n, err))
        packet += data
        packet.append(~(servo_id + n + err + sum(data)) & 0xFF)
        corrupt = False
        if self.corrupt_next > 0:
            self.corrupt_next -= 1
            corrupt = True
        elif self.corrupt_fraction and self._rng.random() < self.corrupt_fraction:
            corrupt = True
        if corrupt:
            index = self._rng.randrange(5, len(packet))  # data or checksum: always detectable
            packet[index] ^= 1 << self._rng.randrange(8)
            self.stats.replies_corrupted += 1
        self.stats.replies_sent += 1
        return bytes(packet)

    def _reply(self, servo: SimulatedServo, data: bytes, now: float) -> bool:
        packet = self._status_packet(servo, data)
        if packet is not None:
            self.link.send(packet, now, servo.memory[7] * 2e-6)
        return packet is not None

    def _log_position(self, servo: SimulatedServo, address: int, length: int,
                      now: float) -> None:
        if address <= 56 and address + length >= 58:
            self.position_log.append(PositionRecord(now, servo.servo_id, servo.signed(56, 15)))

    def _log_goals(self, servo: SimulatedServo, goals: list[int], now: float) -> None:
        for ticks in goals:
            record = GoalRecord(now, servo.servo_id, ticks)
            self.goal_log.append(record)
            self.goals_total += 1
            if servo.goal_outside_limits(ticks):
                self.limit_violations += 1
                self.violation_log.append(record)

    # -- control commands ----------------------------------------------------------------------
    def state(self, servo_id: int) -> dict[str, Any]:
        servo = self.servo(servo_id)
        servo._sync_present()
        return {
            "id": servo_id,
            "position_ticks": servo.present_position,
            "position_rad": self.present_position_rad(servo_id),
            "goal_ticks": servo.signed(42, 15),
            "speed": servo.signed(58, 15),
            "load": servo.signed(60, 10),
            "moving": servo.moving,
            "torque_enabled": servo.torque_enabled,
            "stalled": servo.stalled,
            "external_torque_nm": servo.external_torque_nm,
            "temperature_c": servo.temperature,
            "voltage_v": servo.supply_voltage,
            "status": servo.status_byte,
            "lock": servo.memory[STS.LOCK.address],
        }

    def register_commands(self, core: SimCore) -> None:
        """Expose fault injection and inspection as ``servo_*`` control commands."""

        def ids(cmd: dict[str, Any]) -> list[int]:
            if "id" in cmd:
                return [int(cmd["id"])]
            return sorted(self._by_id)

        def drop(cmd: dict[str, Any]) -> None:
            self.drop_replies(int(cmd.get("count", 0)), cmd.get("fraction"))

        def corrupt(cmd: dict[str, Any]) -> None:
            self.corrupt_replies(int(cmd.get("count", 0)), cmd.get("fraction"))

        def silence(cmd: dict[str, Any]) -> None:
            self.silence(int(cmd["id"]), bool(cmd.get("on", True)))

        def error_bits(cmd: dict[str, Any]) -> int:
            servo_id = int(cmd["id"])
            if "clear" in cmd:
                self.clear_error_bits(servo_id, int(cmd["clear"]))
            return self.set_error_bits(servo_id, int(cmd.get("set", 0)))

        def goal_log(cmd: dict[str, Any]) -> list[list[float]]:
            since = float(cmd.get("since", float("-inf")))
            out = [[g.time, g.servo_id, g.ticks] for g in _newer(self.goal_log, since)]
            if cmd.get("clear"):
                self.goal_log.clear()
            return out

        def position_log(cmd: dict[str, Any]) -> list[list[float]]:
            since = float(cmd.get("since", float("-inf")))
            out = [[r.time, r.servo_id, r.ticks] for r in _newer(self.position_log, since)]
            if cmd.get("clear"):
                self.position_log.clear()
            return out

        def violations(_cmd: dict[str, Any]) -> dict[str, Any]:
            return {"count": self.limit_violations, "goals_total": self.goals_total,
                    "recent": [[g.time, g.servo_id, g.ticks] for g in self.violation_log]}

        def external_torque(cmd: dict[str, Any]) -> None:
            self.set_external_torque(int(cmd["id"]), float(cmd["nm"]))

        def set_register(cmd: dict[str, Any]) -> None:
            for servo in self._by_id.get(int(cmd["id"]), []):
                servo.set_register(int(cmd["address"]), int(cmd["value"]))
            self._reindex()

        def get_register(cmd: dict[str, Any]) -> int:
            return self.servo(int(cmd["id"])).get_register(int(cmd["address"]))

        def echo(cmd: dict[str, Any]) -> None:
            self.echo = bool(cmd.get("on", True))

        def stats(_cmd: dict[str, Any]) -> dict[str, int]:
            s = self.stats
            return {"packets_received": s.packets_received, "replies_sent": s.replies_sent,
                    "replies_dropped": s.replies_dropped,
                    "replies_corrupted": s.replies_corrupted,
                    "collisions": s.collisions, "eeprom_writes": s.eeprom_writes,
                    "checksum_errors": self.parser.stats.checksum_errors}

        core.register("servo_drop", drop)
        core.register("servo_corrupt", corrupt)
        core.register("servo_silence", silence)
        core.register("servo_error_bits", error_bits)
        core.register("servo_clear_faults", lambda _c: self.clear_faults())
        core.register("servo_goal_log", goal_log)
        core.register("servo_limit_violations", violations)
        core.register("servo_position_log", position_log)
        core.register("servo_state", lambda c: [self.state(i) for i in ids(c)])
        core.register("servo_external_torque", external_torque)
        core.register("servo_set_register", set_register)
        core.register("servo_get_register", get_register)
        core.register("servo_power_cycle", lambda _c: self.power_cycle())
        core.register("servo_echo", echo)
        core.register("servo_stats", stats)
        core.register("servo_connect",
                      lambda c: self.connect(int(c["slot"]), bool(c.get("on", True))))
        core.register("servo_slots", lambda _c: self.slots())
