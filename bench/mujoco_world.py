"""The MuJoCo world with the node stack running: its real-time factor, and the orange grasped
at the grasp controller's default parameters.

The whole stack (``hardware_sim --physics mujoco``, driver, kinematics node and grasp
controller from install/, through :class:`grasp.GraspSession`) runs on this machine; the
figures come from the world's own counters (``world_state`` stats):

- **real-time factor**: simulated time over the wall time its stepping took, while the stack
  runs beside it (``realtime_factor``; bar: 2 or more), and over the CPU time the stepping
  thread used (``realtime_factor_cpu``: what the host's other load does not take);
  ``dropped_pct``: the share of wall time the world could not keep up with and skipped;
- **floor**: a bare ``mj_step`` of the same model (the hand and the orange on its support,
  nothing else in the process) timed in this run: ``floor_realtime_factor`` = the model's
  timestep over its cost, and ``step_ratio`` = the world's mean cost per physics step over
  it (the servo models, the pads, the arm and the thread hand-over on top of MuJoCo);
- **the orange at the defaults**: ``palm_mode auto`` with the size unknown (``object_size
  0``, so the open palm) and ``target_force`` as shipped: the final grasp state, each
  fingertip's mean force over the last ``--window`` s of ``--hold`` s against
  ``target_force`` (bar: within 10 %), then the paper's protocol (lift 0.30 m, hold 3 s, move
  along x, lower) and whether the orange stayed in the hand.

    .venv/bin/python bench/mujoco_world.py [--idle 5] [--hold 2] [--window 0.5] [--load N]

``--load N`` (or ``BRICARD_LOAD``) runs N CPU-bound processes beside it, as the fault bench
does.  ``realtime_factor`` is over the whole run (the idle stack included, when the world
mostly rests); ``realtime_factor_busy`` over the grasp and the protocol alone, when every
step runs.

The last line: ``bench mujoco_world: load= realtime_factor= realtime_factor_busy=
realtime_factor_cpu= dropped_pct= floor_realtime_factor= step_ratio= orange_state=
force_error_pct_max= protocol=``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from typing import Any

import yaml
from grasp import END_STATES, ROOT, session
from std_srvs.srv import Trigger

from bricard_hand_driver.grasp import GraspParams
from bricard_hand_driver.stack import CpuLoad, load_from_env, prepare_environment, wait_for


def bare_step_us(obj: str = "orange", steps: int = 1000) -> tuple[float, float]:
    """Mean cost of one ``mj_step`` [us] of the world's model with ``obj`` on its support,
    at rest, in this process (the floor), and the model's timestep [us]: the best of three
    runs, so a stall of the host counts as little as it can."""
    import mujoco

    from bricard_hand_driver.sim.mjcf import build_model
    from bricard_hand_driver.sim.mujoco_world import compile_model
    from bricard_hand_driver.sim.objects import get_object

    model = compile_model(build_model(obj=get_object(obj)))
    data = mujoco.MjData(model)
    for _ in range(200):
        mujoco.mj_step(model, data)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        best = min(best, (time.perf_counter() - t0) / steps * 1e6)
    return best, model.opt.timestep * 1e6


def _stats_between(a: dict[str, Any], b: dict[str, Any]) -> dict[str, float]:
    sim = b["sim_time_s"] - a["sim_time_s"]
    wall = b["stepping_wall_s"] - a["stepping_wall_s"]
    cpu = b["stepping_cpu_s"] - a["stepping_cpu_s"]
    steps = b["physics_steps"] - a["physics_steps"]
    return {"sim_s": sim, "rtf": sim / wall if wall else float("inf"),
            "rtf_cpu": sim / cpu if cpu else float("inf"),
            "dropped_s": b["dropped_time_s"] - a["dropped_time_s"],
            "step_us": 1e6 * wall / steps if steps else float("nan")}


def orange_at_defaults(s: Any, hold_s: float, window_s: float,
                       timeout_s: float) -> dict[str, Any]:
    """Grasp the orange with palm_mode auto and the size unknown, hold, run the protocol."""
    s.release()
    s.settle_palm(GraspParams(object_size_m=0.0, palm_mode="auto").resolved_palm_mode())
    s.control("object_place", name="orange")  # after the palm: bench/table3.py says why
    s.set_params(object_size=0.0, palm_mode="auto")
    n_states = len(s.states)
    t_request = time.monotonic()
    reply = s._call(s.grasp_srv, Trigger.Request())  # noqa: SLF001 - the session's plumbing
    if not reply.success:
        return {"state": "refused", "reason": reply.message}
    with contextlib.suppress(TimeoutError):
        wait_for(lambda: s.state in END_STATES and len(s.states) > n_states + 1,
                 timeout_s, "orange: holding (or an end state)")
    result: dict[str, Any] = {"state": s.state, "log": s.grasp_log()[-6:]}
    if s.state != "holding":
        return result
    time.sleep(hold_s)
    t_end = time.monotonic()
    log = s.control("world_force_log", since=t_request)
    result["forces_n"] = _mean_forces(log, t_end - window_s, t_end)
    result["state_after_hold"] = s.state
    s.control("protocol_start")
    deadline = time.monotonic() + 60.0
    protocol: dict[str, Any] = {}
    while time.monotonic() < deadline:
        protocol = s.control("protocol_state")
        if protocol["done"]:
            break
        time.sleep(0.1)
    result["protocol"] = protocol
    s.release()
    s.control("object_remove")
    return result


def _mean_forces(log: list[list[float]], start: float, end: float) -> list[float]:
    """Time-weighted mean of each tip force in the world's force log over [start, end]."""
    means = []
    for i in range(3):
        level = 0.0
        for e in log:
            if e[0] <= start:
                level = e[1 + i]
        total, t_prev = 0.0, start
        for e in log:
            if start < e[0] <= end:
                total += level * (e[0] - t_prev)
                level, t_prev = e[1 + i], e[0]
        total += level * (end - t_prev)
        means.append(total / (end - start))
    return means


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--idle", type=float, default=5.0, help="seconds of the idle stack")
    parser.add_argument("--hold", type=float, default=2.0, help="seconds held before the "
                        "forces are read")
    parser.add_argument("--window", type=float, default=0.5, help="force averaging window [s]")
    parser.add_argument("--grasp-timeout", type=float, default=30.0)
    parser.add_argument("--load", type=int, default=None, metavar="N",
                        help="CPU-bound processes beside the run (default $BRICARD_LOAD or 0)")
    args = parser.parse_args()
    busy_procs = load_from_env() if args.load is None else args.load
    if busy_procs < 0:
        parser.error(f"--load {busy_procs}: a number of busy processes, >= 0")
    prepare_environment()
    params = yaml.safe_load((ROOT / "config" / "hand.yaml").read_text())
    target = float(params["/**/grasp_controller"]["ros__parameters"]["target_force"])
    load = os.getloadavg()
    floor_us, timestep_us = bare_step_us()
    floor_rtf = timestep_us / floor_us
    with CpuLoad(busy_procs), session("bench-mujoco-world-",
                                      sim_args=("--physics", "mujoco")) as s:
        s.control("world_state", reset_stats=True)
        a = s.world()["stats"]
        time.sleep(args.idle)
        b = s.world()["stats"]
        idle = _stats_between(a, b)
        orange = orange_at_defaults(s, args.hold, args.window, args.grasp_timeout)
        c = s.world()["stats"]
        busy = _stats_between(b, c)
        whole = _stats_between(a, c)
        wall_s = c["sim_time_s"] - a["sim_time_s"] + whole["dropped_s"]
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the start, "
          f"{busy_procs} busy process(es) beside the run (--load)")
    print(f"floor: bare mj_step {floor_us:.0f} us per {timestep_us:.0f} us step (real-time "
          f"factor {floor_rtf:.1f})")
    for name, st in (("idle stack", idle), ("grasp + protocol", busy), ("whole run", whole)):
        print(f"{name:>17}: {st['sim_s']:6.1f} s simulated, real-time factor {st['rtf']:.2f} "
              f"(CPU {st['rtf_cpu']:.2f}), {st['step_us']:.0f} us per physics step, "
              f"{st['dropped_s']:.2f} s dropped")
    print(f"orange, palm_mode auto, size unknown: {orange['state']}")
    for line in orange.get("log", []):
        print(f"  {line}")
    forces = orange.get("forces_n")
    error = float("nan")
    if forces:
        error = max(100.0 * abs(f - target) / target for f in forces)
        print(f"  fingertip forces over the last {args.window} s of {args.hold} s: "
              + ", ".join(f"{f:.2f}" for f in forces) + f" N (target {target} N, "
              f"worst {error:.1f} %)")
    protocol = orange.get("protocol") or {}
    verdict = ("none" if not protocol else "unfinished" if not protocol.get("done") else
               "dropped" if protocol.get("dropped") else "held")
    if protocol:
        print(f"  protocol: {verdict}, largest shift {1000 * protocol.get('max_shift_m', 0):.1f}"
              f" mm" + (f" (dropped during {protocol['dropped_phase']})"
                        if protocol.get("dropped") else ""))
    dropped_pct = 100.0 * whole["dropped_s"] / wall_s if wall_s else float("nan")
    print(f"bench mujoco_world: load={busy_procs} realtime_factor={whole['rtf']:.2f} "
          f"realtime_factor_busy={busy['rtf']:.2f} "
          f"realtime_factor_cpu={whole['rtf_cpu']:.2f} dropped_pct={dropped_pct:.1f} "
          f"floor_realtime_factor={floor_rtf:.2f} "
          f"step_ratio={whole['step_us'] / floor_us:.2f} orange_state={orange['state']} "
          f"force_error_pct_max={error:.1f} protocol={verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
