"""Entities made and destroyed on a spinning client node's own thread (``on_spin_thread``).

Destroyed from another thread while the node spins, a subscription under a wait in
progress makes rclpy raise ``InvalidHandle`` in the spinning thread (ros2/rclpy#1142); the
bench and the tests make and destroy theirs through ``on_spin_thread`` instead."""

from __future__ import annotations

import threading

import pytest
from std_msgs.msg import Float64

from bricard_hand_driver.stack import on_spin_thread, ros_client_node
from bricard_hand_msgs_py import qos


def test_it_returns_the_value_and_raises_the_error_of_the_call() -> None:
    with ros_client_node("test_on_spin_thread_value") as node:
        caller = threading.get_ident()
        assert on_spin_thread(node, threading.get_ident) != caller
        assert on_spin_thread(node, lambda: 42) == 42
        with pytest.raises(ZeroDivisionError):
            on_spin_thread(node, lambda: 1 / 0)


def test_subscriptions_come_and_go_under_traffic_without_an_error_in_the_spin_thread(
    capfd: pytest.CaptureFixture[str],
) -> None:
    topic = "test_on_spin_thread/traffic"
    with ros_client_node("test_on_spin_thread_churn") as node:
        pub = on_spin_thread(node, lambda: node.create_publisher(Float64, topic, qos.COMMAND))
        seen: list[float] = []
        for k in range(40):
            sub = on_spin_thread(node, lambda: node.create_subscription(
                Float64, topic, lambda m: seen.append(m.data), qos.COMMAND))
            pub.publish(Float64(data=float(k)))
            on_spin_thread(node, lambda s=sub: node.destroy_subscription(s))
        on_spin_thread(node, lambda: node.destroy_publisher(pub))
    err = capfd.readouterr().err
    assert "InvalidHandle" not in err and "Traceback" not in err, err[-2000:]
