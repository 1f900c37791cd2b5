"""The per-step kernels written in Python floats for speed, checked against the vector forms they replace.

Each reference below is written with numpy arrays and model.py's matrix functions, independently of the scalar code:
the flight controller (module docstring of control.py), the prioritized allocation (vectorized), and the estimators'
shared sample check.
"""

import math

import numpy as np
import pytest
from agno_msgs_free_pkg.allocation import ControlAllocator
from agno_msgs_free_pkg.control import FlightController, Reference
from agno_msgs_free_pkg.estimators.base import check_sample
from agno_msgs_free_pkg.model import (
    VehicleParams,
    coriolis_matrix,
    euler_rate_matrix,
    inertia_tensor,
    rotation_matrix,
    wrap_angle,
)

P = VehicleParams()


def sig(x, a):
    return np.sign(x) * np.abs(x) ** a


def controller_reference(ctl: FlightController, dt: float, eta, eta_dot, ref: Reference, disturbance, tilt):
    """One FlightController step in vector form: (output [T, tau], new disturbance, new tilt filter state)."""
    g, a, m = ctl.position_gains, ctl.attitude_gains, P.mass
    c1, c2 = np.array(g.c1), np.array(g.c2)
    e1, e_v = eta[:3] - ref.eta[:3], eta_dot[:3] - ref.eta_dot[:3]
    e2 = e_v + c1 * e1
    d = np.clip(disturbance + dt * g.gamma * (e2 - g.sigma * disturbance), -g.d_max, g.d_max)
    force = m * (ref.eta_ddot[:3] - c1 * e_v - e1 - c2 * e2) - d + np.array([0.0, 0.0, m * P.g])
    force[2] = max(force[2], 0.2 * m * P.g)
    horizontal, limit = np.hypot(*force[:2]), math.tan(g.max_tilt) * force[2]
    if horizontal > limit:
        force[:2] *= limit / horizontal
    thrust = max(0.0, force @ rotation_matrix(eta[3:])[:, 2])
    # Desired tilt: body z along F with the reference yaw, b = Rz(psi_r)^T F / |F|.
    psi = ref.eta[5]
    b = np.array([[math.cos(psi), math.sin(psi), 0.0], [-math.sin(psi), math.cos(psi), 0.0], [0, 0, 1]]) @ force
    cmd = np.array([math.atan2(-b[1], b[2]), math.atan2(b[0], math.hypot(b[1], b[2]))])
    angle, rate, wn = tilt[:2], tilt[2:], a.filter_bandwidth
    rate = rate + dt * (wn * wn * (cmd - angle) - 2 * wn * rate)
    angle = angle + dt * rate
    accel = wn * wn * (cmd - angle) - 2 * wn * rate
    xi_d, xi_d_dot = np.r_[angle, psi], np.r_[rate, ref.eta_dot[5]]
    xi_d_ddot = np.r_[accel, ref.eta_ddot[5]]
    xi, xi_dot = eta[3:], eta_dot[3:]
    e = xi - xi_d
    e[2] = wrap_angle(e[2])
    e_dot = xi_dot - xi_d_dot
    alpha, beta = np.array(a.alpha), np.array(a.beta)
    s = e + alpha * sig(e, a.g1) + beta * sig(e_dot, a.g2)
    equivalent = sig(e_dot, 2 - a.g2) * (1 + alpha * a.g1 * np.abs(e) ** (a.g1 - 1)) / (beta * a.g2)
    xi_dd = xi_d_ddot - equivalent - np.array(a.k1) * s - np.array(a.k2) * sig(s, a.rho)
    xi_dd = np.clip(xi_dd, -np.array(a.max_angular_acceleration), a.max_angular_acceleration)
    # tau = Theta^-T (J xi_dd + C_r xi_dot).
    generalized = inertia_tensor(xi, P.inertia) @ xi_dd + coriolis_matrix(xi, xi_dot, P.inertia) @ xi_dot
    tau = np.linalg.solve(euler_rate_matrix(xi).T, generalized)
    return np.r_[thrust, tau], d, np.r_[angle, rate]


def assert_update_is_the_vector_form(ctl: FlightController, dt: float, eta, eta_dot, ref: Reference) -> None:
    """One update of ctl (primed) against controller_reference from its state before: command, d^ and tilt filter."""
    disturbance, tilt = ctl.disturbance, np.array(ctl._tilt)
    out = ctl.update(dt, eta, eta_dot, ref)
    expected, d, tilt_next = controller_reference(ctl, dt, eta, eta_dot, ref, disturbance, tilt)
    np.testing.assert_allclose(out, expected, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ctl.disturbance, d, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ctl._tilt, tilt_next, rtol=1e-12, atol=1e-12)


def test_controller_update_matches_the_vector_form():
    rng = np.random.default_rng(21)
    for _ in range(40):
        ctl = FlightController(P)
        eta0 = np.r_[rng.normal(size=3), rng.uniform(-0.3, 0.3, 3)]
        ref0 = Reference(np.r_[rng.normal(size=3), 0, 0, rng.uniform(-3, 3)], np.r_[rng.normal(size=3), 0, 0, 0.1],
                         np.r_[rng.normal(size=3), 0, 0, -0.05])
        ctl.update(0.0, eta0, rng.normal(size=6) * 0.3, ref0)  # starts the tilt filter and the clock
        ctl.disturbance = rng.normal(size=3) * 5
        dt = rng.uniform(0.005, 0.02)
        eta = np.r_[rng.normal(size=3), rng.uniform(-0.4, 0.4, 2), rng.uniform(-3, 3)]
        eta_dot = rng.normal(size=6) * 0.5
        ref = Reference(np.r_[rng.normal(size=3), 0, 0, rng.uniform(-3, 3)], rng.normal(size=6) * 0.3,
                        rng.normal(size=6) * 0.3)
        assert_update_is_the_vector_form(ctl, dt, eta, eta_dot, ref)


def test_controller_takes_a_numpy_time_and_keeps_python_floats():
    ctl = FlightController(P)
    hold = Reference.hold(np.zeros(6))
    ctl.update(np.float64(0.0), np.zeros(6), np.zeros(6), hold)
    ctl.update(np.float64(0.01), np.full(6, 0.01), np.full(6, 0.02), hold)
    assert type(ctl._t) is float and all(type(v) is float for v in ctl._disturbance + ctl._tilt)


def test_disturbance_property_is_a_copy_and_with_gains_carries_it():
    ctl = FlightController(P)
    ctl.disturbance = np.array([1.0, -2.0, 3.0])
    view = ctl.disturbance
    view[0] = 99.0  # the property hands out a copy: the state is not changed through it
    np.testing.assert_array_equal(ctl.disturbance, [1.0, -2.0, 3.0])
    new = ctl.with_gains(ctl.position_gains, ctl.attitude_gains)
    np.testing.assert_array_equal(new.disturbance, [1.0, -2.0, 3.0])
    ctl.disturbance = [math.nan, 0.0, 0.0]
    assert not ctl.healthy()
    np.testing.assert_array_equal(ctl.with_gains(ctl.position_gains, ctl.attitude_gains).disturbance, 0.0)
    with pytest.raises(ValueError):
        ctl.disturbance = [1.0, 2.0]


def reference_scale(base, direction, hi, lo=0.0):
    """Largest s in [0, 1] keeping lo <= base + s direction <= hi, vectorized."""
    base, direction = np.asarray(base), np.asarray(direction)
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where((direction > 0) & (base + direction > hi), (hi - base) / direction, 1.0)
        down = np.where((direction < 0) & (base + direction < lo), (lo - base) / direction, 1.0)
    return max(min(1.0, up.min(), down.min()), 0.0)


def test_allocate_within_matches_the_vectorized_priority_rule():
    alloc = ControlAllocator(P)
    per_rotor = np.kron(np.eye(2), np.linalg.inv(np.array(
        [[1, 1, 1, 1], [0, P.arm_length, 0, -P.arm_length], [-P.arm_length, 0, P.arm_length, 0],
         [P.drag_ratio, -P.drag_ratio, P.drag_ratio, -P.drag_ratio]]))) @ alloc.matrix
    hi = P.max_thrust_per_uav / 4
    rng = np.random.default_rng(22)
    saturated = 0
    for _ in range(300):
        w = np.array([rng.uniform(-10, 90), *rng.normal(size=2) * 3, rng.normal() * 0.5])
        thrust, tilt, yaw = per_rotor[:, 0] * w[0], per_rotor[:, 1:3] @ w[1:3], per_rotor[:, 3] * w[3]
        s_thrust = reference_scale(np.zeros(8), thrust, hi)
        s_tilt = reference_scale(s_thrust * thrust, tilt, hi)
        s_yaw = reference_scale(s_thrust * thrust + s_tilt * tilt, yaw, hi)
        saturated += (s_thrust, s_tilt, s_yaw) != (1.0, 1.0, 1.0)
        expected = alloc.matrix @ (w * np.array([s_thrust, s_tilt, s_tilt, s_yaw]))
        np.testing.assert_allclose(alloc.allocate_within(w), expected, rtol=1e-12, atol=1e-12)
    assert 50 < saturated < 250  # both branches are exercised


def test_check_sample_hands_the_estimators_python_floats():
    dt, eta, eta_dot, u = check_sample(1.0, np.float64(1.01), np.arange(6) * 0.1, [0.5] * 6, np.array([38.0, 0, 0, 0]))
    assert dt == pytest.approx(0.01, abs=1e-15) and type(dt) is float
    assert eta == [0.0, 0.1, 0.2, 0.30000000000000004, 0.4, 0.5] and eta_dot == [0.5] * 6 and u == [38.0, 0, 0, 0]
    assert all(type(v) is float for v in eta + eta_dot + u)
    with pytest.raises(ValueError, match=r"expected eta \(6,\)"):
        check_sample(None, 0.0, np.zeros(5), np.zeros(6), np.zeros(4))
    with pytest.raises(ValueError, match="non-finite"):
        check_sample(None, 0.0, np.zeros(6), [0, 0, 0, 0, math.inf, 0], np.zeros(4))
    with pytest.raises(ValueError, match=r"t=1.0 after t=1.0"):
        check_sample(1.0, np.float64(1.0), np.zeros(6), np.zeros(6), np.zeros(4))
