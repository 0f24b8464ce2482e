"""One lockstep trial, traced: what the fingers, the pads and the object do, against time.

A Table III cell that fails says only *that* the object fell; the trace says how. Every
``period_s`` of simulated time it records the grasp state and the protocol's phase, each
pad's force (what the sensor board gets), each finger's whole contact force on the object
(pads or not), how steeply each finger pushes the object towards the palm, the joint angles
and the object's place in the hand. ``plot`` draws it as one PNG:

    python -m bricard_hand_driver.sim.trial_trace orange --palm-mode half
    python -m bricard_hand_driver.sim.trial_trace orange --size-unknown --csv out/trace/o.csv

The trial is :func:`~.lockstep.run_trial`'s, on simulated time: the same seed gives the same
trace on every run, however loaded the host.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from .objects import OBJECTS, get_object

if TYPE_CHECKING:
    from .lockstep import LockstepHand, TrialResult

PALM_MODES = ("auto", "closed", "half", "open")
PARTS = ("base", "middle", "tip")
PHASE_SHADES = {"lift": "0.84", "hold": "0.92", "move": "0.88", "lower": "0.84"}
#: the object panel's top [mm]: twice the fingers' length, so a drop shows as leaving it
OBJECT_AXIS_TOP_MM = 300.0


@dataclass(frozen=True, slots=True)
class TraceSample:
    """The trial at one instant (forces [N], angles [rad], lengths [m], the hand's frame)."""

    t_s: float
    grasp_state: str
    phase: str  #: the protocol's phase, or ``grasp`` before it starts
    pads_n: tuple[float, float, float]
    contact_n: tuple[float, float, float]  #: every contact of the finger with the object
    lift_deg: tuple[float, float, float]  #: force-weighted; NaN without contact
    joints_rad: tuple[tuple[float, float, float], ...]  #: per finger base, middle, tip
    object_m: tuple[float, float, float]


@dataclass(slots=True)
class TrialTrace:
    """A recorder for :func:`~.lockstep.run_trial` (its ``observer``)."""

    period_s: float = 0.01
    samples: list[TraceSample] = field(default_factory=list)
    _next_s: float = 0.0

    def __call__(self, hand: LockstepHand) -> None:
        if hand.t + 1e-9 < self._next_s:
            return
        self._next_s = hand.t + self.period_s
        world = hand.world
        contact = [0.0, 0.0, 0.0]
        lift = [0.0, 0.0, 0.0]
        for c in world.hand_contacts():
            contact[c.finger] += c.force_n
            lift[c.finger] += c.force_n * c.lift_deg
        protocol = world.protocol_state()["phase"]
        self.samples.append(TraceSample(
            hand.t, hand.state, "grasp" if protocol == "idle" else protocol,
            tuple(hand.pads.forces),  # type: ignore[arg-type]
            tuple(contact),  # type: ignore[arg-type]
            tuple(a / f if f > 0.0 else math.nan
                  for a, f in zip(lift, contact, strict=True)),  # type: ignore[arg-type]
            tuple(tuple(q) for q in world.finger_joint_angles()),
            tuple(float(v) for v in world.object_in_hand()),  # type: ignore[arg-type]
        ))


def trace_trial(obj: str, palm_mode: str = "auto", *, seed: int = 1,
                object_size_known: bool = True, period_s: float = 0.01
                ) -> tuple[TrialResult, TrialTrace]:
    """Run one lockstep trial with a recorder; returns the verdict and the trace."""
    from .lockstep import run_trial  # imports mujoco

    trace = TrialTrace(period_s)
    result = run_trial(obj, palm_mode, seed=seed, object_size_known=object_size_known,
                       observer=trace)
    return result, trace


def write_csv(trace: TrialTrace, path: Path) -> Path:
    """One row a sample, one column a quantity (finger k as ``_k``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    header = ["t_s", "grasp_state", "phase"]
    for name in ("pad_n", "contact_n", "lift_deg"):
        header += [f"{name}_{k}" for k in (1, 2, 3)]
    header += [f"q_{part}_{k}" for k in (1, 2, 3) for part in PARTS]
    header += ["object_x_m", "object_y_m", "object_z_m"]
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for s in trace.samples:
            writer.writerow([f"{s.t_s:.3f}", s.grasp_state, s.phase, *s.pads_n, *s.contact_n,
                             *s.lift_deg, *(q for finger in s.joints_rad for q in finger),
                             *s.object_m])
    return path


def _transitions(samples: Sequence[TraceSample], key: str) -> list[tuple[float, str]]:
    out: list[tuple[float, str]] = []
    for s in samples:
        value = getattr(s, key)
        if not out or out[-1][1] != value:
            out.append((s.t_s, value))
    return out


def plot(trace: TrialTrace, out: Path, title: str, target_n: float | None = None) -> Path:
    """Forces, push angles, finger 1's joints and the object's place against time: one PNG.
    The grasp states are marked at the top, the protocol's phases as shaded spans."""
    from ..figures import pyplot, save

    plt = pyplot()
    samples = trace.samples
    if not samples:
        raise ValueError("an empty trace has nothing to plot")
    t = [s.t_s for s in samples]
    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True,
                             gridspec_kw={"height_ratios": [3, 2, 2, 2]})
    ax_f, ax_a, ax_q, ax_o = axes
    colours = ("tab:blue", "tab:orange", "tab:green")
    for k in range(3):
        ax_f.plot(t, [s.pads_n[k] for s in samples], color=colours[k], lw=1.3,
                  label=f"finger {k + 1} pad")
        ax_f.plot(t, [s.contact_n[k] for s in samples], color=colours[k], lw=0.9, ls="--",
                  label=f"finger {k + 1} all contacts")
        ax_a.plot(t, [s.lift_deg[k] for s in samples], color=colours[k], lw=1.1,
                  label=f"finger {k + 1}")
    if target_n is not None:
        ax_f.axhline(target_n, color="grey", lw=0.8, ls=":", label="target force")
    ax_f.set_ylabel("force on the object [N]")
    ax_f.legend(loc="upper left", fontsize=7, ncol=2)
    ax_a.axhline(0.0, color="grey", lw=0.6)
    ax_a.set_ylabel("push towards the palm\n[deg above horizontal]")
    ax_a.legend(loc="upper left", fontsize=7)
    for p, part in enumerate(PARTS):
        ax_q.plot(t, [s.joints_rad[0][p] for s in samples], lw=1.2, label=part)
    ax_q.set_ylabel("finger 1 joints [rad]")
    ax_q.legend(loc="upper left", fontsize=7)
    ax_o.plot(t, [1000 * s.object_m[2] for s in samples], color="tab:red", lw=1.3,
              label="depth (from the palm)")
    ax_o.plot(t, [1000 * math.hypot(s.object_m[0], s.object_m[1]) for s in samples],
              color="tab:purple", lw=1.1, label="off the palm axis")
    ax_o.set_ylim(-10.0, OBJECT_AXIS_TOP_MM)  # a dropped object's fall would flatten the rest
    ax_o.set_ylabel("object centre [mm]")
    ax_o.set_xlabel("simulated time [s]")
    ax_o.legend(loc="upper left", fontsize=7)
    end = t[-1]
    phases = _transitions(samples, "phase")
    for (start, phase), (stop, _) in zip(phases, phases[1:] + [(end, "")], strict=True):
        if phase != "grasp":
            for ax in axes:
                ax.axvspan(start, stop, color=PHASE_SHADES.get(phase, "0.95"), lw=0)
            ax_o.text(start, 1.0, phase, transform=ax_o.get_xaxis_transform(), fontsize=7,
                      va="bottom")
    for start, state in _transitions(samples, "grasp_state"):
        ax_f.axvline(start, color="grey", lw=0.5)
        ax_f.text(start, 1.0, state, transform=ax_f.get_xaxis_transform(), rotation=30,
                  fontsize=7, va="bottom")
    for ax in axes:
        ax.grid(alpha=0.3)
    return save(fig, out, title, y=0.995)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="trial_trace", description=__doc__.splitlines()[0])
    parser.add_argument("object", help=f"a catalogue object: {', '.join(OBJECTS)}")
    parser.add_argument("--palm-mode", default="auto", choices=PALM_MODES)
    parser.add_argument("--size-unknown", action="store_true",
                        help="leave the object's size unknown (0), as a new user does")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--period", type=float, default=0.01,
                        help="simulated time between samples [s] (default 0.01)")
    parser.add_argument("--out", type=Path, default=None,
                        help="PNG path (default out/trace/OBJECT_MODE.png)")
    parser.add_argument("--csv", type=Path, default=None, help="also write the samples here")
    args = parser.parse_args(argv)
    try:
        body = get_object(args.object)
    except KeyError as exc:
        print(f"trial_trace: {exc.args[0]}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.period) and 0.001 <= args.period <= 1.0):
        print(f"trial_trace: --period {args.period} s must be within 0.001..1 s",
              file=sys.stderr)
        return 2
    result, trace = trace_trial(body.name, args.palm_mode, seed=args.seed,
                                object_size_known=not args.size_unknown, period_s=args.period)
    print(f"{body.name} {result.palm_mode}: {'held' if result.held else 'FAIL'}  {result.why}")
    from ..grasp import GraspParams
    from .lockstep import SimStackConfig

    target = GraspParams.from_ros_parameters(SimStackConfig.load().grasp).target_force_n
    out = args.out or Path("out/trace") / f"{body.name}_{result.palm_mode}.png"
    plot(trace, out, f"{body.name}, {result.palm_mode} palm, seed {args.seed}: "
         f"{'held' if result.held else 'FAIL'} ({result.why})", target_n=target)
    print(f"wrote {out} ({len(trace.samples)} samples)")
    if args.csv:
        print(f"wrote {write_csv(trace, args.csv)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
