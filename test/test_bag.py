"""agno-bag: bags that survive checkpoints and kills, the recorder (counts, bytes, QoS, late topics), a recorded
lockstep run (replayed into a fresh estimator, looped, evaluated offline) and the recorder process under
SIGINT and SIGKILL. Every bag is opened with rosbags and, independently, with the mcap library."""

import json
import os
import signal
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from agno_estimator.estimator_node import EstimatorNode
from agno_msgs_free_pkg.metrics import metrics_table
from agno_msgs_free_pkg.scenarios import MeasurementNoise, get_scenario
from agno_msgs_free_pkg.simulation import run_closed_loop
from agno_sim_node.bag import main as agno_bag
from agno_sim_node.bag import read_bag_run
from agno_sim_node.bagfile import CheckpointWriter, reindex
from agno_sim_node.player import BagPlayer
from agno_sim_node.recorder import BagRecorder
from geometry_msgs.msg import WrenchStamped
from mcap.reader import make_reader
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from ros_helpers import ros_context, spin_until
from rosbags.interfaces import QosReliability
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import String
from test_system_in_process import run_system

BIN = Path(sys.executable).parent
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
DURATION = 2.0


def bag_messages(path: Path) -> dict[str, list[bytes]]:
    with Reader(path) as reader:
        out = {c.topic: [] for c in reader.connections}
        for conn, _, data in reader.messages():
            out[conn.topic].append(bytes(data))
    return out


def mcap_count(path: Path) -> int:
    """Messages in the bag's MCAP file, read by the mcap library (not rosbags)."""
    (storage,) = path.glob("*.mcap")
    with storage.open("rb") as stream:
        return sum(1 for _ in make_reader(stream).iter_messages())


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_checkpointed_bag_is_complete_to_its_last_checkpoint_before_close(tmp_path, storage):
    writer = CheckpointWriter(tmp_path / "bag", storage)
    writer.open()
    conn = writer.add_connection("/x", "std_msgs/msg/String", typestore=TYPESTORE)
    data = [serialize_message(String(data=f"m{i}")) for i in range(150)]
    for i, raw in enumerate(data[:100]):
        writer.write(conn, i, raw)
    writer.checkpoint()
    for i, raw in enumerate(data[100:]):
        writer.write(conn, 100 + i, raw)
    # Not closed (as after a SIGKILL now): what was checkpointed is there, the rest was only in memory.
    assert bag_messages(tmp_path / "bag")["/x"] == data[:100]
    if storage == "mcap":
        assert mcap_count(tmp_path / "bag") == 100
    writer.close()
    assert bag_messages(tmp_path / "bag")["/x"] == data
    if storage == "mcap":
        assert mcap_count(tmp_path / "bag") == 150


def test_recorder_writes_what_was_published_byte_for_byte(tmp_path):
    """A typed topic (subscribed before its publisher exists) and a topic that appears later (found by
    discovery); every message arrives, as published; QoS and type hash are in the metadata."""
    with ros_context() as (context, executor):
        recorder = BagRecorder(tmp_path / "bag", ["/typed:nav_msgs/msg/Odometry", "/late"], context=context,
                               discovery_period=0.05)
        executor.add_node(recorder)
        source = Node("source", context=context)
        executor.add_node(source)
        odom_pub = source.create_publisher(Odometry, "/typed", 10)
        assert spin_until(executor, lambda: odom_pub.get_subscription_count() == 1)
        sent = {"/typed": [], "/late": []}
        for i in range(200):
            msg = Odometry()
            msg.header.stamp.sec, msg.pose.pose.position.x = i, 0.5 * i
            sent["/typed"].append(serialize_message(msg))
            odom_pub.publish(msg)
            executor.spin_once(timeout_sec=0)
        late_pub = source.create_publisher(String, "/late", 10)
        assert spin_until(executor, lambda: late_pub.get_subscription_count() == 1)
        for i in range(50):
            late_pub.publish(String(data=f"late {i}"))
            sent["/late"].append(serialize_message(String(data=f"late {i}")))
        assert spin_until(executor, lambda: recorder.received == {"/typed": 200, "/late": 50})
        odom_hash = str(source.get_publishers_info_by_topic("/typed")[0].topic_type_hash)
        assert recorder.close(executor) == {"/typed": 200, "/late": 50}
    # Compared as messages: the CDR padding bytes of a serialization are not initialized, so equal messages may
    # differ there.
    recorded = bag_messages(tmp_path / "bag")
    for topic, cls in (("/typed", Odometry), ("/late", String)):
        assert [deserialize_message(m, cls) for m in recorded[topic]] == [deserialize_message(m, cls)
                                                                         for m in sent[topic]]
    with Reader(tmp_path / "bag") as reader:
        conns = {c.topic: c for c in reader.connections}
    assert conns["/typed"].digest == odom_hash == TYPESTORE.hash_rihs01("nav_msgs/msg/Odometry")
    for conn in conns.values():
        (qos,) = conn.ext.offered_qos_profiles
        assert qos.reliability == QosReliability.RELIABLE
    assert mcap_count(tmp_path / "bag") == 250


def test_a_typed_topic_follows_a_best_effort_publisher_that_appears_later(tmp_path):
    """Subscribed (reliable) before its publisher exists; the publisher turns out best-effort, which a reliable
    subscription never matches: the recorder subscribes again best-effort and records it."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    with ros_context() as (context, executor):
        recorder = BagRecorder(tmp_path / "bag", ["/sensor:std_msgs/msg/String"], context=context,
                               discovery_period=0.05)
        source = Node("sensor_source", context=context)
        for node in (recorder, source):
            executor.add_node(node)
        pub = source.create_publisher(String, "/sensor", QoSProfile(depth=100,
                                                                    reliability=ReliabilityPolicy.BEST_EFFORT))
        assert spin_until(executor, lambda: pub.get_subscription_count() == 1)
        for i in range(20):
            pub.publish(String(data=str(i)))
        assert spin_until(executor, lambda: recorder.received["/sensor"] == 20)
        recorder.close(executor)
    with Reader(tmp_path / "bag") as reader:
        (conn,) = reader.connections
    assert conn.msgcount == 20 and conn.ext.offered_qos_profiles[0].reliability.name == "BEST_EFFORT"


# ---------------------------------------------------------------------------- a recorded lockstep run

@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """paper70[:2 s] in lockstep with agno (driver) and ekf, recorded by a BagRecorder in the same executor."""
    bag = tmp_path_factory.mktemp("lockstep") / "bag"
    with ros_context() as (context, executor):
        recorder = BagRecorder(bag, ["/odom:nav_msgs/msg/Odometry", "/control:geometry_msgs/msg/WrenchStamped",
                                     "/wrench/truth:geometry_msgs/msg/WrenchStamped",
                                     "/wrench/agno:geometry_msgs/msg/WrenchStamped"], context=context)
        got, _ = run_system(context, executor, estimators=("agno", "ekf"), extra=[recorder], duration=DURATION)
        counts = recorder.close(executor)
    return bag, got, counts


def test_the_recorded_run_holds_every_step(recorded):
    bag, got, counts = recorded
    messages = bag_messages(bag)
    assert {t: len(m) for t, m in messages.items()} == counts
    steps = round(DURATION / 0.01) + 1
    for topic in ("/odom", "/wrench/truth", "/wrench/agno"):
        stamps = {deserialize_message(m, Odometry if topic == "/odom" else WrenchStamped).header.stamp.nanosec
                  + 10**9 * deserialize_message(m, Odometry if topic == "/odom" else WrenchStamped).header.stamp.sec
                  for m in messages[topic]}
        assert len(stamps) == steps, topic  # re-sends repeat a stamp; none is missing
    recorded_agno = {}
    for raw in messages["/wrench/agno"]:
        msg = deserialize_message(raw, WrenchStamped)
        stamp = round(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, 9)
        recorded_agno[stamp] = [msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z, msg.wrench.torque.z]
    assert recorded_agno == got["agno"]
    assert mcap_count(bag) == sum(counts.values())


def test_eval_on_the_bag_equals_the_offline_closed_loop(recorded, tmp_path):
    bag, _, _ = recorded
    run, topics, refused = read_bag_run(bag)
    assert topics == {"odom": "/odom", "control": "/control", "truth": "/wrench/truth"} and refused == {}
    named, _, _ = read_bag_run(bag, odom="/odom", control="/control", truth="/wrench/truth")  # topic options
    np.testing.assert_array_equal(named.eta, run.eta)
    with pytest.raises(ValueError, match="--control /wrench/agno_x: no geometry_msgs/msg/WrenchStamped topic"):
        read_bag_run(bag, control="/wrench/agno_x")
    offline = run_closed_loop(get_scenario("paper70").shortened(DURATION), ["agno", "ekf"], noise=MeasurementNoise(),
                              rng=np.random.default_rng(0))
    once = np.r_[True, np.diff(run.t) > 0]  # lockstep re-sends repeat a stamp (eval scores them once)
    np.testing.assert_allclose(run.t[once], offline.t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.u[once], offline.u, rtol=0, atol=1e-12)
    assert agno_bag(["eval", str(bag), "--estimators", "agno,ekf", "--out", str(tmp_path / "eval")]) == 0
    table = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    expected = metrics_table(offline.truth_world, offline.estimates_world, {})
    for name in ("agno", "ekf"):
        assert table[name]["rmse"] == pytest.approx(expected[name]["rmse"], rel=0, abs=1e-9)
    assert {p.name for p in (tmp_path / "eval").iterdir()} >= {"metrics.json", "log.npz", "log.csv",
                                                               "wrench_estimates.png"}


def collect_estimates(context, executor, bag, *, loop=False, condition=None, clock=False):
    """Replay odom + control of ``bag`` into a fresh agno EstimatorNode (with ``clock``: /clock from the bag and
    use_sim_time); returns (estimates in arrival order as (stamp ns, [fx, fy, fz, mz])), estimator node, player)."""
    estimator = EstimatorNode(context=context, parameter_overrides=[Parameter("control_timeout", value=5.0),
                                                                    Parameter("use_sim_time", value=clock)])
    sink = Node("sink", context=context)
    out = []
    sink.create_subscription(WrenchStamped, "/wrench/agno", lambda m: out.append(
        (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
         [m.wrench.force.x, m.wrench.force.y, m.wrench.force.z, m.wrench.torque.z])), 1000)
    player = BagPlayer(bag, fast=True, loop=loop, topics=["/odom", "/control"], wait_for_subscribers=1,
                       clock=clock, context=context)
    for node in (estimator, sink, player):
        executor.add_node(node)
    done = condition or (lambda: player.finished and len({s for s, _ in out}) == round(DURATION / 0.01) + 1)
    assert spin_until(executor, lambda: done(out, player) if condition else done(), timeout=60), len(out)
    return out, estimator, player


@pytest.mark.parametrize("clock", [False, True], ids=["wall clock", "use_sim_time on the bag's /clock"])
def test_replay_into_a_fresh_estimator_gives_the_recorded_estimates(recorded, clock):
    bag, got, _ = recorded
    with ros_context() as (context, executor):
        out, estimator, player = collect_estimates(context, executor, bag, clock=clock)
        if clock:  # the node's ROS time is the bag's: /clock = each played message's recorded time
            with Reader(bag) as reader:
                last = max(ts for c, ts, _ in reader.messages() if c.topic in ("/odom", "/control"))
            assert spin_until(executor, lambda: estimator.get_clock().now().nanoseconds == last, 5.0)
    replayed = dict((round(s * 1e-9, 9), v) for s, v in out)
    assert set(replayed) == set(got["agno"])
    worst = max(max(abs(a - b) for a, b in zip(replayed[s], got["agno"][s])) for s in replayed)
    assert worst < 1e-9, worst
    messages = bag_messages(bag)
    assert player.published == {"/odom": len(messages["/odom"]), "/control": len(messages["/control"])}


def test_looped_replay_resets_the_estimator_and_repeats_the_estimates(recorded):
    bag, _, _ = recorded
    steps = round(DURATION / 0.01) + 1
    with ros_context() as (context, executor):
        out, estimator, player = collect_estimates(
            context, executor, bag, loop=True,
            condition=lambda out, player: player.loops >= 1 and len(dict(out)) == steps
            and sum(1 for s, _ in out if s == max(dict(out))) >= 2)
        resets = estimator.counts["resets"]
    first, second = {}, {}
    for stamp, values in out:
        (second if stamp in first and len(first) == steps else first).setdefault(stamp, values)
    assert resets >= 1
    assert len(second) == steps and all(np.allclose(first[s], second[s], rtol=0, atol=1e-12) for s in first)


# ---------------------------------------------------------------------------- the recorder process, signalled

def start_recorder(bag: Path, storage: str) -> subprocess.Popen:
    return subprocess.Popen([str(BIN / "agno-bag"), "record", "/agno_bag_test:std_msgs/msg/String", "-o", str(bag),
                             "--storage", storage, "--flush-interval", "0.2"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def checkpointed(bag: Path) -> int:
    """Messages metadata.yaml reports (the recorder rewrites it at every checkpoint)."""
    try:
        text = (bag / "metadata.yaml").read_text()
    except OSError:
        return -1
    return next((int(line.split(":")[1]) for line in text.splitlines() if line.strip().startswith("message_count")),
                -1)


@contextmanager
def recorder_and_source(bag: Path, storage: str):
    """An `agno-bag record` process on /agno_bag_test and a publisher it has matched: yields (process, executor,
    publisher, publish(range)); the process is killed at the end if it still runs."""
    proc = start_recorder(bag, storage)
    try:
        with ros_context() as (context, executor):
            node = Node("bag_test_source", context=context)
            executor.add_node(node)
            pub = node.create_publisher(String, "/agno_bag_test", 1000)  # holds the whole burst
            assert spin_until(executor, lambda: pub.get_subscription_count() == 1, timeout=30)

            def publish(numbers, checkpointed_at_least=None):
                for i in numbers:
                    pub.publish(String(data=str(i)))
                if checkpointed_at_least is not None:
                    assert spin_until(executor, lambda: checkpointed(bag) >= checkpointed_at_least, timeout=30), \
                        checkpointed(bag)

            yield proc, publish
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)


@pytest.mark.parametrize(("storage", "sig"), [("mcap", signal.SIGINT), ("sqlite3", signal.SIGINT),
                                             ("mcap", signal.SIGTERM)])
def test_recorder_process_stopped_by_a_signal_closes_the_bag_with_every_message(tmp_path, storage, sig):
    bag = tmp_path / "bag"
    with recorder_and_source(bag, storage) as (proc, publish):
        publish(range(300), checkpointed_at_least=300)
        proc.send_signal(sig)
        output = proc.communicate(timeout=30)[0]
    assert proc.returncode == 0, output
    assert "300 messages on 1 topics" in output and "DDS-reported lost: 0" in output, output
    assert [deserialize_message(m, String).data for m in bag_messages(bag)["/agno_bag_test"]] == [
        str(i) for i in range(300)]
    if storage == "mcap":
        assert mcap_count(bag) == 300


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_sigkilled_recorder_leaves_a_bag_readable_to_its_last_checkpoint(tmp_path, storage):
    bag = tmp_path / "bag"
    with recorder_and_source(bag, storage) as (proc, publish):
        publish(range(200), checkpointed_at_least=200)
        publish(range(200, 260))
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    as_left = [deserialize_message(m, String).data for m in bag_messages(bag)["/agno_bag_test"]]
    assert 200 <= len(as_left) <= 260 and as_left == [str(i) for i in range(len(as_left))]
    counts = reindex(bag)
    assert counts == {"/agno_bag_test": len(as_left)}
    assert [deserialize_message(m, String).data for m in bag_messages(bag)["/agno_bag_test"]] == as_left
    if storage == "mcap":
        assert mcap_count(bag) == len(as_left)
