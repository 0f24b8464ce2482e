"""Bus cycle benchmark: SYNC WRITE of 6 goals + SYNC READ of addresses 56-63 from 6 servos.

Runs our :class:`FeetechBus` and then the official SDK (``scservo_sdk`` GroupSyncWrite +
GroupSyncRead) against the same responder, and measures each client's cycle rate and its CPU
time per cycle (``time.thread_time`` of this thread: the client's own).  The responder is
``bench/bus_responder.c`` (built here with ``cc``): a servo bus on a pty that releases each
reply when the 1 Mbaud wire would have delivered it and does nothing else, so
``cycles_per_s / wire_limit_per_s`` (``wire_share``) measures the client, not the responder;
it reports how late its own writes were.  ``--responder sim`` runs the same against
``hardware_sim --no-sensor`` instead (its Python loop is slower than the wire).
The clients take turns in short rounds (``--rounds``), so a drift of the shared machine's
speed reaches each of them alike; every figure is the client's median round.
Prints figures; never fails on them.  Usage: ``python bench/bus.py [--seconds 4]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from bricard_hand_driver.feetech import STS, FeetechBus, ServoState
from bricard_hand_driver.sim.pty_link import BITS_PER_BYTE
from bricard_hand_driver.sim.servo_bus_sim import SimulatedServo

RESPONDER_SRC = Path(__file__).resolve().with_name("bus_responder.c")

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


def _goal_table(n: int = 628) -> tuple[dict[int, int], ...]:
    """Goals that keep every servo moving a little (a real cycle, not a settled bus), made
    before timing starts: working them out is the caller's cost, not the client's."""
    return tuple({sid: 2048 + round(200 * math.sin(k * 0.01 + sid)) for sid in IDS}
                 for k in range(n))


GOALS = _goal_table()


def goals_at(k: int) -> dict[int, int]:
    return GOALS[k % len(GOALS)]


def realtime(priority: int) -> bool:
    """SCHED_FIFO ``priority`` for this thread (0: back to normal); False where not permitted."""
    policy = os.SCHED_FIFO if priority else os.SCHED_OTHER
    try:
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except (PermissionError, OSError):
        return False
    return True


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
    return _start(cmd)


def build_responder(directory: Path) -> Path:
    """Compile bench/bus_responder.c (the responder and the bare floor client) with cc."""
    binary = directory / "bus_responder"
    build = subprocess.run(["cc", "-O2", "-o", str(binary), str(RESPONDER_SRC), "-lutil"],
                           capture_output=True, text=True, check=False)
    if build.returncode != 0:
        raise RuntimeError(f"cannot build {RESPONDER_SRC.name}: {build.stderr[-2000:]}")
    return binary


def start_responder(binary: Path, directory: Path
                    ) -> tuple[subprocess.Popen[str], dict[str, str]]:
    """The responder on a pty, with the simulator's control table for each servo."""
    memory = directory / "memory.bin"
    memory.write_bytes(b"".join(bytes(SimulatedServo(sid).memory) for sid in IDS))
    return _start([str(binary), "--link", str(directory / "servo"), "--memory", str(memory),
                   "--baud", str(BAUD)])


def run_bare(binary: Path, port: str, seconds: float, priority: int) -> float:
    """The bare C client's cycles/s: the same bytes, no decoding (the floor of any client)."""
    out = subprocess.run([str(binary), "--bare-client", port, "--seconds", str(seconds)],
                         capture_output=True, text=True, check=True,
                         preexec_fn=(lambda: realtime(priority)) if priority else None)  # noqa: PLW1509
    return float(json.loads(out.stdout)["cycles_per_s"])


def _start(cmd: list[str]) -> tuple[subprocess.Popen[str], dict[str, str]]:
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if not line:
        proc.wait(timeout=5)
        raise RuntimeError(f"{cmd[0]} exited ({proc.returncode}) without printing its port")
    return proc, json.loads(line)


def stop(proc: subprocess.Popen[str]) -> dict[str, float]:
    """Stop the responder; its last line (the responder's counts) if it printed one."""
    proc.terminate()
    out, _ = proc.communicate(timeout=10)
    lines = [x for x in out.splitlines() if x.startswith("{")]
    return json.loads(lines[-1]) if lines else {}


def median_result(results: list[Result]) -> Result:
    """The round with the median cycle rate (its CPU per cycle with it): one whole round,
    not a mix of figures from different rounds."""
    ranked = sorted(results, key=lambda r: r.cycles_per_s)
    return ranked[len(ranked) // 2]


def interleaved(binary: Path | None, port: str, args: argparse.Namespace
                ) -> tuple[Result, Result | None, float]:
    """Rounds of floor, ours, SDK, one after the other, and each one's median round.

    The machine is shared: its speed drifts over seconds.  Taking the clients in turns, a
    short run each, puts every client under the same drift, so their ratios compare.
    """
    seconds = args.seconds / args.rounds
    ours: list[Result] = []
    sdk: list[Result] = []
    bare: list[float] = []
    for k in range(args.rounds):
        print(f"round {k + 1}/{args.rounds}", file=sys.stderr, flush=True)
        if binary is not None:
            bare.append(run_bare(binary, port, seconds, args.priority))
        ours.append(run_ours(port, seconds))
        theirs = run_sdk(port, seconds)
        if theirs is not None:
            sdk.append(theirs)
    floor = sorted(bare)[len(bare) // 2] if bare else math.nan
    return median_result(ours), median_result(sdk) if sdk else None, floor


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0,
                        help="per client, over all rounds")
    parser.add_argument("--rounds", type=int, default=8,
                        help="turns of floor, ours and SDK; each figure is its median round")
    parser.add_argument("--responder", choices=("c", "sim"), default="c",
                        help="bench/bus_responder.c (default) or hardware_sim")
    parser.add_argument("--priority", type=int, default=0,
                        help="run every client at this SCHED_FIFO priority (0: normal, the "
                        "machine's load included)")
    parser.add_argument("--return-delay-us", type=float, default=0.0,
                        help="simulated servo return delay (--responder sim only)")
    args = parser.parse_args()
    bare = math.nan
    with tempfile.TemporaryDirectory(prefix="bench-bus-") as tmp:
        if args.responder == "c":
            binary = build_responder(Path(tmp))
            proc, ports = start_responder(binary, Path(tmp))
            delay_us = 0.0
        else:
            proc, ports = start_sim(Path(tmp), args.return_delay_us)
            delay_us = args.return_delay_us
        try:
            if args.priority and not realtime(args.priority):
                print(f"SCHED_FIFO {args.priority} not permitted: clients at normal priority")
            try:
                ours, sdk, bare = interleaved(binary if args.responder == "c" else None,
                                              ports["servo_port"], args)
            finally:
                realtime(0)
        finally:
            counts = stop(proc)
    n_bytes = cycle_bytes()
    delay_s = len(IDS) * delay_us * 1e-6
    cycle_s = n_bytes * BITS_PER_BYTE / BAUD + delay_s
    wire_limit = 1.0 / cycle_s
    print(f"cycle: SYNC WRITE 6x goal position + SYNC READ 56-63 of 6 servos = {n_bytes} bytes "
          f"at {BAUD} baud (10 bits/byte) + return delays {delay_s * 1e6:.0f} us "
          f"-> {cycle_s * 1e3:.3f} ms, wire limit {wire_limit:.1f} cycles/s")
    if args.responder == "c":
        rt = "real-time priority" if ports.get("realtime") else "normal priority (no SCHED_FIFO)"
        print(f"responder ({RESPONDER_SRC.name}, {rt}): {counts.get('writes', 0)} reply writes, "
              f"late p50 {counts.get('late_us_p50', 0):.0f} us, "
              f"p99 {counts.get('late_us_p99', 0):.0f} us after the wire's due time, "
              f"{counts.get('bad_bytes', 0)} bad bytes")
        print(f"floor: the bare C client (same bytes, no decoding) {bare:.1f} cycles/s "
              f"({100 * bare / wire_limit:.1f} % of the wire limit: the rest is the pty and the "
              "scheduler)")
    else:
        print("responder: hardware_sim (Python; slower than the wire), no floor client")
    share = ours.cycles_per_s / wire_limit
    print(f"ours: {ours.cycles_per_s:.1f} cycles/s ({100 * share:.1f} % of the wire limit, "
          f"{100 * ours.cycles_per_s / bare:.1f} % of the floor), "
          f"{ours.cpu_us_per_cycle:.1f} us CPU/cycle, {ours.cycles} cycles, "
          f"{ours.failures} servo misses")
    if sdk is None:
        print("scservo_sdk not installed: no comparison")
        sdk = Result(float("nan"), float("nan"), 0, 0)
    else:
        print(f"scservo_sdk: {sdk.cycles_per_s:.1f} cycles/s "
              f"({100 * sdk.cycles_per_s / wire_limit:.1f} % of the wire limit), "
              f"{sdk.cpu_us_per_cycle:.1f} us CPU/cycle, {sdk.cycles} cycles, "
              f"{sdk.failures} failed sync reads (x6 servos)")
    cpu_ratio = ours.cpu_us_per_cycle / sdk.cpu_us_per_cycle
    print(f"CPU per cycle, ours / SDK: {cpu_ratio:.3f} (1/{1 / cpu_ratio:.1f})")
    bar = share >= 0.90 and cpu_ratio <= 0.2
    print(f"bar (>= 90 % of the wire limit, goal 97 %; <= 1/5 of the SDK's CPU per cycle): "
          f"{'met' if bar else 'NOT met'}")
    print(f"bench bus: cycles_per_s={ours.cycles_per_s:.1f} wire_limit_per_s={wire_limit:.1f} "
          f"cpu_us_per_cycle={ours.cpu_us_per_cycle:.1f} sdk_cycles_per_s={sdk.cycles_per_s:.1f} "
          f"sdk_cpu_us_per_cycle={sdk.cpu_us_per_cycle:.1f} wire_share={share:.3f} "
          f"floor_cycles_per_s={bare:.1f} floor_share={ours.cycles_per_s / bare:.3f} "
          f"sdk_cpu_ratio={cpu_ratio:.3f} responder={args.responder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
