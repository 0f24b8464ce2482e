"""``grasp_controller`` node: force-feedback grasps through the public topics only.

It feeds the pure grasp machine (:mod:`bricard_hand_driver.grasp`) with what the driver
publishes (finger angles and loads from joint_states, forces from finger_N/force, servo error
bits from /diagnostics), steps it the moment a new force sample arrives (and on a timer, so
timeouts and a silent stream are noticed), and publishes its commands: finger goals on
servo/targets, the palm preset on palm/mode_cmd, the state on grasp/state (latched).

Services: ``grasp``, ``release`` (std_srvs/Trigger) and ``grasp/stop`` (stop the grasp
sequence, fingers held where they are).  The hand-wide ``stop`` belongs to the driver; when it
is called the driver announces it on ``stop_event`` and this node stops its sequence too, so
no finger goal follows a stop.  Parameters are declared with ranges and validated as a whole
in the on-set hook: a change that makes the parameter set inconsistent is refused with the
reason; a running grasp keeps the parameters it started with.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty, String
from std_srvs.srv import Trigger

from bricard_hand_msgs_py import converters, names, qos
from bricard_hand_msgs_py.params import Param, declare_all
from bricard_hand_msgs_py.runtime import run_node

from .grasp import FingerInput, GraspController, GraspInputs, GraspParams
from .grasp.params import PARAM_SPECS

#: ROS parameter names of the grasp fields the issue and README name; others keep their field
#: name (units in the descriptors).
ALIASES = {
    "target_force_n": "target_force",
    "contact_threshold_n": "contact_threshold",
    "closing_speed_rad_s": "close_speed",
    "object_size_m": "object_size",
    "preshape_timeout_s": "preshape_timeout",
    "closing_timeout_s": "closing_timeout",
    "squeeze_timeout_s": "squeeze_timeout",
    "hold_timeout_s": "hold_timeout",
    "release_timeout_s": "release_timeout",
    "sensor_timeout_s": "sensor_timeout",
    "servo_timeout_s": "servo_timeout",
}
FIELD_OF = {ros: field for field, ros in ALIASES.items()}
NODE_PARAMS = [
    Param("step_rate", 100.0, "grasp machine step rate without new samples [Hz]", 10.0, 1000.0),
    Param("stall_torque", 1.9, "servo torque at full load, for effort -> load [N m]", 0.1, 100.0),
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
        own = declare_all(self, NODE_PARAMS)
        values = declare_all(self, _grasp_params())
        self._stall_torque = float(own["stall_torque"])
        self.params = self._to_grasp_params(values)  # the defaults/YAML must be valid
        self._lock = threading.Lock()
        self.controller = GraspController(self.params, time.monotonic())
        n = len(names.FINGER_SERVOS)
        self._force = [math.nan] * n
        self._force_at = [-math.inf] * n
        self._force_new = [False] * n
        self._angle: list[float | None] = [None] * n
        self._load = [0.0] * n
        self._angle_new = [False] * n
        self._error_bits = [0] * n
        self._state = ""

        self._targets_pub = self.create_publisher(JointState, names.SERVO_TARGETS, qos.COMMAND)
        self._mode_pub = self.create_publisher(String, names.PALM_MODE_CMD, qos.COMMAND)
        self._state_pub = self.create_publisher(String, names.GRASP_STATE, qos.LATCHED)
        for i, topic in enumerate(names.FINGER_FORCES):
            self.create_subscription(
                WrenchStamped, topic, lambda m, i=i: self._on_force(i, m), qos.STATE
            )
        self.create_subscription(JointState, names.JOINT_STATES, self._on_joints, qos.STATE)
        self.create_subscription(
            DiagnosticArray, names.DIAGNOSTICS, self._on_diagnostics, qos.DIAGNOSTICS
        )
        self.create_subscription(Empty, names.STOP_EVENT, self._on_stop_event, qos.COMMAND)
        self.create_service(Trigger, names.GRASP, self._on_grasp)
        self.create_service(Trigger, names.RELEASE, self._on_release)
        self.create_service(Trigger, names.GRASP_STOP, self._on_stop)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(1.0 / own["step_rate"], self._step)
        self._publish_state(self.controller.state.value, "started")

    # -- parameters ----------------------------------------------------------------------------
    @staticmethod
    def _to_grasp_params(values: dict[str, Any]) -> GraspParams:
        fields = {FIELD_OF.get(k, k): v for k, v in values.items()}
        return GraspParams.from_mapping(fields)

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
            self.get_logger().warning(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:
            self.params = new
            self.controller.params = new  # used by the next grasp; a running one keeps its own
        return SetParametersResult(successful=True)

    # -- inputs --------------------------------------------------------------------------------
    def _on_force(self, i: int, msg: WrenchStamped) -> None:
        with self._lock:
            self._force[i] = float(msg.wrench.force.z)
            self._force_at[i] = time.monotonic()
            self._force_new[i] = True
        self._step()

    def _on_joints(self, msg: JointState) -> None:
        with self._lock:
            for name, pos, effort in zip(
                msg.name, msg.position, msg.effort or [0.0] * len(msg.name), strict=False
            ):
                if name in names.FINGER_SERVOS:
                    i = names.FINGER_SERVOS.index(name)
                    self._angle[i] = float(pos)
                    self._load[i] = abs(float(effort)) / self._stall_torque
                    self._angle_new[i] = True

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            for i, finger in enumerate(names.FINGER_SERVOS):
                if status.name.endswith(f"servo {finger}"):
                    for kv in status.values:
                        if kv.key == "error_byte":
                            with contextlib.suppress(ValueError):
                                self._error_bits[i] = int(kv.value, 16)

    # -- the machine ---------------------------------------------------------------------------
    def _step(self) -> None:
        with self._lock:
            now = time.monotonic()
            fingers = tuple(
                FingerInput(
                    force_n=self._force[i],
                    force_fresh=self._force_new[i],
                    angle_rad=self._angle[i],
                    load=self._load[i],
                    responding=self._angle_new[i],
                    error_bits=self._error_bits[i],
                )
                for i in range(len(names.FINGER_SERVOS))
            )
            self._force_new = [False] * len(fingers)
            self._angle_new = [False] * len(fingers)
            inputs = GraspInputs(fingers, sensor_age_s=now - min(self._force_at))
            commands = self.controller.step(inputs, now)
        goals = [(n, g) for n, g in zip(names.FINGER_SERVOS, commands.finger_goals, strict=True)
                 if g is not None]
        if goals:
            self._targets_pub.publish(
                converters.joint_state([n for n, _ in goals], [g for _, g in goals])
            )
        if commands.palm_mode is not None:
            self._mode_pub.publish(String(data=commands.palm_mode))
        if commands.state != self._state:
            self._publish_state(commands.state, commands.reason)

    def _publish_state(self, state: str, reason: str | None) -> None:
        self._state = state
        self._state_pub.publish(String(data=state))
        self.get_logger().info(f"grasp state: {state}" + (f" ({reason})" if reason else ""))

    # -- services ------------------------------------------------------------------------------
    def _reply(self, response: Trigger.Response, result: tuple[bool, str]) -> Trigger.Response:
        response.success, response.message = result
        if not response.success:
            self.get_logger().warning(f"request refused: {response.message}")
        self._step()  # the request's entry actions go out now, not at the next tick
        return response

    def _on_grasp(self, _req: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            result = self.controller.request_grasp(time.monotonic(), self.params)
        return self._reply(response, result)

    def _on_release(self, _req: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            result = self.controller.request_release(time.monotonic())
        return self._reply(response, result)

    def _on_stop(self, _req: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            result = self.controller.request_stop(time.monotonic())
        return self._reply(response, result)

    def _on_stop_event(self, _msg: Empty) -> None:
        with self._lock:
            ok, message = self.controller.request_stop(time.monotonic())
        self.get_logger().info(f"hand-wide stop: {message}")
        self._step()


def main(args: list[str] | None = None) -> None:
    run_node(GraspNode, args)


if __name__ == "__main__":
    main()
