"""agno_estimator.conversions: Odometry/WrenchStamped <-> the core's arrays (no rclpy context needed)."""

import math

import numpy as np
import pytest
from agno_msgs_free_pkg.metrics import world_channels
from agno_msgs_free_pkg.model import pose_twist_from_eta, rotation_matrix
from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry

from agno_estimator import conversions as cv


def random_states(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        eta = np.concatenate([rng.uniform(-5, 5, 3), [rng.uniform(-1.3, 1.3)], rng.uniform(-3.1, 3.1, 2)])
        yield eta, np.concatenate([rng.uniform(-2, 2, 3), rng.uniform(-1.5, 1.5, 3)])


def odometry_by_hand(eta, eta_dot, stamp=Time(sec=12, nanosec=340_000_000)) -> Odometry:
    """An Odometry filled field by field from model.pose_twist_from_eta (geometry_msgs order x, y, z, w)."""
    position, q, v_body, omega_body = pose_twist_from_eta(eta, eta_dot)
    msg = Odometry()
    msg.header.stamp, msg.header.frame_id, msg.child_frame_id = stamp, "world", "base_link"
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = position.tolist()
    o.x, o.y, o.z, o.w = q[1], q[2], q[3], q[0]
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    lin.x, lin.y, lin.z = v_body.tolist()
    ang.x, ang.y, ang.z = omega_body.tolist()
    return msg


def test_odometry_round_trips_to_eta_and_eta_dot():
    for eta, eta_dot in random_states(300):
        msg = odometry_by_hand(eta, eta_dot)
        t, eta_back, eta_dot_back = cv.odometry_to_state(msg)
        assert t == 12.34
        np.testing.assert_allclose(eta_back, eta, rtol=0, atol=1e-12)
        np.testing.assert_allclose(eta_dot_back, eta_dot, rtol=0, atol=1e-12)
        # The helper builds the very same message.
        assert cv.odometry_from_state(msg.header.stamp, eta, eta_dot) == msg


def test_quaternion_order_is_xyzw_on_the_wire():
    msg = Odometry()
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(math.pi / 4), math.cos(math.pi / 4)
    msg.twist.twist.linear.x = 1.0  # body x = world y after a +90 deg yaw
    _, eta, eta_dot = cv.odometry_to_state(msg)
    np.testing.assert_allclose(eta[3:], [0.0, 0.0, math.pi / 2], atol=1e-15)
    np.testing.assert_allclose(eta_dot[:3], [0.0, 1.0, 0.0], atol=1e-15)


def test_near_unit_quaternion_is_normalized_and_bad_odometry_raises():
    eta, eta_dot = next(random_states(1, seed=3))
    msg = odometry_by_hand(eta, eta_dot)
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = (v * (1 + 1e-5) for v in (o.x, o.y, o.z, o.w))
    _, eta_back, _ = cv.odometry_to_state(msg)
    np.testing.assert_allclose(eta_back, eta, atol=1e-12)
    for field, value, match in (("w", 0.0, "unit quaternion"), ("w", 2.0, "unit quaternion"),
                                ("x", math.nan, "non-finite")):
        bad = odometry_by_hand(eta, eta_dot)
        bad.pose.pose.orientation.x = bad.pose.pose.orientation.y = bad.pose.pose.orientation.z = 0.0
        setattr(bad.pose.pose.orientation, field, value)
        with pytest.raises(ValueError, match=match):
            cv.odometry_to_state(bad)
    bad = odometry_by_hand(eta, eta_dot)
    bad.twist.twist.angular.y = math.inf
    with pytest.raises(ValueError, match="non-finite"):
        cv.odometry_to_state(bad)


def test_stamps():
    stamp = Time(sec=7, nanosec=10_000_000)
    assert cv.stamp_to_ns(stamp) == 7_010_000_000 and cv.stamp_to_seconds(stamp) == 7.01
    assert cv.stamp_from_ns(7_010_000_000) == stamp and cv.stamp_from_seconds(7.01) == stamp
    assert all(cv.stamp_to_ns(cv.stamp_from_seconds(k * 0.01)) == k * 10_000_000 for k in range(10_000))


def test_control_to_input_reads_thrust_and_body_torques():
    msg = WrenchStamped()
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = 5.0, 6.0, 38.2  # x, y: not inputs
    msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = 0.1, -0.2, 0.3
    np.testing.assert_array_equal(cv.control_to_input(msg), [38.2, 0.1, -0.2, 0.3])
    back = cv.input_to_control(Time(sec=1), [38.2, 0.1, -0.2, 0.3])
    assert back.header.frame_id == "base_link" and back.header.stamp == Time(sec=1)
    np.testing.assert_array_equal(cv.control_to_input(back), [38.2, 0.1, -0.2, 0.3])
    assert (back.wrench.force.x, back.wrench.force.y) == (0.0, 0.0)


@pytest.mark.parametrize("frame", ["world", "body"])
def test_wrench_output_frames_against_rotation_matrix(frame):
    rng = np.random.default_rng(7)
    stamp = Time(sec=3, nanosec=5)
    for eta, _ in random_states(50, seed=11):
        xi, wrench = eta[3:], rng.normal(size=6) * [5, 5, 5, 1, 1, 1]
        msg = cv.wrench_to_msg(stamp, wrench, xi, frame)
        f, tau = msg.wrench.force, msg.wrench.torque
        force, torque = np.array([f.x, f.y, f.z]), np.array([tau.x, tau.y, tau.z])
        r = rotation_matrix(xi)  # body -> world
        assert msg.header.stamp == stamp
        if frame == "world":
            assert msg.header.frame_id == "world"
            np.testing.assert_array_equal(force, wrench[:3])
            np.testing.assert_allclose(torque, r @ wrench[3:], atol=1e-14)
            assert torque[2] == pytest.approx(world_channels(wrench, xi)[3], abs=1e-13)
        else:
            assert msg.header.frame_id == "base_link"
            np.testing.assert_allclose(force, r.T @ wrench[:3], atol=1e-14)
            np.testing.assert_array_equal(torque, wrench[3:])
            # The same physical wrench: rotating the body-frame message to world gives the world one.
            world = cv.wrench_to_msg(stamp, wrench, xi, "world").wrench
            np.testing.assert_allclose(r @ force, [world.force.x, world.force.y, world.force.z], atol=1e-13)
            np.testing.assert_allclose(r @ torque, [world.torque.x, world.torque.y, world.torque.z], atol=1e-13)


def test_hand_computed_rotation_example():
    # Yaw +90 deg: body x = world y. A body torque about x is a world torque about y; a world force along
    # x is a body force along -y.
    xi = np.array([0.0, 0.0, math.pi / 2])
    world = cv.wrench_to_msg(Time(), [1.0, 0.0, 0.0, 2.0, 0.0, 0.0], xi, "world").wrench
    body = cv.wrench_to_msg(Time(), [1.0, 0.0, 0.0, 2.0, 0.0, 0.0], xi, "body").wrench
    np.testing.assert_allclose([world.torque.x, world.torque.y, world.torque.z], [0, 2, 0], atol=1e-15)
    np.testing.assert_allclose([body.force.x, body.force.y, body.force.z], [0, -1, 0], atol=1e-15)
    with pytest.raises(ValueError, match="wrench frame"):
        cv.wrench_to_msg(Time(), np.zeros(6), xi, "ned")


def test_the_covariance_screen_checks_again_when_the_covariances_change():
    screen, msg = cv.CovarianceScreen(), cv.odometry_from_state(cv.stamp_from_ns(0), np.zeros(6), np.zeros(6))
    assert screen.problem(msg) is None  # all zeros: unknown, fine
    msg.pose.covariance[0] = -1.0
    assert "negative variance" in screen.problem(msg)
    msg.pose.covariance[0] = 0.0
    msg.twist.covariance[35] = float("nan")
    assert screen.problem(msg) == "odometry twist covariance: non-finite entries"
    msg.twist.covariance[35] = 0.0
    assert screen.problem(msg) is None
