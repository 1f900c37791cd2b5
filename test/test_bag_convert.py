"""``agno-bag convert``: PX4's public SITL log (jMAVSim iris, 31 s at 50 Hz, actuator_motors logged at 10 Hz) -> a bag
of ours. Evaluated offline, the bag gives the log's own estimates; replayed into a live estimator node (with the
parameters eval uses for a 50-Hz log), every sample pairs with its control at once and the node publishes them."""

from pathlib import Path

import numpy as np
import pytest
from agno_estimator.estimator_node import EstimatorNode
from agno_sim_node.bag import main as agno_bag
from agno_sim_node.player import BagPlayer
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import ros_context, spin_until

ULOG = Path(__file__).parent / "data" / "ulog" / "sample_px4_events.ulg"
NS = 1_000_000_000
NAME = "agno_tuned"
LIVE_SECONDS = 5.0


def keys(t) -> np.ndarray:
    return np.round(np.asarray(t) * NS).astype(np.int64)


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    """(bag, eval of the bag's log.npz, eval of the ULog's log.npz, convert's output)."""
    root = tmp_path_factory.mktemp("bag_convert")
    bag = root / "bag"
    capture = pytest.MonkeyPatch()
    lines = []
    capture.setattr("builtins.print", lambda *a, **kw: lines.append(" ".join(str(x) for x in a)))
    try:
        assert agno_bag(["convert", str(ULOG), "-o", str(bag), "--vehicle", "jmavsim_iris"]) == 0
        converted_lines = list(lines)
        for source, out in ((bag, root / "bag_eval"), (ULOG, root / "ulog_eval")):
            assert agno_bag(["eval", str(source), "--vehicle", "jmavsim_iris", "--estimators", NAME, "--no-figures",
                             "--out", str(out)]) == 0
    finally:
        capture.undo()
    return (bag, dict(np.load(root / "bag_eval" / "log.npz")), dict(np.load(root / "ulog_eval" / "log.npz")),
            converted_lines)


def test_convert_prints_what_it_read_and_wrote(converted):
    bag, _, ulog, lines = converted
    n = len(ulog["t"])
    assert n == 1558
    assert lines[0].startswith(f"agno-bag convert: {ULOG} -> {bag} (mcap): {3 * n - 1} messages, {n} samples")
    assert any(line.strip().startswith("input: actuator_motors:") for line in lines)
    # a control per sample but the first (stamped at the previous sample), /clock beside every odometry
    assert [line.strip() for line in lines[-3:]] == [f"/agno/odom: {n}", f"/clock: {n}", f"/agno/control: {n - 1}"]


def test_the_bag_evaluates_to_the_logs_estimates(converted):
    _, from_bag, from_ulog, _ = converted
    # The ULog's 7 NaN rows (the position stream starts late and ends early) are not in the bag's run: they are
    # refused at conversion, as the node refuses them. Every other row is estimated in both, the same.
    index = {k: i for i, k in enumerate(keys(from_ulog["t"]).tolist())}
    rows = [index[k] for k in keys(from_bag["t"]).tolist()]
    assert len(rows) == 1551 == int(from_ulog[f"published_{NAME}"].sum()) == int(from_bag[f"published_{NAME}"].sum())
    assert from_ulog[f"published_{NAME}"][rows].all()
    for name in ("eta", "eta_dot", "u", f"estimate_{NAME}", f"estimate_world_{NAME}"):
        worst = float(np.max(np.abs(from_bag[name] - from_ulog[name][rows])))
        assert worst < 1e-9, (name, worst)
    # not a trivial agreement: on the ground the estimate is the support force (f_z up to m g = 7.85 N)
    assert float(np.max(from_bag[f"estimate_world_{NAME}"][:, 2])) > 5.0


def test_replayed_into_a_live_node_the_bag_gives_the_offline_estimates(converted):
    bag, from_bag, _, _ = converted
    t = from_bag["t"]
    published = from_bag[f"published_{NAME}"] & (t <= t[0] + LIVE_SECONDS)
    expected = dict(zip(keys(t[published]).tolist(), from_bag[f"estimate_world_{NAME}"][published]))
    assert len(expected) == 251  # 0.088 .. 5.088 s
    with ros_context() as (context, executor):
        # eval's timing for a 50-Hz log (evaluation.default_timing(0.02)); control_timeout 5 s, so that a control
        # arriving after its odometry still pairs exactly on a loaded machine: stale_pairs below counts the samples
        # that found no control stamped at the previous sample (with the log's own 10-Hz input stamps in the bag
        # instead, 46 of the first 60 did)
        estimator = EstimatorNode(context=context, namespace="/agno", parameter_overrides=[
            Parameter("estimator", value=NAME), Parameter("vehicle", value="jmavsim_iris"),
            Parameter("dt", value=0.02), Parameter("max_gap", value=0.2), Parameter("max_control_age", value=0.1),
            Parameter("control_timeout", value=5.0)])
        sink = Node("sink", context=context)
        live = {}
        sink.create_subscription(WrenchStamped, f"/agno/wrench/{NAME}", lambda m: live.setdefault(
            m.header.stamp.sec * NS + m.header.stamp.nanosec,
            [m.wrench.force.x, m.wrench.force.y, m.wrench.force.z, m.wrench.torque.z]), 1000)
        player = BagPlayer(bag, fast=True, topics=["/agno/odom", "/agno/control"], wait_for_subscribers=1,
                           context=context)
        for node in (estimator, sink, player):
            executor.add_node(node)
        assert spin_until(executor, lambda: set(expected) <= set(live), timeout=60), len(live)
        stats = estimator.stats()
    assert stats["stale_pairs"] == 0 and stats["exact_pairs"] >= len(expected)
    assert stats["odometry_non_finite"] == 5  # the log's first 5 rows, before the position stream starts
    worst = max(float(np.max(np.abs(np.subtract(live[k], expected[k])))) for k in expected)
    print(f"\nlive vs offline, {len(expected)} samples: worst {worst:.3g}; exact pairs {stats['exact_pairs']}, "
          f"stale {stats['stale_pairs']}")
    assert worst < 1e-9, worst
    extra = sorted(k for k in live if k <= keys(t[0] + LIVE_SECONDS) and k not in expected)
    assert not extra, extra[:5]
