"""Shared helpers for the rclpy tests: a private Context per test and spinning until a condition."""

from __future__ import annotations

import gc
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node


@contextmanager
def ros_context(domain_id: int | None = None) -> Iterator[tuple[Context, SingleThreadedExecutor]]:
    """rclpy initialised on a private Context (DDS domain ``domain_id``, default ROS_DOMAIN_ID) with its own
    executor; everything is torn down after."""
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    executor = SingleThreadedExecutor(context=context)
    try:
        yield context, executor
    finally:
        for node in list(executor.get_nodes()):
            executor.remove_node(node)
            node.destroy_node()
        # Also every node of this context a test made but did not add to the executor: a node outlives its
        # context's shutdown in the DDS graph (its participant stays), so later tests of the session would
        # see it (measured: a leaked node was still listed 3 s after shutdown).
        for obj in gc.get_objects():
            if isinstance(obj, Node) and obj.context is context and obj.handle is not None:
                obj.destroy_node()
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
