"""Serialized templates (``bricard_hand_msgs_py.serialized``): what the driver publishes as
bytes reads back, through rclpy, as the message it stands for."""

from __future__ import annotations

import math

import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from bricard_hand_msgs_py import converters
from bricard_hand_msgs_py.serialized import SerializedTemplate, set_force_z, set_joint_arrays


def test_a_fingertip_force_reads_back_with_its_stamp_and_frame() -> None:
    template = SerializedTemplate(converters.fingertip_force(0.0, "left_finger_2_tip"), 1,
                                  set_force_z)
    for stamp_ns, force in ((1_800_000_000_000_000_123, 2.5), (5, -0.125), (0, 0.0)):
        msg = deserialize_message(template.fill(stamp_ns, (force,)), WrenchStamped)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(stamp_ns, 10**9)
        assert msg.header.frame_id == "left_finger_2_tip"
        assert msg.wrench.force.z == force
        assert (msg.wrench.force.x, msg.wrench.torque.z) == (0.0, 0.0)
        assert converters.stamp_seconds(msg.header.stamp) == pytest.approx(stamp_ns * 1e-9,
                                                                           abs=1e-6)


@pytest.mark.parametrize("size", [1, 6, 13])
def test_a_joint_state_reads_back_with_nan_for_passive_joints(size: int) -> None:
    msg = JointState(name=[f"prefix_joint_{k}" for k in range(size)])
    template = SerializedTemplate(msg, 3 * size, set_joint_arrays)
    positions = [0.1 * k - 0.3 for k in range(size)]
    velocities = [1.0] + [math.nan] * (size - 1)
    efforts = [-2.0] + [math.nan] * (size - 1)
    read = deserialize_message(template.fill(1_234_000_000_567, (*positions, *velocities,
                                                                  *efforts)), JointState)
    assert list(read.name) == msg.name
    assert (read.header.stamp.sec, read.header.stamp.nanosec) == (1234, 567)
    assert list(read.position) == positions
    assert read.velocity[0] == 1.0 and read.effort[0] == -2.0
    assert all(math.isnan(v) for v in [*read.velocity[1:], *read.effort[1:]])


def test_the_wrong_number_of_values_is_refused() -> None:
    template = SerializedTemplate(WrenchStamped(), 1, set_force_z)
    with pytest.raises(ValueError, match="2 values for a template of 1"):
        template.fill(0, (1.0, 2.0))


def test_a_setter_that_misses_its_fields_makes_no_template() -> None:
    with pytest.raises(ValueError, match="value 1: not found"):
        SerializedTemplate(WrenchStamped(), 2, set_force_z)  # writes one value of two
