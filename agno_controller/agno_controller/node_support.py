"""What both nodes share: the diagnostics period and a wall-clock source (QoS and main(): agno_estimator.runtime)."""

from __future__ import annotations

from rclpy.clock import Clock, ClockType

DIAGNOSTICS_PERIOD = 1.0  # s, steady (wall) clock: ~1 Hz whatever the simulation speed


def steady_clock() -> Clock:
    return Clock(clock_type=ClockType.STEADY_TIME)
