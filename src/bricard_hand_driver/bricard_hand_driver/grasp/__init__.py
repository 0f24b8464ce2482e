"""The grasp controller's pure core: parameters and the state machine (no rclpy, I/O or clock)."""

from .machine import (
    FingerInput,
    GraspCommands,
    GraspController,
    GraspInputs,
    GraspMachine,
    GraspState,
    initial_machine,
    request_grasp,
    request_release,
    request_stop,
    step,
)
from .params import PALM_MODES, PARAM_SPECS, GraspParams, GraspParamsError, ParamSpec
from .refusal import Refusal, Reply

__all__ = [
    "PALM_MODES",
    "PARAM_SPECS",
    "FingerInput",
    "GraspCommands",
    "GraspController",
    "GraspInputs",
    "GraspMachine",
    "GraspParams",
    "GraspParamsError",
    "GraspState",
    "ParamSpec",
    "Refusal",
    "Reply",
    "initial_machine",
    "request_grasp",
    "request_release",
    "request_stop",
    "step",
]
