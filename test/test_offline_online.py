"""Offline = online: a bag with injected faults (NaN odometry, a re-send, a 0.3-s gap, a stretch in the ZXY
singular band) evaluated offline (agno-bag eval's path: read_bag_run + evaluate) gives the estimates, and the
counters, that a live estimator node publishes when the same bag is replayed into it."""

import numpy as np
import pytest
from agno_estimator.conversions import input_to_control, stamp_from_ns
from agno_estimator.estimator_node import EstimatorNode
from agno_msgs_free_pkg.evaluation import evaluate
from agno_msgs_free_pkg.metrics import world_channels
from agno_msgs_free_pkg.scenarios import MeasurementNoise, get_scenario
from agno_msgs_free_pkg.simulation import run_closed_loop
from agno_msgs_free_pkg.vehicles import load_vehicle
from agno_sim_node.bag import read_bag_run
from agno_sim_node.bagfile import CheckpointWriter
from agno_sim_node.conversions import odometry_msg
from agno_sim_node.player import BagPlayer
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from ros_helpers import ros_context, spin_until
from rosbags.typesys import Stores, get_typestore

NAN_ROWS = (30, 31, 150)
GAP = range(100, 130)  # odometry lost for 0.3 s (> max_gap 0.1 s); the controls go on
SINGULAR = range(200, 206)  # roll 88 deg: inside the 84.3..90 deg band
RESENT = 60


@pytest.fixture(scope="module")
def faulty_bag(tmp_path_factory):
    """A 3-s noisy closed loop as a lockstep bag (odometry t_k, then the control stamped t_k that acts over
    (t_k, t_k+1]), with the faults above."""
    log = run_closed_loop(get_scenario("paper70").shortened(3.0), ["agno"], noise=MeasurementNoise(),
                          rng=np.random.default_rng(5))
    eta, eta_dot = log.eta_meas.copy(), log.eta_dot_meas.copy()
    eta[list(SINGULAR), 3] = np.radians(88.0)
    bag = tmp_path_factory.mktemp("offline_online") / "bag"
    writer = CheckpointWriter(bag)
    writer.open()
    typestore = get_typestore(Stores.ROS2_JAZZY)
    odom = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=typestore)
    control = writer.add_connection("/control", "geometry_msgs/msg/WrenchStamped", typestore=typestore)
    clock = 0
    for k in range(len(log.t)):
        stamp = round(log.t[k] * 1e9)
        if k not in GAP:
            msg = odometry_msg(stamp, eta[k], eta_dot[k])
            if k in NAN_ROWS:
                msg.pose.pose.position.x = float("nan")
            for _ in range(2 if k == RESENT else 1):
                clock += 1
                writer.write(odom, clock, serialize_message(msg))
        if k + 1 < len(log.t):
            clock += 1
            writer.write(control, clock, serialize_message(input_to_control(stamp_from_ns(stamp), log.u[k + 1])))
    writer.close()
    return bag


def test_offline_evaluation_equals_the_live_node_on_a_faulty_bag(faulty_bag):
    run, _, refused = read_bag_run(faulty_bag)
    offline = evaluate(run, ["agno"], load_vehicle("paper_carrier"))
    published = offline.published["agno"]
    expected = {round(run.t[k] * 1e9): world_channels(offline.estimates["agno"][k], run.eta[k, 3:])
                for k in np.flatnonzero(published)}
    counts = {**offline.counts["agno"], **refused}
    assert counts["odometry_non_finite"] == len(NAN_ROWS) and counts["duplicates_ignored"] == 1
    assert counts["gap_reinits"] == 1 and counts["withheld_singular_attitude"] == len(SINGULAR)

    with ros_context() as (context, executor):
        estimator = EstimatorNode(context=context, parameter_overrides=[Parameter("control_timeout", value=5.0)])
        sink = Node("sink", context=context)
        live = {}
        sink.create_subscription(WrenchStamped, "/wrench/agno", lambda m: live.setdefault(
            m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
            [m.wrench.force.x, m.wrench.force.y, m.wrench.force.z, m.wrench.torque.z]), 1000)
        player = BagPlayer(faulty_bag, fast=True, topics=["/odom", "/control"], wait_for_subscribers=1,
                           context=context)
        for node in (estimator, sink, player):
            executor.add_node(node)
        assert spin_until(executor, lambda: player.finished and len(live) >= len(expected), timeout=60), len(live)
        node_counts = dict(estimator.counts)
    assert set(live) == set(expected)
    worst = max(float(np.max(np.abs(np.subtract(live[s], expected[s])))) for s in expected)
    assert worst < 1e-9, worst
    for key in ("samples", "odometry_non_finite", "duplicates_ignored", "gap_reinits", "withheld_singular_attitude",
                "withheld_no_control", "withheld_stale_control", "too_close"):
        assert node_counts.get(key, 0) == counts.get(key, 0), key
