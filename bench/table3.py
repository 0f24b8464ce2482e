"""Paper Table III on the simulated stack: every catalogue object in every palm mode, in the
MuJoCo world (the paper's protocol) and, in the same run, in the planar world.

The whole stack runs (``hardware_sim``, driver, kinematics node and grasp controller from
install/, through :class:`grasp.GraspSession`), driven through the public interface: set
the palm mode explicitly, place the object, grasp.

- **MuJoCo** (``--physics mujoco``, 16 objects x 3 palm modes x ``--trials`` 3): the object
  rests on a support under the hand; once the fingers have closed (the grasp ended
  ``holding``, ``empty`` or ``lost``, in which the fingers stay where they are),
  ``protocol_start`` runs the paper's test (section V): lift the hand 0.30 m, hold 3 s,
  move along x, lower.  As in the paper, a trial succeeds when the object was never
  dropped (it never moved more than 30 mm out of the hand: away from the palm or
  sideways); the grasp controller's own verdict is printed beside it.  Nothing decides it
  but the physics: the grasp controller feels the loads of lifting and moving through the
  servos and the pads.
- **Lockstep** (``--physics lockstep``, the same cells and trials): the same MuJoCo world,
  objects and protocol with the grasp controller's pure core stepped beside it on one
  simulated clock (``bricard_hand_driver.sim.lockstep``: no serial links, no nodes, no host
  timing).  It separates what the physics and the controller do from what a loaded host
  does to the stack, and gives the same table on every run (its time: the ``in ... s`` of
  its summary line).
- **Planar** (one trial per cell, its model has no object dynamics): the hold verdict of the
  planar physics sampled over the hold (friction ``mu * sum(N)`` against ``m (g + a)``).

The paper's cell counts as a success when at least 2 of its 3 trials succeeded; ours when
at least 2 of 3 did (planar: the one); ``agreement`` is the share of the 48 cells where the
two agree.  Nothing is taken from the paper's table but the column printed beside ours.
The world's real-time factor (simulated time over the time its stepping took, the stack
running beside it) comes from the simulator's own counters.  A contact sheet of the MuJoCo
grasps (one picture per cell, taken during the hold) is saved with ``--out``.  The planar
world's grasp targets ``--target`` N per fingertip (2 N, the default): heavy objects need a
higher target there (see docs/hand-physics.md).  The friction budget printed before the
summary names the objects that three pads at the target cannot carry through the lift by
friction alone, in any world.

    .venv/bin/python bench/table3.py [--physics mujoco,lockstep,planar] [--trials 3]
        [--hold 3] [--target 2] [--objects ...] [--modes ...] [--out out/table3]

The last line: ``bench table3: physics=mujoco success= paper_success= agreement=
planar_agreement= lockstep_agreement= realtime_factor=`` (a world not run prints ``-``).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from grasp import END_STATES, ROOT, GraspSession, Trial, session
from std_srvs.srv import SetBool, Trigger

from bricard_hand_driver.grasp import GraspParams
from bricard_hand_driver.grasp.machine import CLOSED_END_STATES
from bricard_hand_driver.sim.hand_physics import check_hold
from bricard_hand_driver.sim.objects import get_object, list_objects
from bricard_hand_driver.sim.protocol import ProtocolSpec
from bricard_hand_driver.stack import prepare_environment, wait_for

MODES = ("closed", "half", "open")
WORLDS = ("mujoco", "lockstep", "planar")
#: Paper Table III (successes out of 3), rows in the paper's order, columns Close /
#: Partially close / Open.  Printed for comparison only.
PAPER_TABLE_III: dict[str, tuple[int, int, int]] = {
    "sphere_160": (0, 0, 3),
    "sphere_120": (0, 3, 3),
    "sphere_80": (0, 3, 3),
    "sphere_40": (3, 3, 3),
    "mouse": (0, 3, 3),
    "plate": (0, 0, 3),
    "cylinder": (3, 3, 3),
    "plush_toy": (3, 3, 3),
    "handle": (0, 3, 3),
    "banana": (3, 3, 3),
    "apple": (1, 3, 1),
    "jujube": (3, 3, 3),
    "orange": (3, 3, 3),
    "bottle_small": (3, 3, 3),
    "bottle_medium": (3, 3, 3),
    "bottle_large": (3, 1, 1),
}


@dataclass
class Cell:
    """The trials of one object in one palm mode."""

    results: list[tuple[bool, str]] = field(default_factory=list)
    snapshot: dict[str, Any] | None = None

    @property
    def successes(self) -> int:
        return sum(ok for ok, _ in self.results)

    @property
    def success(self) -> bool:
        """A majority of the trials (the paper's 2 of 3; one trial: that one)."""
        return 2 * self.successes > len(self.results)


def planar_verdict(trial: Trial) -> tuple[bool, str]:
    """Success and a short reason, from the grasp state and the sampled physics verdicts."""
    if trial.first("holding") is None:
        last = trial.reasons[-1] if trial.reasons else trial.final_state or "no state"
        return False, f"grasp ended {trial.final_state}: {last}"
    if not trial.hold_samples:
        return False, "no hold sample"
    if any(s["state"] != "holding" for s in trial.hold_samples):
        states = sorted({s["state"] for s in trial.hold_samples})
        return False, f"left holding ({', '.join(states)})"
    worst = min(trial.hold_samples, key=lambda s: (s["holds"], s["margin_n"]))
    if not worst["holds"]:
        return False, worst["reason"]
    return True, worst["reason"]


def protocol_trial(s: GraspSession, obj: str, mode: str, args: argparse.Namespace,
                   want_snapshot: bool) -> tuple[bool, str, dict[str, Any] | None]:
    """One MuJoCo trial: set the palm, place, grasp, the paper's lift-hold-move-lower,
    release.

    The palm takes its mode before the object is placed, as the lockstep trial does (and as
    a hand is reconfigured before it approaches): placed under the previous trial's palm, an
    object the fingers stand around can block a palm that closes onto it, and its servos
    then trip their overload protection.
    """
    s.release()
    size = get_object(obj).size_m
    s.settle_palm(GraspParams(object_size_m=size, palm_mode=mode).resolved_palm_mode())
    s.control("object_place", name=obj)
    s.set_params(object_size=size, palm_mode=mode, target_force=args.target,
                 contact_threshold=0.3)
    n_states = len(s.states)
    reply = s._call(s.grasp_srv, Trigger.Request())  # noqa: SLF001 - the session's plumbing
    if not reply.success:
        return False, f"grasp refused: {reply.message}", None
    with contextlib.suppress(TimeoutError):
        wait_for(lambda: s.state in END_STATES and len(s.states) > n_states + 1,
                 args.grasp_timeout, f"{obj}: holding (or an end state)")
    snapshot = None
    try:
        ended = s.state
        if ended not in CLOSED_END_STATES:  # the protocol runs: fingers stay closed
            return False, f"grasp ended {ended or 'without a state'}", None
        verdict = "" if ended == "holding" else f"; grasp ended {ended}"
        s.control("protocol_start", hold_s=args.hold)
        states_seen: set[str] = set()
        deadline = time.monotonic() + args.hold + 30.0
        protocol: dict[str, Any] = {}
        while time.monotonic() < deadline:
            protocol = s.control("protocol_state")
            states_seen.add(s.state)
            if want_snapshot and snapshot is None and protocol["phase"] == "hold":
                snapshot = s.control("world_snapshot")
            if protocol["done"]:
                break
            time.sleep(0.1)
        if not protocol.get("done"):
            return False, "protocol did not finish" + verdict, snapshot
        if protocol["dropped"]:
            return (False, f"dropped during {protocol['dropped_phase']} "
                    f"(after {protocol['dropped_at_s']:.1f} s){verdict}", snapshot)
        note = "" if states_seen <= {ended} else f", grasp states {sorted(states_seen)}"
        return (True, f"held through the protocol (largest shift "
                f"{1000 * protocol['max_shift_m']:.1f} mm{note}){verdict}", snapshot)
    finally:
        s.release()
        s.control("object_remove")


def recover_tripped_servos(s: GraspSession) -> list[int]:
    """Servos whose protection turned their torque off (an overload), turned back on.

    The session runs every trial, so a servo left limp by one trial would spoil every later
    one (a palm that no longer follows its mode).  An operator clears the trip with
    ``torque_enable``; the bench does the same and says so.  Returns the ids recovered.
    """
    tripped = [st for st in s.control("servo_state") if not st["torque_enabled"]]
    if not tripped:
        return []
    ids = [int(st["id"]) for st in tripped]
    print(f"    servo(s) {ids} tripped (status {[st['status'] for st in tripped]}, torque off): "
          "torque_enable true", flush=True)
    reply = s._call(s.torque_srv, SetBool.Request(data=True))  # noqa: SLF001
    if not reply.success:
        raise RuntimeError(f"torque_enable refused: {reply.message}")
    return ids


def run_world(world: str, objects: list[str], modes: list[str],
              args: argparse.Namespace) -> tuple[dict[tuple[str, str], Cell], dict[str, Any]]:
    """Every cell in ``world``; returns the cells and the world's final stats."""
    cells: dict[tuple[str, str], Cell] = {}
    if world == "lockstep":
        return run_lockstep(objects, modes, args)
    trials = args.trials if world == "mujoco" else 1
    print(f"== {world}: {len(objects)} objects x {len(modes)} palm modes x {trials} trial(s)",
          flush=True)
    sim_args = ("--physics", world)
    with session(f"bench-table3-{world}-", args.seed, sim_args=sim_args) as s:
        s.control("world_state", reset_stats=True)
        trips = 0  # servos whose overload protection turned their torque off
        for name in objects:
            for mode in modes:
                cell = cells.setdefault((name, mode), Cell())
                for k in range(trials):
                    if world == "mujoco":
                        ok, why, snap = protocol_trial(s, name, mode, args,
                                                       want_snapshot=k == 0 and bool(args.out))
                        if snap is not None:
                            cell.snapshot = snap
                        trips += len(recover_tripped_servos(s))
                    else:
                        trial = s.grasp(name, palm_mode=mode, target_n=args.target,
                                        hold_s=args.hold, sample_hold_hz=args.rate)
                        ok, why = planar_verdict(trial)
                    cell.results.append((ok, why))
                    print(f"  {name:<14} {mode:<6} #{k + 1} {'held' if ok else 'FAIL':<4}  {why}",
                          flush=True)
        stats = s.world()["stats"] | ({"servo_trips": trips} if world == "mujoco" else {})
    return cells, stats


def run_lockstep(objects: list[str], modes: list[str], args: argparse.Namespace
                 ) -> tuple[dict[tuple[str, str], Cell], dict[str, Any]]:
    """Every cell on simulated time: the grasp controller and the MuJoCo world in lockstep
    (``sim/lockstep.py``), no stack and no host timing.  Returns the cells and the
    simulated and wall time they took."""
    os.environ.setdefault("MUJOCO_GL", "egl")  # read when mujoco is first imported (pictures)
    from bricard_hand_driver.sim.lockstep import run_trial

    cells: dict[tuple[str, str], Cell] = {}
    print(f"== lockstep: {len(objects)} objects x {len(modes)} palm modes x {args.trials} "
          "trial(s), on simulated time", flush=True)
    sim_s, t0 = 0.0, time.monotonic()
    unfelt = 0  # trials lost to the controller with two fingers still pressing, off their pads
    for name in objects:
        for mode in modes:
            cell = cells.setdefault((name, mode), Cell())
            for k in range(args.trials):
                r = run_trial(name, mode, seed=args.seed + k + 1,
                              changes={"target_force_n": args.target},
                              hold_s=args.hold, snapshot=k == 0 and bool(args.out))
                sim_s += r.sim_time_s
                if r.snapshot is not None:
                    cell.snapshot = r.snapshot
                cell.results.append((r.held, r.why))
                unfelt += r.pressed_unfelt
                print(f"  {name:<14} {mode:<6} #{k + 1} {'held' if r.held else 'FAIL':<4}  "
                      f"{r.why}", flush=True)
    wall = time.monotonic() - t0
    return cells, {"sim_time_s": sim_s, "wall_s": wall, "speed": sim_s / wall if wall else 0.0,
                   "lost_but_pressed": unfelt}


def print_table(world: str, cells: dict[tuple[str, str], Cell], objects: list[str],
                modes: list[str]) -> tuple[int, int, int]:
    """Ours beside the paper's; returns (our successes, the paper's, agreeing cells)."""
    head = "  ".join(f"{m:>6}" for m in modes)
    print()
    print(f"[{world}] {'object':<14}  ours: {head}   paper (of 3): {head}")
    ours_n = paper_n = agree = 0
    for name in objects:
        ours_cells, paper_cells = [], []
        for mode in modes:
            cell = cells[(name, mode)]
            paper = PAPER_TABLE_III[name][MODES.index(mode)]
            paper_ok = paper >= 2
            ours_n += cell.success
            paper_n += paper_ok
            agree += cell.success == paper_ok
            mark = "" if cell.success == paper_ok else "*"
            ours_cells.append(f"{f'{cell.successes}/{len(cell.results)}' + mark:>6}")
            paper_cells.append(f"{f'{paper}/3':>6}")
        print(f"[{world}] {name:<14}        {'  '.join(ours_cells)}                 "
              f"{'  '.join(paper_cells)}")
    return ours_n, paper_n, agree


def friction_shortfalls(objects: list[str], force_n: float, accel_m_s2: float) -> list[str]:
    """The objects that three pads pressing at ``force_n`` cannot carry through a lift that
    peaks at ``accel_m_s2`` by friction alone (``mu * 3 F`` against ``m (g + a)``): a
    fingertip grasp at the target drops them whatever the model, unless the phalanges cage
    them."""
    short = []
    for name in objects:
        check = check_hold([force_n] * 3, get_object(name), accel_m_s2=accel_m_s2)
        if not check.holds:
            short.append(f"{name} ({check.friction_capacity_n:.2f} N < "
                         f"{check.required_n:.2f} N)")
    return short


def save_contact_sheet(cells: dict[tuple[str, str], Cell], objects: list[str],
                       modes: list[str], out: Path, world: str = "mujoco") -> Path | None:
    from bricard_hand_driver.sim.render import contact_sheet, render_snapshot

    tiles = []
    for name in objects:
        for mode in modes:
            cell = cells[(name, mode)]
            if cell.snapshot is None:
                continue
            verdict = f"{cell.successes}/{len(cell.results)}"
            tiles.append((f"{name} {mode} {verdict}",
                          render_snapshot(cell.snapshot, camera="side", size=(320, 240))))
    if not tiles:
        return None
    name = "table3_contact_sheet.png" if world == "mujoco" else f"table3_{world}_sheet.png"
    where = "the stack" if world == "mujoco" else "simulated time, no stack"
    return contact_sheet(tiles, out / name, columns=len(modes) * 2,
                         title=f"MuJoCo world ({where}): each grasp during the 3 s hold "
                         "(object, palm mode, trials held)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--physics", default="mujoco,lockstep,planar",
                        help="comma-separated worlds, run in turn (default mujoco,lockstep,"
                        "planar): mujoco (through the stack), lockstep (the MuJoCo world and "
                        "the grasp controller on simulated time, no stack), planar; the first "
                        "is the headline, and the others' agreements are printed beside it")
    parser.add_argument("--objects", default="", help="comma-separated subset (default: all)")
    parser.add_argument("--modes", default=",".join(MODES), help="comma-separated palm modes")
    parser.add_argument("--trials", type=int, default=3, help="MuJoCo trials per cell")
    parser.add_argument("--hold", type=float, default=3.0, help="seconds held (the paper: 3)")
    parser.add_argument("--rate", type=float, default=10.0, help="planar hold samples per s")
    parser.add_argument("--target", type=float, default=2.0, help="target_force [N]")
    parser.add_argument("--grasp-timeout", type=float, default=30.0,
                        help="seconds a grasp may take to reach an end state")
    parser.add_argument("--seed", type=int, default=0, help="simulator seed (sensor noise)")
    parser.add_argument("--out", type=Path, default=Path("out/table3"),
                        help="folder for the contact sheet ('' for none)")
    args = parser.parse_args()
    worlds = [w.strip() for w in args.physics.split(",") if w.strip()]
    for world in worlds:
        if world not in WORLDS:
            parser.error(f"unknown world {world!r}; use {', '.join(WORLDS)}")
    objects = [o.strip() for o in args.objects.split(",") if o.strip()] or [
        str(o) for o in list_objects()
    ]
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    for name in objects:
        get_object(name)
    for mode in modes:
        if mode not in MODES:
            parser.error(f"unknown palm mode {mode!r}; use {', '.join(MODES)}")
    if args.trials < 1:
        parser.error("--trials must be at least 1")
    prepare_environment(ROOT)  # before any node starts: the DDS set-up, a domain of its own
    results: dict[str, tuple[int, int, int, dict[str, Any], float]] = {}
    sheets: list[Path] = []
    for world in worlds:
        t0 = time.monotonic()
        cells, stats = run_world(world, objects, modes, args)
        ours, paper, agree = print_table(world, cells, objects, modes)
        results[world] = (ours, paper, agree, stats, time.monotonic() - t0)
        if world in ("mujoco", "lockstep") and str(args.out) not in ("", "."):
            sheet = save_contact_sheet(cells, objects, modes, args.out, world)
            if sheet is not None:
                sheets.append(sheet)
    cells_n = len(objects) * len(modes)
    print()
    print("ours: MuJoCo, the paper's lift-hold-move-lower through the whole stack, a cell held "
          "at 2 of 3 trials or more; lockstep: the same world and protocol with the grasp "
          "controller on simulated time (no stack); planar: one trial, the physics' friction "
          f"verdict over the hold; {args.target:g} N per fingertip; paper: 3 trials, a success "
          "at 2/3 or more; * marks a disagreement")
    accel = ProtocolSpec().peak_lift_accel_m_s2  # the protocol's lift (only its hold varies)
    short = friction_shortfalls(objects, args.target, accel)
    print(f"friction budget: three pads at {args.target:g} N carry mu * 3 * {args.target:g} N "
          f"against m (g + {accel:.2f} m/s^2), the lift's peak; short for "
          + (", ".join(short) if short else "none"))
    for world, (ours, _paper, agree, stats, elapsed) in results.items():
        rtf = stats.get("realtime_factor", math.nan)
        print(f"[{world}] success={ours}/{cells_n} agreement={agree / cells_n:.2f} "
              f"in {elapsed:.0f} s; world stats: {stats}")
        if world == "mujoco":
            print(f"[mujoco] real-time factor {rtf:.2f} (bar: 2 or more) over "
                  f"{stats.get('sim_time_s', 0):.0f} s of simulated time, "
                  f"{stats.get('physics_steps', 0)} physics steps at "
                  f"{stats.get('physics_step_us_mean', 0):.0f} us, "
                  f"{stats.get('dropped_time_s', 0):.1f} s dropped")
        if world == "lockstep":
            print(f"[lockstep] {stats['sim_time_s']:.0f} s of simulated time in "
                  f"{stats['wall_s']:.0f} s ({stats['speed']:.1f}x real time, one process); "
                  f"{stats['lost_but_pressed']} trial(s) ended lost with two fingers still "
                  "pressing the object off their pads")
    for sheet in sheets:
        print(f"contact sheet: {sheet}")
    head = worlds[0]
    ours, paper, agree, stats, _ = results[head]
    def agreement_of(world: str) -> str:
        got = results.get(world)
        return f"{got[2] / cells_n:.2f}" if got is not None else "-"

    rtf = stats.get("realtime_factor", math.nan) if head == "mujoco" else math.nan
    print(f"bench table3: physics={head} success={ours}/{cells_n} paper_success={paper}/{cells_n} "
          f"agreement={agree / cells_n:.2f} planar_agreement={agreement_of('planar')} "
          f"lockstep_agreement={agreement_of('lockstep')} realtime_factor={rtf:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
