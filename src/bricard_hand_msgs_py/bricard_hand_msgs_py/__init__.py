"""The Bricard hand's public ROS 2 interface: names, QoS, converters, diagnostics.

Only standard message packages are used, so any stack can drive the hand.  ``names`` is
importable without rclpy; the other modules need the ROS message packages.
"""
