"""Latency odometry-in -> estimate-out of the agno EstimatorNode beside a bare relay node, same run.

    python test/bench/bench_estimator_latency.py [--samples 2000] [--estimator agno]

One process, one SingleThreadedExecutor holding a driver node, the estimator node and a relay node (it
subscribes Odometry and republishes a WrenchStamped at once, the floor for any rclpy node on this
machine). Per step k the driver publishes the control stamped t_{k-1} (untimed, spun until received, as
in lockstep), then one Odometry to each of the two nodes in alternating order, each timed from publish to
the output's arrival in the driver's callback. The samples are a noisy paper70 closed loop of the core.
Machines are shared and noisy: read the ratio (goal: estimator <= 1.2x relay), not the microseconds.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # never leave this machine
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # test/ros_helpers

import numpy as np  # noqa: E402
from agno_estimator.estimator_node import STATE_QOS, EstimatorNode  # noqa: E402
from agno_msgs_free_pkg.estimators import make_estimator  # noqa: E402
from agno_msgs_free_pkg.scenarios import MeasurementNoise, get_scenario  # noqa: E402
from agno_msgs_free_pkg.simulation import run_closed_loop  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from ros_helpers import ros_context, spin_until  # noqa: E402

from agno_estimator import conversions as cv  # noqa: E402


class Relay(Node):
    """Odometry in, a WrenchStamped with the same stamp out, nothing else."""

    def __init__(self, **kwargs) -> None:
        super().__init__("latency_relay", **kwargs)
        self._pub = self.create_publisher(WrenchStamped, "relay/wrench", STATE_QOS)
        self.create_subscription(Odometry, "relay/odom", self._on_odom, STATE_QOS)

    def _on_odom(self, msg: Odometry) -> None:
        out = WrenchStamped()
        out.header.stamp, out.header.frame_id = msg.header.stamp, "world"
        self._pub.publish(out)


def summary(us: np.ndarray) -> str:
    return (f"median {np.median(us):7.1f}  mean {us.mean():7.1f}  p90 {np.percentile(us, 90):7.1f}  "
            f"p99 {np.percentile(us, 99):7.1f}  us")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--warmup", type=int, default=100)
    parser.add_argument("--estimator", default="agno")
    args = parser.parse_args()
    n = args.samples + args.warmup
    log = run_closed_loop(get_scenario("paper70").shortened(n * 0.01 + 0.01), [args.estimator],
                          driver=args.estimator, noise=MeasurementNoise(), rng=np.random.default_rng(0))
    stamps = [cv.stamp_from_ns(k * 10_000_000) for k in range(n)]
    odoms = [cv.odometry_from_state(s, e, d) for s, e, d in zip(stamps, log.eta_meas, log.eta_dot_meas)]
    controls = [cv.input_to_control(s, u) for s, u in zip(stamps, log.u[1:])]

    with ros_context() as (context, executor):
        est = EstimatorNode(context=context, default_estimator=args.estimator,
                            parameter_overrides=[Parameter("control_timeout", value=1.0)])
        relay = Relay(context=context)
        driver = Node("latency_driver", context=context)
        for node in (est, relay, driver):
            executor.add_node(node)
        arrived: dict[str, float] = {}
        pub = {"estimator": driver.create_publisher(Odometry, "odom", STATE_QOS),
               "relay": driver.create_publisher(Odometry, "relay/odom", STATE_QOS)}
        control = driver.create_publisher(WrenchStamped, "control", STATE_QOS)
        driver.create_subscription(WrenchStamped, est.wrench_topic,
                                   lambda _m: arrived.__setitem__("estimator", time.perf_counter()), STATE_QOS)
        driver.create_subscription(WrenchStamped, "relay/wrench",
                                   lambda _m: arrived.__setitem__("relay", time.perf_counter()), STATE_QOS)
        assert spin_until(executor, lambda: all(p.get_subscription_count() for p in (*pub.values(), control))
                          and est._publisher.get_subscription_count() and relay._pub.get_subscription_count()), \
            "timed out"

        latency = {"estimator": [], "relay": []}
        for k in range(n):
            if k:
                before = est.stats()["controls_received"]
                control.publish(controls[k - 1])
                assert spin_until(executor, lambda: est.stats()["controls_received"] > before), "timed out"
            for target in (("estimator", "relay") if k % 2 else ("relay", "estimator")):
                arrived.pop(target, None)
                start = time.perf_counter()
                pub[target].publish(odoms[k])
                assert spin_until(executor, lambda: target in arrived), "timed out"
                if k >= args.warmup:
                    latency[target].append(arrived[target] - start)
        stats = est.stats()
    assert stats["exact_pairs"] == n and stats["stale_pairs"] == 0, stats

    # The node's own work per sample, outside ROS: conversions + core update + output message.
    work_us = np.inf
    for _ in range(3):  # best of 3
        core = make_estimator(args.estimator)
        start = time.perf_counter()
        for k in range(n):
            t, eta, eta_dot = cv.odometry_to_state(odoms[k])
            u = cv.control_to_input(controls[k - 1]) if k else log.u[0]
            cv.wrench_to_msg(stamps[k], core.update(t, eta, eta_dot, u), eta[3:], "world")
        work_us = min(work_us, 1e6 * (time.perf_counter() - start) / n)

    us = {name: 1e6 * np.array(v) for name, v in latency.items()}
    print(f"odometry -> estimate latency, {args.samples} samples each, interleaved in one executor")
    print(f"  {args.estimator + ' node':<14}{summary(us['estimator'])}")
    print(f"  {'relay node':<14}{summary(us['relay'])}")
    ratio_median = np.median(us["estimator"]) / np.median(us["relay"])
    ratio_mean = us["estimator"].mean() / us["relay"].mean()
    print(f"  ratio estimator/relay: median {ratio_median:.2f}x, mean {ratio_mean:.2f}x (goal <= 1.2x)")
    print(f"  conversions + core update + output message alone (no ROS): {work_us:.1f} us/sample")


if __name__ == "__main__":
    main()
