"""Rigid-body model of the two-quadrotor beam carrier (paper eqs. 1-19, corrected by ERRATA 1-7).

Conventions
-----------
* World frame: ENU (REP-103), z up. Body frame: FLU at the system CoM; the beam lies along body y.
* Euler angles ``xi = [phi, theta, psi]`` in the ZXY convention: ``R = Rz(psi) Rx(phi) Ry(theta)``
  maps body vectors to world (erratum 1).
* Generalized coordinates ``eta = [x, y, z, phi, theta, psi]`` (m, rad); ``eta_dot`` is its time
  derivative (Euler *rates*, not body rates).
* Input ``u = [T, tau_x, tau_y, tau_z]``: total thrust along body z (N) and body torques (N m).
* Generalized wrench ``[f_ex (world, N), Theta^T M_body (N m)]`` (erratum 7); its last entry is the
  world-z (yaw) torque exactly.

All functions are pure and allocate small numpy arrays; angles in rad.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from types import ModuleType

import numpy as np

from . import lanes

E3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters, defaults from the paper's Table I and errata 14-15.

    mass: total mass m (kg). inertia: body principal inertia (Ixx, Iyy, Izz) about the CoM (kg m^2).
    g: gravity (m/s^2). attachments: quadrotor CoM positions s_1, s_2 in the body frame (m).
    quad_mass: mass of one quadrotor (kg); the payload beam carries the rest.
    payload_radius: beam tube radius (m). arm_length: rotor arm r (m). thrust_coefficient k_t
    (N s^2/rad^2), drag_coefficient k_m (N m s^2/rad^2). max_thrust_per_uav: 35 N (erratum 14).
    """

    mass: float = 3.9
    inertia: tuple[float, float, float] = (3.227, 0.061, 3.277)
    g: float = 9.81
    attachments: tuple[tuple[float, float, float], ...] = ((0.0, 1.0, 0.0), (0.0, -1.0, 0.0))
    quad_mass: float = 1.4
    payload_radius: float = 0.05
    arm_length: float = 0.25
    thrust_coefficient: float = 1.2e-5
    drag_coefficient: float = 4.8e-7
    max_thrust_per_uav: float = 35.0
    inertia_matrix: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Types and sizes first, each named, so the relations below compare numbers only.
        for name in ("mass", "g", "quad_mass", "payload_radius", "arm_length", "thrust_coefficient",
                     "drag_coefficient", "max_thrust_per_uav"):
            _finite_number(name, getattr(self, name))
        for i, value in enumerate(_sized("inertia", self.inertia, 3, "(Ixx, Iyy, Izz) in kg m^2")):
            _finite_number(f"inertia[{i}]", value)
        for j, s in enumerate(_sized("attachments", self.attachments, 2, "two 3-vectors s_1, s_2 in m")):
            for i, value in enumerate(_sized(f"attachments[{j}]", s, 3, "a 3-vector in m")):
                _finite_number(f"attachments[{j}][{i}]", value)
        checks = [
            (self.mass > 0, f"mass must be > 0 kg, got {self.mass}"),
            (all(i > 0 for i in self.inertia), f"inertias must be > 0 kg m^2, got {self.inertia}"),
            (self.g > 0, f"g must be > 0 m/s^2, got {self.g}"),
            (0 < 2 * self.quad_mass < self.mass,
             f"quad_mass must satisfy 0 < 2*quad_mass < mass, got {self.quad_mass}"),
            (self.payload_radius > 0, "payload_radius must be > 0 m"),
            (self.arm_length > 0, "arm_length must be > 0 m"),
            (self.thrust_coefficient > 0, "thrust_coefficient must be > 0"),
            (self.drag_coefficient > 0, "drag_coefficient must be > 0"),
            (self.max_thrust_per_uav > 0, "max_thrust_per_uav must be > 0 N"),
            (2 * self.max_thrust_per_uav > self.mass * self.g,
             "two UAVs at max_thrust_per_uav cannot lift mass*g"),
        ]
        for ok, reason in checks:
            if not ok:
                raise ValueError(f"VehicleParams: {reason}")
        s1, s2 = np.asarray(self.attachments, dtype=float)
        # The body frame is at the CoM with a diagonal inertia (Assumption 3, erratum 15): the two
        # quadrotors must sit symmetrically on body y, or the model's I and CoM would be wrong.
        if np.abs(s1 + s2).max() > 1e-9 or abs(s1[0]) + abs(s1[2]) > 1e-9 or s1[1] == 0:
            raise ValueError(f"VehicleParams: attachments must be (0, +-L/2, 0) about the CoM, got {self.attachments}")
        object.__setattr__(self, "inertia_matrix", np.diag(np.asarray(self.inertia, dtype=float)))
        quad = quad_inertia(self)
        if np.any(quad <= 0):
            raise ValueError(
                f"VehicleParams: inertia {self.inertia} is too small for two {self.quad_mass} kg "
                f"quadrotors at {self.attachments} plus the beam (quadrotor inertia would be {quad})")

    @property
    def payload_mass(self) -> float:
        """Beam mass m_p = m - 2 m_q (kg)."""
        return self.mass - 2 * self.quad_mass

    @property
    def drag_ratio(self) -> float:
        """varrho = k_m / k_t (m): yaw torque per newton of rotor thrust (eq. 4)."""
        return self.drag_coefficient / self.thrust_coefficient

    @property
    def beam_length(self) -> float:
        """L_p: distance between the two attachment points (m)."""
        return float(np.linalg.norm(np.subtract(*self.attachments)))


def _finite_number(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"VehicleParams: {name} must be a finite number, got {value!r}")


def _sized(name: str, value, size: int, what: str) -> list:
    try:
        items = list(value)
    except TypeError:
        items = None
    if isinstance(value, str) or items is None or len(items) != size:
        raise ValueError(f"VehicleParams: {name} must be {what}, got {value!r}")
    return items


def payload_inertia(params: VehicleParams) -> np.ndarray:
    """Thin-walled tube along body y about its own CoM: diag(m(r^2/2 + L^2/12), m r^2, same)."""
    m, r, length = params.payload_mass, params.payload_radius, params.beam_length
    transverse = m * (r * r / 2 + length * length / 12)
    return np.array([transverse, m * r * r, transverse])


def quad_inertia(params: VehicleParams) -> np.ndarray:
    """Per-quadrotor principal inertia (kg m^2) implied by the total: I = I_p + sum(I_q + m_q(|s|^2 1 - s s^T))."""
    parallel = sum(params.quad_mass * (np.dot(s, s) - np.square(s)) for s in map(np.asarray, params.attachments))
    return (np.asarray(params.inertia) - payload_inertia(params) - parallel) / 2


def rotation_matrix(xi: np.ndarray) -> np.ndarray:
    """R(xi) = Rz(psi) Rx(phi) Ry(theta): body -> world (erratum 1)."""
    sf, cf = math.sin(xi[0]), math.cos(xi[0])
    st, ct = math.sin(xi[1]), math.cos(xi[1])
    sp, cp = math.sin(xi[2]), math.cos(xi[2])
    return np.array([
        [cp * ct - sp * sf * st, -sp * cf, cp * st + sp * sf * ct],
        [sp * ct + cp * sf * st, cp * cf, sp * st - cp * sf * ct],
        [-cf * st, sf, cf * ct],
    ])


def euler_from_rotation(r: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation_matrix`: [phi, theta, psi] with phi in [-pi/2, pi/2]."""
    phi = math.asin(max(-1.0, min(1.0, r[2, 1])))
    return np.array([phi, math.atan2(-r[2, 0], r[2, 2]), math.atan2(-r[0, 1], r[1, 1])])


def euler_rate_matrix(xi: np.ndarray) -> np.ndarray:
    """Theta(xi) with omega_body = Theta xi_dot (eq. 1 with the (1,3) entry of erratum 2). det = cos(phi)."""
    sf, cf = math.sin(xi[0]), math.cos(xi[0])
    st, ct = math.sin(xi[1]), math.cos(xi[1])
    return np.array([[ct, 0.0, -cf * st], [0.0, 1.0, sf], [st, 0.0, cf * ct]])


def euler_rate_matrix_partials(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(dTheta/dphi, dTheta/dtheta); Theta does not depend on psi."""
    sf, cf = math.sin(xi[0]), math.cos(xi[0])
    st, ct = math.sin(xi[1]), math.cos(xi[1])
    d_phi = np.array([[0.0, 0.0, sf * st], [0.0, 0.0, cf], [0.0, 0.0, -sf * ct]])
    d_theta = np.array([[-st, 0.0, -cf * ct], [0.0, 0.0, 0.0], [ct, 0.0, -cf * st]])
    return d_phi, d_theta


def euler_rate_matrix_derivative(xi: np.ndarray, xi_dot: np.ndarray) -> np.ndarray:
    """dTheta/dt = dTheta/dphi * phi_dot + dTheta/dtheta * theta_dot."""
    d_phi, d_theta = euler_rate_matrix_partials(xi)
    return d_phi * xi_dot[0] + d_theta * xi_dot[1]


def inertia_tensor(xi: np.ndarray, inertia_diag) -> np.ndarray:
    """J(xi) = Theta^T I Theta (eq. 17, erratum 3), kg m^2, in Euler coordinates."""
    theta = euler_rate_matrix(xi)
    return theta.T @ (np.asarray(inertia_diag, dtype=float)[:, None] * theta)


def coriolis_matrix(xi: np.ndarray, xi_dot: np.ndarray, inertia_diag) -> np.ndarray:
    """C_r(xi, xi_dot) = Theta^T (I dTheta/dt + [Theta xi_dot]x I Theta) (erratum 6).

    Then J xi_ddot + C_r xi_dot = Theta^T (tau + M_body) is the body Euler equation in ZXY coordinates.
    """
    inertia = np.diag(np.asarray(inertia_diag, dtype=float))
    theta = euler_rate_matrix(xi)
    omega = theta @ xi_dot
    return theta.T @ (inertia @ euler_rate_matrix_derivative(xi, xi_dot) + skew(omega) @ inertia @ theta)


def wrap_angle(a):
    """Angle(s) in rad wrapped to (-pi, pi]; a float or a numpy array (plain operators, no numpy call for a
    float: it runs per sample in the EKF and the attitude controller)."""
    return math.pi - (math.pi - a) % (2 * math.pi)


def skew(v: np.ndarray) -> np.ndarray:
    """[v]x such that skew(v) @ w = v x w."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def generalized_inertia(eta: np.ndarray, params: VehicleParams) -> np.ndarray:
    """M(eta) = blkdiag(m 1_3, J(xi)) (eq. 19), 6x6."""
    out = np.zeros((6, 6))
    out[0, 0] = out[1, 1] = out[2, 2] = params.mass
    out[3:, 3:] = inertia_tensor(eta[3:], params.inertia)
    return out


def generalized_coriolis(eta: np.ndarray, eta_dot: np.ndarray, params: VehicleParams) -> np.ndarray:
    """C(eta, eta_dot) = blkdiag(0_3, C_r) (eq. 19), 6x6."""
    out = np.zeros((6, 6))
    out[3:, 3:] = coriolis_matrix(eta[3:], eta_dot[3:], params.inertia)
    return out


def gravity_vector(params: VehicleParams) -> np.ndarray:
    """G = [0, 0, m g, 0, 0, 0] (eq. 19), N."""
    return np.array([0.0, 0.0, params.mass * params.g, 0.0, 0.0, 0.0])


def hover_input(params: VehicleParams) -> np.ndarray:
    """u = [T, tau] = [m g, 0, 0, 0] (N along body z, N m body): the total input that holds the level carrier at
    rest; what the loop and the estimators assume before any control is known."""
    return np.array([params.mass * params.g, 0.0, 0.0, 0.0])


def input_matrix(eta: np.ndarray) -> np.ndarray:
    """A(eta) = [[-R e3, 0], [0, -Theta^T]] for u = [T, tau_body] (erratum 5), 6x4."""
    xi = eta[3:]
    out = np.zeros((6, 4))
    out[:3, 0] = -rotation_matrix(xi)[:, 2]
    out[3:, 1:] = -euler_rate_matrix(xi).T
    return out


def generalized_wrench(f_world: np.ndarray, m_body: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """[f_ex, Theta^T M_body]: the wrench as it enters eq. 18 (erratum 7)."""
    return np.concatenate([f_world, euler_rate_matrix(xi).T @ m_body])


def body_wrench(generalized: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Inverse of :func:`generalized_wrench`: [f_ex world, M_body = Theta^-T M_gen]."""
    return np.concatenate([generalized[:3], np.linalg.solve(euler_rate_matrix(xi).T, generalized[3:])])


# ZXY Euler angles are singular at |phi| = 90 deg (det Theta = cos phi): the Euler rates Theta^-1 omega and the body
# torque Theta^-T M_gen grow like 1/cos(phi) (the EKF's J^-1 like 1/cos(phi)^2), and at cos(phi) = 0 they do not
# exist. Below this |cos(phi)| (|phi| > 84.26 deg; the closed loop counts 1.2 rad = 69 deg as diverged) measurement
# noise would be amplified more than 10x into the estimate, so such attitudes are refused rather than estimated.
SINGULAR_COS_PHI = 0.1


class SingularAttitudeError(ValueError):
    """The attitude is too close to the ZXY singularity for Euler rates (|cos(phi)| < SINGULAR_COS_PHI)."""


def outside_singular_band(cos_phi):
    """|cos(phi)| >= SINGULAR_COS_PHI, for a float or per lane (a nan fails it): where Euler rates are computed."""
    return abs(cos_phi) >= SINGULAR_COS_PHI


def check_attitude(phi: float) -> None:
    """Raise SingularAttitudeError if the roll phi (rad) is within the singular band |cos(phi)| < SINGULAR_COS_PHI."""
    if not outside_singular_band(math.cos(phi)):
        raise SingularAttitudeError(f"roll {math.degrees(phi):.2f} deg is within "
                                    f"{math.degrees(math.acos(SINGULAR_COS_PHI)):.2f}..90 deg of the ZXY "
                                    "singularity (det Theta = cos phi): no Euler rates there")


def body_rates_to_euler_rates(xi: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """xi_dot = Theta^-1 omega_body (closed form; det Theta = cos(phi), singular at phi = +-90 deg). For B runs
    (lanes.py): xi and omega (3, B) arrays or 3 lane values each -> (3, B)."""
    phi, theta = xi[0], xi[1]
    ops = lanes.of(phi, theta)  # once per call
    sf, cf = ops.sin(phi), ops.cos(phi)
    st, ct = ops.sin(theta), ops.cos(theta)
    w1, w2, w3 = omega
    psi_dot = (ct * w3 - st * w1) / cf
    return np.array([ct * w1 + st * w3, w2 - sf * psi_dot, psi_dot])


def body_torque(xi, xi_dot, xi_ddot, inertia_diag, ops: ModuleType = lanes.floats) -> list:
    """Body torque (N m) that produces the Euler acceleration xi_ddot, free of external torque:
    tau = I (Theta xi_ddot + Thetadot xi_dot) + omega x I omega, i.e. Theta^-T (J xi_ddot + C_r xi_dot).
    xi, xi_dot, xi_ddot: 3 floats each, or 3 lane values ((B,) arrays) with ops=lanes; returns 3 of them."""
    a, b, c = inertia_diag
    sf, cf = ops.sin(xi[0]), ops.cos(xi[0])
    st, ct = ops.sin(xi[1]), ops.cos(xi[1])
    dphi, dtheta, dpsi = xi_dot
    ddphi, ddtheta, ddpsi = xi_ddot
    w1, w2, w3 = ct * dphi - cf * st * dpsi, dtheta + sf * dpsi, st * dphi + cf * ct * dpsi
    # omega_dot = Theta xi_ddot + Thetadot xi_dot
    v1 = ct * ddphi - cf * st * ddpsi - st * dtheta * dphi + (sf * st * dphi - cf * ct * dtheta) * dpsi
    v2 = ddtheta + sf * ddpsi + cf * dphi * dpsi
    v3 = st * ddphi + cf * ct * ddpsi + ct * dtheta * dphi - (sf * ct * dphi + cf * st * dtheta) * dpsi
    return [a * v1 + (c - b) * w2 * w3, b * v2 + (a - c) * w3 * w1, c * v3 + (b - a) * w1 * w2]


# --- quaternions [w, x, y, z], body -> world -------------------------------------------------


def quaternion_from_euler(xi: np.ndarray) -> np.ndarray:
    """Unit quaternion of R = Rz(psi) Rx(phi) Ry(theta)."""
    def axis_quat(angle: float, axis: int) -> np.ndarray:
        q = np.zeros(4)
        q[0] = math.cos(angle / 2)
        q[1 + axis] = math.sin(angle / 2)
        return q

    return quaternion_multiply(quaternion_multiply(axis_quat(xi[2], 2), axis_quat(xi[0], 0)), axis_quat(xi[1], 1))


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a (x) b."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def rotation_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (body -> world) of a unit quaternion [w, x, y, z]."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def euler_from_quaternion(q) -> np.ndarray:
    """ZXY Euler angles of a unit quaternion (the entries of R that :func:`euler_from_rotation` reads). For B runs
    (lanes.py): q a (4, B) array or 4 lane values -> (3, B)."""
    w, x, y, z = q
    r21 = 2 * (y * z + w * x)
    ops = lanes.of(r21)  # once per call (r21 has every component)
    phi = ops.asin(ops.maximum(-1.0, ops.minimum(1.0, r21)))  # not clip: a float NaN still gives pi/2
    theta = ops.atan2(-2 * (x * z - w * y), 1 - 2 * (x * x + y * y))
    psi = ops.atan2(-2 * (x * y - w * z), 1 - 2 * (x * x + z * z))
    return np.array([phi, theta, psi])


# --- pose/twist <-> eta (Odometry per REP-105: pose in world, twist in the child/body frame) ---------


def eta_from_pose_twist(position, quaternion, linear_body, angular_body) -> tuple[np.ndarray, np.ndarray]:
    """(eta, eta_dot) from a world pose (m, unit quaternion [w, x, y, z] body->world) and a body-frame twist
    (m/s, rad/s): v_world = R v_body, xi_dot = Theta^-1 omega_body. Raises SingularAttitudeError near phi = +-90 deg
    (see check_attitude)."""
    xi = euler_from_quaternion(quaternion)
    check_attitude(xi[0])
    w, x, y, z = (float(c) for c in quaternion)
    vx, vy, vz = (float(c) for c in linear_body)
    # R v = v + 2 w (r x v) + 2 r x (r x v), r = (x, y, z): no 3x3 matrix per sample (a bag has thousands)
    cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
    v_world = (vx + 2 * (w * cx + y * cz - z * cy), vy + 2 * (w * cy + z * cx - x * cz),
               vz + 2 * (w * cz + x * cy - y * cx))
    eta = np.array([*(float(c) for c in position), *xi.tolist()])
    return eta, np.array([*v_world, *body_rates_to_euler_rates(xi, angular_body).tolist()])


def pose_twist_from_eta(eta, eta_dot) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`eta_from_pose_twist`: (position, quaternion [w, x, y, z], v_body, omega_body)."""
    eta, eta_dot = np.asarray(eta, dtype=float), np.asarray(eta_dot, dtype=float)
    xi = eta[3:]
    rot = rotation_matrix(xi)
    return eta[:3].copy(), quaternion_from_euler(xi), rot.T @ eta_dot[:3], euler_rate_matrix(xi) @ eta_dot[3:]
