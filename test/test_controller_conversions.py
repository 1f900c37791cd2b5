"""agno_controller.conversions: every message <-> array conversion, checked by hand and by round trip."""

import math

import numpy as np
import pytest
from agno_msgs_free_pkg.control import Reference
from agno_msgs_free_pkg.model import pose_twist_from_eta, quaternion_from_euler
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from agno_controller import conversions as cv
from agno_estimator import conversions as est_cv

STAMP = Time(sec=12, nanosec=340_000_000)


def test_stamps_follow_the_estimator_convention():
    # One rule in the whole suite: these are agno_estimator's functions, re-exported.
    assert (cv.stamp_to_seconds, cv.stamp_from_ns, cv.stamp_to_ns, cv.odometry_to_state) == (
        est_cv.stamp_to_seconds, est_cv.stamp_from_ns, est_cv.stamp_to_ns, est_cv.odometry_to_state)
    assert cv.stamp_to_seconds(STAMP) == 12 + 0.34
    assert cv.stamp_to_seconds(Time(sec=0, nanosec=10_000_000)) == 0.01
    assert cv.stamp_from_ns(12_340_000_000) == STAMP and cv.stamp_to_ns(STAMP) == 12_340_000_000
    copy = cv.copy_stamp(STAMP)
    assert copy == STAMP and copy is not STAMP


def test_quaternion_order():
    q = cv.quaternion_from_wxyz([0.1, 0.2, 0.3, 0.4])
    assert (q.x, q.y, q.z, q.w) == (0.2, 0.3, 0.4, 0.1)
    assert cv.quaternion_to_wxyz(q).tolist() == [0.1, 0.2, 0.3, 0.4]
    yaw = cv.yaw_quaternion(math.pi / 2)
    assert (yaw.x, yaw.y) == (0.0, 0.0)
    assert (yaw.z, yaw.w) == pytest.approx((math.sqrt(0.5), math.sqrt(0.5)), abs=1e-15)


def _reference(psi=0.4):
    eta = np.array([1.5, -2.0, 3.25, 0.0, 0.0, psi])
    eta_dot = np.array([0.1, 0.2, -0.3, 0.0, 0.0, 0.05])
    eta_ddot = np.array([-0.4, 0.5, 0.6, 0.0, 0.0, -0.07])
    return Reference(eta, eta_dot, eta_ddot)


def test_trajectory_fields_by_hand():
    msg = cv.trajectory_from_reference(_reference(), STAMP)
    assert msg.header.frame_id == "world" and msg.header.stamp == STAMP
    assert list(msg.joint_names) == ["base_link"] and len(msg.points) == 1
    (point,) = msg.points
    (tr,), (vel,), (acc,) = point.transforms, point.velocities, point.accelerations
    assert (tr.translation.x, tr.translation.y, tr.translation.z) == (1.5, -2.0, 3.25)
    w, x, y, z = quaternion_from_euler(np.array([0.0, 0.0, 0.4]))
    assert (tr.rotation.w, tr.rotation.x, tr.rotation.y, tr.rotation.z) == (w, x, y, z)
    assert (vel.linear.x, vel.linear.y, vel.linear.z, vel.angular.x, vel.angular.y, vel.angular.z) == \
        (0.1, 0.2, -0.3, 0.0, 0.0, 0.05)
    assert (acc.linear.x, acc.linear.y, acc.linear.z, acc.angular.z) == (-0.4, 0.5, 0.6, -0.07)


@pytest.mark.parametrize("psi", [0.0, 0.4, -3.0, 3.1, 2 * math.pi + 0.3])
def test_reference_round_trip(psi):
    ref = _reference(psi)
    back = cv.reference_from_trajectory(cv.trajectory_from_reference(ref, STAMP))
    assert back.eta[:5].tolist() == ref.eta[:5].tolist()  # x, y, z exact; phi = theta = 0
    wrapped = math.remainder(psi, 2 * math.pi)
    assert back.eta[5] == pytest.approx(wrapped, abs=1e-14)  # psi returns wrapped to (-pi, pi]
    assert back.eta_dot.tolist() == ref.eta_dot.tolist() and back.eta_ddot.tolist() == ref.eta_ddot.tolist()


def test_reference_without_rates_and_malformed():
    msg = cv.trajectory_from_reference(_reference(), STAMP)
    msg.points[0].velocities = []
    msg.points[0].accelerations = []
    back = cv.reference_from_trajectory(msg)
    assert back.eta_dot.tolist() == [0.0] * 6 and back.eta_ddot.tolist() == [0.0] * 6
    with pytest.raises(ValueError, match="joint_names"):
        cv.reference_from_trajectory(MultiDOFJointTrajectory(joint_names=["arm"]))
    with pytest.raises(ValueError, match="one point"):
        cv.reference_from_trajectory(MultiDOFJointTrajectory(joint_names=["base_link"]))
    empty = MultiDOFJointTrajectory(joint_names=["base_link"], points=[MultiDOFJointTrajectoryPoint()])
    with pytest.raises(ValueError, match="one point"):
        cv.reference_from_trajectory(empty)
    zero_quat = cv.trajectory_from_reference(_reference(), STAMP)
    zero_quat.points[0].transforms[0].rotation.w = 0.0
    zero_quat.points[0].transforms[0].rotation.z = 0.0
    with pytest.raises(ValueError, match="quaternion"):
        cv.reference_from_trajectory(zero_quat)
    nan = cv.trajectory_from_reference(_reference(), STAMP)
    nan.points[0].velocities[0].linear.x = math.nan
    with pytest.raises(ValueError, match="non-finite"):
        cv.reference_from_trajectory(nan)


def test_desired_from_pose_takes_position_and_zxy_yaw():
    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = 1.0, 2.0, 3.0
    msg.pose.orientation = cv.quaternion_from_wxyz(quaternion_from_euler(np.array([0.1, -0.2, 0.7])))
    ref = cv.desired_from_pose(msg)
    assert ref.eta[[0, 1, 2]].tolist() == [1.0, 2.0, 3.0] and ref.eta[[3, 4]].tolist() == [0.0, 0.0]
    assert ref.eta[5] == pytest.approx(0.7, abs=1e-12)
    assert ref.eta_dot.tolist() == [0.0] * 6 and ref.eta_ddot.tolist() == [0.0] * 6
    # A non-normalized quaternion is normalized first; a default (all-zero) one is refused.
    msg.pose.orientation = cv.quaternion_from_wxyz([2 * math.cos(0.25), 0.0, 0.0, 2 * math.sin(0.25)])
    assert cv.desired_from_pose(msg).eta[5] == pytest.approx(0.5, abs=1e-12)
    msg.pose.orientation.w = msg.pose.orientation.z = 0.0
    with pytest.raises(ValueError):
        cv.desired_from_pose(msg)
    msg.pose.orientation.w, msg.pose.position.x = 1.0, math.inf
    with pytest.raises(ValueError, match="finite"):
        cv.desired_from_pose(msg)


def _odometry(eta, eta_dot):
    pos, quat, v_body, w_body = pose_twist_from_eta(eta, eta_dot)
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = "world", "base_link"
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = pos.tolist()
    msg.pose.pose.orientation = cv.quaternion_from_wxyz(quat)
    msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.linear.z = v_body.tolist()
    msg.twist.twist.angular.x, msg.twist.twist.angular.y, msg.twist.twist.angular.z = w_body.tolist()
    return msg


def test_odometry_by_hand_body_twist_goes_to_world():
    msg = Odometry()
    msg.pose.pose.position.x, msg.pose.pose.position.z = 1.0, 2.0
    msg.pose.pose.orientation = cv.yaw_quaternion(math.pi / 2)  # body x points along world y
    msg.twist.twist.linear.x = 1.0
    msg.twist.twist.angular.z = 0.3
    msg.header.stamp = STAMP
    t, eta, eta_dot = cv.odometry_to_state(msg)
    assert t == cv.stamp_to_seconds(STAMP)
    np.testing.assert_allclose(eta, [1.0, 0.0, 2.0, 0.0, 0.0, math.pi / 2], atol=1e-15)
    np.testing.assert_allclose(eta_dot, [0.0, 1.0, 0.0, 0.0, 0.0, 0.3], atol=1e-15)


def test_odometry_round_trip_at_attitude():
    eta = np.array([0.3, -1.2, 2.0, 0.15, -0.1, 2.5])
    eta_dot = np.array([0.4, 0.1, -0.2, 0.05, -0.3, 0.2])
    _, back, back_dot = cv.odometry_to_state(_odometry(eta, eta_dot))
    np.testing.assert_allclose(back, eta, atol=1e-14)
    np.testing.assert_allclose(back_dot, eta_dot, atol=1e-14)
    bad = _odometry(eta, eta_dot)
    bad.twist.twist.linear.x = math.nan
    with pytest.raises(ValueError):
        cv.odometry_to_state(bad)


def test_wrench_channels_take_world_torque_z():
    msg = cv.wrench_stamped("world", STAMP, (1.0, -2.0, 3.0), (0.4, 0.5, -0.6))
    assert msg.header.frame_id == "world" and msg.header.stamp == STAMP
    assert cv.wrench_channels_from_msg(msg).tolist() == [1.0, -2.0, 3.0, -0.6]


def test_command_messages_by_hand():
    u_q = np.array([20.0, 0.1, -0.2, 0.3, 18.0, -0.4, 0.5, -0.06])
    uav1, uav2 = cv.command_messages(u_q, STAMP)
    for msg, frame, (thrust, tx, ty, tz) in ((uav1, "uav1/base_link", u_q[:4]), (uav2, "uav2/base_link", u_q[4:])):
        assert isinstance(msg, WrenchStamped) and msg.header.frame_id == frame and msg.header.stamp == STAMP
        f, m = msg.wrench.force, msg.wrench.torque
        assert (f.x, f.y, f.z) == (0.0, 0.0, thrust) and (m.x, m.y, m.z) == (tx, ty, tz)
    assert cv.u_q_from_command_messages(uav1, uav2).tolist() == u_q.tolist()


def test_control_message_by_hand():
    msg = cv.control_message([38.0, 0.5, -0.25, 0.125], STAMP)
    assert msg.header.frame_id == "base_link" and msg.header.stamp == STAMP
    f, m = msg.wrench.force, msg.wrench.torque
    assert (f.x, f.y, f.z, m.x, m.y, m.z) == (0.0, 0.0, 38.0, 0.5, -0.25, 0.125)


def test_diagnostic_status():
    status = cv.diagnostic_status("controller: x", DiagnosticStatus.WARN, "msg", {"a": 0.1 + 0.2, "b": 3, "c": [1]})
    assert status.level == DiagnosticStatus.WARN and status.name == "controller: x" and status.message == "msg"
    assert [(kv.key, kv.value) for kv in status.values] == [("a", "0.3"), ("b", "3"), ("c", "[1]")]
    assert cv.diagnostic_status("n", 2, "", []).level == DiagnosticStatus.ERROR
