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

from collections.abc import Mapping

import numpy as np
from agno_estimator.conversions import odometry_from_state, stamp_from_ns
from agno_msgs_free_pkg.model import euler_rate_matrix
from agno_msgs_free_pkg.scenarios import MeasurementNoise
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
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
