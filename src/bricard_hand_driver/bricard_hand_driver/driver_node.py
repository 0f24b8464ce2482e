"""``driver`` node: the only owner of the servo bus and the sensor port (a lifecycle node).

configure opens and checks both ports (a missing fingertip board is reported and reconnected,
it does not keep the servos from working); activate holds every servo where it is and only then
enables torque; deactivate relaxes; cleanup closes the ports.  With ``auto_start`` (default)
the node runs configure and activate itself, retrying until the hardware is there, so a
plain ``ros2 run`` gives a working hand.

Two threads of its own: a fixed-rate bus cycle reads the servos and publishes joint_states
and the palm state; a sensor thread wakes when the fingertip board's bytes arrive and
publishes each new set of forces at once (a contact reaches the grasp controller within
about a board frame, not a bus cycle later).  Only topics someone subscribes to are built
and published, from messages each thread reuses, and the sensor thread sleeps until a
publication is due; the board runs at ``sensor_rate`` (set after every handshake).  A servo
target is written from its own callback the moment it arrives.  Everything about bytes,
limits and reconnection lives in :class:`~bricard_hand_driver.hand_io.HandIO`.  At start it
publishes the hand's URDF on robot_description (transient local), generated from its
parameters (:mod:`bricard_hand_kinematics.description`); joint_states carries every moving
joint of it, the servos first (:mod:`bricard_hand_kinematics.joint_model` fills in the
others).  A controller in the same process (``hand_node``) takes the readings from the two
threads and hands goals in without the executor, through the typed seam of
:mod:`.controller_interface` (``attach_controller``, ``activate_controller``,
``deactivate_controller``, ``set_targets``); the goals it hands in are published on
``servo/applied_targets`` while anyone subscribes there.

The ``tare`` service (std_srvs/Trigger) zeroes the fingertip forces; with ``tare_on_start``
the driver tares once after activation, when the first samples arrive with every finger open.
A tare is refused, with the reason, while a grasp runs (``grasp/state``) or while any raw force
is above ``sensor.max_tare_n``; the offsets are in /diagnostics ("sensor tare").
"""

from __future__ import annotations

import concurrent.futures
import math
import sys
import threading
import time
from array import array
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from geometry_msgs.msg import WrenchStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty, Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

from bricard_hand_kinematics.config import (
    geometry_from_params,
    geometry_params,
    palm_from_params,
    palm_params,
)
from bricard_hand_kinematics.description import check_prefix, hand_urdf
from bricard_hand_kinematics.joint_model import HandJointModel
from bricard_hand_msgs_py import commands as reasons
from bricard_hand_msgs_py import converters, names, qos
from bricard_hand_msgs_py.commands import CommandCounter
from bricard_hand_msgs_py.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher, StatusBuilder
from bricard_hand_msgs_py.params import Param, declare_all
from bricard_hand_msgs_py.runtime import run_node
from bricard_hand_msgs_py.serialized import SerializedTemplate, set_force_z, set_joint_arrays

from . import servo_trips
from .controller_interface import (
    BusCycle,
    FingertipSample,
    HandController,
    ServoGoals,
    ServoReading,
)
from .errors import HandError
from .feetech.control_table import STS3215, error_names
from .hand_config import GoalRejectedError, HandConfig
from .hand_io import HandIO, HandIOSettings
from .palm_state import PalmEstimator
from .sensor.calibration import CalibrationConfig, TareResult
from .sensor.tare import GRASP_RUNNING, fingers_open, tare_refusal
from .sensor_params import sensor_params

DRIVER_PARAMS = [
    Param("servo_port", "/dev/bricard_servo", "Feetech bus serial port (URT-1)"),
    Param("sensor_port", "/dev/bricard_sensor", "fingertip sensor board serial port (Nano)"),
    Param("servo_baud", 1_000_000, "servo bus baud rate", 9600, 1_000_000),
    Param("sensor_baud", 1_000_000, "sensor board baud rate", 9600, 2_000_000),
    Param("cycle_rate", 200.0, "bus cycle rate [Hz]", 1.0, 1000.0),
    Param("diagnostics_rate", 1.0, "/diagnostics rate [Hz]", 0.1, 10.0),
    Param("auto_start", True, "configure and activate at start (retrying until it works)"),
    Param("relax_on_shutdown", True, "disable torque when the node shuts down"),
    Param("retries", 2, "bus retries per read", 0, 10),
    Param("adapter_margin", 0.004, "USB adapter latency allowance per reply [s]", 0.0, 0.1),
    Param("stall_torque", STS3215.stall_torque_nm, "servo torque at full load, for effort [N m]",
          0.1, 100.0),
    Param("feedback_loss_cycles", 3, "missed reads before a servo counts as lost", 1, 100),
    Param("reconnect_interval", 0.2, "seconds between reconnect attempts", 0.01, 10.0),
    Param("sensor_stale_timeout", 0.1, "sensor data older than this is stale [s]", 0.01, 5.0),
    Param("sensor_rate", 1000, "fingertip board sample rate [Hz], set (SET_RATE) after every "
          "handshake: the firmware boots at 500", 10, 1000),
    Param("force_rate", 250.0, "highest finger_N/force rate [Hz]: each new board sample is "
          "published as it arrives, at most this often (in-process controllers get every "
          "sample)", 1.0, 2000.0),
    Param("prefix", "", "prefix of every joint, link and frame name the hand publishes "
          "(robot_description, joint_states, fingertip frame ids), e.g. 'left_'"),
    Param("frame_prefix", "", "older name of prefix, for the fingertip frame ids only; "
          "used when prefix is empty"),
    Param("servos.names", list(names.SERVO_NAMES), "servo names", read_only=True),
    # Read-only: the goal limits are the driver's last line of defence; a run-time change
    # would be accepted but never applied (they are read at start), so it is refused.
    Param("servos.ids", [1, 2, 3, 4, 5, 6], "bus IDs, in the order of servos.names",
          read_only=True),
    Param("servos.min_angle", [-3.0] * 3 + [-0.2] * 3, "lowest goal per servo [rad]",
          read_only=True),
    Param("servos.max_angle", [3.0] * 3 + [2.6] * 3, "highest goal per servo [rad]",
          read_only=True),
]

# -- fingertip tare: the tare service and the tare on activation ---------------------------------
TARE_PARAMS = [
    Param("tare_on_start", True, "tare the fingertips once after activation, as soon as samples "
          "arrive, if every finger is open and nothing presses a sensor"),
    Param("tare_open_tolerance", 0.1, "a finger servo this close to its open angle counts as "
          "open for the tare on start [rad]", 0.001, 1.0),
    Param("open_angles_rad", [0.0, 0.0, 0.0], "finger servo angle of each open finger [rad] "
          "(the grasp controller's parameter of that name; the shipped files set it under /**)"),
]
#: How long after its averaging window a tare may take to end before it is given up [s]
#: (the stream stalled): the old zero stays.
TARE_SLACK_S = 1.0
#: How often a waiting tare call looks whether its window has ended [s].
TARE_POLL_S = 0.02
#: How long the tare on start waits for a fresh fingertip stream after activation [s]: the
#: Nano resets when its port opens and streams about 2 s later.
TARE_ON_START_WAIT_S = 10.0


@dataclass(slots=True)
class _TareWait:
    """A tare started by a caller, waiting for its averaging window to end."""

    previous: TareResult | None  # the result it replaces
    deadline: float  # monotonic [s]
    why: str  # "tare service" or "tare on start"
    #: the service call's reply (ok, message), or None for the tare on start
    future: concurrent.futures.Future[tuple[bool, str]] | None


class DriverNode(LifecycleNode):
    """Thin wiring of HandIO to topics, services, timers and the lifecycle."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(names.DRIVER_NODE, **kwargs)
        # Every driver parameter is read at start (ports, rates, limits, calibration).
        self.p = declare_all(self, DRIVER_PARAMS, read_only=True)
        palm_values = declare_all(self, palm_params(), read_only=True)
        sensor_values = declare_all(self, sensor_params(), read_only=True)
        geometry_values = declare_all(self, geometry_params(), read_only=True)
        self.hand = HandConfig.from_lists(
            self.p["servos.names"], self.p["servos.ids"],
            self.p["servos.min_angle"], self.p["servos.max_angle"],
        )
        _, transmission = palm_from_params(palm_values)
        prefix = check_prefix(self.p["prefix"])
        frame_prefix = check_prefix(self.p["frame_prefix"], "frame_prefix")
        if prefix and frame_prefix and frame_prefix != prefix:
            raise ValueError(f"frame_prefix = {frame_prefix!r} differs from prefix = "
                             f"{prefix!r}: set prefix only (frame_prefix is its older name)")
        geometry = geometry_from_params({**palm_values, **geometry_values})
        self.joint_model = HandJointModel(geometry, prefix)
        self._prefixed = {n: prefix + n for n in self.hand.names}
        self.robot_description = hand_urdf(
            geometry, {s.name: (s.min_angle, s.max_angle) for s in self.hand.servos},
            prefix, servo_effort=self.p["stall_torque"])
        self.palm = PalmEstimator(transmission)
        self.calibration = CalibrationConfig.from_parameters(sensor_values)
        self.io: HandIO | None = None
        # servo/targets, torque_enable and stop, each counted once (/diagnostics "commands")
        self.commands = CommandCounter(
            refused=(reasons.EMPTY, reasons.WRONG_LENGTH, reasons.UNKNOWN_NAME,
                     reasons.REPEATED_NAME, reasons.NOT_FINITE, reasons.OUT_OF_RANGE,
                     reasons.TORQUE_OFF, reasons.FEEDBACK_LOST, reasons.TRIPPED,
                     reasons.NOT_ACTIVE),
            dropped=(reasons.LINK_DOWN, reasons.STOPPED),
        )
        self._cmd_group = MutuallyExclusiveCallbackGroup()
        self._threads: list[threading.Thread] = []
        self._cycle_stop = threading.Event()
        self._cycle_times: deque[float] = deque(maxlen=400)
        self._frames = [f"{prefix or frame_prefix}{n}_tip" for n in names.FINGER_SERVOS]
        # In-process controllers (hand_node's grasp controller, like a ros2_control
        # controller in the hardware's loop; controller_interface): the active ones get each
        # board sample on the sensor thread and each bus cycle on the bus thread; every
        # attached one is stopped before a hand-wide stop's hold is written.  The tuple is
        # replaced, never changed in place, so the threads iterate a consistent one while a
        # controller comes and goes.
        self._active_controllers: tuple[HandController, ...] = ()
        self._attached_controllers: list[HandController] = []
        # The messages each thread fills and publishes again and again (rclpy serialises in
        # publish(), so a message can be reused the moment publish returns): the bus thread
        # owns the joint and palm messages, the sensor thread the three fingertip ones.
        # joint_states and the forces go out as serialized templates rewritten in place
        # (bricard_hand_msgs_py.serialized: a third of the CPU of publish(msg)).
        self._joint_msg = JointState()
        self._joint_names: tuple[str, ...] = ()
        self._joint_raw: SerializedTemplate | None = None  # for the current joint names
        self._palm_msg = converters.palm_state(0.0, 0.0, 0.0)
        self._force_raw = [SerializedTemplate(converters.fingertip_force(0.0, frame), 1,
                                              set_force_z) for frame in self._frames]

        self._description_pub = self.create_publisher(
            String, names.ROBOT_DESCRIPTION, qos.LATCHED)
        self._description_pub.publish(String(data=self.robot_description))
        self._joint_pub = self.create_publisher(JointState, names.JOINT_STATES, qos.STATE)
        self._palm_pub = self.create_publisher(JointState, names.PALM_STATE, qos.STATE)
        self._metrics_pub = self.create_publisher(
            Float64MultiArray, names.PALM_METRICS, qos.STATE
        )
        self._stop_event_pub = self.create_publisher(Empty, names.STOP_EVENT, qos.COMMAND)
        # The goals in-process controllers hand in (set_targets), for whoever watches them
        self._applied_pub = self.create_publisher(
            JointState, names.SERVO_APPLIED_TARGETS, qos.COMMAND)
        self._applied_heard = Audience(self._applied_pub)
        self._force_pubs = [
            self.create_publisher(WrenchStamped, topic, qos.STATE) for topic in names.FINGER_FORCES
        ]
        # Nothing is built or published for a topic nobody subscribes to.
        self._joints_heard = Audience(self._joint_pub)
        self._palm_heard = Audience(self._palm_pub)
        self._metrics_heard = Audience(self._metrics_pub)
        self._forces_heard = [Audience(pub) for pub in self._force_pubs]
        self.create_subscription(
            JointState, names.SERVO_TARGETS, self.apply_targets, qos.COMMAND,
            callback_group=self._cmd_group,
        )
        self.create_service(
            SetBool, names.TORQUE_ENABLE, self._on_torque, callback_group=self._cmd_group
        )
        # The stop has a thread of its own: in the executor's queue it waited behind a command
        # flood for seconds on a loaded host (docs/faults.md).
        self._stop_service = ServiceThread(self, "stop")
        self._stop_service.node.create_service(Trigger, names.STOP, self._on_stop)
        # hardware_id names the hand (namespace) and the port behind each status
        hand_id = f"bricard_hand {self.get_namespace()}"
        self._servo_hw = f"{hand_id} {self.p['servo_port']}"
        self._sensor_hw = f"{hand_id} {self.p['sensor_port']}"
        self.diagnostics = DiagnosticsPublisher(self, hardware_id=self._servo_hw)
        self._add_diagnostics()
        self.create_timer(1.0 / self.p["diagnostics_rate"], self.diagnostics.publish)
        self._start_timer = None
        if self.p["auto_start"]:
            self._start_timer = self.create_timer(0.05, self._auto_start)
        self._init_tare()

    # -- lifecycle ---------------------------------------------------------------------------
    def _auto_start(self) -> None:
        """configure + activate, retried every second until both succeed."""
        state = self._state_machine.current_state[1]
        if state == "unconfigured":
            self.trigger_configure()
        elif state == "inactive":
            self.trigger_activate()
        if self._state_machine.current_state[1] == "active":
            self._start_timer.cancel()
        else:
            self._start_timer.timer_period_ns = 1_000_000_000

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        settings = HandIOSettings(
            servo_port=self.p["servo_port"],
            sensor_port=self.p["sensor_port"],
            servo_baud=self.p["servo_baud"],
            sensor_baud=self.p["sensor_baud"],
            retries=self.p["retries"],
            adapter_margin_s=self.p["adapter_margin"],
            stall_torque_nm=self.p["stall_torque"],
            feedback_loss_cycles=self.p["feedback_loss_cycles"],
            reconnect_interval_s=self.p["reconnect_interval"],
            sensor_stale_s=self.p["sensor_stale_timeout"],
            sensor_rate_hz=self.p["sensor_rate"],
        )
        io = HandIO(settings, self.hand, self.calibration, self.commands, self._log_drop)
        try:
            io.configure(time.monotonic())
        except HandError as exc:
            self.get_logger().error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        self.io = io
        if io.sensor_problem:
            self.get_logger().warning(
                f"sensor board not available ({io.sensor_problem}): the servos work, fingertip "
                "forces are published once the board answers (reconnecting)"
            )
        self.get_logger().info(
            f"configured: servos {dict(zip(self.hand.names, self.hand.ids, strict=True))} on "
            f"{settings.servo_port}, sensor board on {settings.sensor_port}"
        )
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        assert self.io is not None
        try:
            self.io.activate()
        except HandError as exc:
            self.get_logger().error(f"activate failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        self._cycle_stop.clear()
        # A fingertip sample (and a goal) must not wait Python's default 5 ms for the GIL
        # while another thread of this process runs Python: hand it over sooner.
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL_S))
        self._threads = [
            threading.Thread(target=self._cycle_loop, name="bus-cycle", daemon=True),
            threading.Thread(target=self._sensor_loop, name="sensor-stream", daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        self.get_logger().info("active: goals set to present positions, torque on")
        if self.tare_params["tare_on_start"]:
            self._tare_on_start_pending = True
            self._tare_on_start_until = time.monotonic() + TARE_ON_START_WAIT_S
            self._tare_timer.reset()
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._end_tares("the driver was deactivated")
        self._stop_cycle()
        if self.io is not None:
            self.io.deactivate()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._end_tares("the driver was cleaned up")
        self._stop_cycle()
        if self.io is not None:
            self.io.cleanup()
            self.io = None
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_cycle()
        if self.io is not None:
            if self.p["relax_on_shutdown"]:
                self.io.relax()
            self.io.cleanup()
            self.io = None
        return TransitionCallbackReturn.SUCCESS

    def _stop_cycle(self) -> None:
        self._cycle_stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads = []

    # -- the bus cycle -----------------------------------------------------------------------
    def _cycle_loop(self) -> None:
        """Fixed-rate bus cycle on its own thread, so no executor callback waits for it.

        rclpy timers on a loaded 2-core machine drift well below 200 Hz; a monotonic
        deadline loop holds the rate, and publishing from this thread is safe.
        """
        period = 1.0 / self.p["cycle_rate"]
        deadline = time.monotonic()
        while not self._cycle_stop.is_set():
            try:
                self._cycle()
            except Exception as exc:  # noqa: BLE001 - the cycle must survive anything
                self.get_logger().error(f"bus cycle failed: {exc!r}", throttle_duration_sec=1.0)
            deadline += period
            delay = deadline - time.monotonic()
            if delay < -period:  # fell behind by a whole cycle: do not burst to catch up
                deadline = time.monotonic()
            elif delay > 0:
                self._cycle_stop.wait(delay)

    def _cycle(self) -> None:
        io = self.io
        if io is None:
            return
        now = time.monotonic()
        # Stamped when the cycle starts reading (the acquisition time): a thread preempted
        # between the read and the publish must not make what it read look newer than it is.
        stamp_ns = self.get_clock().now().nanoseconds
        # While a grasp controller is active, the groups are read one at a time so that its
        # reaction to a contact waits for three replies at most.  Not for every target: under
        # a flood of commands the extra reads held the bus (and a stop) back.
        result = io.read_servos(now, by_group=bool(self._active_controllers))
        self._cycle_times.append(now)
        if result.reconnected:
            self.get_logger().info("servo bus back: positions re-read and held")
        controllers = self._active_controllers
        fresh = [j for j in result.joints if j.fresh]
        joints_heard = self._joints_heard(now)
        palm_heard, metrics_heard = self._palm_heard(now), self._metrics_heard(now)
        palm = None
        if joints_heard or palm_heard or metrics_heard or controllers:
            # joint_states needs L1 too: the palm's passive joints follow from it
            palm = self.palm.update({j.name: j.position for j in fresh}, metrics=metrics_heard)
        if fresh and joints_heard:
            self._joint_pub.publish(self._fill_joint_state(
                fresh, stamp_ns, None if palm is None else palm.l1))
        if palm is not None:
            palm_msg = self._palm_msg
            palm_msg.position[0], palm_msg.position[1], palm_msg.position[2] = (
                palm.l1, palm.l2, palm.l3)
            _set_stamp(palm_msg.header, stamp_ns)
            if palm_heard:
                self._palm_pub.publish(palm_msg)
            if metrics_heard:
                self._metrics_pub.publish(converters.metrics_array(palm.metrics))
        if controllers:
            cycle = BusCycle(
                _seconds(stamp_ns),
                tuple(ServoReading(j.name, j.position, j.effort, j.error) for j in fresh),
                None if palm is None else palm.l3,
            )
            for controller in controllers:
                try:
                    controller.on_cycle(cycle)
                except Exception as exc:  # noqa: BLE001 - the cycle must go on
                    self.get_logger().error(f"controller {controller!r} failed on a cycle: "
                                            f"{exc!r}", throttle_duration_sec=1.0)

    def _fill_joint_state(self, joints: Sequence[Any], stamp_ns: int,
                          l1: float | None) -> bytes:
        """joint_states for ``joints`` (their name, position, velocity, effort), then every
        other joint of the description that has a value (the palm's from ``l1``, the
        phalanges' estimates; velocity and effort NaN), serialized: the message and its
        template are rebuilt only when the set of names changes."""
        msg = self._joint_msg
        extra_names, extra_values = self.joint_model.passive_values(
            l1, {j.name: j.position for j in joints})
        joint_names = (*(j.name for j in joints), *extra_names)
        n = len(joints)
        if joint_names != self._joint_names:
            self._joint_names = joint_names
            msg.name = [self._prefixed[j.name] for j in joints] + extra_names
            size = len(msg.name)
            msg.position = array("d", bytes(8 * size))
            msg.velocity = array("d", [0.0] * n + [math.nan] * (size - n))
            msg.effort = array("d", [0.0] * n + [math.nan] * (size - n))
            self._joint_raw = SerializedTemplate(msg, 3 * size, set_joint_arrays)
        position, velocity, effort = msg.position, msg.velocity, msg.effort
        for k, j in enumerate(joints):
            position[k], velocity[k], effort[k] = j.position, j.velocity, j.effort
        position[n:] = array("d", extra_values)
        assert self._joint_raw is not None
        return self._joint_raw.fill(stamp_ns, (*position, *velocity, *effort))

    def _sensor_loop(self) -> None:
        """Publish each new fingertip sample as its frame arrives (at most ``force_rate``).

        Waiting for the 200 Hz bus cycle would add up to a cycle and a servo read (~6 ms) to
        every contact.  Active in-process controllers get every sample at once (no DDS
        between them and the board, so no reason to thin it): the thread then wakes for each
        frame (when it falls behind, a read that returns several samples hands on the newest).
        Otherwise it sleeps until there is work: until the next publication is due when
        someone subscribes (the newest sample is published then), and for
        ``IDLE_SENSOR_POLL_S`` at a time when nobody does (the link is still read, so its
        reconnects, staleness and diagnostics stay current).  Stale data is never published.
        """
        min_interval = 1.0 / self.p["force_rate"]
        last_publish = -float("inf")
        pending: tuple[tuple[float, ...], int] | None = None  # newest unpublished: forces, stamp
        stop = self._cycle_stop
        while not stop.is_set():
            io = self.io
            if io is None:
                stop.wait(0.01)
                continue
            try:
                controllers = self._active_controllers
                now = time.monotonic()
                heard = [audience(now) for audience in self._forces_heard]
                if controllers:
                    wait = 0.005
                    if pending is not None:
                        wait = min(max(last_publish + min_interval - now, 0.0), wait)
                    io.wait_sensor(wait)
                elif any(heard):
                    if now < last_publish + min_interval:
                        stop.wait(last_publish + min_interval - now)
                    io.wait_sensor(0.0 if pending is not None else 0.005)
                else:
                    pending = None
                    stop.wait(IDLE_SENSOR_POLL_S)
                now = time.monotonic()
                result = io.poll_sensor(now)
                if result.stale:
                    pending = None
                    continue
                if result.samples:  # stamped with their arrival
                    stamp_ns = self.get_clock().now().nanoseconds
                    if controllers:  # the newest: one behind it is already out of date
                        self._notify_sample(FingertipSample(
                            _seconds(stamp_ns), tuple(result.samples[-1].forces_n)))
                    if any(heard):
                        pending = (result.samples[-1].forces_n, stamp_ns)
                if pending is None or now - last_publish < min_interval:
                    continue
                last_publish = now
                forces_n, sampled_ns = pending
                for pub, raw, force, audience in zip(self._force_pubs, self._force_raw,
                                                     forces_n, heard, strict=True):
                    if audience:
                        pub.publish(raw.fill(sampled_ns, (float(force),)))
                pending = None
            except Exception as exc:  # noqa: BLE001 - the stream must survive anything
                self.get_logger().error(f"sensor stream failed: {exc!r}",
                                        throttle_duration_sec=1.0)
                stop.wait(0.01)

    def _notify_sample(self, sample: FingertipSample) -> None:
        """Hand a sample to the active controllers; a failing one never stops the stream."""
        for controller in self._active_controllers:
            try:
                controller.on_sample(sample)
            except Exception as exc:  # noqa: BLE001 - the forces must still be published
                self.get_logger().error(f"controller {controller!r} failed on a sample: "
                                        f"{exc!r}", throttle_duration_sec=1.0)

    # -- in-process controllers (controller_interface.ControllerHost) ------------------------
    def attach_controller(self, controller: HandController) -> None:
        """Call ``controller.on_stop()`` on every hand-wide stop, before the hold is written."""
        self._attached_controllers.append(controller)

    def activate_controller(self, controller: HandController) -> None:
        """Hand ``controller`` every board sample (sensor thread) and every bus cycle (bus
        thread) from now on; a no-op if it is active already."""
        if controller not in self._active_controllers:
            self._active_controllers = (*self._active_controllers, controller)

    def deactivate_controller(self, controller: HandController) -> None:
        """Stop handing ``controller`` readings (a no-op if it is not active)."""
        self._active_controllers = tuple(
            c for c in self._active_controllers if c is not controller)

    def set_targets(self, goals: ServoGoals) -> None:
        """Goals from a controller in this process: the same checks, limits and counting as a
        servo/targets message, applied now; published on servo/applied_targets once accepted
        (while anyone subscribes there)."""
        if self._apply(goals.names, goals.angles_rad) and self._applied_heard(time.monotonic()):
            self._applied_pub.publish(converters.joint_state(
                goals.names, goals.angles_rad, stamp=self.get_clock().now().to_msg()))

    @property
    def is_active(self) -> bool:
        """Goals can be written (configured and activated)."""
        return self.io is not None and self.io.active

    # -- commands ----------------------------------------------------------------------------
    def apply_targets(self, msg: JointState) -> None:
        """A servo/targets message (the subscription's callback; thread-safe)."""
        self._apply(msg.name, msg.position)

    def _apply(self, servo_names: Sequence[str], angles: Sequence[float]) -> bool:
        """Check and write goals; False (logged, counted) when they were refused."""
        io = self.io
        if io is None:
            self.commands.refuse(reasons.NOT_ACTIVE)
            self.get_logger().warning(f"{names.SERVO_TARGETS} ignored: the driver is not active")
            return False
        try:
            targets = converters.targets_from_names(servo_names, angles, self.hand.names)
        except ValueError as exc:
            self.commands.count_refusal(exc)
            self._log_refusal(exc)
            return False
        try:
            io.set_targets(targets)  # counts the target set itself, whatever becomes of it
        except GoalRejectedError as exc:
            self._log_refusal(exc)
            return False
        return True

    def _log_refusal(self, exc: Exception) -> None:
        self.get_logger().warning(
            f"{names.SERVO_TARGETS} refused, nothing written: {exc}", throttle_duration_sec=0.5
        )

    def _log_drop(self, reason: str, count: int) -> None:
        """Accepted targets given up before they could be written (HandIO, bus thread)."""
        self.get_logger().warning(
            f"{count} accepted {names.SERVO_TARGETS} message(s) not written: {reason} "
            "(counted in /diagnostics, commands)", throttle_duration_sec=0.5,
        )

    def _on_torque(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if self.io is None:
            self.commands.refuse(reasons.NOT_ACTIVE)
            response.success, response.message = False, "the driver is not configured"
            return response
        try:
            if request.data:
                self.io.enable_torque()
                response.message = "torque on; goals set to the present positions"
            else:
                self.io.disable_torque()  # refuses while the bus is gone: no false success
                response.message = "torque off: servos relaxed"
            response.success = True
        except HandError as exc:
            response.success, response.message = False, str(exc)
        if response.success:
            self.commands.accept()
        elif not self.io.servo_connected:
            self.commands.drop(reasons.LINK_DOWN)
        else:
            self.commands.refuse(reasons.NOT_ACTIVE if not self.io.active else reasons.INVALID)
        self.get_logger().info(f"torque_enable({request.data}): {response.message}")
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.io is None:
            self.commands.refuse(reasons.NOT_ACTIVE)
            response.success, response.message = False, "the driver is not configured"
            return response
        for controller in self._attached_controllers:  # no goal of theirs follows the hold
            try:
                controller.on_stop()
            except Exception as exc:  # noqa: BLE001 - the hold below must be written anyway
                self.get_logger().error(f"controller {controller!r} failed to stop: {exc!r}")
        held = self.io.stop()  # never raises: a stop must not take the node down
        self._stop_event_pub.publish(Empty())  # so the grasp controller stops its sequence
        if held:
            response.success, response.message = True, "stopped: every servo holds its position"
        elif not self.io.servo_connected:
            response.success, response.message = False, (
                "stop not written: the servo bus is disconnected; the servos keep their last "
                "goals and are held where they are when it returns")
        elif not self.io.torque_on:
            response.success, response.message = True, "torque is off: no servo is driven"
        else:
            response.success = False
            response.message = f"stop not written: {self.io.stats.last_error}"
        if response.success:
            self.commands.accept()
        else:  # the hold could not be written: the bus is gone or a write failed
            self.commands.drop(reasons.LINK_DOWN)
        self.get_logger().info(response.message)
        return response

    # -- diagnostics -------------------------------------------------------------------------
    def _add_diagnostics(self) -> None:
        for spec in self.hand.servos:
            self.diagnostics.add(f"servo {spec.name}", self._servo_task(spec.name, spec.servo_id))
        self.diagnostics.add("servo bus", self._bus_task)
        self.diagnostics.add("sensor link", self._sensor_task, hardware_id=self._sensor_hw)
        self.diagnostics.add_command_counter(self.commands)

    def _servo_task(self, name: str, servo_id: int) -> Any:
        def task(stat: StatusBuilder) -> None:
            stat.add("id", servo_id)
            if self.io is None or self.io.bus is None:
                stat.summary(WARN, "not configured")
                return
            reading = self.io.readings().get(name)
            bus_stats = self.io.bus.stats
            stat.add("consecutive_misses", bus_stats.consecutive_misses.get(servo_id, 0))
            stat.add("total_misses", bus_stats.total_misses.get(servo_id, 0))
            if reading is None:
                stat.summary(ERROR, "no reading yet")
                return
            stat.add("position_rad", reading.position)
            stat.add("load", reading.load)
            stat.add("voltage_v", reading.voltage)
            stat.add("temperature_c", reading.temperature)
            stat.add("error_byte", f"0x{reading.error:02X}")
            stat.add("unload_condition", f"0x{self.io.unload_condition(servo_id):02X}")
            if name in self.io.stats.lost_servos:
                stat.summary(ERROR, "feedback lost: holding")
            elif reading.error:
                message = "servo error: " + ", ".join(error_names(reading.error))
                tripping = reading.error & self.io.unload_condition(servo_id)
                if tripping:
                    message += (f"; its {servo_trips.bit_names(tripping)} protection turns its "
                                f"torque off: {servo_trips.remedy(tripping)}")
                stat.summary(ERROR, message)
            elif not reading.fresh:
                stat.summary(WARN, "missed the last read")
            else:
                stat.summary(OK, "ok")

        return task

    def _bus_task(self, stat: StatusBuilder) -> None:
        if self.io is None or self.io.bus is None:
            stat.summary(WARN, "not configured")
            return
        io, bus = self.io, self.io.bus
        s = bus.stats
        for key in ("transactions", "timeouts", "checksum_errors", "retries", "protocol_errors"):
            stat.add(key, getattr(s, key))
        for key in ("cycles", "goal_writes", "goals_rejected", "servo_disconnects",
                    "servo_reconnects"):
            stat.add(key, getattr(io.stats, key))
        times = self._cycle_times
        rate = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 2 else 0.0
        stat.add("cycle_rate_hz", rate)
        stat.add("last_error", io.stats.last_error)
        if not io.servo_connected:
            stat.summary(ERROR, f"servo port disconnected, reconnecting: {io.stats.last_error}")
        elif rate < 0.9 * self.p["cycle_rate"] and len(times) > 2:
            stat.summary(WARN, f"bus cycle at {rate:.0f} Hz of {self.p['cycle_rate']:.0f} Hz")
        else:
            stat.summary(OK, "ok")

    def _sensor_task(self, stat: StatusBuilder) -> None:
        if self.io is None or self.io.sensor is None:
            stat.summary(WARN, "not configured")
            return
        now = time.monotonic()
        for key, value in self.io.sensor.diagnostics(now).items():
            stat.add(key, value)
        if self.io.sensor.is_stale(now):
            stat.summary(ERROR, f"sensor stream stale ({self.io.sensor.state.value})")
        else:
            stat.summary(OK, "streaming")


    # -- fingertip tare ---------------------------------------------------------------------
    def _init_tare(self) -> None:
        """The ``tare`` service, the tare on activation, and their diagnostics.

        Both go through :func:`~.sensor.tare.tare_refusal` (no grasp running, fresh samples,
        no raw force above ``max_tare_n``); the tare on start also needs every finger open
        (:func:`~.sensor.tare.fingers_open`) and waits for the first samples (a Nano boots
        about 2 s after its port opens).  The service replies when the averaging window has
        ended, without holding the executor: it runs on a node and a thread of its own
        (``<driver>_tare``, same namespace), whose callback waits for the window; rclpy's
        EventsExecutor that spins the driver runs no coroutine service callbacks.  The tare
        on start is finished by a 20 Hz timer that runs only while it is pending.
        """
        self.tare_params = declare_all(self, TARE_PARAMS, read_only=True)
        self._grasp_state = ""
        self._tare_waits: list[_TareWait] = []
        self._tare_on_start_pending = False
        self._tare_on_start_until = -float("inf")
        self._tare_note = "configured offsets (no tare yet)"
        self._tare_ok: bool | None = None
        self._tare_lock = threading.Lock()  # the waits: service thread and executor thread
        self.create_subscription(String, names.GRASP_STATE, self._on_grasp_state, qos.LATCHED)
        self._tare_service = ServiceThread(self, "tare")
        self._tare_service.node.create_service(Trigger, names.TARE, self._on_tare)
        self._tare_timer = self.create_timer(0.05, self._tare_tick)
        self._tare_timer.cancel()
        self.diagnostics.add("sensor tare", self._tare_task)

    def destroy_node(self) -> None:
        """The service nodes and their threads go first."""
        self._stop_service.close()
        self._tare_service.close()
        super().destroy_node()

    def _on_grasp_state(self, msg: String) -> None:
        self._grasp_state = msg.data

    def _known_grasp_state(self) -> str:
        """A running grasp state if an attached controller or grasp/state says one, else
        what grasp/state said last.  The tare service runs on its own thread: a request
        sent by a client that saw grasp/state change can arrive before this node's
        executor has handed it the same message, but not before an attached controller
        (the same process) set it."""
        for controller in self._attached_controllers:
            state = controller.published_state()
            if state in GRASP_RUNNING:
                return state
        return self._grasp_state

    def _on_tare(self, _req: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """The tare service (on its own thread): start a tare, reply once its window ended,
        it was refused, or the driver stopped (every wait ends by its deadline)."""
        reply: concurrent.futures.Future[tuple[bool, str]] = concurrent.futures.Future()
        with self._tare_lock:
            refused = self._begin_tare("tare service", reply)
        if refused is not None:
            response.success, response.message = False, f"tare refused: {refused}"
            self.get_logger().warning(response.message)
            return response
        while not reply.done():
            time.sleep(TARE_POLL_S)
            with self._tare_lock:
                self._settle_tares(service=True)
        response.success, response.message = reply.result()
        return response

    def _begin_tare(self, why: str, future: concurrent.futures.Future[tuple[bool, str]] | None,
                    now: float | None = None) -> str | None:
        """Start a tare now (at ``now``, default the present), or say why not
        (``_tare_lock`` held)."""
        io = self.io
        if io is None or io.sensor is None:
            return "the driver is not configured"
        now = time.monotonic() if now is None else now
        refused = tare_refusal(
            io.last_raw_forces(now), self.calibration.max_tare_n, self._known_grasp_state(),
            stale=io.sensor.is_stale(now), in_progress=io.tare_in_progress,
            names=names.FINGER_SERVOS,
        )
        if refused is not None:
            return refused
        previous = io.start_tare()
        deadline = now + self.calibration.tare_duration_s + TARE_SLACK_S
        self._tare_waits.append(_TareWait(previous, deadline, why, future))
        return None

    def _tare_tick(self) -> None:
        """Start the tare on start when it can run; finish it when its window ended."""
        with self._tare_lock:
            io = self.io
            if self._tare_on_start_pending and io is not None and io.sensor is not None:
                self._try_tare_on_start(io)
            self._settle_tares(service=False)
            if not self._tare_on_start_pending and not any(
                    w.future is None for w in self._tare_waits):
                self._tare_timer.cancel()

    def _settle_tares(self, service: bool) -> None:
        """Finish the service's tares (``service``) or the tare on start, where the window
        ended or the deadline passed (``_tare_lock`` held)."""
        io = self.io
        now = time.monotonic()
        grasp = self._known_grasp_state() if self._tare_waits else ""
        for wait in list(self._tare_waits):
            if (wait.future is not None) != service:
                continue
            result = io.tare_done(wait.previous) if io is not None else None
            if result is None and grasp in GRASP_RUNNING:
                # A grasp started inside the window (or its grasp/state reached this node
                # only after the request): the fingers move, the samples are no zero.
                self._tare_waits.remove(wait)
                if io is not None:
                    io.cancel_tare()
                self._finish_tare(wait, False, f"tare refused: a grasp is running (grasp/state "
                                  f"{grasp}) inside the tare window; the old zero stays")
                continue
            if result is None and now <= wait.deadline:
                continue
            self._tare_waits.remove(wait)
            if result is None:
                if io is not None:
                    io.cancel_tare()
                ok, message = False, (f"tare not finished within {TARE_SLACK_S:g} s of its "
                                      "window (no fingertip samples?): the old zero stays")
            elif result.ok:
                offsets = ", ".join(f"{o:.3f}" for o in result.offsets_n)
                ok, message = True, f"tared: offsets [{offsets}] N"
            else:
                ok, message = False, f"tare refused: {result.reason}; the old zero stays"
            self._finish_tare(wait, ok, message)

    def _try_tare_on_start(self, io: HandIO) -> None:
        # One instant for the freshness test and the tare's own checks: taken apart, a
        # stream that was fresh at the first could be stale at the second on a loaded host
        # (seen: "not tared on start: no fresh fingertip samples" 0.5 s after activation).
        now = time.monotonic()
        angles = {n: (r.position if r.fresh else None) for n, r in io.readings().items()}
        waiting = (io.last_raw_forces(now) is None or io.sensor.is_stale(now)
                   or any(angles.get(n) is None for n in names.FINGER_SERVOS))
        if waiting and now < self._tare_on_start_until:
            # no fresh samples or finger readings yet (the Nano boots, or resets as its port
            # opens; a bus cycle missed): wait
            return
        self._tare_on_start_pending = False
        problem = fingers_open(angles, self.tare_params["open_angles_rad"],
                               self.tare_params["tare_open_tolerance"], names.FINGER_SERVOS)
        if problem is None:
            problem = self._begin_tare("tare on start", None, now)
        if problem is not None:
            self._tare_ok = False
            self._tare_note = f"not tared on start: {problem}"
            self.get_logger().warning(f"{self._tare_note}; the configured offsets stay (call "
                                      f"{names.TARE} with the fingers open)")

    def _finish_tare(self, wait: _TareWait, ok: bool, message: str) -> None:
        self._tare_ok, self._tare_note = ok, f"{wait.why}: {message}"
        if ok:  # one severity per call site (rclpy refuses to change it between calls)
            self.get_logger().info(self._tare_note)
        else:
            self.get_logger().warning(self._tare_note)
        if wait.future is not None and not wait.future.done():
            wait.future.set_result((ok, message))

    def _end_tares(self, why: str) -> None:
        """Answer every waiting tare call (the driver stops or leaves active)."""
        with self._tare_lock:
            self._tare_on_start_pending = False
            for wait in self._tare_waits:
                self._finish_tare(wait, False, f"{why}: no tare")
            self._tare_waits.clear()
            if self.io is not None:
                self.io.cancel_tare()

    def _tare_task(self, stat: StatusBuilder) -> None:
        io = self.io
        offsets = io.tare_offsets() if io is not None else tuple(
            s.tare_n for s in self.calibration.sensors)
        for name, offset in zip(names.FINGER_SERVOS, offsets, strict=True):
            stat.add(f"{name}_offset_n", offset)
        stat.add("max_tare_n", self.calibration.max_tare_n)
        stat.add("tare_on_start", self.tare_params["tare_on_start"])
        stat.add("last", self._tare_note)
        if io is not None and io.tare_in_progress:
            stat.summary(OK, "taring")
        elif self._tare_ok is False:
            stat.summary(WARN, self._tare_note)
        else:
            stat.summary(OK, self._tare_note)


#: How long the sensor thread sleeps between reads of the link while nobody takes the forces
#: (no subscriber, no active in-process controller): well inside ``sensor_stale_timeout``.
IDLE_SENSOR_POLL_S = 0.02
SWITCH_INTERVAL_S = 0.0005  # [s] the GIL hand-over between the driver's threads


class Audience:
    """Whether a publisher has subscribers, asked of the middleware at most every
    ``every_s`` (the question is an rmw call; a new subscriber waits that long at most)."""

    def __init__(self, publisher: Any, every_s: float = 0.1) -> None:
        self._publisher = publisher
        self._every_s = every_s
        self._next = -float("inf")
        self._heard = False

    def __call__(self, now: float) -> bool:
        if now >= self._next:
            self._next = now + self._every_s
            self._heard = self._publisher.get_subscription_count() > 0
        return self._heard


def _set_stamp(header: Any, stamp_ns: int) -> None:
    """``header.stamp`` from nanoseconds, in place (no Time objects per message)."""
    stamp = header.stamp
    stamp.sec, stamp.nanosec = divmod(stamp_ns, 1_000_000_000)


def _seconds(stamp_ns: int) -> float:
    """A stamp in nanoseconds as seconds, the way a reader of its header computes them."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return sec + nanosec * 1e-9


def close_driver(node: DriverNode) -> None:
    """Stop the bus threads and relax the servos (``relax_on_shutdown``), in any state."""
    node.on_shutdown(None)  # type: ignore[arg-type]


class ServiceThread:
    """A node of the driver's own (``<driver>_<suffix>``, same namespace) spun by a thread of
    its own, for a service that must not wait in the executor's queue (the stop, behind a
    command flood) or must not hold it (the tare, through its averaging window)."""

    def __init__(self, parent: Node, suffix: str) -> None:
        self.node = Node(f"{parent.get_name()}_{suffix}", namespace=parent.get_namespace(),
                         context=parent.context, start_parameter_services=False)
        self._executor = SingleThreadedExecutor(context=parent.context)
        self._executor.add_node(self.node)
        self._spinning = threading.Event()
        self._spinning.set()
        self._thread = threading.Thread(target=self._spin, name=f"{suffix}-service",
                                        daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self._spinning.is_set() and self.node.context.ok():
            try:
                self._executor.spin_once(timeout_sec=0.2)
            except (ExternalShutdownException, KeyboardInterrupt):
                return

    def close(self) -> None:
        self._spinning.clear()
        self._thread.join(timeout=2.0)
        self._executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()


def main(args: list[str] | None = None) -> None:
    run_node(DriverNode, args, close=close_driver)


if __name__ == "__main__":
    main()
