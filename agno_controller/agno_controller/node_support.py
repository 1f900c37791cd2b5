"""What both nodes share: the state-topic QoS and a wall-clock source (main() uses agno_estimator.runtime)."""

from __future__ import annotations

from rclpy.clock import Clock, ClockType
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
