"""What both nodes share: the state-topic QoS, a wall-clock source and the main() runner."""

from __future__ import annotations

import sys
from collections.abc import Callable

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

STATE_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10,
                       durability=DurabilityPolicy.VOLATILE)
"""State topics (odom, wrench_estimate, desired, reference, commands, control): reliable, because the
lockstep loop must reproduce the offline run sample for sample and a dropped estimate/reference/command
would change (or stall) it; keep-last 10, enough for short bursts (StampPairing holds up to 8 pending
odometry messages) while bounding memory and latency; volatile, since an old state sample is useless to
a late joiner. A best-effort publisher would not match these subscriptions, by design."""

DIAGNOSTICS_PERIOD = 1.0  # s, steady (wall) clock: ~1 Hz whatever the simulation speed


def steady_clock() -> Clock:
    return Clock(clock_type=ClockType.STEADY_TIME)


def run(make_node: Callable[[], Node], args: list[str] | None = None) -> int:
    """rclpy.init, spin ``make_node()`` until Ctrl-C / SIGTERM / external shutdown, clean up. Exit status 0
    (also when the signal comes during start-up), or 2 if the node refused its start-up parameters."""
    rclpy.init(args=args)  # installs rclpy's SIGINT and SIGTERM handlers: they shut the context down
    executor = node = None
    status = 0
    try:
        executor = SingleThreadedExecutor()
        node = make_node()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as err:
        if not rclpy.ok():
            pass  # the context was shut down (signal) while starting up: not an error
        elif isinstance(err, ValueError):  # invalid start-up parameters (ParameterTable says why)
            print(f"error: {err}", file=sys.stderr)
            status = 2
        else:
            raise
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status
