"""``hand_node``: the driver, the kinematics node and the grasp controller in one process.

The same three nodes (names, topics, services, parameters, parameter files) as
``driver_node``, ``kinematics_node`` and ``grasp_node``, spun by one executor, the way
rclpy's composition examples run several nodes in a process.  Why: a contact travels
fingertip force -> grasp controller -> finger goal -> bus, and between three processes
that is two DDS deliveries, each waking another process on a shared CPU.  In one process
Fast DDS hands the messages over in memory (its intra-process delivery), and the two hops
cost a callback each.  ``bench/grasp.py --layouts separate,composed`` measures both.

Use the three executables instead when a node must be restarted on its own (a crashed
grasp controller then leaves the driver holding the hand).

    ros2 run bricard_hand_driver hand_node --ros-args -r __ns:=/bricard_hand \\
        --params-file config/hand.yaml
"""

from __future__ import annotations

from bricard_hand_kinematics.kinematics_node import KinematicsNode
from bricard_hand_msgs_py.runtime import run_nodes

from .driver_node import DriverNode, close_driver
from .grasp_node import GraspNode


def main(args: list[str] | None = None) -> None:
    drivers: list[DriverNode] = []

    def make_driver() -> DriverNode:
        drivers.append(DriverNode())
        return drivers[0]

    def make_grasp() -> GraspNode:
        node = GraspNode()
        node.attach_to_driver(drivers[0])
        return node

    # built in this order, closed in reverse: the grasp controller stops before the driver
    # relaxes the servos
    run_nodes([(make_driver, close_driver), (KinematicsNode, None), (make_grasp, None)], args)


if __name__ == "__main__":
    main()
