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
import math
import struct
from collections.abc import Mapping, Sequence

import numpy as np
from agno_estimator.conversions import odometry_from_state, stamp_from_ns, state_from_pose_twist
from agno_msgs_free_pkg.conventions import to_rep105
from agno_msgs_free_pkg.evaluation import RecordedRun, control_stamps_applied, inputs_applied
from agno_msgs_free_pkg.model import SingularAttitudeError, euler_from_quaternion, euler_rate_matrix
from agno_msgs_free_pkg.scenarios import MeasurementNoise
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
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


_CDR_LE = b"\x00\x01\x00\x00"  # encapsulation header: plain CDR, little endian
ODOMETRY_DOUBLES = 85
"""float64 fields of a serialized nav_msgs/Odometry after its strings: pose (7), covariance (36), twist (6),
covariance (36)."""


def _cdr_string(data: bytes, offset: int) -> tuple[str, int]:
    """A CDR string at ``offset`` (aligned to 4, relative to the payload after the 4-byte encapsulation):
    (text, offset after it)."""
    offset = (offset + 3) & ~3
    (length,) = struct.unpack_from("<I", data, 4 + offset)
    return data[8 + offset:7 + offset + length].decode(), offset + 4 + length


def _layout(data: bytes, strings: int) -> tuple[list[str], int]:
    """(the strings after the stamp, byte offset of the float64 block) of one serialized message."""
    offset, names = 8, []
    for _ in range(strings):
        name, offset = _cdr_string(data, offset)
        names.append(name)
    return names, 4 + ((offset + 7) & ~7)


def decode_stamped(raw: Sequence[bytes], doubles: int, strings: int) -> tuple[np.ndarray, list[tuple], np.ndarray]:
    """Decode serialized messages of a header-first type whose other fields are ``strings`` - 1 more strings and
    then ``doubles`` float64 (geometry_msgs/WrenchStamped: 1, 6; nav_msgs/Odometry: 2, 85), without message
    objects (a bag is read ~10x faster than through rosbags' or rclpy's deserializers). Returns (stamps ns
    (N,) int64, per message the strings (frame_id, ...), (N, doubles) float64). Raises ValueError for another
    encoding or a size that does not fit the layout."""
    if not raw:
        return np.empty(0, dtype=np.int64), [], np.empty((0, doubles))
    names, start = _layout(raw[0], strings)
    size, head = start + 8 * doubles, raw[0][:4] + raw[0][12:start]
    if all(len(d) == size and d[:4] + d[12:start] == head for d in raw):  # one layout (usual): vectorized
        block = np.frombuffer(b"".join(raw), dtype=np.uint8).reshape(len(raw), size)
        if raw[0][:4] != _CDR_LE:
            raise ValueError(f"not little-endian CDR (encapsulation {bytes(raw[0][:4]).hex()})")
        sec = block[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
        nanosec = block[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
        return sec * _NS + nanosec, [tuple(names)] * len(raw), block[:, start:].copy().view("<f8")
    stamps = np.empty(len(raw), dtype=np.int64)
    frames, values = [], np.empty((len(raw), doubles))
    for i, data in enumerate(raw):
        if data[:4] != _CDR_LE:
            raise ValueError(f"message {i}: not little-endian CDR (encapsulation {bytes(data[:4]).hex()})")
        sec, nanosec = struct.unpack_from("<iI", data, 4)
        stamps[i] = sec * _NS + nanosec
        names, start = _layout(data, strings)
        frames.append(tuple(names))
        if len(data) != start + 8 * doubles:
            raise ValueError(f"message {i}: {len(data)} bytes, expected {start + 8 * doubles} for this layout")
        values[i] = np.frombuffer(data, dtype="<f8", count=doubles, offset=start)
    return stamps, frames, values


def odometry_rows(fields: np.ndarray, convention: str = "enu_flu", twist_frame: str = "child") -> tuple[
        np.ndarray, np.ndarray, np.ndarray, dict[str, int]]:
    """The odometry rows the estimator node would accept, converted as it converts them: (kept (M,) indices into
    ``fields``, eta (M, 6), eta_dot (M, 6), {node counter ``odometry_<kind>``: rows refused}).

    ``fields`` (N, ODOMETRY_DOUBLES): decoded nav_msgs/Odometry float64 blocks (:func:`decode_stamped`);
    ``convention`` / ``twist_frame``: the source's frames (agno_estimator.conversions.state_from_pose_twist, the
    one odometry conversion). A row it refuses (non-finite, not a unit quaternion) is dropped and counted, as the
    node drops it; a row in the ZXY singular band is kept with its pose and a nan eta_dot, so evaluation.evaluate
    withholds it as the node withholds it. eta: world ENU position (m), ZXY Euler angles (rad); eta_dot: world
    velocity (m/s), Euler rates (rad/s)."""
    pose_twist = np.hstack([fields[:, 0:7], fields[:, 43:49]]).tolist()  # covariances are not used
    kept: list[int] = []
    eta_rows: list[np.ndarray] = []
    eta_dot_rows: list[np.ndarray] = []
    refused: dict[str, int] = {}
    for k, values in enumerate(pose_twist):
        try:
            _, eta, eta_dot = state_from_pose_twist(0.0, values, convention, twist_frame)
        except SingularAttitudeError:
            px, py, pz, ox, oy, oz, ow = values[:7]
            norm = math.sqrt(ow * ow + ox * ox + oy * oy + oz * oz)  # within 1e-3 of 1: the conversion checked it
            position, q, _, _ = to_rep105((px, py, pz), (ow / norm, ox / norm, oy / norm, oz / norm), values[7:10],
                                          values[10:13], convention, twist_frame)
            eta, eta_dot = np.concatenate([position, euler_from_quaternion(q)]), np.full(6, np.nan)
        except ValueError as err:
            kind = f"odometry_{getattr(err, 'kind', 'refused')}"
            refused[kind] = refused.get(kind, 0) + 1
            continue
        kept.append(k)
        eta_rows.append(eta)
        eta_dot_rows.append(eta_dot)
    return (np.array(kept, dtype=np.int64), np.array(eta_rows).reshape(-1, 6), np.array(eta_dot_rows).reshape(-1, 6),
            refused)


def describe_refused(refused: Mapping[str, int]) -> str:
    """One line for eval's notes: the odometry rows :func:`odometry_rows` dropped, per node counter."""
    return ("odometry refused at conversion (dropped, as the estimator node refuses it): "
            + (", ".join(f"{n} {kind}" for kind, n in refused.items()) if refused else "none"))


def recorded_run(odometry: Sequence[bytes], controls: Sequence[bytes], truth: Sequence[bytes] | None,
                 hover: Sequence[float], name: str = "bag") -> tuple[RecordedRun, dict[str, int]]:
    """A core RecordedRun from serialized (CDR) nav_msgs/Odometry, control and truth geometry_msgs/WrenchStamped
    messages, and the odometry samples refused at conversion, per node counter (:func:`odometry_rows`: refused
    rows dropped, singular ones kept with a nan eta_dot). The odometry rows stay in bag order, re-sends and stamps
    going back included: evaluation.evaluate screens them as the node does. u[k] = the control in
    force over (t_{k-1}, t_k] (evaluation.inputs_applied; u = [force.z, torque] as control_to_input), control_t its
    stamp. Truth must be in frame world, one per odometry stamp."""
    stamps, _, fields = decode_stamped(odometry, ODOMETRY_DOUBLES, 2)
    kept, eta, eta_dot, refused = odometry_rows(fields)
    if len(kept) < 2:
        raise ValueError(f"{name}: fewer than 2 usable odometry messages (refused: {refused or 'none'})")
    keys = stamps[kept]
    t = keys / _NS
    control_stamps, _, wrenches = decode_stamped(controls, 6, 1)
    order = np.argsort(control_stamps, kind="stable")
    control_t = control_stamps[order] / _NS
    u = inputs_applied(t, control_t, wrenches[order][:, 2:], hover)
    truth_world = None
    if truth is not None:
        truth_stamps, frames, wrenches = decode_stamped(truth, 6, 1)
        wrong = sorted({f for (f,) in frames if f != WORLD_FRAME})
        if wrong:
            raise ValueError(f"{name}: truth must be in frame {WORLD_FRAME!r}, got {wrong}")
        channels = dict(zip(truth_stamps.tolist(), wrenches[:, [0, 1, 2, 5]]))
        missing = [s for s in keys.tolist() if s not in channels]
        if missing:
            raise ValueError(f"{name}: {len(missing)} odometry stamps have no truth sample (first at "
                             f"{missing[0] / _NS:.9f} s)")
        truth_world = np.array([channels[s] for s in keys.tolist()])
    run = RecordedRun(t, eta, eta_dot, u, truth_world, name, control_t=control_stamps_applied(t, control_t))
    return run, refused
