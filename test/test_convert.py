"""FlightLog -> rosbag2 bag (agno_sim_node.convert.write_flight_bag): the bag read back by independent readers (the
mcap library and sqlite3 with rclpy's deserializer, values checked against hand-built poses), by our read_bag_run,
and replayed by agno-bag's player into a live estimator, which must give the offline estimates."""

import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from agno_estimator.estimator_node import EstimatorNode
from agno_msgs_free_pkg.evaluation import FlightLog, RecordedRun, evaluate
from agno_msgs_free_pkg.scenarios import MeasurementNoise, get_scenario
from agno_msgs_free_pkg.simulation import run_closed_loop
from agno_msgs_free_pkg.vehicles import load_vehicle
from agno_sim_node.bag import read_bag_run
from agno_sim_node.convert import write_flight_bag
from agno_sim_node.foreign import read_foreign_bag
from agno_sim_node.player import BagPlayer
from agno_sim_node.px4 import read_ulog
from geometry_msgs.msg import WrenchStamped
from mcap.reader import make_reader
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from ros_helpers import ros_context, spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from test_foreign_bags import mavros_messages, write_bag

NS = 1_000_000_000
ULOG = Path(__file__).parent / "data" / "ulog" / "sample_px4_events.ulg"
X500 = load_vehicle("x500")
TYPES = {"/agno/odom": Odometry, "/agno/control": WrenchStamped, "/clock": Clock, "/agno/rotor_input": JointState}


def raw_messages(bag, storage) -> dict[str, list[tuple[int, bytes]]]:
    """topic -> [(bag time ns, CDR bytes)] in file order, read without rosbags."""
    out: dict[str, list[tuple[int, bytes]]] = {}
    if storage == "mcap":
        (path,) = bag.glob("*.mcap")
        with path.open("rb") as stream:
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
                out.setdefault(channel.topic, []).append((message.log_time, message.data))
    else:
        (path,) = bag.glob("*.db3")
        with sqlite3.connect(path) as db:
            rows = db.execute("SELECT topics.name, messages.timestamp, messages.data FROM messages JOIN topics ON "
                              "messages.topic_id = topics.id ORDER BY messages.id").fetchall()
        for topic, timestamp, data in rows:
            out.setdefault(topic, []).append((timestamp, bytes(data)))
    return out


def file_order(bag, storage) -> list[tuple[str, int]]:
    """(topic, header or clock stamp ns) of every message in the order the file holds them (a player's order)."""
    if storage == "mcap":
        (path,) = bag.glob("*.mcap")
        with path.open("rb") as stream:
            items = [(c.topic, m.data) for _, c, m in make_reader(stream).iter_messages(log_time_order=False)]
    else:
        (path,) = bag.glob("*.db3")
        with sqlite3.connect(path) as db:
            items = db.execute("SELECT topics.name, messages.data FROM messages JOIN topics ON messages.topic_id = "
                               "topics.id ORDER BY messages.id").fetchall()
    out = []
    for topic, raw in items:
        msg = deserialize_message(bytes(raw), TYPES[topic])
        out.append((topic, msg.clock.sec * NS + msg.clock.nanosec if topic == "/clock" else stamp_ns(msg)))
    return out


def decoded(bag, storage):
    return {topic: [(t, deserialize_message(raw, TYPES[topic])) for t, raw in items]
            for topic, items in raw_messages(bag, storage).items()}


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def quaternion_zxy(phi, theta, psi):
    """[w, x, y, z] of R = Rz(psi) Rx(phi) Ry(theta), by the Hamilton product of the three axis rotations."""
    def mul(a, b):
        w1, x1, y1, z1 = a
        w2, x2, y2, z2 = b
        return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)
    qz = (math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2))
    qx = (math.cos(phi / 2), math.sin(phi / 2), 0.0, 0.0)
    qy = (math.cos(theta / 2), 0.0, math.sin(theta / 2), 0.0)
    return mul(mul(qz, qx), qy)


def small_log() -> FlightLog:
    """10 samples at 50 Hz from t = 3 s: yawed 90 deg, rolled 0.1 rad, moving +x in the world; row 4 NaN (odometry),
    row 6 NaN (input)."""
    n = 10
    t = 3.0 + 0.02 * np.arange(n)
    eta = np.array([[0.5 * k, 1.0, 2.0, 0.1, 0.0, math.pi / 2] for k in range(n)])
    eta_dot = np.array([[1.0, 0.0, 0.0, 0.0, 0.0, 0.3]] * n)
    u = np.array([[20.0 + k, 0.1, -0.2, 0.05 * k] for k in range(n)])
    eta[4] = np.nan
    u[6, 2] = np.nan
    return FlightLog(RecordedRun(t, eta, eta_dot, u, name="small"), X500)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_the_bag_holds_rep105_odometry_stamped_controls_and_clock(tmp_path, storage):
    log = small_log()
    speeds_t = log.run.t[:3] - 0.005
    speeds = np.array([[600.0, 610.0, 620.0, 630.0]] * 3)
    counts = write_flight_bag(log, tmp_path / "bag", storage, rotor_speeds=(speeds_t, speeds))
    assert counts == {"/agno/odom": 10, "/clock": 10, "/agno/control": 9, "/agno/rotor_input": 3}
    msgs = decoded(tmp_path / "bag", storage)
    t_ns = [round(x * NS) for x in log.run.t]
    odom = msgs["/agno/odom"]
    assert [stamp_ns(m) for _, m in odom] == [t for t, _ in odom] == t_ns
    for k, (_, m) in enumerate(odom):
        assert (m.header.frame_id, m.child_frame_id) == ("world", "base_link")
        p, q, v, w = m.pose.pose.position, m.pose.pose.orientation, m.twist.twist.linear, m.twist.twist.angular
        if k == 4:
            assert math.isnan(p.x) and math.isnan(q.w)  # written as it is
            continue
        assert (p.x, p.y, p.z) == (0.5 * k, 1.0, 2.0)
        expected = quaternion_zxy(0.1, 0.0, math.pi / 2)
        sign = 1.0 if q.w * expected[0] > 0 else -1.0
        np.testing.assert_allclose([sign * q.w, sign * q.x, sign * q.y, sign * q.z], expected, atol=1e-12)
        # World velocity +x seen from a body yawed 90 deg and rolled 0.1 rad: body x is world +y, so v_body =
        # R^T (1, 0, 0) = (0, -cos 0.1, sin 0.1); omega = Theta xi_dot with only psi_dot = 0.3: Theta's third
        # column (-cos(phi) sin(theta), sin(phi), cos(phi) cos(theta)) * 0.3 (erratum 2).
        np.testing.assert_allclose([v.x, v.y, v.z], [0.0, -math.cos(0.1), math.sin(0.1)], atol=1e-12)
        np.testing.assert_allclose([w.x, w.y, w.z], [0.0, 0.3 * math.sin(0.1), 0.3 * math.cos(0.1)], atol=1e-12)
    # u[k] stamped t_{k-1} (applied over (t_{k-1}, t_k]), none for row 0; frame base_link, force.z = T; in the
    # file after odometry k-1 and before odometry k, as the node pairs them (StampPairing "previous").
    control = msgs["/agno/control"]
    assert [stamp_ns(m) for _, m in control] == [t for t, _ in control] == t_ns[:-1]
    state = [(topic, stamp) for topic, stamp in file_order(tmp_path / "bag", storage) if topic != "/agno/rotor_input"]
    expected = [("/agno/odom", t_ns[0]), ("/clock", t_ns[0])]
    for k in range(1, 10):
        expected += [("/agno/control", t_ns[k - 1]), ("/agno/odom", t_ns[k]), ("/clock", t_ns[k])]
    assert state == expected
    for k, (_, m) in enumerate(control, start=1):
        got = [m.wrench.force.z, m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z]
        np.testing.assert_array_equal(got, log.run.u[k])  # NaN included (row 6)
        assert m.header.frame_id == "base_link" and m.wrench.force.x == m.wrench.force.y == 0.0
    assert [m.clock.sec * NS + m.clock.nanosec for _, m in msgs["/clock"]] == t_ns
    joints = msgs["/agno/rotor_input"]
    assert [m.name for _, m in joints] == [["rotor_0", "rotor_1", "rotor_2", "rotor_3"]] * 3
    assert [list(m.velocity) for _, m in joints] == speeds.tolist()
    assert [stamp_ns(m) for _, m in joints] == [round(x * NS) for x in speeds_t]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_read_bag_run_gives_the_log_back(tmp_path, storage):
    log = small_log()
    write_flight_bag(log, tmp_path / "bag", storage)
    run, topics, refused = read_bag_run(tmp_path / "bag", vehicle=X500.to_params())
    assert topics == {"odom": "/agno/odom", "control": "/agno/control", "truth": None}
    assert refused == {"odometry_non_finite": 1}  # row 4, refused as the estimator node refuses it
    kept = [k for k in range(10) if k != 4]
    np.testing.assert_allclose(run.t, log.run.t[kept], rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.eta, log.run.eta[kept], rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.eta_dot, log.run.eta_dot[kept], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(run.u[1:], log.run.u[kept[1:]])  # each row's own input, NaN of row 6 included
    np.testing.assert_array_equal(run.u[0], [X500.mass * X500.g, 0.0, 0.0, 0.0])  # no control before row 0: hover
    np.testing.assert_allclose(run.control_t[1:], log.run.t[[k - 1 for k in kept[1:]]], rtol=0, atol=1e-12)


def test_a_logs_own_control_stamps_give_way_to_the_nodes_pairing(tmp_path):
    """ESC telemetry at 25 Hz beside 50-Hz odometry, 4 ms before every other sample, none before row 2: each row
    from 2 on gets a control of its own stamped at the previous sample (what the live node pairs it with), rows
    0 and 1 none (no control in force yet)."""
    log = small_log()
    t = log.run.t
    control_t = np.array([np.nan, np.nan, *(t[k - k % 2] - 0.004 for k in range(2, 10))])
    u = log.run.u.copy()
    u[3::2] = u[2::2]  # the same control, held over two rows
    held = FlightLog(RecordedRun(t, log.run.eta, log.run.eta_dot, u, name="held", control_t=control_t), X500)
    counts = write_flight_bag(held, tmp_path / "bag")
    control = decoded(tmp_path / "bag", "mcap")["/agno/control"]
    t_ns = [round(x * NS) for x in t]
    assert counts["/agno/control"] == 8 and [stamp_ns(m) for _, m in control] == t_ns[1:9]
    for k, (_, m) in enumerate(control, start=2):
        np.testing.assert_array_equal([m.wrench.force.z, m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z],
                                      u[k])
    run, _, refused = read_bag_run(tmp_path / "bag", vehicle=X500.to_params())
    kept = [k for k in range(10) if k != 4]  # row 4's NaN odometry is refused, its stamp still pairs row 5
    assert refused == {"odometry_non_finite": 1}
    np.testing.assert_allclose(run.control_t, [np.nan, np.nan, *(t[k - 1] for k in kept[2:])], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(run.u[2:], u[kept[2:]])
    np.testing.assert_array_equal(run.u[:2], [[X500.mass * X500.g, 0.0, 0.0, 0.0]] * 2)  # hover: no control yet


def test_a_log_before_time_zero_or_with_bad_rotor_speeds_is_refused(tmp_path):
    log = small_log()
    early = FlightLog(RecordedRun(log.run.t - 3.5, log.run.eta, log.run.eta_dot, log.run.u, name="early"), X500)
    with pytest.raises(ValueError, match=r"early: odometry: row 0 at t = -0.5 s is before time 0"):
        write_flight_bag(early, tmp_path / "a")
    with pytest.raises(ValueError, match=r"rotor_speeds must be stamps \(M,\) and speeds \(M, 4\)"):
        write_flight_bag(log, tmp_path / "b", rotor_speeds=(np.zeros(2), np.zeros((2, 3))))
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_a_log_whose_time_steps_back_is_written_in_its_own_order(tmp_path):
    log = small_log()
    t = log.run.t.copy()
    t[5:] -= 0.5  # a restart: stamps step back at row 5
    t[8] = t[7]  # and row 8 re-sends row 7
    write_flight_bag(FlightLog(RecordedRun(t, log.run.eta, log.run.eta_dot, log.run.u, name="restart"), X500),
                     tmp_path / "bag")
    msgs = decoded(tmp_path / "bag", "mcap")
    odom = msgs["/agno/odom"]
    t_ns = [round(x * NS) for x in t]
    assert [stamp_ns(m) for _, m in odom] == t_ns
    bag_times = [bag_time for bag_time, _ in odom]
    assert bag_times == sorted(bag_times) and bag_times[5] == bag_times[4]  # the recorder's clock never goes back
    # A control per step forward: none for the restart (row 5: its first update takes the hover input) nor the
    # re-send (row 8: ignored by the node); row 9's is stamped t_8 = t_7, once.
    forward = [1, 2, 3, 4, 6, 7, 9]
    assert [stamp_ns(m) for _, m in msgs["/agno/control"]] == [t_ns[k - 1] for k in forward]
    assert [m.wrench.force.z for _, m in msgs["/agno/control"]] == [log.run.u[k, 0] for k in forward]


def test_played_into_a_live_estimator_the_bag_gives_the_offline_estimates(tmp_path):
    sim = run_closed_loop(get_scenario("paper70").shortened(1.0), ["agno"], noise=MeasurementNoise(),
                          rng=np.random.default_rng(0))
    run = RecordedRun(sim.t, sim.eta_meas, sim.eta_dot_meas, sim.u, sim.truth_world, name="paper70")
    counts = write_flight_bag(FlightLog(run, load_vehicle("paper_carrier")), tmp_path / "bag")
    assert counts["/agno/control"] == len(run.t) - 1  # u[0] would be stamped before t = 0: left out
    offline = evaluate(run, ["agno"]).estimates_world["agno"]
    with ros_context() as (context, executor):
        estimator = EstimatorNode(context=context, namespace="/agno",
                                  parameter_overrides=[Parameter("control_timeout", value=5.0)])
        sink = Node("sink", context=context)
        out = {}
        sink.create_subscription(WrenchStamped, "/agno/wrench/agno", lambda m: out.setdefault(
            stamp_ns(m), [m.wrench.force.x, m.wrench.force.y, m.wrench.force.z, m.wrench.torque.z]), 1000)
        player = BagPlayer(tmp_path / "bag", fast=True, topics=["/agno/odom", "/agno/control"],
                           wait_for_subscribers=1, context=context)
        for node in (estimator, sink, player):
            executor.add_node(node)
        assert spin_until(executor, lambda: player.finished and len(out) == len(run.t), timeout=60), len(out)
    live = np.array([out[round(x * NS)] for x in run.t])
    worst = float(np.max(np.abs(live - offline)))
    assert worst < 1e-9, worst


def test_a_px4_ulog_becomes_a_bag_that_reads_back_sample_for_sample(tmp_path):
    """PX4's public SITL log (jMAVSim iris, 31 s): ULog -> FlightLog -> bag -> read_bag_run."""
    iris = load_vehicle("jmavsim_iris")
    log = read_ulog(ULOG, iris)
    counts = write_flight_bag(log, tmp_path / "bag", "sqlite3")
    n = len(log.run.t)
    assert counts == {"/agno/odom": n, "/clock": n, "/agno/control": n - 1}
    run, _, refused = read_bag_run(tmp_path / "bag", vehicle=iris.to_params())
    whole = np.isfinite(log.run.eta).all(axis=1) & np.isfinite(log.run.eta_dot).all(axis=1)
    assert refused == {"odometry_non_finite": int((~whole).sum())} and len(run.t) == int(whole.sum()) > 1500
    np.testing.assert_allclose(run.t, log.run.t[whole], rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.eta, log.run.eta[whole], rtol=0, atol=1e-12)
    np.testing.assert_allclose(run.eta_dot, log.run.eta_dot[whole], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(run.u[1:], log.run.u[whole][1:])
    # each row's control is stamped at the log's previous row (refused or not), not when PX4 logged it (10 Hz)
    previous = log.run.t[np.flatnonzero(whole)[1:] - 1]
    np.testing.assert_allclose(run.control_t[1:], previous, rtol=0, atol=1e-12)
    assert float(np.nanmax(log.run.t - log.run.control_t)) == pytest.approx(0.1, abs=1e-9)  # the log's own ages


def test_a_mavros_bag_becomes_one_of_ours_sample_for_sample(tmp_path):
    write_bag(tmp_path / "mavros", "mcap", mavros_messages())
    log = read_foreign_bag(tmp_path / "mavros", "mavros", X500)
    write_flight_bag(log, tmp_path / "ours")
    run, _, refused = read_bag_run(tmp_path / "ours", vehicle=X500.to_params())
    assert refused == {}  # the NaN odometry was dropped when the MAVROS bag was read
    np.testing.assert_allclose(run.t, log.run.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run.eta, log.run.eta, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(run.u, log.run.u)  # hover before the first ESC sample, then ESC wrenches
    np.testing.assert_allclose(run.control_t[1:], log.run.t[:-1], rtol=0, atol=1e-9)  # the previous sample
