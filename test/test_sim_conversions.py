"""agno_sim_node.conversions: every message <-> array conversion of the simulator node."""

import math

import numpy as np
import pytest
from agno_estimator.conversions import (
    control_to_input,
    input_to_control,
    odometry_to_state,
    stamp_from_ns,
    stamp_to_ns,
    stamp_to_seconds,
)
from agno_msgs_free_pkg.model import euler_rate_matrix, pose_twist_from_eta, quaternion_from_euler, rotation_matrix
from agno_msgs_free_pkg.scenarios import MeasurementNoise
from agno_sim_node.conversions import (
    clock_msg,
    diagnostic_array,
    odometry_msg,
    pose_covariance,
    truth_msg,
    twist_covariance,
    wrench_from_msg,
    wrench_stamped_msg,
)
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import Odometry
from ros_helpers import pose_twist_of

ETA = np.array([0.4, -1.2, 2.5, 0.2, -0.3, 1.1])
ETA_DOT = np.array([0.3, -0.1, 0.2, 0.05, -0.4, 0.25])


@pytest.mark.parametrize("ns", [0, 1, 999_999_999, 1_000_000_000, 10_000_000, 70 * 10 ** 9 + 5, 2 ** 40])
def test_time_round_trip_is_exact(ns):
    stamp = stamp_from_ns(ns)
    assert isinstance(stamp, Time) and 0 <= stamp.nanosec < 10 ** 9
    assert stamp_to_ns(stamp) == ns
    assert stamp_to_seconds(stamp) == stamp.sec + stamp.nanosec / 1e9
    assert stamp_to_seconds(stamp) == pytest.approx(ns / 1e9, rel=1e-15, abs=0)
    assert stamp_to_ns(clock_msg(ns).clock) == ns


def test_time_rejects_negative_stamps():
    with pytest.raises(ValueError, match=">= 0"):
        stamp_from_ns(-1)


def test_odometry_fields_follow_rep105_and_the_core():
    msg = odometry_msg(1_230_000_000, ETA, ETA_DOT, MeasurementNoise())
    assert isinstance(msg, Odometry)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 230_000_000)
    assert msg.header.frame_id == "world" and msg.child_frame_id == "base_link"
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    assert [p.x, p.y, p.z] == ETA[:3].tolist()
    w, x, y, z = quaternion_from_euler(ETA[3:])
    assert [q.x, q.y, q.z, q.w] == [x, y, z, w]  # geometry_msgs order x, y, z, w
    rot = rotation_matrix(ETA[3:])
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    np.testing.assert_allclose([lin.x, lin.y, lin.z], rot.T @ ETA_DOT[:3], rtol=0, atol=1e-15)
    np.testing.assert_allclose([ang.x, ang.y, ang.z], euler_rate_matrix(ETA[3:]) @ ETA_DOT[3:], rtol=0, atol=1e-15)
    # Exactly the core's conversion.
    for got, want in zip(pose_twist_of(msg), pose_twist_from_eta(ETA, ETA_DOT)):
        assert got.tolist() == want.tolist()


def test_odometry_round_trip_through_the_core():
    eta, eta_dot = odometry_to_state(odometry_msg(0, ETA, ETA_DOT))[1:]
    np.testing.assert_allclose(eta, ETA, rtol=0, atol=1e-12)
    np.testing.assert_allclose(eta_dot, ETA_DOT, rtol=0, atol=1e-12)


def test_covariances_of_the_noise_model():
    noise = MeasurementNoise()
    msg = odometry_msg(0, ETA, ETA_DOT, noise)
    pose = np.reshape(msg.pose.covariance, (6, 6))
    np.testing.assert_array_equal(pose, np.diag([noise.position ** 2] * 3 + [noise.attitude ** 2] * 3))
    twist = np.reshape(msg.twist.covariance, (6, 6))
    theta = euler_rate_matrix(ETA[3:])
    np.testing.assert_array_equal(twist[:3, :3], noise.velocity ** 2 * np.eye(3))
    np.testing.assert_allclose(twist[3:, 3:], theta @ np.diag([noise.euler_rate ** 2] * 3) @ theta.T,
                               rtol=0, atol=1e-18)
    assert not twist[:3, 3:].any() and not twist[3:, :3].any()
    np.testing.assert_allclose(twist, twist.T, rtol=0, atol=0)
    assert pose_covariance(noise) == list(msg.pose.covariance)
    assert twist_covariance(noise, ETA[3:]) == list(msg.twist.covariance)
    # The true state (noise off) is exact.
    exact = odometry_msg(0, ETA, ETA_DOT, None)
    assert not any(exact.pose.covariance) and not any(exact.twist.covariance)


def test_truth_wrench_in_world():
    msg = truth_msg(20_000_000, [1.0, -2.0, 3.0, 0.0, 0.0, 0.4])
    assert msg.header.frame_id == "world" and stamp_to_ns(msg.header.stamp) == 20_000_000
    assert wrench_from_msg(msg).tolist() == [1.0, -2.0, 3.0, 0.0, 0.0, 0.4]
    with pytest.raises(ValueError, match=r"\(6,\)"):
        truth_msg(0, [1.0, 2.0])


def test_command_round_trip_and_layout():
    u = [18.5, 0.1, -0.2, 0.03]
    msg = input_to_control(stamp_from_ns(30_000_000), u, "uav2/base_link")
    assert msg.header.frame_id == "uav2/base_link" and stamp_to_ns(msg.header.stamp) == 30_000_000
    f, m = msg.wrench.force, msg.wrench.torque
    assert [f.x, f.y, f.z, m.x, m.y, m.z] == [0.0, 0.0, 18.5, 0.1, -0.2, 0.03]
    assert control_to_input(msg).tolist() == u
    # Lateral force is not actuated: ignored.
    lateral = wrench_stamped_msg(0, "uav1/base_link", [5.0, -5.0, 10.0], [0.0, 0.0, 0.0])
    assert control_to_input(lateral).tolist() == [10.0, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match=r"\(4,\)"):
        input_to_control(stamp_from_ns(0), [1.0, 2.0, 3.0], "uav1/base_link")
    nan = input_to_control(stamp_from_ns(0), [math.nan, 0.0, 0.0, 0.0], "uav1/base_link")
    assert math.isnan(control_to_input(nan)[0])


def test_diagnostic_array():
    msg = diagnostic_array(1_500_000_000, "plant_sim: sim", "agno_sim", DiagnosticStatus.WARN, "waiting",
                           {"step": 3, "sim time [s]": "1.5"})
    assert stamp_to_ns(msg.header.stamp) == 1_500_000_000
    (status,) = msg.status
    assert status.level == DiagnosticStatus.WARN and status.name == "plant_sim: sim"
    assert status.hardware_id == "agno_sim" and status.message == "waiting"
    assert [(kv.key, kv.value) for kv in status.values] == [("step", "3"), ("sim time [s]", "1.5")]


# --------------------------------------------------------------------------- bags

def _odometry(k: int, frame: str = "world", child: str = "base_link") -> Odometry:
    rng = np.random.default_rng(k)
    eta = np.concatenate([rng.normal(size=3), rng.uniform(-0.5, 0.5, 3)])
    msg = odometry_msg(10_000_000 * k + 7, eta, rng.normal(size=6), MeasurementNoise())
    msg.header.frame_id, msg.child_frame_id = frame, child
    return msg


@pytest.mark.parametrize("frames", [("world", "base_link"), ("w", "a/much/longer/child_frame_id")],
                         ids=["one layout", "mixed layouts"])
def test_decode_stamped_equals_rclpy_deserialization(frames):
    """The bag reader's CDR decode gives exactly the fields of rclpy's messages (stamps, frame strings, every
    double incl. covariances), for one layout (vectorized path) and mixed string lengths (per-message path)."""
    from agno_sim_node.conversions import decode_stamped
    from rclpy.serialization import serialize_message

    odoms = [_odometry(k) for k in range(4)] + [_odometry(k, *frames) for k in range(4, 7)]
    stamps, names, values = decode_stamped([serialize_message(m) for m in odoms], 85, 2)
    assert stamps.tolist() == [stamp_to_ns(m.header.stamp) for m in odoms]
    assert names == [(m.header.frame_id, m.child_frame_id) for m in odoms]
    for row, m in zip(values, odoms):
        p, o = m.pose.pose.position, m.pose.pose.orientation
        lin, ang = m.twist.twist.linear, m.twist.twist.angular
        np.testing.assert_array_equal(row[:7], [p.x, p.y, p.z, o.x, o.y, o.z, o.w])
        np.testing.assert_array_equal(row[7:43], m.pose.covariance)
        np.testing.assert_array_equal(row[43:49], [lin.x, lin.y, lin.z, ang.x, ang.y, ang.z])
        np.testing.assert_array_equal(row[49:], m.twist.covariance)
    controls = [input_to_control(stamp_from_ns(k), [30.0 + k, 0.1, -0.2, 0.3 * k], frame) for k, frame in
                enumerate(["base_link", "base_link", frames[1]])]
    stamps, names, values = decode_stamped([serialize_message(m) for m in controls], 6, 1)
    assert stamps.tolist() == [0, 1, 2] and [n for (n,) in names] == [m.header.frame_id for m in controls]
    np.testing.assert_array_equal(values[:, 2:], [control_to_input(m) for m in controls])  # u = [force.z, torque]
    with pytest.raises(ValueError, match="bytes, expected"):
        decode_stamped([serialize_message(controls[0])], 85, 2)


def test_recorded_run_converts_like_the_node_and_counts_refused_odometry():
    from agno_sim_node.conversions import recorded_run
    from rclpy.serialization import serialize_message

    odoms = [_odometry(k) for k in range(5)]
    odoms[3].pose.pose.orientation.w = 3.0  # not a unit quaternion: refused, as the estimator node refuses it
    truth = [truth_msg(stamp_to_ns(m.header.stamp), np.arange(6.0)) for m in odoms]
    controls = [input_to_control(m.header.stamp, [35.0 + k, 0.0, 0.0, 0.0]) for k, m in enumerate(odoms)]
    run, refused = recorded_run([serialize_message(m) for m in odoms + odoms[:1]],  # kept in order: eval screens it
                                [serialize_message(m) for m in controls], [serialize_message(m) for m in truth],
                                (38.0, 0.0, 0.0, 0.0))
    assert refused == {"odometry_bad_quaternion": 1}
    kept = [m for k, m in enumerate(odoms) if k != 3] + odoms[:1]
    for k, m in enumerate(kept):
        t, eta, eta_dot = odometry_to_state(m)
        assert run.t[k] == t
        np.testing.assert_allclose(run.eta[k], eta, rtol=0, atol=1e-15)
        np.testing.assert_allclose(run.eta_dot[k], eta_dot, rtol=0, atol=1e-15)
    # u[k]: the control stamped at the sample before (hover first); sample 4 follows the refused 3, whose control
    # (stamped t_3) is still the one in force over (t_3, t_4].
    np.testing.assert_array_equal(run.u[:, 0], [38.0, 35.0, 36.0, 38.0, 38.0])
    np.testing.assert_allclose(run.control_t, [np.nan, 7e-9, 0.01 + 7e-9, 0.03 + 7e-9, np.nan], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(run.truth, np.tile([0.0, 1.0, 2.0, 5.0], (5, 1)))  # [f_x, f_y, f_z, m_z] world


def test_odometry_rows_drop_what_the_node_refuses_and_keep_the_singular_band():
    from agno_sim_node.conversions import ODOMETRY_DOUBLES, describe_refused, odometry_rows

    def fields(position, q_xyzw, linear, angular):
        row = np.zeros(ODOMETRY_DOUBLES)
        row[0:7], row[43:46], row[46:49] = [*position, *q_xyzw], linear, angular
        return row

    h = math.sqrt(0.5)
    roll = math.radians(88.0)  # |cos| = 0.035 < 0.1: the ZXY singular band
    rows = np.array([
        fields((1.0, 2.0, 3.0), (0.0, 0.0, h, h), (1.0, 0.0, 0.0), (0.0, 0.0, 0.5)),  # level, yawed +90 deg
        fields((np.nan, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        fields((1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 2.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),  # |q| = 2
        fields((4.0, 5.0, 6.0), (math.sin(roll / 2), 0.0, 0.0, math.cos(roll / 2)), (0.0, 0.0, 0.0), (0.1, 0, 0)),
    ])
    kept, eta, eta_dot, refused = odometry_rows(rows)
    assert kept.tolist() == [0, 3] and refused == {"odometry_non_finite": 1, "odometry_bad_quaternion": 1}
    # body velocity +x at yaw 90 deg is world +y; body rate z at level attitude is psi_dot
    np.testing.assert_allclose(eta[0], [1.0, 2.0, 3.0, 0.0, 0.0, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(eta_dot[0], [0.0, 1.0, 0.0, 0.0, 0.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(eta[1], [4.0, 5.0, 6.0, roll, 0.0, 0.0], atol=1e-12)  # its pose is kept
    assert np.isnan(eta_dot[1]).all()  # no Euler rates: evaluate withholds it as the node does
    # The same level row read as PX4 NED/FRD: NED (1, 2, 3) is ENU (2, 1, -3); the FRD body yawed +90 deg about
    # down faces east, ENU psi 0; forward is then east (+x), FRD yaw rate +0.5 (down) is psi_dot -0.5.
    _, ned_eta, ned_eta_dot, _ = odometry_rows(rows[:1], "ned_frd", "child")
    np.testing.assert_allclose(ned_eta[0], [2.0, 1.0, -3.0, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ned_eta_dot[0], [1.0, 0.0, 0.0, 0.0, 0.0, -0.5], atol=1e-12)
    assert describe_refused(refused) == ("odometry refused at conversion (dropped, as the estimator node refuses "
                                         "it): 1 odometry_non_finite, 1 odometry_bad_quaternion")


def test_bag_qos_round_trip_and_message_classes():
    from agno_sim_node.conversions import message_class, qos_from_bag, qos_to_bag
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    best_effort = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    bag = [qos_to_bag(q) for q in (reliable, latched, best_effort)]
    assert [q.depth for q in bag] == [10, 1, 5]
    assert qos_from_bag(bag[:1], 100).reliability == ReliabilityPolicy.RELIABLE
    assert qos_from_bag(bag[1:2], 100).durability == DurabilityPolicy.TRANSIENT_LOCAL
    mixed = qos_from_bag(bag, 100)  # every recorded subscriber must match the player
    assert mixed.reliability == ReliabilityPolicy.BEST_EFFORT and mixed.durability == DurabilityPolicy.VOLATILE
    assert mixed.depth == 100 and qos_from_bag([], 7).reliability == ReliabilityPolicy.BEST_EFFORT
    assert message_class("nav_msgs/msg/Odometry") is Odometry
    for bad in ("nav_msgs/Odometry", "nav_msgs/msg/Nope", "no_such_pkg/msg/X"):
        with pytest.raises(ValueError):
            message_class(bad)
