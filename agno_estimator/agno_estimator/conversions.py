"""ROS messages <-> the core's arrays: the one conversions module of agno_estimator (no numerics of its own).

Conventions (see agno_msgs_free_pkg.model):

* ``nav_msgs/Odometry`` per REP-105: pose in the world frame (ENU), twist in the body frame
  (``child_frame_id``, base_link, FLU); other conventions (PX4's NED/FRD, a world-frame linear velocity) are
  converted to it first (core ``conventions``). The core's ``eta = [x, y, z, phi, theta, psi]`` (ZXY Euler) and
  ``eta_dot`` (world velocity, Euler *rates*) come from :func:`model.eta_from_pose_twist`.
* geometry_msgs quaternions are ``(x, y, z, w)``; the core's are ``[w, x, y, z]``.
* Control ``geometry_msgs/WrenchStamped`` in base_link: total thrust along body z in ``force.z`` and the
  body torques, so ``u = [force.z, torque.x, torque.y, torque.z]`` (force.x/y are not inputs of the model).
* An estimate ``[f_ex (world, N), M_ex (body, N m)]`` is published either in ``world`` (force as is,
  torque ``R M_body``) or in ``body`` = base_link (force ``R^T f``, torque as is), R = R(xi) body -> world.
* Stamps: integer nanoseconds are the exact key (pairing, duplicate detection); float seconds
  ``sec + nanosec / 1e9`` are what the core's ``t`` gets.
* Refusals raise the core's ``screening.RejectedInput`` (a ValueError) whose ``kind`` says why: "bad_stamp",
  "wrong_frame", "non_finite", "bad_quaternion"; an attitude in the ZXY singular band raises
  ``model.SingularAttitudeError`` (also a ValueError).
"""

from __future__ import annotations

import math

import numpy as np
from agno_msgs_free_pkg.conventions import to_rep105
from agno_msgs_free_pkg.model import eta_from_pose_twist, pose_twist_from_eta, rotation_matrix
from agno_msgs_free_pkg.screening import RejectedInput, covariance_problem
from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry

WORLD_FRAME = "world"
BODY_FRAME = "base_link"
WRENCH_FRAMES = {"world": WORLD_FRAME, "body": BODY_FRAME}  # wrench_frame parameter -> header.frame_id
# |q| may differ from 1 by this much (float32 sources, rounding) before the pose is rejected; it is then
# normalized.
QUATERNION_NORM_TOLERANCE = 1e-3

_NS = 1_000_000_000


# --------------------------------------------------------------------------- stamps

def stamp_to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time -> integer nanoseconds (exact)."""
    return stamp.sec * _NS + stamp.nanosec


def checked_stamp_ns(stamp: Time) -> int:
    """:func:`stamp_to_ns` of a well-formed stamp; raises RejectedInput "bad_stamp" for a negative time or
    nanosec >= 1e9 (not normalized: it would alias another second)."""
    if stamp.sec < 0 or stamp.nanosec >= _NS:
        raise RejectedInput("bad_stamp", f"malformed stamp sec={stamp.sec} nanosec={stamp.nanosec}")
    return stamp_to_ns(stamp)


def stamp_to_seconds(stamp: Time) -> float:
    """builtin_interfaces/Time -> float seconds, the core's t."""
    return stamp.sec + stamp.nanosec / 1e9


def stamp_from_ns(ns: int) -> Time:
    """Integer nanoseconds (>= 0) -> builtin_interfaces/Time."""
    if int(ns) < 0:
        raise ValueError(f"stamp_from_ns: stamps must be >= 0 ns, got {ns}")
    sec, nanosec = divmod(int(ns), _NS)
    return Time(sec=sec, nanosec=nanosec)


def stamp_from_seconds(t: float) -> Time:
    """Float seconds -> builtin_interfaces/Time, rounded to the nearest nanosecond (k * 0.01 -> exact ms)."""
    return stamp_from_ns(round(t * _NS))


# --------------------------------------------------------------------------- odometry

def check_frame(what: str, frame_id: str, expected: str) -> None:
    """Raise RejectedInput "wrong_frame" unless frame_id == expected ("" expected: any frame is accepted)."""
    if expected and frame_id != expected:
        hint = (" (empty: the source does not say which frame it means, as Crazyswarm2's odom child_frame_id; set the "
                "expected frame parameter to '' to accept it as the default frame)") if not frame_id else ""
        raise RejectedInput("wrong_frame", f"{what} is {frame_id!r}, expected {expected!r}{hint}")


def odometry_to_state(msg: Odometry, convention: str = "enu_flu",
                      twist_frame: str = "child") -> tuple[float, np.ndarray, np.ndarray]:
    """(t [s], eta (6,), eta_dot (6,)) of an Odometry message (frames and covariance are not looked at); see
    :func:`state_from_pose_twist` for the conventions and what is refused."""
    pose, twist = msg.pose.pose, msg.twist.twist
    p, o, v, w = pose.position, pose.orientation, twist.linear, twist.angular
    return state_from_pose_twist(stamp_to_seconds(msg.header.stamp), (p.x, p.y, p.z, o.x, o.y, o.z, o.w,
                                                                       v.x, v.y, v.z, w.x, w.y, w.z),
                                 convention, twist_frame)


def state_from_pose_twist(t: float, values, convention: str = "enu_flu",
                          twist_frame: str = "child") -> tuple[float, np.ndarray, np.ndarray]:
    """(t, eta, eta_dot) from an Odometry's 13 pose/twist fields in message order: position x y z, orientation
    x y z w, twist linear x y z, angular x y z (floats). The one odometry conversion: :func:`odometry_to_state`
    and the bag reader (agno_sim_node.conversions, which decodes the fields without message objects) call it.
    ``convention``/``twist_frame``: the source's frames (core ``conventions.to_rep105``: "enu_flu" = REP-105,
    "ned_frd" = PX4; linear velocity in the "child" (body) or "parent" (world) frame).

    Raises RejectedInput "non_finite" for non-finite (or overflowing) fields, "bad_quaternion" for a quaternion
    whose norm is not 1 within QUATERNION_NORM_TOLERANCE (a near-unit one is normalized; a zero one is refused),
    and model.SingularAttitudeError for a roll in the ZXY singular band.
    """
    px, py, pz, ox, oy, oz, ow, vx, vy, vz, wx, wy, wz = values
    if not math.isfinite(sum(values)):
        raise RejectedInput("non_finite", "non-finite pose or twist")
    norm = math.sqrt(ow * ow + ox * ox + oy * oy + oz * oz)
    if not abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE:  # an overflowing norm is inf, never within
        raise RejectedInput("bad_quaternion", f"orientation is not a unit quaternion (|q| = {norm:.6g})")
    quaternion = (ow / norm, ox / norm, oy / norm, oz / norm)  # core order [w, x, y, z]
    position, linear, angular = (px, py, pz), (vx, vy, vz), (wx, wy, wz)
    if (convention, twist_frame) != ("enu_flu", "child"):  # the REP-105 path stays exactly as it was
        position, quaternion, linear, angular = to_rep105(position, quaternion, linear, angular, convention,
                                                          twist_frame)
    eta, eta_dot = eta_from_pose_twist(position, quaternion, linear, angular)
    if not math.isfinite(sum(eta_dot.tolist())):  # finite but huge body rates can overflow Theta^-1 omega
        raise RejectedInput("non_finite", "twist overflows (non-finite eta_dot)")
    return t, eta, eta_dot


def odometry_covariance_problem(msg: Odometry) -> str | None:
    """Why the pose or twist covariance of an Odometry is garbage (see screening.covariance_problem), or None."""
    for name, covariance in (("pose", msg.pose.covariance), ("twist", msg.twist.covariance)):
        problem = covariance_problem(covariance)
        if problem is not None:
            return f"odometry {name} covariance: {problem}"
    return None


class CovarianceScreen:
    """:func:`odometry_covariance_problem` remembered for the last covariances seen: a source sends the same (often
    constant) covariances with every message, so the numpy checks run once per change, not per sample."""

    def __init__(self) -> None:
        self._key: bytes | None = None
        self._problem: str | None = None

    def problem(self, msg: Odometry) -> str | None:
        key = msg.pose.covariance.tobytes() + msg.twist.covariance.tobytes()
        if key != self._key:
            self._key, self._problem = key, odometry_covariance_problem(msg)
        return self._problem


def odometry_from_state(stamp: Time, eta, eta_dot, frame_id: str = WORLD_FRAME,
                        child_frame_id: str = BODY_FRAME) -> Odometry:
    """Inverse of :func:`odometry_to_state` (via model.pose_twist_from_eta): pose in frame_id, twist in
    child_frame_id (REP-105). Covariances are left zero."""
    position, q, v_body, omega_body = pose_twist_from_eta(eta, eta_dot)
    msg = Odometry()
    msg.header.stamp, msg.header.frame_id, msg.child_frame_id = stamp, frame_id, child_frame_id
    pose, twist = msg.pose.pose, msg.twist.twist
    pose.position.x, pose.position.y, pose.position.z = (float(x) for x in position)
    o = pose.orientation
    o.w, o.x, o.y, o.z = (float(x) for x in q)
    twist.linear.x, twist.linear.y, twist.linear.z = (float(x) for x in v_body)
    twist.angular.x, twist.angular.y, twist.angular.z = (float(x) for x in omega_body)
    return msg


# --------------------------------------------------------------------------- control input

def control_to_input(msg: WrenchStamped) -> np.ndarray:
    """u = [T, tau_x, tau_y, tau_z] = [force.z, torque.x, torque.y, torque.z] (base_link). Not validated
    (screening.InputLimits.check does that): the simulator also reads commands with it."""
    f, tau = msg.wrench.force, msg.wrench.torque
    return np.array([f.z, tau.x, tau.y, tau.z], dtype=float)


def input_to_control(stamp: Time, u, frame_id: str = BODY_FRAME) -> WrenchStamped:
    """Inverse of :func:`control_to_input` (force.x = force.y = 0)."""
    values = np.asarray(u, dtype=float)
    if values.shape != (4,):
        raise ValueError(f"input_to_control: expected [T, tau_x, tau_y, tau_z] (4,), got shape {values.shape}")
    thrust, tau_x, tau_y, tau_z = values.tolist()
    msg = WrenchStamped()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.wrench.force.z = thrust
    msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = tau_x, tau_y, tau_z
    return msg


# --------------------------------------------------------------------------- estimate

def wrench_vectors(wrench, xi, frame: str) -> tuple[np.ndarray, np.ndarray]:
    """(force, torque) of an estimate [f world, M body] at attitude xi, expressed in frame 'world' or 'body'."""
    wrench = np.asarray(wrench, dtype=float)
    rot = rotation_matrix(xi)
    if frame == "world":
        return wrench[:3], rot @ wrench[3:]
    if frame == "body":
        return rot.T @ wrench[:3], wrench[3:]
    raise ValueError(f"wrench frame must be one of {sorted(WRENCH_FRAMES)}, got {frame!r}")


def wrench_to_msg(stamp: Time, wrench, xi, frame: str = "world") -> WrenchStamped:
    """WrenchStamped of an estimate [f world, M body] at attitude xi in frame 'world' (frame_id world) or
    'body' (frame_id base_link); header.stamp = stamp."""
    return fill_wrench_msg(WrenchStamped(), stamp, wrench, xi, frame)


def fill_wrench_msg(msg: WrenchStamped, stamp: Time, wrench, xi, frame: str = "world") -> WrenchStamped:
    """:func:`wrench_to_msg` into an existing message (a node may reuse one: publish() serializes at once)."""
    force, torque = wrench_vectors(wrench, xi, frame)
    msg.header.stamp, msg.header.frame_id = stamp, WRENCH_FRAMES[frame]
    f, tau = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z = force.tolist()
    tau.x, tau.y, tau.z = torque.tolist()
    return msg
