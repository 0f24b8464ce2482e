"""``grasp_controller`` node: force-feedback grasps on the driver's readings and goal path.

It feeds the pure grasp machine (:mod:`bricard_hand_driver.grasp`) with what the driver
publishes (finger angles and loads from joint_states, forces from finger_N/force, servo error
bits from /diagnostics), steps it the moment a bus cycle's set of fingertip forces is complete
(and on a timer, so timeouts and a silent stream are noticed), and publishes its commands:
finger goals on servo/targets, the palm preset on palm/mode_cmd, the state on grasp/state
(latched).  In ``hand_node``, one process with the driver, the readings and the finger goals
skip the executor (:meth:`GraspNode.attach_to_driver`, through the typed seam of
:mod:`.controller_interface`): every board sample reaches the node, a contact is stepped on
the sample that crossed the threshold, and the servo error bits come with each bus cycle.
What the node knows of the readings is :class:`~.grasp.input_tracker.InputTracker` (pure).
While no grasp runs (idle, empty, lost) the node takes no readings at all
(:meth:`GraspNode._set_listening`): its callbacks return at once, attached it is not an
active controller of the driver, and its timer is off.

Services: ``grasp``, ``release`` (std_srvs/Trigger) and ``grasp/stop`` (stop the grasp
sequence, fingers held where they are).  The action ``gripper_cmd``
(control_msgs/action/GripperCommand, where control_msgs is installed) carries out position /
max_effort goals on the same machine (:mod:`.grasp.gripper_command`): a service request made
while a goal runs ends that goal (aborted, "superseded"); a goal pre-empts a service's grasp
(``docs/gripper-action.md``).  The hand-wide ``stop`` belongs to the driver; when it is called
the driver announces it on ``stop_event`` and this node stops its sequence too, so no finger
goal follows a stop.  Parameters are declared with ranges and validated as a whole
in the on-set hook: a change that makes the parameter set inconsistent is refused with the
reason; a running grasp keeps the parameters it started with.  Every request (the three
services, parameter sets) is counted on ``/diagnostics`` (status
``grasp_controller: commands``: accepted, refused and why).
"""

from __future__ import annotations

import contextlib
import copy
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty, String
from std_srvs.srv import Trigger

from bricard_hand_kinematics.description import check_prefix
from bricard_hand_msgs_py import commands as reasons
from bricard_hand_msgs_py import converters, names, qos
from bricard_hand_msgs_py.commands import CommandCounter, CommandRefusedError
from bricard_hand_msgs_py.diagnostics import DiagnosticsPublisher
from bricard_hand_msgs_py.params import Param, declare_all
from bricard_hand_msgs_py.runtime import run_node

from .controller_interface import BusCycle, FingertipSample, ServoGoals
from .feetech.control_table import STS3215
from .feetech.units import rad_to_ticks
from .grasp import GraspController, GraspParams, Refusal, Reply
from .grasp import gripper_command as gc
from .grasp.input_tracker import InputTracker
from .grasp.machine import DORMANT_STATES
from .grasp.params import ALIASES, PARAM_SPECS
from .grasp.step_schedule import SAMPLE_STEP_RATE_HZ, STEP_RATE_HZ, StepSchedule

if TYPE_CHECKING:
    from rclpy.action.server import ServerGoalHandle

    from .driver_node import DriverNode

# control_msgs has no wheel on the Python package index: where it is missing the hand runs
# without the gripper_cmd action (one log line at start says why).
try:
    from control_msgs.action import GripperCommand
except ImportError as _exc:
    GripperCommand = None
    NO_GRIPPER_ACTION = f"control_msgs is not importable ({_exc})"
else:
    NO_GRIPPER_ACTION = ""

NODE_PARAMS = [
    Param("step_rate", STEP_RATE_HZ, "grasp machine step rate without new samples [Hz]", 10.0,
          1000.0),
    Param("sample_step_rate", SAMPLE_STEP_RATE_HZ, "highest step rate on new fingertip "
          "samples [Hz]; a force crossing the contact threshold is stepped at once", 10.0,
          2000.0),
    Param("stall_torque", STS3215.stall_torque_nm,
          "servo torque at full load, for effort -> load [N m]", 0.1, 100.0),
    # gripper_cmd
    Param("sensor_range", 15.0, "highest fingertip force the sensors measure [N] (the "
          "driver's sensor.finger_N.f_max_n): a gripper_cmd max_effort above it is rejected",
          0.5, 100.0),
    Param("gripper_feedback_rate", 20.0, "gripper_cmd feedback rate while a goal runs [Hz]",
          10.0, 100.0),
    Param("diagnostics_rate", 1.0, "/diagnostics rate [Hz]", 0.1, 10.0),
    Param("prefix", "", "the driver's prefix of joint names (its prefix parameter)"),
    Param("driver_name", names.DRIVER_NODE, "the name of this hand's driver node, in this "
          "node's namespace: only its /diagnostics are followed"),
]


def _grasp_params() -> list[Param]:
    defaults = GraspParams()
    out = []
    for field, spec in PARAM_SPECS.items():
        value = getattr(defaults, field)
        if isinstance(value, tuple):
            value = [float(v) for v in value]
            low = high = None
        else:
            value = int(value) if spec.integer else float(value)
            low, high = spec.low, spec.high
        unit = f" [{spec.unit}]" if spec.unit else ""
        out.append(Param(ALIASES.get(field, field), value, spec.description + unit, low, high))
    out.append(
        Param("palm_mode", defaults.palm_mode, "palm preset for the grasp: closed, half, open "
              "or auto (from object_size)")
    )
    return out


class GraspNode(Node):
    """Thin wiring of GraspController to the hand's public interface."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(names.GRASP_NODE, **kwargs)
        own = declare_all(self, NODE_PARAMS, read_only=True)  # read at start
        values = declare_all(self, _grasp_params())
        self._stall_torque = float(own["stall_torque"])
        prefix = check_prefix(own["prefix"])
        self._finger_of = {prefix + n: i for i, n in enumerate(names.FINGER_SERVOS)}
        self._finger_index = {n: i for i, n in enumerate(names.FINGER_SERVOS)}  # unprefixed
        # diagnostic_updater names a status "<node's full name>: <task>": this hand's driver
        # only, never another hand's in the same domain
        driver = f"{self.get_namespace().rstrip('/')}/{own['driver_name']}"
        # status name -> (is a palm servo, index): the palm's error bits count too
        self._servo_status = {f"{driver}: servo {n}": (n in names.PALM_SERVOS, i)
                              for group in (names.FINGER_SERVOS, names.PALM_SERVOS)
                              for i, n in enumerate(group)}
        self._palm_index = {n: i for i, n in enumerate(names.PALM_SERVOS)}  # unprefixed
        self.params = self._to_grasp_params(values)  # the defaults/YAML must be valid
        self._lock = threading.Lock()
        self.controller = GraspController(self.params, time.monotonic())
        n = len(names.FINGER_SERVOS)
        # The readings, their freshness and their driver-clock stamps (pure, under the lock)
        self.inputs = InputTracker()
        self._state = ""

        self._targets_pub = self.create_publisher(JointState, names.SERVO_TARGETS, qos.COMMAND)
        # Where finger goals go and whether anyone takes them: the topic, or a driver in this
        # process (attach_to_driver).
        self._send_targets: Callable[[list[str], list[float]], None] = self._publish_targets
        self._targets_unready: Callable[[], str | None] = self._no_target_subscriber
        self._mode_pub = self.create_publisher(String, names.PALM_MODE_CMD, qos.COMMAND)
        self._state_pub = self.create_publisher(String, names.GRASP_STATE, qos.LATCHED)
        # The readings are taken newest-only (the public STATE profile with a history of one):
        # a controller acts on the latest cycle, and on a loaded host a queue of old cycles
        # would only add their age to every reaction (measured: 50-100 ms, and joint_states
        # falling behind the forces).  The machine integrates over the time a sample stands
        # for, so a skipped cycle costs nothing.  Taken only while a grasp runs or a fault is
        # watched (_set_listening): an idle controller does no work per sample.
        self._latest = copy.copy(qos.STATE)
        self._latest.depth = 1
        # Over the topics the subscriptions stay (a subscription created at a grasp request
        # would wait for DDS discovery, seconds on a loaded host); dormant, their callbacks
        # return at once.
        self._listening = False
        # The running gripper_cmd goal: while one runs the readings are kept, even in a dormant
        # state, so that its end (fingers open, at the limit) is judged on what they show.
        self._gripper_active: _GripperGoal | None = None
        self._driver: DriverNode | None = None
        self._force_subs = [
            self._subscribe_readings(WrenchStamped, topic, lambda m, i=i: self._on_force(i, m))
            for i, topic in enumerate(names.FINGER_FORCES)
        ]
        self._joint_subs = [
            self._subscribe_readings(JointState, names.JOINT_STATES, self._on_joints),
            self._subscribe_readings(JointState, names.PALM_STATE, self._on_palm_state),
        ]
        self._diagnostics_sub = self.create_subscription(
            DiagnosticArray, names.DIAGNOSTICS, self._on_diagnostics, qos.DIAGNOSTICS
        )
        self._stop_event_sub = self.create_subscription(
            Empty, names.STOP_EVENT, lambda _msg: self._hand_wide_stop(), qos.COMMAND
        )
        self.create_service(Trigger, names.GRASP, self._on_grasp)
        self.create_service(Trigger, names.RELEASE, self._on_release)
        self.create_service(Trigger, names.GRASP_STOP, self._on_stop)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # When the machine steps and which goals a step sends: the rules the lockstep shares
        self._schedule = StepSchedule(1.0 / float(own["sample_step_rate"]),
                                      1.0 / own["step_rate"], rad_to_ticks, n)
        self._timer = self.create_timer(self._schedule.timer_period, self._on_timer)
        self._timer.cancel()  # runs while readings are taken
        self._add_command_diagnostics(float(own["diagnostics_rate"]))
        self._publish_state(self.controller.state.value, "started")
        self._init_gripper_action(own)

    def attach_to_driver(self, driver: DriverNode) -> None:
        """Share a process with the driver (hand_node): the contact path skips the executor.

        The node becomes the driver's in-process controller (:mod:`.controller_interface`,
        the methods :meth:`on_sample`, :meth:`on_cycle`, :meth:`on_stop`): the fingertip
        forces come straight from the driver's sensor thread, every board sample (the step
        that stops a closing ramp runs there, on the sample that crossed the threshold), the
        joint and palm readings and the servo error bits from its bus thread, and the finger
        goals go straight into the driver (``set_targets``), with its checks and limits: the
        executor is left with this node's timer and services, and no longer competes with
        the two threads for the interpreter.  A hand-wide stop stops this sequence before the
        driver writes its hold, so no goal of ours follows it.  Everything else (services,
        parameters, grasp/state, this node's diagnostics) stays on the ROS interface; the
        driver publishes the goals it took on servo/applied_targets.
        """
        with self._lock:
            listening = self._listening
            self._set_listening(False)
            self._driver = driver
            self._set_listening(listening)
        for sub in [*self._force_subs, *self._joint_subs]:
            self.destroy_subscription(sub)
        self._force_subs, self._joint_subs = [], []
        self.destroy_subscription(self._stop_event_sub)
        self.destroy_subscription(self._diagnostics_sub)  # the error bits come with the cycles
        driver.attach_controller(self)
        self._sensor_range = min(self._sensor_range,
                                 *(s.f_max_n for s in driver.calibration.sensors))
        self._send_targets = lambda servo_names, angles: driver.set_targets(
            ServoGoals.of(servo_names, angles))
        self._targets_unready = lambda: None if driver.is_active else "the driver is not active yet"

    def _set_listening(self, on: bool) -> None:
        """Take the driver's readings (a grasp runs, or a fault is watched) or none at all.

        Off in the dormant states (idle, empty, lost): no in-process listener (attached), the
        topic callbacks return at once (separate), no timer, so an idle controller does no
        work per sample.  On again at a
        grasp or release request, with every reading forgotten first (here and in the
        machine): the sensor ages and servo freshness start from "never seen", so preshaping
        waits for fresh readings instead of judging the hand by what it saw before it slept.
        Called with the lock held.
        """
        if on == self._listening:
            return
        self._listening = on
        driver = self._driver
        if on:
            self._forget_readings()
            if driver is not None:
                driver.activate_controller(self)
            self._timer.reset()
        else:
            self._timer.cancel()
            if driver is not None:
                driver.deactivate_controller(self)

    def _forget_readings(self) -> None:
        # attached, the error bits come with every cycle: forgotten with the readings
        self.inputs.forget(errors=self._driver is not None)
        self._schedule.forget()
        self.controller.forget_readings()

    def _publish_targets(self, servo_names: list[str], angles: list[float]) -> None:
        self._targets_pub.publish(converters.joint_state(
            servo_names, angles, stamp=self.get_clock().now().to_msg()))

    def _no_target_subscriber(self) -> str | None:
        if self._targets_pub.get_subscription_count() > 0:
            return None
        return f"no driver is subscribed to {names.SERVO_TARGETS} yet: try again shortly"

    def _unready(self) -> Refusal | None:
        """Whether finger goals would reach a driver now; refused as ``not ready`` if not."""
        unready = self._targets_unready()
        return None if unready is None else Refusal(reasons.NOT_READY, unready)

    # -- command counters ----------------------------------------------------------------------
    def _add_command_diagnostics(self, rate_hz: float) -> None:
        """Count every request from outside (services, parameter sets) on /diagnostics.

        Each refusal is counted under the reason code it carries from where it was decided
        (the grasp core, the parameter validation), never one read from its message.
        """
        self.commands = CommandCounter(
            refused=(reasons.BUSY, reasons.FAULT, reasons.NOT_READY, reasons.INVALID,
                     reasons.OUT_OF_RANGE, reasons.NOT_FINITE, reasons.WRONG_TYPE,
                     reasons.WRONG_LENGTH, reasons.READ_ONLY, reasons.UNKNOWN_NAME),
        )
        # the reason code of the parameter set being refused by our on-set hook, for
        # set_parameters_atomically to count (per thread: the hook runs inside that call)
        self._param_refusal = threading.local()
        self.diagnostics = DiagnosticsPublisher(
            self, hardware_id=f"bricard_hand {self.get_namespace()}")  # names the hand
        self.diagnostics.add_command_counter(self.commands)
        self.create_timer(1.0 / rate_hz, self.diagnostics.publish)

    def set_parameters_atomically(self, parameter_list: list[Parameter]) -> SetParametersResult:
        """Every parameter set from outside (both parameter services call this) is counted;
        the node's own sets at start-up do not come through here."""
        self._param_refusal.reason = None
        try:
            result = super().set_parameters_atomically(parameter_list)
        except ParameterNotDeclaredException:
            self.commands.refuse(reasons.UNKNOWN_NAME)
            raise
        if result.successful:
            self.commands.accept()
        else:
            ours = self._param_refusal.reason  # None: rclpy refused before our hook ran
            self.commands.refuse(ours if ours is not None else _descriptor_refusal(result.reason))
        return result

    # -- parameters ----------------------------------------------------------------------------
    @staticmethod
    def _to_grasp_params(values: dict[str, Any]) -> GraspParams:
        return GraspParams.from_ros_parameters(values)

    def _on_set_parameters(self, changes: list[Parameter]) -> SetParametersResult:
        """Validate the whole set with the change applied; refuse with the reason."""
        grasp_names = {ALIASES.get(f, f) for f in PARAM_SPECS} | {"palm_mode"}
        relevant = {p.name: p.value for p in changes if p.name in grasp_names}
        if not relevant:
            return SetParametersResult(successful=True)
        current = {n: self.get_parameter(n).value for n in grasp_names}
        current.update(relevant)
        try:
            new = self._to_grasp_params(current)
        except (ValueError, TypeError) as exc:
            self._param_refusal.reason = (
                exc.reason if isinstance(exc, CommandRefusedError) else reasons.INVALID)
            self.get_logger().warning(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:
            self.params = new
            self.controller.params = new  # used by the next grasp; a running one keeps its own
        return SetParametersResult(successful=True)

    # -- inputs --------------------------------------------------------------------------------
    def _subscribe_readings(self, msg_type: Any, topic: str,
                            handle: Callable[[Any], None]) -> Any:
        """A readings topic taken as bytes, deserialized only while listening: dormant, the
        controller does nothing with the driver's ~950 messages a second but drop them."""
        def on_bytes(data: bytes) -> None:
            if self._listening:
                handle(deserialize_message(data, msg_type))

        return self.create_subscription(msg_type, topic, on_bytes, self._latest, raw=True)

    def _on_force(self, i: int, msg: WrenchStamped) -> None:
        """One finger_N/force message (the topic); nothing while dormant."""
        if self._listening:
            self._on_forces([(i, float(msg.wrench.force.z), _stamp(msg.header))])

    def on_sample(self, sample: FingertipSample) -> None:
        """A whole board sample from an attached driver (every one of the board's samples,
        while active): at most one step for it, even when several fingers touch in it (one
        goal write, not three)."""
        self._on_forces([(i, force, sample.stamp_s) for i, force in enumerate(sample.forces_n)])

    def _on_forces(self, forces: list[tuple[int, float, float]]) -> None:
        """Fingertip forces ``(finger, force [N], driver stamp [s])``."""
        # Step once a sample's set of fingertips is complete, at most at sample_step_rate:
        # the machine's gains are per second, so stepping on every 1 kHz sample buys nothing
        # but load, and attached, on the driver's sensor thread, it kept the node's lock (and
        # with it the executor's timer, services and parameters) busy most of the time on a
        # loaded host.  Every sample still updates the readings, and a force crossing the
        # contact threshold is stepped at once: that step stops the closing ramp.  On the
        # topics, a finger whose message is late or lost is picked up by the next step.
        with self._lock:
            threshold = self.controller.machine.params.contact_threshold_n
            arrival = time.monotonic()
            touch = self.inputs.add_forces(forces, arrival, threshold)
            # idle, empty, lost, fault: the timer's steps are enough
            steps = self._schedule.sample_steps(arrival, complete=self.inputs.sample_complete,
                                                touch=touch, state=self.controller.state)
        if steps:
            self._step()

    def _on_joints(self, msg: JointState) -> None:
        if not self._listening:
            return
        fingers: dict[int, tuple[float, float]] = {}
        for name, pos, effort in zip(
            msg.name, msg.position, msg.effort or [0.0] * len(msg.name), strict=False
        ):
            i = self._finger_of.get(name)
            if i is not None:
                fingers[i] = (float(pos), abs(float(effort)) / self._stall_torque)
        with self._lock:
            self.inputs.add_joints(_stamp(msg.header), fingers, time.monotonic())

    def on_cycle(self, cycle: BusCycle) -> None:
        """One bus cycle of an attached driver (while active): the finger servos read in it,
        their error bits, and the palm height when it was measured."""
        if not self._listening:
            return
        fingers: dict[int, tuple[float, float]] = {}
        bits: dict[int, int] = {}
        palm_bits: dict[int, int] = {}
        for servo in cycle.servos:
            i = self._finger_index.get(servo.name)
            if i is not None:
                fingers[i] = (servo.position_rad, abs(servo.effort_nm) / self._stall_torque)
                bits[i] = servo.error_bits
            elif (p := self._palm_index.get(servo.name)) is not None:
                palm_bits[p] = servo.error_bits
        with self._lock:
            for i, error in bits.items():
                self.inputs.set_error_bits(i, error)
            for p, error in palm_bits.items():
                self.inputs.set_palm_error_bits(p, error)
            if cycle.servos:  # a cycle that read nothing says nothing about the fingers
                self.inputs.add_joints(cycle.stamp_s, fingers, time.monotonic())
            if cycle.palm_height_m is not None:
                self.inputs.set_palm_height(cycle.palm_height_m)

    def on_stop(self) -> None:
        """A hand-wide stop of an attached driver, before it writes its hold."""
        self._hand_wide_stop()

    def published_state(self) -> str:
        """grasp/state as published last (set before the message goes out)."""
        return self._state

    def _on_palm_state(self, msg: JointState) -> None:
        if not self._listening:
            return
        if len(msg.position) == len(names.PALM_STATE_NAMES):
            height = float(msg.position[names.PALM_STATE_NAMES.index("palm_l3")])
            with self._lock:
                self.inputs.set_palm_height(height)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            servo = self._servo_status.get(status.name)
            if servo is None:
                continue
            palm, i = servo
            for kv in status.values:
                if kv.key == "error_byte":
                    with contextlib.suppress(ValueError), self._lock:
                        bits = int(kv.value, 16)
                        if palm:
                            self.inputs.set_palm_error_bits(i, bits)
                        else:
                            self.inputs.set_error_bits(i, bits)

    # -- the machine ---------------------------------------------------------------------------
    def _on_timer(self) -> None:
        """Step when no sample has stepped the machine for a timer period: while samples
        come they step it, and a timer step beside them would only contend for the lock
        that a contact's step needs at once."""
        if self._schedule.timer_steps(time.monotonic()):
            self._step()

    def _step(self) -> None:
        with self._lock:
            now = time.monotonic()
            commands = self.controller.step(self.inputs.take_inputs(now), now)
            # Sent under the lock: steps run on two threads when attached to the driver (its
            # sensor thread, this node's executor), and a goal must never overtake a newer one.
            # A goal in the same servo step as the last one sent is not sent again: stepping
            # on every 1 kHz sample, a closing ramp moves less than a step per sample.
            goals = [(names.FINGER_SERVOS[i], g) for i, g in
                     self._schedule.stepped(now, commands.state, commands.finger_goals)]
            if goals:
                self._send_targets([n for n, _ in goals], [g for _, g in goals])
            if commands.palm_mode is not None:
                self._mode_pub.publish(String(data=commands.palm_mode))
            if commands.state != self._state:
                self._publish_state(commands.state, commands.reason)
            self._sleep_if_dormant()

    def _sleep_if_dormant(self) -> None:
        """Stop taking readings in a dormant state, unless a gripper_cmd goal still watches
        them (called with the lock held)."""
        machine = self.controller.machine
        if (machine.state in DORMANT_STATES and not machine.pending_entry
                and self._gripper_active is None):
            self._set_listening(False)

    def _publish_state(self, state: str, reason: str | None) -> None:
        self._state = state
        self._state_pub.publish(String(data=state))
        self.get_logger().info(f"grasp state: {state}" + (f" ({reason})" if reason else ""))

    # -- services ------------------------------------------------------------------------------
    def _reply(self, response: Trigger.Response, reply: Reply) -> Trigger.Response:
        response.success, response.message = reply
        if reply.reason is None:
            self.commands.accept()
        else:
            self.commands.refuse(reply.reason)
            self.get_logger().warning(f"request refused: {response.message}")
        self._step()  # the request's entry actions go out now, not at the next tick
        return response

    def _on_grasp(self, _req: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        # The preshape goals go out once: published before the driver has discovered this
        # node (right after start-up) they would be lost and the grasp would time out.
        unready = self._unready()
        if unready is not None:
            return self._reply(response, Reply.of(unready))
        with self._lock:
            self._set_listening(True)
            result = self.controller.request_grasp(time.monotonic(), self.params)
        return self._reply(response, result)

    def _on_release(self, _req: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            self._set_listening(True)
            result = self.controller.request_release(time.monotonic())
        return self._reply(response, result)

    def _on_stop(self, _req: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            result = self.controller.request_stop(time.monotonic())
        return self._reply(response, result)

    def _hand_wide_stop(self) -> None:
        """The driver's stop (announced on stop_event, or called by an attached driver before
        it writes the hold: the lock waits for a step in progress)."""
        with self._lock:
            _, message = self.controller.request_stop(time.monotonic())
        self.get_logger().info(f"hand-wide stop: {message}")
        self._step()


    # -- gripper_cmd: control_msgs/action/GripperCommand ------------------------------------
    def _init_gripper_action(self, own: dict[str, Any]) -> None:
        """The action server; goals are judged by :mod:`.grasp.gripper_command` (pure).

        One goal runs at a time: a new one pre-empts it (the old one is aborted).  Feedback
        and the end of a goal come from a timer at ``gripper_feedback_rate`` that runs only
        while a goal does; the execute coroutine waits on a future, so no executor thread is
        held.  A cancel holds the fingers where they are (as grasp/stop does).
        """
        self._sensor_range = float(own["sensor_range"])
        self._gripper_goals: dict[bytes, _GripperGoal] = {}
        if GripperCommand is None:
            self.get_logger().warning(f"{names.GRIPPER_CMD} action off: {NO_GRIPPER_ACTION}; "
                                      "install control_msgs (rosdep) for it")
            return
        self._gripper_server = ActionServer(
            self, GripperCommand, names.GRIPPER_CMD,
            execute_callback=self._gripper_execute,
            goal_callback=self._gripper_goal,
            handle_accepted_callback=self._gripper_accepted,
            cancel_callback=self._gripper_cancel,
        )
        self._gripper_timer = self.create_timer(1.0 / own["gripper_feedback_rate"],
                                                self._gripper_tick)
        self._gripper_timer.cancel()

    @staticmethod
    def _goal_of(request: Any) -> gc.GripperGoal:
        return gc.GripperGoal(float(request.command.position), float(request.command.max_effort))

    def _gripper_goal(self, request: Any) -> GoalResponse:
        """Accept or reject at goal time, logging what was wrong and what is allowed."""
        goal = self._goal_of(request)
        with self._lock:
            refusal = gc.check_goal(goal, self.params, self._sensor_range) or self._unready()
            if refusal is None:
                _, reply = gc.begin(self.controller, goal, self.params, time.monotonic(),
                                    dry_run=True)
                refusal = reply.refusal
        if refusal is not None:
            self.commands.refuse(refusal.reason)
            self.get_logger().warning(
                f"{names.GRIPPER_CMD} goal (position {goal.position!r} rad, max_effort "
                f"{goal.max_effort!r} N) rejected: {refusal.message}")
            return GoalResponse.REJECT
        self.commands.accept()
        return GoalResponse.ACCEPT

    def _gripper_accepted(self, handle: ServerGoalHandle) -> None:
        goal = self._goal_of(handle.request)
        with self._lock:
            self._set_listening(True)
            run, reply = gc.begin(self.controller, goal, self.params, time.monotonic())
        entry = _GripperGoal(handle, run, Future())
        old, self._gripper_active = self._gripper_active, entry
        self._gripper_goals[bytes(handle.goal_id.uuid)] = entry
        if old is not None:
            self._end_goal(old, gc.Outcome.ABORTED, "pre-empted by a newer goal")
        if run is None:  # the machine changed its mind since goal time (a fault came)
            self._end_goal(entry, gc.Outcome.ABORTED, reply.message)
        else:
            self.get_logger().info(
                f"{names.GRIPPER_CMD} goal: {run.kind.value} to {goal.position:g} rad at "
                f"{goal.max_effort:g} N: {reply.message}")
            self._step()  # the entry actions go out now
            self._gripper_timer.reset()
        handle.execute()

    def _gripper_cancel(self, handle: ServerGoalHandle) -> CancelResponse:
        entry = self._gripper_active
        if entry is None or entry.handle is not handle:
            return CancelResponse.REJECT  # finished already
        with self._lock:
            message = gc.cancel(self.controller, time.monotonic())
        self._step()
        self._end_goal(entry, gc.Outcome.CANCELED, f"canceled: {message}")
        return CancelResponse.ACCEPT

    def _gripper_tick(self) -> None:
        entry = self._gripper_active
        if entry is None or entry.run is None:
            self._gripper_timer.cancel()
            return
        with self._lock:
            outcome, st, reason = gc.judge(entry.run, self.controller)
        if outcome is gc.Outcome.RUNNING:
            entry.handle.publish_feedback(_gripper_msg(GripperCommand.Feedback(), st))
        else:
            self._end_goal(entry, outcome, reason, st)

    def _end_goal(self, entry: _GripperGoal, outcome: gc.Outcome, reason: str,
                  st: gc.GripperStatus | None = None) -> None:
        """Hand the goal's end to its execute coroutine (once)."""
        if self._gripper_active is entry:
            self._gripper_active = None
        if entry.future.done():
            return
        if st is None:
            with self._lock:
                st = gc.status(self.controller.machine, entry.run)
            st = gc.GripperStatus(st.position, st.effort, False, False)
        entry.future.set_result((outcome, st, reason))
        text = (f"{names.GRIPPER_CMD} goal {outcome.value}: {reason} (position "
                f"{st.position:.3f} rad, effort {st.effort:.2f} N, stalled {st.stalled}, "
                f"reached_goal {st.reached_goal})")
        # one severity per call site (rclpy refuses to change it between calls)
        if outcome is gc.Outcome.SUCCEEDED:
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)
        with self._lock:
            self._sleep_if_dormant()

    async def _gripper_execute(self, handle: ServerGoalHandle) -> Any:
        entry = self._gripper_goals[bytes(handle.goal_id.uuid)]
        outcome, st, _reason = await entry.future
        del self._gripper_goals[bytes(handle.goal_id.uuid)]
        if handle.is_active:
            if outcome is gc.Outcome.SUCCEEDED:
                handle.succeed()
            elif outcome is gc.Outcome.CANCELED and handle.is_cancel_requested:
                handle.canceled()
            else:
                handle.abort()
        return _gripper_msg(GripperCommand.Result(), st)


class _GripperGoal:
    """One accepted gripper_cmd goal: its handle, its run, and the future its end sets."""

    __slots__ = ("future", "handle", "run")

    def __init__(self, handle: ServerGoalHandle, run: gc.GoalRun | None, future: Future) -> None:
        self.handle, self.run, self.future = handle, run, future


def _gripper_msg(msg: Any, st: gc.GripperStatus) -> Any:
    """Fill a GripperCommand feedback or result."""
    msg.position, msg.effort = float(st.position), float(st.effort)
    msg.stalled, msg.reached_goal = bool(st.stalled), bool(st.reached_goal)
    return msg


def _descriptor_refusal(text: str) -> str:
    """The counter reason of a parameter set refused by rclpy's own descriptor checks
    (read-only, wrong type, outside a descriptor's range), read from rclpy's text.

    rclpy gives no code, only its ``SetParametersResult.reason`` ("Trying to set a read-only
    parameter", "Wrong parameter type", "Parameter ... out of range", "... not a valid
    step"), so this is the one place a reason is read from words; the grasp's own validation
    carries its code (:class:`~.grasp.params.GraspParamsError`).
    """
    lowered = text.lower()
    if "read-only" in lowered:
        return reasons.READ_ONLY
    if "type" in lowered:
        return reasons.WRONG_TYPE
    if "range" in lowered or "step" in lowered:
        return reasons.OUT_OF_RANGE
    return reasons.INVALID


def _stamp(header: Any) -> float:
    """A header stamp [s] on the driver's clock; the arrival time if it carries none."""
    stamp = converters.stamp_seconds(header.stamp)
    return stamp if stamp > 0.0 else time.time()


def main(args: list[str] | None = None) -> None:
    run_node(GraspNode, args)


if __name__ == "__main__":
    main()
