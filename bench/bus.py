"""Bus cycle benchmark: SYNC WRITE of 6 goals + SYNC READ of addresses 56-63 from 6 servos.

Runs our :class:`FeetechBus` and then the official SDK (``scservo_sdk`` GroupSyncWrite +
GroupSyncRead) against the same ``hardware_sim --no-sensor`` subprocess (1 Mbaud byte timing),
so the CPU time measured here (``time.thread_time`` of this thread) is the client's own.
Prints figures; never fails on them.  Usage: ``python bench/bus.py [--seconds 3]``.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from bricard_hand_driver.feetech import STS, FeetechBus, ServoState
from bricard_hand_driver.sim.pty_link import BITS_PER_BYTE

IDS = (1, 2, 3, 4, 5, 6)
BAUD = 1_000_000
STATE_LEN = 8  # addresses 56..63


@dataclass(frozen=True, slots=True)
class Result:
    cycles_per_s: float
    cpu_us_per_cycle: float
    cycles: int
    failures: int


def cycle_bytes(n: int = len(IDS)) -> int:
    """Bytes on the wire per cycle: SYNC WRITE (8 + 3n), SYNC READ (8 + n), n replies (6 + 8)."""
    return (8 + 3 * n) + (8 + n) + n * (6 + STATE_LEN)


def goals_at(k: int) -> dict[int, int]:
    """Goals that keep every servo moving a little (a real cycle, not a settled bus)."""
    return {sid: 2048 + round(200 * math.sin(k * 0.01 + sid)) for sid in IDS}


def run_ours(port: str, seconds: float) -> Result:
    with FeetechBus(port, BAUD) as bus:
        bus.connect(IDS)
        bus.write_torque_enable(IDS, True)
        failures = cycles = 0
        for k in range(50):  # warm up
            bus.cycle(goals_at(k), IDS)
        wall0, cpu0 = time.perf_counter(), time.thread_time()
        end = wall0 + seconds
        while time.perf_counter() < end:
            states = bus.cycle(goals_at(cycles), IDS)  # SYNC WRITE + SYNC READ, one write
            cycles += 1
            failures += sum(not isinstance(s, ServoState) for s in states.values())
        wall, cpu = time.perf_counter() - wall0, time.thread_time() - cpu0
        bus.write_torque_enable(IDS, False)
    return Result(cycles / wall, cpu / cycles * 1e6, cycles, failures)


def run_sdk(port: str, seconds: float) -> Result | None:
    try:
        import scservo_sdk as sdk  # noqa: PLC0415 - optional, only for the comparison
    except ImportError:
        return None
    handler = sdk.PortHandler(port)
    if not handler.openPort() or not handler.setBaudRate(BAUD):
        raise RuntimeError(f"scservo_sdk could not open {port}")
    ph = sdk.PacketHandler(0)
    for sid in IDS:  # same conditions as our run: torque on, servos following the goals
        ph.write1ByteTxRx(handler, sid, STS.TORQUE_ENABLE.address, 1)
    writer = sdk.GroupSyncWrite(handler, ph, STS.GOAL_POSITION.address, 2)
    reader = sdk.GroupSyncRead(handler, ph, STS.PRESENT_POSITION.address, STATE_LEN)
    for sid in IDS:
        reader.addParam(sid)

    def one(k: int) -> int:
        writer.clearParam()
        for sid, goal in goals_at(k).items():
            writer.addParam(sid, [goal & 0xFF, goal >> 8])
        writer.txPacket()
        if reader.txRxPacket() != sdk.COMM_SUCCESS:
            return len(IDS)
        for sid in IDS:  # decode what we decode, to compare like with like
            reader.getData(sid, 56, 2), reader.getData(sid, 58, 2), reader.getData(sid, 60, 2)
            reader.getData(sid, 62, 1), reader.getData(sid, 63, 1)
        return 0

    try:
        for k in range(50):
            one(k)
        failures = cycles = 0
        wall0, cpu0 = time.perf_counter(), time.thread_time()
        end = wall0 + seconds
        while time.perf_counter() < end:
            failures += one(cycles)
            cycles += 1
        wall, cpu = time.perf_counter() - wall0, time.thread_time() - cpu0
    finally:
        handler.closePort()
    return Result(cycles / wall, cpu / cycles * 1e6, cycles, failures)


def start_sim(directory: Path, return_delay_us: float
              ) -> tuple[subprocess.Popen[str], dict[str, str]]:
    cmd = [sys.executable, "-m", "bricard_hand_driver.sim.hardware_sim", "--no-sensor",
           "--servo-baud", str(BAUD), "--dir", str(directory)]
    if return_delay_us:
        cmd += ["--return-delay-us", str(return_delay_us)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if not line:
        proc.wait(timeout=5)
        raise RuntimeError(f"hardware_sim exited ({proc.returncode}) without printing its ports")
    return proc, json.loads(line)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="per client")
    parser.add_argument("--return-delay-us", type=float, default=0.0,
                        help="simulated servo return delay (default 0: wire time only)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-bus-") as tmp:
        proc, ports = start_sim(Path(tmp), args.return_delay_us)
        try:
            ours = run_ours(ports["servo_port"], args.seconds)
            sdk = run_sdk(ports["servo_port"], args.seconds)
        finally:
            proc.terminate()
            proc.wait(timeout=10)
    n_bytes = cycle_bytes()
    delay_s = len(IDS) * args.return_delay_us * 1e-6
    cycle_s = n_bytes * BITS_PER_BYTE / BAUD + delay_s
    wire_limit = 1.0 / cycle_s
    print(f"cycle: SYNC WRITE 6x goal position + SYNC READ 56-63 of 6 servos = {n_bytes} bytes "
          f"at {BAUD} baud (10 bits/byte) + return delays {delay_s * 1e6:.0f} us "
          f"-> {cycle_s * 1e3:.3f} ms, wire limit {wire_limit:.1f} cycles/s")
    share = 100 * ours.cycles_per_s / wire_limit
    print(f"ours: {ours.cycles_per_s:.1f} cycles/s ({share:.1f} % of the wire limit), "
          f"{ours.cpu_us_per_cycle:.1f} us CPU/cycle, {ours.cycles} cycles, "
          f"{ours.failures} servo misses")
    if sdk is None:
        print("scservo_sdk not installed: no comparison")
        sdk = Result(float("nan"), float("nan"), 0, 0)
    else:
        print(f"scservo_sdk: {sdk.cycles_per_s:.1f} cycles/s, {sdk.cpu_us_per_cycle:.1f} us "
              f"CPU/cycle, {sdk.cycles} cycles, {sdk.failures} failed sync reads (x6 servos)")
    bar = ours.cycles_per_s >= 0.8 * wire_limit and ours.cpu_us_per_cycle < sdk.cpu_us_per_cycle
    print(f"bar (>= 80 % of wire limit, less CPU than the SDK): {'met' if bar else 'NOT met'}")
    print(f"bench bus: cycles_per_s={ours.cycles_per_s:.1f} wire_limit_per_s={wire_limit:.1f} "
          f"cpu_us_per_cycle={ours.cpu_us_per_cycle:.1f} sdk_cycles_per_s={sdk.cycles_per_s:.1f} "
          f"sdk_cpu_us_per_cycle={sdk.cpu_us_per_cycle:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
