"""Grasps on the whole simulated stack: contact -> reaction latency, overshoot, steady error.

Starts ``hardware_sim --record``, the driver, the kinematics node and the grasp controller
from install/ (as ``ros2 run`` would, through :mod:`bricard_hand_driver.stack`), then grasps
each object (palm ``auto`` from its size) through the public services and parameters, holds
it, and releases it.  Everything is measured on the simulator's own clock (the monotonic
clock of its loop, shared with this process):

- **contact -> reaction**: per finger, from the moment the *simulated* fingertip force
  reaches ``contact_threshold`` to stay (``world_force_log``: every force change the physics
  hands to the sensor board; a damping spike shorter than two 1 kHz board samples does not
  count, ``Trial.crossing``; the figure from the first touch of any length is printed too)
  to the first goal for that finger's servo on the bus that stops or reverses its closing
  ramp (``servo_goal_log``: every goal with its arrival time; 0 ms if the noisy reading
  crossed first and the ramp was already pulled back).  The chain in between: the board's
  next sample (1 kHz, the driver's ``sensor_rate``), the driver's sensor thread, the grasp
  machine, the driver's bus write, and with ``--layouts separate`` two DDS deliveries
  between processes (``--breakdown`` splits it);
- **time to hold**: the grasp request to ``holding`` on ``grasp/state``;
- **overshoot**: the largest simulated fingertip force until the release, over the target;
- **steady error**: the time-weighted mean simulated force over the last 0.5 s of the
  hold, against the target (the worst finger).

The **floor** of contact -> reaction, measured in the same run: one board frame period (the
simulated board's, from its status) + one SYNC WRITE of three finger goals into the same
simulator (measured before the hand starts, :mod:`_floors`) + with ``separate`` the two DDS
hops on the path (forces to the grasp node, its goals to the driver), each a bare rclpy hop
between two processes with the same QoS, measured while the hand runs.
``contact_reaction_ratio_p50/p99`` = the figure / the floor at that percentile.

The bars (contact->reaction p99 <= 2x its floor, overshoot <= 15 %, steady error <= 10 %)
are printed next to the figures; nothing here passes or fails on time.

Both layouts run one after the other (``--layouts composed,separate``: ``hand_node``, the
three nodes in one process, and the three executables), printed side by side.

    .venv/bin/python bench/grasp.py [--objects sphere_80,plush_toy,...] [--repeat 2]
        [--layouts composed,separate] [--breakdown] [--force-rate 250]
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import math
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from bricard_hand_driver.driver_node import DRIVER_PARAMS
from bricard_hand_driver.errors import ConfigurationError
from bricard_hand_driver.grasp import GraspParams
from bricard_hand_driver.sim.core import send_control
from bricard_hand_driver.sim.objects import get_object
from bricard_hand_driver.stack import (
    LAYOUTS,
    Process,
    layouts_arg,
    on_spin_thread,
    prepare_environment,
    ros_client_node,
    start_hand,
    start_sim,
    wait_for,
)
from bricard_hand_msgs_py import names, qos
from bricard_hand_msgs_py.converters import stamp_seconds as seconds

sys.path.insert(0, str(Path(__file__).resolve().parent))  # _floors, beside this file
from _floors import measure_bus_write, measure_hop  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

FINGER_IDS = (4, 5, 6)
DEFAULT_OBJECTS = ("sphere_80", "plush_toy", "apple", "sphere_40", "mouse", "plate",
                   "cylinder", "orange")
END_STATES = {"holding", "empty", "lost", "fault", "idle"}
#: A crossing counts once the simulated force stays over the threshold this long: two sample
#: periods of the fingertip board at the driver's 1 kHz ``sensor_rate`` (Trial.crossing).
SUSTAIN_S = 0.002
#: How long before the simulated crossing a pull-back still counts as the reaction to it.
LOOKBACK_S = 0.010
BARS = {"contact_reaction_ratio_p99": 2.0, "overshoot_pct": 15.0, "steady_error_pct": 10.0}
SENSOR_RATE = next(p.default for p in DRIVER_PARAMS if p.name == "sensor_rate")
#: DDS hops between a fingertip sample and the goal it causes, per layout.
HOPS = {"composed": 0, "separate": 2}


def percentile(values: Sequence[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return math.nan
    return ordered[min(len(ordered) - 1, round(q / 100 * (len(ordered) - 1)))]


@dataclass
class Trial:
    """One grasp, with the simulator's logs over it."""

    obj: str
    palm_mode: str
    target_n: float
    threshold_n: float
    t_request: float
    t_end: float
    states: list[tuple[float, str]]
    forces: list[list[float]]  # [t, f1, f2, f3] at every change (simulated tip forces)
    goals: list[list[float]]  # [t, servo id, ticks]
    hold_samples: list[dict[str, Any]] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)  # the grasp node's state log lines
    # --breakdown: what this process saw of the topics in between (monotonic clock)
    force_msgs: list[list[tuple[float, float, float]]] = field(default_factory=list)
    target_msgs: list[tuple[float, list[str], list[float]]] = field(default_factory=list)

    @property
    def final_state(self) -> str:
        return self.states[-1][1] if self.states else ""

    def first(self, state: str) -> float | None:
        return next((t for t, s in self.states if s == state and t >= self.t_request), None)

    def time_to_hold(self) -> float | None:
        t = self.first("holding")
        return None if t is None else t - self.t_request

    def first_touch(self, finger: int) -> float | None:
        """When the simulated tip force of ``finger`` first reached the contact threshold."""
        return next((e[0] for e in self.forces if e[1 + finger] >= self.threshold_n), None)

    def crossing(self, finger: int) -> float | None:
        """When the simulated tip force reached the contact threshold to stay for at least
        ``SUSTAIN_S`` (two board sample periods).

        A finger that meets the object while moving pushes a short damping spike (~1 ms)
        over the threshold and falls back under it as it slows: no 1 kHz sensor is sure to
        see that, so it is not where a reaction can start (``first_touch`` keeps it).
        """
        start = None
        for e in self.forces:  # each entry holds until the next one
            if e[1 + finger] >= self.threshold_n:
                start = e[0] if start is None else start
            elif start is not None:
                if e[0] - start >= SUSTAIN_S:
                    return start
                start = None
        return start

    def reaction(self, finger: int) -> float | None:
        """The first goal that pulls the closing ramp back, from ``LOOKBACK_S`` before the
        crossing on.

        The ramp's goals only rise.  On the first sample over the threshold the machine sets
        the goal to the finger's present angle, which a moving servo trails: the goal drops
        below the one before it.  (A ramp step can repeat a tick, so an equal goal does not
        count.)  The calibrated reading is noisy and can cross a little before the simulated
        force does: a pull-back in the look-back window is that reaction (0 ms), not a later
        goal.  Goals before the window (the preshape opening the fingers) play no part.
        """
        t_cross = self.crossing(finger)
        if t_cross is None:
            return None
        previous = None
        for t, sid, ticks in self.goals:
            if int(sid) != FINGER_IDS[finger]:
                continue
            if t > t_cross - LOOKBACK_S and previous is not None and ticks < previous:
                return t
            previous = ticks
        return None

    def contact_reaction_ms(self, crossing: str = "sustained") -> list[float]:
        """Per finger, crossing -> reaction [ms] (0 for a reaction that came first); with
        ``crossing="first_touch"`` from the first touch of any length instead."""
        out = []
        for i in range(3):
            t_cross = self.crossing(i) if crossing == "sustained" else self.first_touch(i)
            t_react = self.reaction(i)
            if t_cross is not None and t_react is not None:
                out.append(max(0.0, 1000.0 * (t_react - t_cross)))
        return out

    def stages_ms(self, finger: int, in_process: bool) -> tuple[float, ...] | None:
        """The contact's chain split at the times the topics carry [ms].

        Three processes (``in_process`` False): crossing -> the driver stamps the force (the
        frame's arrival) -> it arrives here (~ at the grasp node) -> the pulled-back target
        arrives here (~ at the driver) -> the goal on the bus.  ``hand_node`` (True):
        crossing -> the driver stamps the sample the reaction answered (the newest before
        the goal) -> the driver stamps the pulled-back goal on servo/applied_targets (the
        one nearest the reaction on the bus; stamped once written, or handed to the bus read
        in progress) -> the goal on the bus (about 0, or slightly below, when it was written
        at once).  A reading that crossed before the simulated force makes the first stage
        negative.
        """
        t_cross, t_bus = self.crossing(finger), self.reaction(finger)
        if t_cross is None or t_bus is None or not self.force_msgs:
            return None
        name = f"finger_{finger + 1}"
        if in_process:
            pulled, previous = [], None
            for t, names_, positions in self.target_msgs:
                if name in names_:
                    g = positions[names_.index(name)]
                    if previous is not None and g < previous - 1e-4:
                        pulled.append(t)
                    previous = g
            if not pulled:
                return None
            t_goal = min(pulled, key=lambda t: abs(t - t_bus))
            t_sample = max((st for _, st, _ in self.force_msgs[finger] if st <= t_goal),
                           default=None)
            if t_sample is None:
                return None
            return tuple(1000.0 * x for x in (t_sample - t_cross, t_goal - t_sample,
                                                t_bus - t_goal))
        msg = next(((a, st) for a, st, f in self.force_msgs[finger]
                    if a >= self.t_request and f >= self.threshold_n), None)
        if msg is None:
            return None
        t_arrive, t_stamp = msg
        highest, t_target = None, None
        for a, names_, positions in self.target_msgs:
            if a < self.t_request or name not in names_:
                continue
            g = positions[names_.index(name)]
            if a >= t_arrive and highest is not None and g < highest - 1e-4:
                t_target = a
                break
            highest = g if highest is None else max(highest, g)
        if t_target is None:
            return None
        return tuple(1000.0 * x for x in (t_stamp - t_cross, t_arrive - t_stamp,
                                            t_target - t_arrive, t_bus - t_target))

    def peaks(self) -> list[float]:
        return [max((e[1 + i] for e in self.forces), default=0.0) for i in range(3)]

    def steady(self, window_s: float = 0.5) -> list[float]:
        """Time-weighted mean of each simulated tip force over the last ``window_s``."""
        start = self.t_end - window_s
        means = []
        for i in range(3):
            level = 0.0
            for e in self.forces:
                if e[0] <= start:
                    level = e[1 + i]
            total, t_prev = 0.0, start
            for e in self.forces:
                if start < e[0] <= self.t_end:
                    total += level * (e[0] - t_prev)
                    level, t_prev = e[1 + i], e[0]
            total += level * (self.t_end - t_prev)
            means.append(total / window_s)
        return means

    def overshoot_pct(self) -> float:
        return max(0.0, 100.0 * (max(self.peaks()) / self.target_n - 1.0))

    def steady_error_pct(self) -> float:
        return max(100.0 * abs(m - self.target_n) / self.target_n for m in self.steady())


class GraspSession:
    """The whole stack on the simulator, driven through the public interface only."""

    def __init__(self, tmp: Path, seed: int = 0, breakdown: bool = False,
                 force_rate: float | None = None, layout: str = "composed",
                 sim_args: Sequence[str] = ()) -> None:
        self.tmp = tmp
        self.layout = layout
        self.sim, self.ports = start_sim(tmp, "--record", "--seed", str(seed), *sim_args)
        self.bus_write = self._bus_write_floor()
        params = {} if force_rate is None else {"force_rate": force_rate}
        self.procs: list[Process] = start_hand(tmp, self.ports, layout, params)
        self.grasp_proc = self.procs[-1]
        self.states: list[tuple[float, str]] = []
        self._node_cm = ros_client_node("bench_grasp")
        self.node = self._node_cm.__enter__()
        self.node.create_subscription(
            String, names.GRASP_STATE,
            lambda m: self.states.append((time.monotonic(), m.data)), qos.LATCHED,
        )
        self.palm_l3: list[tuple[float, float]] = []  # palm/state while settle_palm waits
        self.palm_pub = self.node.create_publisher(String, names.PALM_MODE_CMD, qos.COMMAND)
        self.force_msgs: list[list[tuple[float, float, float]]] = [[], [], []]
        self.target_msgs: list[tuple[float, list[str], list[float]]] = []
        if breakdown:  # the driver stamps on the wall clock; this converts to monotonic
            offset = time.time() - time.monotonic()
            latest = copy.copy(qos.STATE)
            latest.depth = 1
            for i, topic in enumerate(names.FINGER_FORCES):
                self.node.create_subscription(
                    WrenchStamped, topic,
                    lambda m, i=i: self.force_msgs[i].append((
                        time.monotonic(), seconds(m.header.stamp) - offset, m.wrench.force.z)),
                    latest,
                )
            if layout == "separate":  # when the grasp node's goals reach the driver's side
                self.node.create_subscription(
                    JointState, names.SERVO_TARGETS,
                    lambda m: self.target_msgs.append(
                        (time.monotonic(), list(m.name), list(m.position))),
                    qos.COMMAND,
                )
            else:  # in-process goals: the driver's own stamp of each one it took
                self.node.create_subscription(
                    JointState, names.SERVO_APPLIED_TARGETS,
                    lambda m: self.target_msgs.append(
                        (seconds(m.header.stamp) - offset, list(m.name), list(m.position))),
                    qos.COMMAND,
                )
        self.grasp_srv = self.node.create_client(Trigger, names.GRASP)
        self.release_srv = self.node.create_client(Trigger, names.RELEASE)
        self.torque_srv = self.node.create_client(SetBool, names.TORQUE_ENABLE)
        self.param_srv = self.node.create_client(
            SetParameters, f"{names.GRASP_NODE}/set_parameters"
        )
        wait_for(lambda: self.state == "idle", 30, "grasp controller idle")
        wait_for(lambda: self.world()["stats"]["steps"] > 0, 10, "simulator world")
        for client in (self.grasp_srv, self.release_srv, self.torque_srv, self.param_srv):
            if not client.wait_for_service(timeout_sec=10):
                raise RuntimeError(f"service {client.srv_name} not available")
        # the board's period once the driver has set its rate (sensor_rate), not the boot one
        status = wait_for(lambda: (st := self.control("sensor_status"))["rate_hz"] == SENSOR_RATE
                          and st, 30, f"the board at the driver's sensor_rate {SENSOR_RATE} Hz")
        self.frame_period_ms = status["period_us"] / 1000.0
        hops = HOPS[layout]
        self.hop = measure_hop(self.node) if hops else {"p50": 0.0, "p99": 0.0}
        self.floor = {q: self.frame_period_ms + self.bus_write[q] + hops * self.hop[q]
                      for q in ("p50", "p99")}

    def _bus_write_floor(self, tries: int = 3) -> dict[str, float]:
        """The SYNC WRITE floor; tried again after a second when the bus check refuses
        (the MuJoCo world's first second of settling can delay replies past the probe's
        limit on a loaded host)."""
        for attempt in range(tries):
            try:
                return measure_bus_write(self.ports["servo_port"], self.ports["control"],
                                         FINGER_IDS)
            except ConfigurationError:
                if attempt == tries - 1:
                    raise
                time.sleep(1.0)
        raise AssertionError("unreachable")

    # -- plumbing --------------------------------------------------------------------------
    @property
    def state(self) -> str:
        return self.states[-1][1] if self.states else ""

    def control(self, cmd: str, **args: Any) -> Any:
        return send_control(self.ports["control"], {"cmd": cmd, **args})

    def grasp_log(self) -> list[str]:
        """The grasp controller's state changes, with their reasons, as it logged them."""
        text = self.grasp_proc.log_text()
        return [line.split("grasp state: ", 1)[1] for line in text.splitlines()
                if "grasp state: " in line]

    def world(self) -> dict[str, Any]:
        return self.control("world_state")

    def _call(self, client: Any, request: Any) -> Any:
        future = client.call_async(request)
        return wait_for(lambda: future.result() if future.done() else None, 10, "reply")

    def set_params(self, **values: Any) -> None:
        params = [Parameter(name, value=v if isinstance(v, str) else float(v)).to_parameter_msg()
                  for name, v in values.items()]
        reply = self._call(self.param_srv, SetParameters.Request(parameters=params))
        refused = [r.reason for r in reply.results if not r.successful]
        if refused:
            raise RuntimeError(f"parameters refused: {refused}")

    def settle_palm(self, mode: str, timeout_s: float = 8.0) -> None:
        """Command the palm mode and wait until palm/state stops moving.

        The grasp commands the same mode itself, but only waits ``palm_settle_s`` for it (the
        machine does not read the palm state); on a loaded host the palm can take longer, and
        fingers closing at the previous trial's palm height would touch where they should
        not.  Settling it first keeps every trial at its palm mode.

        Subscribed to palm/state only meanwhile: its 200 Hz in this process (and its
        publication, which the driver skips while nobody listens) would otherwise load the
        CPU the measured stack shares, during the grasp itself.
        """
        self.palm_l3.clear()
        sub = on_spin_thread(self.node, lambda: self.node.create_subscription(
            JointState, names.PALM_STATE,
            lambda m: self.palm_l3.append((time.monotonic(), m.position[2])), qos.STATE,
        ))
        try:
            self.palm_pub.publish(String(data=mode))
            t0 = time.monotonic()
            time.sleep(0.3)
            while time.monotonic() - t0 < timeout_s:
                recent = [h for t, h in self.palm_l3 if t >= time.monotonic() - 0.4]
                if len(recent) > 5 and max(recent) - min(recent) < 3e-4:
                    return
                time.sleep(0.05)
            # Not settled (a very loaded host): say so, since the grasp starts anyway.
            print(f"warning: palm {mode!r} not settled in {timeout_s:.0f} s "
                  f"({len(self.palm_l3)} palm/state readings); the grasp starts as it is",
                  file=sys.stderr, flush=True)
        finally:
            on_spin_thread(self.node, lambda: self.node.destroy_subscription(sub))

    def release(self) -> None:
        if self.state != "idle":
            self._call(self.release_srv, Trigger.Request())
            with contextlib.suppress(TimeoutError):
                wait_for(lambda: self.state == "idle", 6, "idle after release")

    # -- one grasp ---------------------------------------------------------------------------
    def grasp(self, obj: str, *, palm_mode: str = "auto", target_n: float = 2.0,
              threshold_n: float = 0.3, hold_s: float = 1.0, sample_hold_hz: float = 0.0,
              timeout_s: float = 25.0, object_size_m: float | None = None) -> Trial:
        """Place ``obj``, grasp, hold ``hold_s`` (sampling the physics' hold verdict at
        ``sample_hold_hz`` if > 0), release; returns the trial with the logs.
        ``object_size_m`` is what the controller is told (default: the catalogue's size;
        0: unknown)."""
        self.release()
        self.control("object_place", name=obj)
        size = get_object(obj).size_m if object_size_m is None else object_size_m
        self.set_params(object_size=size, palm_mode=palm_mode,
                        target_force=target_n, contact_threshold=threshold_n)
        self.settle_palm(GraspParams(object_size_m=size, palm_mode=palm_mode).resolved_palm_mode())
        self.control("servo_goal_log", clear=True)
        self.control("world_force_log", clear=True)
        n_states = len(self.states)
        n_log = len(self.grasp_log())
        t_request = time.monotonic()
        reply = self._call(self.grasp_srv, Trigger.Request())
        if not reply.success:
            raise RuntimeError(f"grasp of {obj} refused: {reply.message}")
        with contextlib.suppress(TimeoutError):
            wait_for(lambda: self.state in END_STATES and len(self.states) > n_states + 1,
                     timeout_s, f"{obj}: holding (or an end state)")
        samples: list[dict[str, Any]] = []
        t_hold_end = time.monotonic() + (hold_s if self.state == "holding" else 0.0)
        while time.monotonic() < t_hold_end:
            if sample_hold_hz > 0:
                world = self.world()
                samples.append({"t": time.monotonic(), "state": self.state, **world["hold"]})
                time.sleep(1.0 / sample_hold_hz)
            else:
                time.sleep(min(0.05, max(t_hold_end - time.monotonic(), 0.0)))
        t_end = time.monotonic()
        forces = self.control("world_force_log", since=t_request)
        goals = self.control("servo_goal_log", since=t_request)
        states = [s for s in self.states[n_states:]]
        trial = Trial(obj, palm_mode, target_n, threshold_n, t_request, t_end, states,
                      forces, goals, samples, [],
                      [[m for m in f if m[0] >= t_request] for f in self.force_msgs],
                      [m for m in self.target_msgs if m[0] >= t_request])
        for f in self.force_msgs:
            f.clear()
        self.target_msgs.clear()
        self.release()
        self.control("object_remove")
        # read after the release: the node's log lines of the grasp have been written by now
        log = self.grasp_log()[n_log:]
        trial.reasons = log[: next((k for k, line in enumerate(log)
                                    if line.startswith("releasing")), len(log))]
        return trial

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._node_cm.__exit__(None, None, None)
        for proc in reversed(self.procs):
            proc.stop()
        self.sim.stop()


@contextlib.contextmanager
def session(prefix: str, seed: int = 0, breakdown: bool = False,
            force_rate: float | None = None, layout: str = "composed",
            sim_args: Sequence[str] = ()) -> Iterator[GraspSession]:
    """A :class:`GraspSession` in a temporary folder; ``sim_args`` go to hardware_sim
    (``("--physics", "mujoco")`` for the MuJoCo world)."""
    with tempfile.TemporaryDirectory(prefix=prefix) as tmp_name:
        s = GraspSession(Path(tmp_name), seed, breakdown, force_rate, layout, sim_args)
        try:
            yield s
        finally:
            s.close()


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


@dataclass
class Summary:
    """The figures of one layout's trials."""

    layout: str
    trials: list[Trial]
    floor: dict[str, float] = field(default_factory=dict)  # p50, p99 [ms]
    floor_parts: str = ""

    @property
    def held(self) -> list[Trial]:
        return [t for t in self.trials if t.first("holding") is not None]

    @property
    def latencies(self) -> list[float]:
        return [x for t in self.trials for x in t.contact_reaction_ms()]

    def figures(self) -> dict[str, float]:
        lat, held = self.latencies, self.held
        touch = [x for t in self.trials for x in t.contact_reaction_ms("first_touch")]
        p50, p99 = percentile(lat, 50), percentile(lat, 99)
        return {
            "contact_reaction_ms_p50": p50,
            "contact_reaction_ms_p99": p99,
            "floor_ms_p50": self.floor.get("p50", math.nan),
            "floor_ms_p99": self.floor.get("p99", math.nan),
            "contact_reaction_ratio_p50": p50 / self.floor["p50"] if self.floor else math.nan,
            "contact_reaction_ratio_p99": p99 / self.floor["p99"] if self.floor else math.nan,
            "contact_reaction_ms_max": max(lat, default=math.nan),
            "first_touch_reaction_ms_p50": percentile(touch, 50),
            "first_touch_reaction_ms_p99": percentile(touch, 99),
            "overshoot_pct_max": max((t.overshoot_pct() for t in held), default=math.nan),
            "steady_error_pct_max": max((t.steady_error_pct() for t in held), default=math.nan),
            "time_to_hold_s_median": statistics.median([t.time_to_hold() for t in held])
            if held else math.nan,
        }

    def line(self) -> str:
        f = self.figures()
        return (f"contact_reaction_ms_p50={f['contact_reaction_ms_p50']:.1f} "
                f"contact_reaction_ms_p99={f['contact_reaction_ms_p99']:.1f} "
                f"floor_ms_p50={f['floor_ms_p50']:.2f} floor_ms_p99={f['floor_ms_p99']:.2f} "
                f"contact_reaction_ratio_p50={f['contact_reaction_ratio_p50']:.2f} "
                f"contact_reaction_ratio_p99={f['contact_reaction_ratio_p99']:.2f} "
                f"overshoot_pct_max={f['overshoot_pct_max']:.1f} "
                f"steady_error_pct_max={f['steady_error_pct_max']:.1f} "
                f"time_to_hold_s_median={f['time_to_hold_s_median']:.2f}")


def run_layout(layout: str, objects: Sequence[str], args: argparse.Namespace) -> Summary:
    """Every object ``args.repeat`` times on a fresh stack of ``layout``; prints as it goes."""
    print(f"== layout {layout}", flush=True)
    trials: list[Trial] = []
    with session(f"bench-grasp-{layout}-", args.seed, args.breakdown, args.force_rate,
                 layout) as s:
        for rep in range(args.repeat):
            for name in objects:
                trial = s.grasp(name, target_n=args.target, hold_s=args.hold)
                trials.append(trial)
                lat = trial.contact_reaction_ms()
                print(f"  {name:<14} #{rep + 1}: {trial.final_state:<8} "
                      f"hold after {_fmt(trial.time_to_hold())} s, "
                      f"peaks {'/'.join(f'{p:.2f}' for p in trial.peaks())} N, "
                      f"steady {'/'.join(f'{m:.2f}' for m in trial.steady())} N, "
                      f"contact->reaction {'/'.join(f'{x:.1f}' for x in lat)} ms", flush=True)
                if trial.steady_error_pct() > BARS["steady_error_pct"] or trial.overshoot_pct() > \
                        BARS["overshoot_pct"] or trial.first("holding") is None:
                    print("      grasp_controller: " + " | ".join(trial.reasons), flush=True)
        parts = (f"board frame period {s.frame_period_ms:.2f} ms + one SYNC WRITE (p50 "
                 f"{s.bus_write['p50']:.2f}, p99 {s.bus_write['p99']:.2f} ms)")
        if HOPS[layout]:
            parts += (f" + {HOPS[layout]} DDS hops (bare rclpy, two processes: p50 "
                      f"{s.hop['p50']:.2f}, p99 {s.hop['p99']:.2f} ms)")
        summary = Summary(layout, trials, s.floor, parts)
    print_layout(summary, objects, args.breakdown)
    return summary


def print_layout(summary: Summary, objects: Sequence[str], breakdown: bool) -> None:
    trials = summary.trials
    print()
    print(f"{'object':<14} {'held':>5} {'t_hold_s':>9} {'overshoot_%':>12} "
          f"{'steady_err_%':>13} {'reaction_ms_p50':>16} {'reaction_ms_max':>16}")
    for name in objects:
        mine = [t for t in trials if t.obj == name]
        held = [t for t in mine if t.first("holding") is not None]
        lat = [x for t in mine for x in t.contact_reaction_ms()]
        hold_times = [t.time_to_hold() for t in held]
        print(f"{name:<14} {len(held):>2}/{len(mine):<2} "
              f"{_fmt(statistics.median(hold_times) if hold_times else None):>9} "
              f"{_fmt(max((t.overshoot_pct() for t in held), default=None), '.1f'):>12} "
              f"{_fmt(max((t.steady_error_pct() for t in held), default=None), '.1f'):>13} "
              f"{_fmt(percentile(lat, 50), '.1f'):>16} {_fmt(max(lat, default=None), '.1f'):>16}")
    missed = [f"{t.obj}: {t.final_state}" for t in trials if t.first("holding") is None]
    f = summary.figures()
    print()
    print(f"[{summary.layout}] grasps held: {len(summary.held)}/{len(trials)}"
          + (f" (not held: {missed})" if missed else ""))
    print(f"[{summary.layout}] contact->reaction over {len(summary.latencies)} finger contacts: "
          f"p50 {f['contact_reaction_ms_p50']:.1f} ms, p99 {f['contact_reaction_ms_p99']:.1f} ms, "
          f"max {f['contact_reaction_ms_max']:.1f} ms")
    print(f"[{summary.layout}] floor: {summary.floor_parts} = p50 {f['floor_ms_p50']:.2f} ms, "
          f"p99 {f['floor_ms_p99']:.2f} ms; ratio p50 {f['contact_reaction_ratio_p50']:.2f}, "
          f"p99 {f['contact_reaction_ratio_p99']:.2f}")
    print(f"[{summary.layout}]   from the first touch of any length (with the sub-sample damping "
          f"spikes): p50 {f['first_touch_reaction_ms_p50']:.1f} ms, "
          f"p99 {f['first_touch_reaction_ms_p99']:.1f} ms")
    in_process = HOPS[summary.layout] == 0
    stages = [st for t in trials for i in range(3)
              if (st := t.stages_ms(i, in_process)) is not None]
    if breakdown and stages:
        labels = (("crossing -> the sample answered (its stamp)", "-> the goal stamped as taken",
                   "-> the goal on the bus") if in_process else
                  ("crossing -> driver's force message", "-> arrival (grasp node side)",
                   "-> pulled-back target arrives (driver side)", "-> goal on the bus"))
        print(f"  stages over {len(stages)} contacts (p50 / p90 / max ms):")
        for k, label in enumerate(labels):
            col = [st[k] for st in stages]
            print(f"    {label:<46} {percentile(col, 50):6.1f} {percentile(col, 90):6.1f} "
                  f"{max(col, default=math.nan):6.1f}")
    elif breakdown:
        print("  stages: no contact to split (no force message over the threshold seen)")
    print(f"bench grasp [{summary.layout}]: {summary.line()}", flush=True)


def print_comparison(summaries: Sequence[Summary]) -> None:
    """The layouts side by side (same objects, same machine, one run), with their ratio."""
    keys = ("contact_reaction_ms_p50", "contact_reaction_ms_p99", "contact_reaction_ms_max",
            "floor_ms_p99", "contact_reaction_ratio_p50", "contact_reaction_ratio_p99",
            "first_touch_reaction_ms_p50", "first_touch_reaction_ms_p99", "overshoot_pct_max",
            "steady_error_pct_max", "time_to_hold_s_median")
    figures = [s.figures() for s in summaries]
    print()
    header = "".join(f"{s.layout:>12}" for s in summaries)
    ratio = len(summaries) == 2
    print(f"{'figure':<30}{header}" + (f"{'ratio':>9}" if ratio else ""))
    for key in keys:
        row = "".join(f"{f[key]:>12.2f}" for f in figures)
        if ratio:
            a, b = figures[0][key], figures[1][key]
            row += f"{a / b:>9.2f}" if b else f"{'-':>9}"
        print(f"{key:<30}{row}")
    held = "".join(f"{f'{len(s.held)}/{len(s.trials)}':>12}" for s in summaries)
    print(f"{'held':<30}{held}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", default=",".join(DEFAULT_OBJECTS),
                        help="comma-separated catalogue names (palm mode auto from the size)")
    parser.add_argument("--repeat", type=int, default=2, help="grasps per object")
    parser.add_argument("--target", type=float, default=2.0, help="target_force [N]")
    parser.add_argument("--hold", type=float, default=1.0, help="seconds held before release")
    parser.add_argument("--seed", type=int, default=0, help="simulator seed (sensor noise)")
    parser.add_argument("--layouts", type=layouts_arg, default="composed,separate",
                        help=f"comma-separated, run one after the other: {', '.join(LAYOUTS)}; "
                        "the last line is the first one's")
    parser.add_argument("--breakdown", action="store_true",
                        help="also subscribe to the forces and the goals (servo/targets, or "
                        "servo/applied_targets in hand_node) and split the contact->reaction "
                        "latency into its stages (adds load; publishes every sample: "
                        "force_rate = sensor_rate unless --force-rate says otherwise)")
    parser.add_argument("--force-rate", type=float, default=None,
                        help="the driver's force_rate [Hz] (default: its own, 250)")
    args = parser.parse_args()
    if args.breakdown and args.force_rate is None:
        args.force_rate = float(SENSOR_RATE)  # a thinned stream's first reading comes late
    prepare_environment(ROOT)  # before any node starts: the DDS set-up, a domain
    objects = [o.strip() for o in args.objects.split(",") if o.strip()]
    for name in objects:
        get_object(name)  # fail early on a typo
    summaries = [run_layout(layout, objects, args) for layout in args.layouts]
    if len(summaries) > 1:
        print_comparison(summaries)
    first = summaries[0]
    print()
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    for key, value in (("contact_reaction_ratio_p99",
                        first.figures()["contact_reaction_ratio_p99"]),
                       ("overshoot_pct", first.figures()["overshoot_pct_max"]),
                       ("steady_error_pct", first.figures()["steady_error_pct_max"])):
        bar = BARS[key]
        verdict = "within" if value <= bar else "OVER"
        print(f"  bar {key} <= {bar:g} ({first.layout}): {value:.2f} ({verdict})")
    print(f"bench grasp: {first.line()} layout={first.layout}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
