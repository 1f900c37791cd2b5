"""Closed-form scalar kernels used on hot paths, checked against the model's matrix forms."""

import numpy as np
from agno_msgs_free_pkg.metrics import world_channels
from agno_msgs_free_pkg.model import (
    VehicleParams,
    body_rates_to_euler_rates,
    body_torque,
    coriolis_matrix,
    euler_rate_matrix,
    inertia_tensor,
    rotation_matrix,
)

P = VehicleParams()
RNG = np.random.default_rng(11)
STATES = [(RNG.uniform(-1.2, 1.2, 3), RNG.normal(size=3), RNG.normal(size=3)) for _ in range(50)]


def test_body_torque_equals_theta_inverse_transpose_of_generalized_torque():
    for xi, xi_dot, xi_ddot in STATES:
        generalized = inertia_tensor(xi, P.inertia) @ xi_ddot + coriolis_matrix(xi, xi_dot, P.inertia) @ xi_dot
        expected = np.linalg.solve(euler_rate_matrix(xi).T, generalized)
        np.testing.assert_allclose(body_torque(xi, xi_dot, xi_ddot, P.inertia), expected, rtol=1e-10, atol=1e-10)


def test_body_rates_to_euler_rates_inverts_theta():
    for xi, omega, _ in STATES:
        np.testing.assert_allclose(euler_rate_matrix(xi) @ body_rates_to_euler_rates(xi, omega), omega, atol=1e-12)


def test_world_channels_is_world_z_of_the_body_torque():
    for xi, f, m_body in STATES:
        out = world_channels(np.r_[f, m_body], xi)
        np.testing.assert_allclose(out[:3], f)
        assert np.isclose(out[3], (rotation_matrix(xi) @ m_body)[2], atol=1e-12)


def test_pose_twist_round_trip():
    from agno_msgs_free_pkg.model import eta_from_pose_twist, pose_twist_from_eta, rotation_from_quaternion

    for xi, v, xi_dot in STATES:
        eta, eta_dot = np.r_[v, xi], np.r_[RNG.normal(size=3), xi_dot]
        position, q, v_body, omega = pose_twist_from_eta(eta, eta_dot)
        np.testing.assert_allclose(rotation_from_quaternion(q) @ v_body, eta_dot[:3], atol=1e-12)  # REP-105 body twist
        back_eta, back_eta_dot = eta_from_pose_twist(position, q, v_body, omega)
        np.testing.assert_allclose(back_eta, eta, atol=1e-12)
        np.testing.assert_allclose(back_eta_dot, eta_dot, atol=1e-10)
