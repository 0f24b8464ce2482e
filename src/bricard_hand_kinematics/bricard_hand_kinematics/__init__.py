"""Bricard palm kinematics (pure core), palm cable transmission and the palm analysis tool.

The core modules (:mod:`.bricard`, :mod:`.transmission`) need only numpy; the ROS node and
the figures live in their own modules and are not imported here.
"""

from .bricard import JOINT_NAMES, LINKS, LOOP_ORDER, OMEGA, BricardPalm, eq8_beta_branches
from .transmission import SERVO_ANGLE_RANGE, PalmTransmission, ServoCalibration

__all__ = [
    "JOINT_NAMES",
    "LINKS",
    "LOOP_ORDER",
    "OMEGA",
    "SERVO_ANGLE_RANGE",
    "BricardPalm",
    "PalmTransmission",
    "ServoCalibration",
    "eq8_beta_branches",
]
