"""Shared helpers for the rclpy tests: a private Context per test and spinning until a condition."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor


@contextmanager
def ros_context() -> Iterator[tuple[Context, SingleThreadedExecutor]]:
    """rclpy initialised on a private Context with its own executor; everything is torn down after."""
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    try:
        yield context, executor
    finally:
        for node in list(executor.get_nodes()):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.shutdown(context=context)


def spin_until(executor: SingleThreadedExecutor, condition: Callable[[], bool], timeout: float = 10.0) -> bool:
    """Spin until condition() is true or timeout (s, wall) expires; returns condition()."""
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    return condition()


def pose_twist_of(msg) -> tuple:
    """The raw fields of a nav_msgs/Odometry as (position, quaternion [w, x, y, z], v_body, omega_body)
    arrays, to compare with model.pose_twist_from_eta."""
    import numpy as np

    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    return (np.array([p.x, p.y, p.z]), np.array([q.w, q.x, q.y, q.z]), np.array([lin.x, lin.y, lin.z]),
            np.array([ang.x, ang.y, ang.z]))
