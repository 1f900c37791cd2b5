"""Message <-> array conversions of agno_sim_node (the package's only conversions module).

No physics here: pose/twist come from the core's :func:`agno_msgs_free_pkg.model.pose_twist_from_eta`
(and back through :func:`~agno_msgs_free_pkg.model.eta_from_pose_twist`); this module only fills and
reads message fields.

Conventions
-----------
* Stamps are integer nanoseconds of simulated time (``builtin_interfaces/Time`` sec + nanosec); the node
  compares stamps as integers, never as floats.
* Quaternions: the core uses [w, x, y, z]; ``geometry_msgs/Quaternion`` stores x, y, z, w.
* Odometry per REP-105: pose of ``base_link`` in ``world``; twist in ``base_link`` (linear = R^T v_world,
  angular = body rate omega = Theta(xi) xi_dot).
* Per-UAV command (``geometry_msgs/WrenchStamped``): force.z = thrust T_qj (N) along the common body z,
  torque = tau_j (N m) in body axes; force.x and force.y are not actuated and are ignored.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Mapping, Sequence

import numpy as np
from agno_estimator.conversions import (
    control_to_input,
    odometry_from_state,
    odometry_to_state,
    stamp_from_ns,
    stamp_to_ns,
)
from agno_msgs_free_pkg.evaluation import RecordedRun, inputs_applied
from agno_msgs_free_pkg.model import euler_rate_matrix
from agno_msgs_free_pkg.scenarios import MeasurementNoise
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock

WORLD_FRAME = "world"


# --------------------------------------------------------------------------- time

def clock_msg(ns: int) -> Clock:
    return Clock(clock=stamp_from_ns(ns))


# --------------------------------------------------------------------------- odometry

def pose_covariance(noise: MeasurementNoise | None) -> list[float]:
    """Row-major 6x6 of (x, y, z, rot x, rot y, rot z): diag(sigma_p^2 x3, sigma_att^2 x3); zeros for the
    exact (noise-free) state."""
    if noise is None:
        return [0.0] * 36
    return np.diag(np.repeat([noise.position ** 2, noise.attitude ** 2], 3)).reshape(36).tolist()


def twist_covariance(noise: MeasurementNoise | None, xi) -> list[float]:
    """Row-major 6x6 of the body twist: linear sigma_v^2 I (rotation-invariant), angular
    Theta(xi) diag(sigma_rate^2) Theta(xi)^T (omega = Theta xi_dot); zeros for the exact state."""
    if noise is None:
        return [0.0] * 36
    cov = np.zeros((6, 6))
    cov[:3, :3] = noise.velocity ** 2 * np.eye(3)
    theta = euler_rate_matrix(np.asarray(xi, dtype=float))
    angular = noise.euler_rate ** 2 * (theta @ theta.T)
    cov[3:, 3:] = 0.5 * (angular + angular.T)  # exactly symmetric
    return cov.reshape(36).tolist()


def odometry_msg(stamp_ns: int, eta, eta_dot, noise: MeasurementNoise | None = None) -> Odometry:
    """nav_msgs/Odometry of (eta, eta_dot) (agno_estimator's conversion: pose in world, twist in base_link);
    ``noise`` (the model the values were drawn with, or None for the true state) fills the covariances."""
    msg = odometry_from_state(stamp_from_ns(stamp_ns), eta, eta_dot)
    msg.pose.covariance = pose_covariance(noise)
    msg.twist.covariance = twist_covariance(noise, np.asarray(eta, dtype=float)[3:])
    return msg


# --------------------------------------------------------------------------- wrenches

def wrench_stamped_msg(stamp_ns: int, frame_id: str, force, torque) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = (float(v) for v in force)
    msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = (float(v) for v in torque)
    return msg


def truth_msg(stamp_ns: int, wrench_world) -> WrenchStamped:
    """wrench/truth: [f (N), torque (N m)], both in the world frame."""
    w = np.asarray(wrench_world, dtype=float)
    if w.shape != (6,):
        raise ValueError(f"truth_msg: expected [f, torque] (6,), got shape {w.shape}")
    return wrench_stamped_msg(stamp_ns, WORLD_FRAME, w[:3], w[3:])


def wrench_from_msg(msg: WrenchStamped) -> np.ndarray:
    """[force, torque] (6,) of a WrenchStamped, in its own frame."""
    f, m = msg.wrench.force, msg.wrench.torque
    return np.array([f.x, f.y, f.z, m.x, m.y, m.z])


# --------------------------------------------------------------------------- diagnostics

def diagnostic_array(stamp_ns: int, name: str, hardware_id: str, level: bytes, message: str,
                     values: Mapping[str, object]) -> DiagnosticArray:
    """One DiagnosticStatus (level: DiagnosticStatus.OK/WARN/ERROR/STALE); values rendered with str()."""
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id,
                              values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = stamp_from_ns(stamp_ns)
    return msg


# --------------------------------------------------------------------------- bags (agno-bag)

_NS = 1_000_000_000
_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def message_class(msgtype: str) -> type:
    """The rclpy message class of a ROS 2 type name like ``nav_msgs/msg/Odometry``; ValueError if not installed."""
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg" or not all(parts):
        raise ValueError(f"message type must look like pkg/msg/Name, got {msgtype!r}")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError):
        raise ValueError(f"message type {msgtype!r} is not installed") from None


def _bag_time(duration) -> QosTime:
    sec, nsec = divmod(duration.nanoseconds, _NS)
    return QosTime(sec, nsec)


def qos_to_bag(qos: QoSProfile) -> Qos:
    """rclpy QoSProfile (as the graph reports a publisher's) -> rosbags Qos (metadata offered_qos_profiles);
    the policy enums have the same values in both."""
    return Qos(QosHistory(int(qos.history)), qos.depth, QosReliability(int(qos.reliability)),
               QosDurability(int(qos.durability)), _bag_time(qos.deadline), _bag_time(qos.lifespan),
               QosLiveliness(int(qos.liveliness)), _bag_time(qos.liveliness_lease_duration),
               qos.avoid_ros_namespace_conventions)


def qos_from_bag(offered: Sequence[Qos], depth: int) -> QoSProfile:
    """The QoS to replay a recorded topic with: reliable / transient-local only if every recorded publisher
    offered it (so every subscriber that matched a recorded publisher matches the player), keep-last ``depth``."""
    reliable = bool(offered) and all(q.reliability == QosReliability.RELIABLE for q in offered)
    latched = bool(offered) and all(q.durability == QosDurability.TRANSIENT_LOCAL for q in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def recorded_run(odometry: Iterable[bytes], controls: Iterable[bytes], truth: Iterable[bytes] | None,
                 hover: Sequence[float], name: str = "bag") -> RecordedRun:
    """A core RecordedRun from serialized (CDR) nav_msgs/Odometry, control and truth geometry_msgs/WrenchStamped
    messages (the estimator node's conversions; u[k] = the control in force over (t_{k-1}, t_k], see
    evaluation.inputs_applied). Repeated stamps (lockstep re-sends) count once; truth must be in frame world.

    Deserialized by rosbags (4x faster here than rclpy's message classes); its messages have the rclpy field
    names, so the estimator node's conversions read them unchanged."""
    deserialize = _TYPESTORE.deserialize_cdr
    states: dict[int, tuple] = {}
    for data in odometry:
        msg = deserialize(data, "nav_msgs/msg/Odometry")
        states.setdefault(stamp_to_ns(msg.header.stamp), odometry_to_state(msg))
    if not states:
        raise ValueError(f"{name}: no odometry messages")
    stamps = sorted(states)
    t = np.array([states[s][0] for s in stamps])
    inputs: dict[int, np.ndarray] = {}
    for data in controls:
        msg = deserialize(data, "geometry_msgs/msg/WrenchStamped")
        inputs.setdefault(stamp_to_ns(msg.header.stamp), control_to_input(msg))
    keys = sorted(inputs)
    u = inputs_applied(np.array(stamps, dtype=np.int64), np.array(keys, dtype=np.int64),
                       np.array([inputs[k] for k in keys]), hover)
    truth_world = None
    if truth is not None:
        channels: dict[int, list[float]] = {}
        for data in truth:
            msg = deserialize(data, "geometry_msgs/msg/WrenchStamped")
            if msg.header.frame_id != WORLD_FRAME:
                raise ValueError(f"{name}: truth must be in frame {WORLD_FRAME!r}, got {msg.header.frame_id!r}")
            f, m = msg.wrench.force, msg.wrench.torque
            channels.setdefault(stamp_to_ns(msg.header.stamp), [f.x, f.y, f.z, m.z])
        missing = [s for s in stamps if s not in channels]
        if missing:
            raise ValueError(f"{name}: {len(missing)} odometry stamps have no truth sample (first at "
                             f"{missing[0] / _NS:.9f} s)")
        truth_world = np.array([channels[s] for s in stamps])
    return RecordedRun(t, np.array([states[s][1] for s in stamps]), np.array([states[s][2] for s in stamps]), u,
                       truth_world, name)
