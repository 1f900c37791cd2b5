"""Unit tests of ``model.py`` against hand-derived and independent references (ERRATA 1-7, 10, 14, 15).

Every reference here is built without calling the function under test: rotations from elementary
matrices and scipy, body rates from finite differences of R, eq. 17 from its printed component
formulas, the generalized torque from virtual work on finite differences of R.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from agno_msgs_free_pkg.model import (
    VehicleParams,
    body_rates_to_euler_rates,
    body_torque,
    body_wrench,
    coriolis_matrix,
    euler_from_quaternion,
    euler_from_rotation,
    euler_rate_matrix,
    euler_rate_matrix_derivative,
    euler_rate_matrix_partials,
    generalized_coriolis,
    generalized_inertia,
    generalized_wrench,
    gravity_vector,
    inertia_tensor,
    input_matrix,
    payload_inertia,
    quad_inertia,
    quaternion_from_euler,
    quaternion_multiply,
    rotation_from_quaternion,
    rotation_matrix,
    skew,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from agno_msgs_free_pkg import model

# ----------------------------------------------------------------------------- independent references

IXX, IYY, IZZ = 3.227, 0.061, 3.277
INERTIA = np.array([IXX, IYY, IZZ])
MASS, G = 3.9, 9.81
E1, E2, E3 = np.eye(3)


def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def r_ref(xi) -> np.ndarray:
    """R = Rz(psi) Rx(phi) Ry(theta) from elementary rotations (erratum 1)."""
    return rz(xi[2]) @ rx(xi[0]) @ ry(xi[1])


def r_scipy(xi) -> np.ndarray:
    return Rotation.from_euler("ZXY", [xi[2], xi[0], xi[1]]).as_matrix()


def vee(s: np.ndarray) -> np.ndarray:
    """Axial vector of the antisymmetric part of s."""
    return 0.5 * np.array([s[2, 1] - s[1, 2], s[0, 2] - s[2, 0], s[1, 0] - s[0, 1]])


def omega_fd(xi0, xi_dot, h: float = 1e-5) -> np.ndarray:
    """Body rate vee(R^T dR/dt) at t=0 along xi(t) = xi0 + t xi_dot, central differences of scipy's R."""
    xi0, xi_dot = np.asarray(xi0, float), np.asarray(xi_dot, float)
    r_dot = (r_scipy(xi0 + h * xi_dot) - r_scipy(xi0 - h * xi_dot)) / (2 * h)
    return vee(r_scipy(xi0).T @ r_dot)


def theta_ref(xi) -> np.ndarray:
    """Theta from its kinematic meaning: omega = phi_dot Ry^T e1 + theta_dot e2 + psi_dot Ry^T Rx^T e3."""
    return np.column_stack([ry(xi[1]).T @ E1, E2, ry(xi[1]).T @ rx(xi[0]).T @ E3])


def theta_dot_fd(xi, xi_dot, h: float = 1e-5) -> np.ndarray:
    xi, xi_dot = np.asarray(xi, float), np.asarray(xi_dot, float)
    return (theta_ref(xi + h * xi_dot) - theta_ref(xi - h * xi_dot)) / (2 * h)


def cross_matrix(v) -> np.ndarray:
    return np.array([np.cross(v, e) for e in np.eye(3)]).T


def j_eq17(xi, inertia=INERTIA) -> np.ndarray:
    """Printed component formulas of eq. 17."""
    ixx, iyy, izz = inertia
    sf, cf, stt, ct = math.sin(xi[0]), math.cos(xi[0]), math.sin(xi[1]), math.cos(xi[1])
    j11 = ixx * ct**2 + izz * stt**2
    j13 = (izz - ixx) * cf * stt * ct
    j22 = iyy
    j23 = iyy * sf
    j33 = ixx * cf**2 * stt**2 + izz * cf**2 * ct**2 + iyy * sf**2
    return np.array([[j11, 0.0, j13], [0.0, j22, j23], [j13, j23, j33]])


def printed_theta_eq1(xi) -> np.ndarray:
    """Eq. 1 exactly as printed (entry (1,3) = -sin(theta))."""
    sf, cf, stt, ct = math.sin(xi[0]), math.cos(xi[0]), math.sin(xi[1]), math.cos(xi[1])
    return np.array([[ct, 0.0, -stt], [0.0, 1.0, sf], [stt, 0.0, cf * ct]])


def body_euler_accel(omega, tau, m_body, inertia=INERTIA) -> np.ndarray:
    """w_dot from I w_dot + w x I w = tau + M_body."""
    return (tau + m_body - np.cross(omega, inertia * omega)) / inertia


phis = st.floats(-1.2, 1.2)
wide = st.floats(-3.1, 3.1)
rates = st.floats(-2.0, 2.0)
xis = st.tuples(phis, wide, wide).map(np.array)
vec3 = st.tuples(rates, rates, rates).map(np.array)
moments = st.tuples(*[st.floats(-5.0, 5.0)] * 3).map(np.array)
FAST = settings(max_examples=60, deadline=None, derandomize=True)


# ----------------------------------------------------------------------------- E1: ZXY convention


@FAST
@given(xis)
def test_E1_rotation_matrix_is_zxy_from_elementary_rotations(xi):
    r = rotation_matrix(xi)
    np.testing.assert_allclose(r, r_ref(xi), atol=1e-12)
    np.testing.assert_allclose(r, r_scipy(xi), atol=1e-12)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)


def test_E1_rotation_matrix_hand_values():
    # Pure yaw 90 deg maps body x to world y; pure roll 90 deg maps body y to world z;
    # pure pitch 90 deg maps body z to world x.
    np.testing.assert_allclose(rotation_matrix([0, 0, math.pi / 2]) @ E1, E2, atol=1e-15)
    np.testing.assert_allclose(rotation_matrix([math.pi / 2, 0, 0]) @ E2, E3, atol=1e-15)
    np.testing.assert_allclose(rotation_matrix([0, math.pi / 2, 0]) @ E3, E1, atol=1e-15)
    # Order matters: ZXY differs from the common ZYX for a combined rotation.
    xi = np.array([0.4, 0.5, 0.6])
    zyx = Rotation.from_euler("ZYX", [xi[2], xi[1], xi[0]]).as_matrix()
    assert np.abs(rotation_matrix(xi) - zyx).max() > 0.05


@FAST
@given(xis)
def test_E1_euler_from_rotation_inverts_rotation_matrix(xi):
    np.testing.assert_allclose(euler_from_rotation(r_scipy(xi)), xi, atol=1e-9)
    np.testing.assert_allclose(euler_from_rotation(rotation_matrix(xi)), xi, atol=1e-9)


@FAST
@given(xis)
def test_E1_quaternions_agree_with_scipy(xi):
    rot = Rotation.from_euler("ZXY", [xi[2], xi[0], xi[1]])
    x, y, z, w = rot.as_quat()
    q_ref = np.array([w, x, y, z])
    q = quaternion_from_euler(xi)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
    assert min(np.abs(q - q_ref).max(), np.abs(q + q_ref).max()) < 1e-12
    np.testing.assert_allclose(rotation_from_quaternion(q_ref), rot.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(euler_from_quaternion(q_ref), xi, atol=1e-9)
    np.testing.assert_allclose(euler_from_quaternion(-q_ref), xi, atol=1e-9)  # q and -q: same attitude
    psi, phi, theta = rot.as_euler("ZXY")
    np.testing.assert_allclose(euler_from_quaternion(q_ref), [phi, theta, psi], atol=1e-9)


def test_E1_quaternion_multiply_matches_scipy_composition():
    rng = np.random.default_rng(1)
    for _ in range(20):
        a, b = Rotation.random(2, random_state=rng.integers(1 << 30))
        qa = np.roll(a.as_quat(), 1)
        qb = np.roll(b.as_quat(), 1)
        qab = quaternion_multiply(qa, qb)
        np.testing.assert_allclose(rotation_from_quaternion(qab), (a * b).as_matrix(), atol=1e-12)


# ----------------------------------------------------------------------------- E2: Theta


@FAST
@given(xis, vec3)
def test_E2_theta_maps_euler_rates_to_body_rates_by_finite_differences(xi, xi_dot):
    np.testing.assert_allclose(euler_rate_matrix(xi) @ xi_dot, omega_fd(xi, xi_dot), atol=1e-8)


@FAST
@given(xis)
def test_E2_theta_matches_independent_construction_and_det_is_cos_phi(xi):
    theta = euler_rate_matrix(xi)
    np.testing.assert_allclose(theta, theta_ref(xi), atol=1e-14)
    assert np.linalg.det(theta) == pytest.approx(math.cos(xi[0]), abs=1e-12)
    # Hand value of the corrected (1,3) entry.
    assert theta[0, 2] == pytest.approx(-math.cos(xi[0]) * math.sin(xi[1]), abs=1e-15)


def test_E2_theta_reference_itself_matches_finite_differences():
    """Cross-check of the test's own Theta reference (so later tests built on it are sound)."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        xi = rng.uniform([-1.2, -3, -3], [1.2, 3, 3])
        for i in range(3):
            np.testing.assert_allclose(theta_ref(xi)[:, i], omega_fd(xi, np.eye(3)[i]), atol=1e-9)


def test_E2_printed_eq1_is_wrong_at_tilt():
    xi = np.array([0.6, 0.6, 0.3])
    xi_dot = np.array([0.0, 0.0, 1.0])  # 1 rad/s yaw rate at 0.6 rad roll and pitch
    truth = omega_fd(xi, xi_dot)
    err_printed = np.abs(printed_theta_eq1(xi) @ xi_dot - truth).max()
    err_code = np.abs(euler_rate_matrix(xi) @ xi_dot - truth).max()
    assert err_printed > 0.05  # (1 - cos 0.6) sin 0.6 = 0.0989 rad/s
    assert err_printed == pytest.approx((1 - math.cos(0.6)) * math.sin(0.6), abs=1e-8)
    assert err_code < 1e-8


def test_E2_theta_singular_at_phi_90_deg():
    assert abs(np.linalg.det(euler_rate_matrix([math.pi / 2, 0.3, 0.1]))) < 1e-15
    np.testing.assert_allclose(euler_rate_matrix([0, 0, 1.7]), np.eye(3), atol=1e-15)


@FAST
@given(xis, vec3)
def test_E2_body_rates_to_euler_rates_inverts_theta(xi, omega):
    xi_dot = body_rates_to_euler_rates(xi, omega)
    np.testing.assert_allclose(theta_ref(xi) @ xi_dot, omega, atol=1e-9)


# ----------------------------------------------------------------------------- E3: J = Theta^T I Theta


@FAST
@given(xis)
def test_E3_inertia_tensor_matches_eq17_components(xi):
    j = inertia_tensor(xi, INERTIA)
    np.testing.assert_allclose(j, j_eq17(xi), atol=1e-12)
    np.testing.assert_allclose(j, theta_ref(xi).T @ np.diag(INERTIA) @ theta_ref(xi), atol=1e-12)
    np.testing.assert_allclose(j, j.T, atol=1e-15)


@FAST
@given(xis)
def test_E3_inertia_tensor_positive_definite_below_90_deg_roll(xi):
    j = inertia_tensor(xi, INERTIA)
    assert np.linalg.eigvalsh(j).min() > 0
    assert np.linalg.det(j) == pytest.approx(IXX * IYY * IZZ * math.cos(xi[0]) ** 2, rel=1e-9)


def test_E3_inertia_tensor_uses_given_inertia_and_depends_on_attitude():
    rng = np.random.default_rng(3)
    for _ in range(10):
        inertia = rng.uniform(0.05, 4.0, 3)
        xi = rng.uniform([-1.2, -3, -3], [1.2, 3, 3])
        np.testing.assert_allclose(inertia_tensor(xi, inertia), j_eq17(xi, inertia), atol=1e-12)
    np.testing.assert_allclose(inertia_tensor(np.zeros(3), INERTIA), np.diag(INERTIA), atol=1e-15)
    # J(xi) is attitude dependent: at 0.5 rad roll J33 = Izz c^2 + Iyy s^2 (theta=0), J23 = Iyy s.
    j = inertia_tensor([0.5, 0.0, 0.0], INERTIA)
    assert j[2, 2] == pytest.approx(IZZ * math.cos(0.5) ** 2 + IYY * math.sin(0.5) ** 2, abs=1e-12)
    assert j[1, 2] == pytest.approx(IYY * math.sin(0.5), abs=1e-12)
    # J does not depend on psi.
    np.testing.assert_allclose(inertia_tensor([0.3, 0.4, 0.0], INERTIA),
                               inertia_tensor([0.3, 0.4, 2.5], INERTIA), atol=1e-15)


# ----------------------------------------------------------------------------- E4/E7: generalized torque


def virtual_work_torque(tau_body, xi, h: float = 1e-6) -> np.ndarray:
    """Q_i = tau . d(theta_body)/d(xi_i), with d(theta_body) = vee(R^T dR) by finite differences."""
    out = np.zeros(3)
    for i in range(3):
        e = np.eye(3)[i]
        out[i] = tau_body @ vee(r_scipy(xi).T @ (r_scipy(xi + h * e) - r_scipy(xi - h * e)) / (2 * h))
    return out


@FAST
@given(xis, moments)
def test_E4_generalized_torque_is_theta_transpose_tau_by_virtual_work(xi, tau):
    gen = generalized_wrench(np.zeros(3), tau, xi)
    np.testing.assert_allclose(gen[3:], virtual_work_torque(tau, xi), atol=1e-8)
    np.testing.assert_allclose(gen[:3], 0.0, atol=0)


@FAST
@given(xis, vec3, moments)
def test_E4_power_balance_tau_dot_omega_equals_generalized_torque_dot_xi_dot(xi, xi_dot, tau):
    power_body = tau @ omega_fd(xi, xi_dot)  # body torque times body rate from R(t)
    power_gen = generalized_wrench(np.zeros(3), tau, xi)[3:] @ xi_dot
    assert power_gen == pytest.approx(power_body, abs=1e-7)


@FAST
@given(xis, moments)
def test_E4_only_psi_row_equals_world_z_torque(xi, tau):
    gen = generalized_wrench(np.zeros(3), tau, xi)[3:]
    assert gen[2] == pytest.approx((r_ref(xi) @ tau)[2], abs=1e-10)


def test_E4_roll_pitch_rows_differ_from_R_tau_when_psi_nonzero():
    # Hand case: level, yawed 90 deg, body torque about body x (= world y).
    xi, tau = np.array([0.0, 0.0, math.pi / 2]), np.array([1.0, 0.0, 0.0])
    gen = generalized_wrench(np.zeros(3), tau, xi)[3:]
    np.testing.assert_allclose(gen, [1.0, 0.0, 0.0], atol=1e-15)  # Theta = 1 when level
    np.testing.assert_allclose(r_ref(xi) @ tau, [0.0, 1.0, 0.0], atol=1e-15)  # eq. 13's R tau
    # A generic tilted, yawed case: both roll and pitch rows differ from R tau.
    xi, tau = np.array([0.3, -0.4, 0.9]), np.array([0.7, -0.5, 0.2])
    diff = generalized_wrench(np.zeros(3), tau, xi)[3:] - r_ref(xi) @ tau
    assert abs(diff[0]) > 0.1 and abs(diff[1]) > 0.1
    assert abs(diff[2]) < 1e-12


@FAST
@given(xis, moments, moments)
def test_E4_body_wrench_and_generalized_wrench_invert_each_other(xi, force, torque):
    gen = generalized_wrench(force, torque, xi)
    np.testing.assert_allclose(body_wrench(gen, xi), np.concatenate([force, torque]), atol=1e-9)
    back = generalized_wrench(*np.split(body_wrench(np.concatenate([force, torque]), xi), 2), xi)
    np.testing.assert_allclose(back, np.concatenate([force, torque]), atol=1e-9)
    np.testing.assert_allclose(gen[:3], force, atol=0)


@FAST
@given(xis, moments)
def test_E7_generalized_wrench_last_entry_is_world_yaw_torque(xi, torque_world):
    m_body = r_ref(xi).T @ torque_world
    gen = generalized_wrench(np.zeros(3), m_body, xi)
    assert gen[5] == pytest.approx(torque_world[2], abs=1e-10)
    # ... and M_body is recovered from the generalized torque by Theta^-T.
    np.testing.assert_allclose(body_wrench(gen, xi)[3:], m_body, atol=1e-9)
    np.testing.assert_allclose(gen[3:], theta_ref(xi).T @ m_body, atol=1e-12)


# ----------------------------------------------------------------------------- E5: input matrix


@FAST
@given(xis, st.floats(0.0, 70.0), moments)
def test_E5_input_matrix_blocks(xi, thrust, tau):
    eta = np.concatenate([[1.0, -2.0, 3.0], xi])
    a = input_matrix(eta)
    assert a.shape == (6, 4)
    out = a @ np.concatenate([[thrust], tau])
    np.testing.assert_allclose(out[:3], -r_ref(xi) @ E3 * thrust, atol=1e-12)
    np.testing.assert_allclose(out[3:], -theta_ref(xi).T @ tau, atol=1e-12)
    np.testing.assert_allclose(a[:3, 1:], 0.0, atol=0)
    np.testing.assert_allclose(a[3:, 0], 0.0, atol=0)


def test_E5_printed_input_matrix_differs_from_corrected():
    xi = np.array([0.2, -0.3, 1.0])
    eta = np.concatenate([np.zeros(3), xi])
    printed = np.zeros((6, 4))
    printed[:3, 0] = -r_ref(xi) @ E3
    printed[3:, 1:] = -r_ref(xi)
    assert np.abs(input_matrix(eta) - printed).max() > 0.3
    # Hover at level: A u = -G exactly, so the compact model gives T_ex = 0.
    np.testing.assert_allclose(input_matrix(np.zeros(6)) @ [MASS * G, 0, 0, 0] + gravity_vector(VehicleParams()),
                               0.0, atol=1e-12)


# ----------------------------------------------------------------------------- E6: Coriolis


@FAST
@given(xis, vec3, moments, moments)
def test_E6_euler_coordinate_dynamics_equal_body_euler_equation(xi, xi_dot, tau, m_body):
    theta = theta_ref(xi)
    omega = theta @ xi_dot
    omega_dot = body_euler_accel(omega, tau, m_body)
    xi_ddot = np.linalg.solve(theta, omega_dot - theta_dot_fd(xi, xi_dot) @ xi_dot)
    lhs = inertia_tensor(xi, INERTIA) @ xi_ddot + coriolis_matrix(xi, xi_dot, INERTIA) @ xi_dot
    np.testing.assert_allclose(lhs, theta.T @ (tau + m_body), atol=1e-7)


@FAST
@given(xis, vec3)
def test_E6_coriolis_power_identity(xi, xi_dot):
    """Kinetic-energy balance: xi_dot^T C xi_dot = 1/2 xi_dot^T J_dot xi_dot (J_dot by finite differences)."""
    h = 1e-5

    def j(x):
        return theta_ref(x).T @ np.diag(INERTIA) @ theta_ref(x)

    j_dot = (j(xi + h * xi_dot) - j(xi - h * xi_dot)) / (2 * h)
    lhs = xi_dot @ coriolis_matrix(xi, xi_dot, INERTIA) @ xi_dot
    assert lhs == pytest.approx(0.5 * xi_dot @ j_dot @ xi_dot, abs=1e-7)


def test_E6_printed_eq14_is_not_the_correct_coriolis_term():
    rng = np.random.default_rng(6)
    worst = 0.0
    for _ in range(20):
        xi = rng.uniform([-1.2, -3, -3], [1.2, 3, 3])
        xi_dot = rng.uniform(-2, 2, 3)
        theta, j = theta_ref(xi), j_eq17(xi)
        printed = j @ theta_dot_fd(xi, xi_dot) @ xi_dot + np.cross(theta @ xi_dot, j @ theta @ xi_dot)
        correct = coriolis_matrix(xi, xi_dot, INERTIA) @ xi_dot
        worst = max(worst, np.abs(printed - correct).max())
    assert worst > 0.5


@FAST
@given(xis, vec3)
def test_E6_euler_rate_matrix_derivative_matches_finite_differences(xi, xi_dot):
    np.testing.assert_allclose(euler_rate_matrix_derivative(xi, xi_dot), theta_dot_fd(xi, xi_dot), atol=1e-9)


@FAST
@given(xis)
def test_E6_euler_rate_matrix_partials_match_finite_differences(xi):
    d_phi, d_theta = euler_rate_matrix_partials(xi)
    np.testing.assert_allclose(d_phi, theta_dot_fd(xi, E1), atol=1e-9)
    np.testing.assert_allclose(d_theta, theta_dot_fd(xi, E2), atol=1e-9)
    np.testing.assert_allclose(theta_dot_fd(xi, E3), 0.0, atol=1e-12)  # no psi dependence


def test_E6_coriolis_hand_value_pure_yaw_rate_at_roll():
    """At xi = (phi, 0, 0) with xi_dot = (0, 0, r): omega = (0, r s, r c), Theta_dot = 0,
    omega x I omega = (r^2 s c (Izz - Iyy), 0, 0), so C xi_dot = Theta^T (that) = (r^2 s c (Izz - Iyy), 0, 0)."""
    phi, r = 0.4, 1.5
    c_xi_dot = coriolis_matrix([phi, 0.0, 0.0], [0.0, 0.0, r], INERTIA) @ [0.0, 0.0, r]
    expected = r * r * math.sin(phi) * math.cos(phi) * (IZZ - IYY)
    np.testing.assert_allclose(c_xi_dot, [expected, 0.0, 0.0], atol=1e-12)


@FAST
@given(xis, vec3, vec3)
def test_E6_body_torque_produces_requested_euler_acceleration(xi, xi_dot, xi_ddot):
    """tau = I (Theta xi_dd + Theta_dot xi_dot) + w x I w (Theta_dot by finite differences), and the body
    Euler equation driven by that tau (no external torque) gives back xi_dd."""
    theta = theta_ref(xi)
    omega = theta @ xi_dot
    theta_dot = theta_dot_fd(xi, xi_dot)
    expected = INERTIA * (theta @ xi_ddot + theta_dot @ xi_dot) + np.cross(omega, INERTIA * omega)
    tau = np.asarray(body_torque(xi, xi_dot, xi_ddot, INERTIA), dtype=float)
    np.testing.assert_allclose(tau, expected, atol=1e-8)
    omega_dot = body_euler_accel(omega, tau, np.zeros(3))
    np.testing.assert_allclose(np.linalg.solve(theta, omega_dot - theta_dot @ xi_dot), xi_ddot, atol=1e-8)
    # Same thing in Euler coordinates: Theta^T tau = J xi_dd + C xi_dot.
    np.testing.assert_allclose(theta.T @ tau, j_eq17(xi) @ xi_ddot + coriolis_matrix(xi, xi_dot, INERTIA) @ xi_dot,
                               atol=1e-8)


def test_E6_body_torque_hand_value():
    """Level, at rest: tau = I xi_dd (Theta = 1)."""
    np.testing.assert_allclose(body_torque([0.0, 0.0, 0.3], [0.0, 0.0, 0.0], [1.0, 2.0, 3.0], INERTIA),
                               INERTIA * [1.0, 2.0, 3.0], atol=1e-14)


def test_skew_is_cross_product():
    rng = np.random.default_rng(7)
    for _ in range(10):
        a, b = rng.normal(size=(2, 3))
        np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-14)
        np.testing.assert_allclose(skew(a), cross_matrix(a), atol=1e-15)


# ----------------------------------------------------------------------------- assembled M, C, G, A


@FAST
@given(xis, st.tuples(*[st.floats(-10, 10)] * 3).map(np.array))
def test_generalized_inertia_block_structure(xi, position):
    params = VehicleParams()
    m = generalized_inertia(np.concatenate([position, xi]), params)
    assert m.shape == (6, 6)
    np.testing.assert_allclose(m[:3, :3], MASS * np.eye(3), atol=0)
    np.testing.assert_allclose(m[:3, 3:], 0.0, atol=0)
    np.testing.assert_allclose(m[3:, :3], 0.0, atol=0)
    np.testing.assert_allclose(m[3:, 3:], j_eq17(xi), atol=1e-12)
    assert np.linalg.eigvalsh(m).min() > 0
    # Erratum 9: lambda_max(J) <= Izz = 3.277 < m, so the spectral norm of M is m = 3.9 at every attitude.
    assert np.linalg.norm(m, 2) == pytest.approx(MASS, abs=1e-12)


@FAST
@given(xis, vec3, vec3)
def test_generalized_coriolis_block_structure(xi, xi_dot, v):
    params = VehicleParams()
    eta = np.concatenate([[0.5, 0.1, -2.0], xi])
    eta_dot = np.concatenate([v, xi_dot])
    c = generalized_coriolis(eta, eta_dot, params)
    assert c.shape == (6, 6)
    np.testing.assert_allclose(c[:3, :], 0.0, atol=0)
    np.testing.assert_allclose(c[:, :3], 0.0, atol=0)
    theta, omega = theta_ref(xi), theta_ref(xi) @ xi_dot
    c_ref = theta.T @ (np.diag(INERTIA) @ theta_dot_fd(xi, xi_dot) + cross_matrix(omega) @ np.diag(INERTIA) @ theta)
    np.testing.assert_allclose(c[3:, 3:], c_ref, atol=1e-8)
    # Translational velocity does not enter.
    np.testing.assert_allclose(generalized_coriolis(eta, np.concatenate([np.zeros(3), xi_dot]), params), c, atol=0)


def test_gravity_vector_hand_value():
    np.testing.assert_allclose(gravity_vector(VehicleParams()), [0, 0, 3.9 * 9.81, 0, 0, 0], atol=1e-12)
    assert gravity_vector(VehicleParams())[2] == pytest.approx(38.259, abs=1e-9)
    np.testing.assert_allclose(gravity_vector(VehicleParams(g=9.0))[2], 3.9 * 9.0, atol=1e-12)
    np.testing.assert_allclose(gravity_vector(VehicleParams(mass=4.0))[2], 4.0 * 9.81, atol=1e-12)


# ----------------------------------------------------------------------------- E10: discrete stability bound


def test_E10_forward_euler_gain_bound_from_generalized_inertia():
    """At hover lambda_max(M^-1) = 1/Iyy, so forward Euler of e' = -kappa M^-1 e (dt = 0.01) is stable
    iff kappa < 2 Iyy / dt = 12.2."""
    m = generalized_inertia(np.zeros(6), VehicleParams())
    lam_max = np.linalg.eigvalsh(np.linalg.inv(m)).max()
    assert lam_max == pytest.approx(1 / IYY, rel=1e-12)
    dt = 0.01
    assert 2 / (dt * lam_max) == pytest.approx(12.2, abs=1e-9)
    m_inv = np.linalg.inv(m)
    for kappa, stable in [(12.1, True), (12.3, False)]:
        rho = np.abs(np.linalg.eigvals(np.eye(6) - dt * kappa * m_inv)).max()
        assert bool(rho < 1) is stable
    # Semi-implicit (I + dt kappa M^-1) e_k = e_{k-1} is stable for any gain.
    rho = np.abs(np.linalg.eigvals(np.linalg.inv(np.eye(6) + 0.01 * 1e4 * m_inv))).max()
    assert rho < 1
    # Spectral norm of M at hover is m = 3.9 (erratum 9).
    assert np.linalg.norm(m, 2) == pytest.approx(MASS, abs=1e-12)


# ----------------------------------------------------------------------------- VehicleParams (E14, E15)


def test_vehicle_params_table_I_defaults():
    p = VehicleParams()
    assert p.mass == 3.9
    assert tuple(p.inertia) == (3.227, 0.061, 3.277)
    assert p.g == 9.81
    assert p.max_thrust_per_uav == 35.0
    np.testing.assert_allclose(np.asarray(p.attachments), [[0, 1, 0], [0, -1, 0]], atol=0)
    assert p.beam_length == pytest.approx(2.0, abs=1e-15)
    np.testing.assert_allclose(p.inertia_matrix, np.diag([3.227, 0.061, 3.277]), atol=0)
    assert p.payload_mass == pytest.approx(3.9 - 2 * 1.4, abs=1e-15)
    assert p.drag_ratio == pytest.approx(4.8e-7 / 1.2e-5, rel=1e-15)


def test_vehicle_params_frozen():
    p = VehicleParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.mass = 4.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.max_thrust_per_uav = 50.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "kwargs, reason",
    [
        (dict(mass=0.0), "mass"),
        (dict(mass=-1.0), "mass"),
        (dict(mass=float("nan")), "mass|finite"),
        (dict(inertia=(3.227, 0.0, 3.277)), "inertias must be > 0"),
        (dict(inertia=(3.227, -0.061, 3.277)), "inertias must be > 0"),
        (dict(inertia=(3.227, 0.061)), "Ixx, Iyy, Izz"),
        (dict(inertia=(3.227, 0.061, 3.277, 1.0)), "Ixx, Iyy, Izz"),
        (dict(inertia=(3.227, 0.061, float("inf"))), "finite"),
        (dict(g=0.0), "g"),
        (dict(attachments=((0.0, 1.0), (0.0, -1.0))), "attachments"),
        (dict(attachments=((0.0, 1.0, 0.0),)), "attachments"),
        (dict(attachments=((0.0, 1.0, 0.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0))), "attachments"),
        (dict(quad_mass=2.0), "quad_mass"),
        (dict(quad_mass=0.0), "quad_mass"),
        (dict(max_thrust_per_uav=19.0), "lift"),  # 2*19 = 38 N < 3.9*9.81 = 38.26 N
        (dict(max_thrust_per_uav=0.0), "max_thrust"),
        (dict(inertia=(1.0, 0.061, 3.277)), "too small"),  # x inertia below the quads' 2.8 kg m^2
        (dict(inertia=(3.227, 0.001, 3.277)), "too small"),  # y inertia below the beam's own m r^2
        # Beam along x with Iyy = 0.061 is physically impossible (erratum 15).
        (dict(attachments=((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0))), "too small|body y|attachments"),
        (dict(payload_radius=0.0), "payload_radius"),
        (dict(arm_length=-0.1), "arm_length"),
        (dict(thrust_coefficient=0.0), "thrust_coefficient"),
        (dict(drag_coefficient=0.0), "drag_coefficient"),
    ],
)
def test_vehicle_params_invalid_values_raise_with_reason(kwargs, reason):
    with pytest.raises(ValueError, match=reason):
        VehicleParams(**kwargs)


@pytest.mark.parametrize("attachments", [
    ((0.0, 1.0, 0.0), (0.0, -0.5, 0.0)),    # CoM of the system 0.18 m off the body origin
    ((0.0, 1.0, 0.1), (0.0, -1.0, 0.1)),    # both quadrotors above the origin: CoM off the origin
    ((0.05, 0.99, 0.0), (-0.05, -0.99, 0.0)),  # beam not along body y: products of inertia dropped
])
def test_E15_vehicle_params_rejects_geometry_inconsistent_with_com_body_frame(attachments):
    """The body frame is at the system CoM with the beam along body y (erratum 15, Assumption 3) and
    the inertia is diagonal. Attachments with s1 + s2 != 0 or off the y axis contradict that (see
    test_plant.test_attachment_wrenches_consistent_for_every_accepted_geometry), so they must be refused."""
    s = np.asarray(attachments)
    offdiag = -2 * 1.4 * np.outer(s[0], s[0])  # parallel-axis products of inertia of the two quads
    com = 1.4 * (s[0] + s[1]) / 3.9
    assert np.abs(com).max() > 0.05 or np.abs(offdiag - np.diag(np.diag(offdiag))).max() > 0.1
    with pytest.raises(ValueError):
        VehicleParams(attachments=attachments)


@pytest.mark.parametrize("kwargs", [
    dict(attachments=((0.0, float("nan"), 0.0), (0.0, -1.0, 0.0))),
    dict(arm_length=float("inf")),
    dict(thrust_coefficient=float("inf")),
    dict(drag_coefficient=float("inf")),
])
def test_vehicle_params_rejects_nonfinite_values(kwargs):
    """Only mass, g and inertia are checked for finiteness; a NaN attachment gives NaN quadrotor
    inertia (NaN <= 0 is False, so the 'too small' check passes) and an infinite k_t makes the
    mixer singular."""
    with pytest.raises(ValueError):
        VehicleParams(**kwargs)


def test_E14_max_thrust_is_per_uav():
    p = VehicleParams()
    hover_per_uav = p.mass * p.g / 2
    assert hover_per_uav == pytest.approx(19.1295, abs=1e-9)
    assert hover_per_uav < p.max_thrust_per_uav < p.mass * p.g  # one UAV alone cannot lift it
    VehicleParams(max_thrust_per_uav=19.2)  # 38.4 N > 38.26 N: still valid


def test_E15_payload_and_quad_inertia_hand_values():
    p = VehicleParams()
    m_p, r, length = 1.1, 0.05, 2.0
    transverse = m_p * (r**2 / 2 + length**2 / 12)
    np.testing.assert_allclose(payload_inertia(p), [transverse, m_p * r**2, transverse], atol=1e-15)
    # Parallel axis for s = (0, +-1, 0): each quadrotor adds m_q * (1, 0, 1).
    expected_quad = (np.array([3.227, 0.061, 3.277]) - payload_inertia(p) - 2 * 1.4 * np.array([1.0, 0.0, 1.0])) / 2
    np.testing.assert_allclose(quad_inertia(p), expected_quad, atol=1e-15)
    assert np.all(quad_inertia(p) > 0)


@pytest.mark.parametrize("attachments", [
    ((0.0, 1.0, 0.0), (0.0, -1.0, 0.0)),
    ((0.0, 0.9, 0.0), (0.0, -0.9, 0.0)),
    ((0.0, 0.5, 0.0), (0.0, -0.5, 0.0)),
])
def test_parallel_axis_sum_reproduces_total_inertia(attachments):
    p = VehicleParams(attachments=attachments)
    total = np.diag(payload_inertia(p))
    for s in map(np.asarray, attachments):
        total = total + np.diag(quad_inertia(p)) + p.quad_mass * (s @ s * np.eye(3) - np.outer(s, s))
    # Full tensor (products of inertia included) equals the declared principal inertia.
    np.testing.assert_allclose(total, np.diag(p.inertia), atol=1e-12)
    # Hand check of the thin-walled tube for this beam length.
    length = 2 * attachments[0][1]
    assert payload_inertia(p)[0] == pytest.approx(1.1 * (0.05**2 / 2 + length**2 / 12), rel=1e-12)
    # Opposite attachment points keep the CoM at the origin.
    np.testing.assert_allclose(np.add(*map(np.asarray, attachments)), 0.0, atol=0)


def test_model_module_exports_e3():
    np.testing.assert_array_equal(model.E3, [0.0, 0.0, 1.0])
