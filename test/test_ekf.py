"""EKF wrench estimator: analytic Jacobians, the Taylor step, convergence on exact plant data, config, registry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from agno_msgs_free_pkg.estimators import WrenchEstimator, make_estimator
from agno_msgs_free_pkg.estimators.ekf import (
    EkfConfig,
    ExtendedKalmanFilter,
    acceleration_jacobian,
    euler_rate_matrix_second_partials,
    taylor_step,
)
from agno_msgs_free_pkg.model import (
    VehicleParams,
    body_wrench,
    euler_rate_matrix,
    euler_rate_matrix_partials,
    generalized_coriolis,
    generalized_inertia,
    gravity_vector,
    inertia_tensor,
    input_matrix,
    rotation_matrix,
    skew,
    wrap_angle,
)
from agno_msgs_free_pkg.plant import RigidBodyPlant

PARAMS = VehicleParams()
HOVER = np.array([PARAMS.mass * PARAMS.g, 0.0, 0.0, 0.0])


def random_state(rng: np.random.Generator) -> np.ndarray:
    """Filter state with tilts up to 0.6 rad, any yaw, rates ~1 rad/s and a few-newton wrench."""
    xi = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-math.pi, math.pi)])
    return np.concatenate([rng.normal(size=3), xi, rng.normal(size=6), rng.normal(scale=3.0, size=6)])


def random_input(rng: np.random.Generator) -> np.ndarray:
    return HOVER + rng.normal(scale=[3.0, 0.5, 0.5, 0.5])


def central_difference(fun, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    columns = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        columns.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.stack(columns, axis=-1)


def test_second_partials_of_theta_match_finite_differences():
    rng = np.random.default_rng(1)
    for _ in range(10):
        xi = rng.uniform(-0.6, 0.6, 3)
        d_pp, d_pt, d_tt = euler_rate_matrix_second_partials(xi)
        fd = central_difference(lambda v: np.stack(euler_rate_matrix_partials(v)), xi)  # (2, 3, 3, 3)
        np.testing.assert_allclose(fd[0, ..., 0], d_pp, atol=1e-8)
        np.testing.assert_allclose(fd[0, ..., 1], d_pt, atol=1e-8)
        np.testing.assert_allclose(fd[1, ..., 0], d_pt, atol=1e-8)
        np.testing.assert_allclose(fd[1, ..., 1], d_tt, atol=1e-8)


def test_acceleration_is_eq_18_solved_for_eta_dd():
    rng = np.random.default_rng(2)
    for _ in range(20):
        x, u = random_state(rng), random_input(rng)
        eta, eta_dot, w = x[:6], x[6:12], x[12:]
        rhs = w - generalized_coriolis(eta, eta_dot, PARAMS) @ eta_dot - gravity_vector(PARAMS) - input_matrix(eta) @ u
        expected = np.linalg.solve(generalized_inertia(eta, PARAMS), rhs)
        np.testing.assert_allclose(acceleration_jacobian(x, u, PARAMS)[0], expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("block", [slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15), slice(15, 18)],
                         ids=["position", "euler", "velocity", "euler_rate", "force", "torque"])
def test_jacobian_block_matches_central_differences(block):
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, u = random_state(rng), random_input(rng)
        jac = acceleration_jacobian(x, u, PARAMS)[1]

        def acc_of_block(v, x=x, u=u):
            y = x.copy()
            y[block] = v
            return acceleration_jacobian(y, u, PARAMS)[0]

        fd = central_difference(acc_of_block, x[block])
        np.testing.assert_allclose(jac[:, block], fd, rtol=1e-6, atol=1e-7)


def rk4_reference(x: np.ndarray, u: np.ndarray, dt: float, substeps: int = 200) -> np.ndarray:
    def f(y):
        return np.concatenate([y[6:12], acceleration_jacobian(y, u, PARAMS)[0], np.zeros(6)])

    h = dt / substeps
    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def test_taylor_step_has_third_order_local_error():
    rng = np.random.default_rng(4)
    x, u = random_state(rng), random_input(rng)
    errors = [np.abs(taylor_step(x, u, dt, PARAMS)[0] - rk4_reference(x, u, dt)).max() for dt in (0.02, 0.01)]
    assert errors[0] / errors[1] > 6  # 8 for O(dt^3); explicit Euler gives 4


def test_transition_matrix_matches_the_step_jacobian_to_second_order():
    rng = np.random.default_rng(5)
    x, u = random_state(rng), random_input(rng)
    mismatch = []
    for dt in (0.02, 0.01):
        phi = taylor_step(x, u, dt, PARAMS)[1]
        fd = central_difference(lambda v, dt=dt: taylor_step(v, u, dt, PARAMS)[0], x)
        mismatch.append(np.abs(phi - fd).max())
    assert mismatch[0] / mismatch[1] == pytest.approx(4.0, rel=1e-3)  # Phi omits exactly a dt^2 term


def test_hover_without_push_estimates_zero():
    est = ExtendedKalmanFilter(PARAMS, 0.01, EkfConfig())
    eta = np.array([1.0, -2.0, 3.0, 0.0, 0.0, 0.7])
    for k in range(300):
        out = est.update(0.01 * k, eta, np.zeros(6), HOVER)
        assert np.abs(out).max() < 1e-6


def simulate(push: np.ndarray, duration: float, dt: float = 0.01, substeps: int = 20):
    """Hover thrust held, constant world push [f, torque]; yields (t, estimate, true [f world, M body])."""
    def human(_t):
        return push

    plant = RigidBodyPlant(PARAMS, substeps=substeps)
    est = make_estimator("ekf", PARAMS, dt)
    u_q = plant.allocator.allocate(HOVER)
    assert np.all(est.update(0.0, plant.state.eta(), plant.state.eta_dot(), HOVER) == 0.0)
    for _ in range(round(duration / dt)):
        u = plant.step(u_q, dt, human)
        out = est.update(plant.time, plant.state.eta(), plant.state.eta_dot(), u)
        yield plant.time, out, plant.true_wrench(human)


def test_constant_wrench_recovered_while_drifting():
    # Level body: it accelerates along the push and spins up in yaw; the model is exact.
    errors = [np.abs(out - true).max() for t, out, true in simulate(np.array([1.0, -0.5, 0.3, 0.0, 0.0, 0.05]), 3.0)
              if t > 2.0]
    assert max(errors) < 1e-6


def test_constant_wrench_recovered_while_tumbling():
    # Roll/pitch torques tilt the thrust (0.66 rad, 0.33 rad/s pitch by 4 s): the error left is the
    # O(dt^2) of the Taylor step (explicit Euler leaves 0.4 N here).
    errors = [np.abs(out - true).max()
              for t, out, true in simulate(np.array([1.0, -0.5, 0.3, 0.02, -0.005, 0.05]), 4.0, substeps=5)
              if t > 1.0]
    assert max(errors) < 1e-3


def test_yaw_wrap_does_not_disturb_the_estimate():
    # Level body spinning at a constant yaw rate is torque-free; the measured yaw jumps by 2 pi.
    est = make_estimator("ekf", PARAMS, 0.01)
    rate = 2.0
    yaws = []
    for k in range(300):
        t = 0.01 * k
        yaw = float(wrap_angle(2.5 + rate * t))
        yaws.append(yaw)
        out = est.update(t, [0.0, 0.0, 1.0, 0.0, 0.0, yaw], [0.0, 0.0, 0.0, 0.0, 0.0, rate], HOVER)
        assert np.abs(out).max() < 1e-6
    assert np.min(np.diff(yaws)) < -6.0


def test_wrap_angle_range():
    a = np.array([-3 * math.pi, -math.pi, -1.0, 0.0, math.pi, 3 * math.pi + 0.5])
    np.testing.assert_allclose(wrap_angle(a), [math.pi, math.pi, -1.0, 0.0, math.pi, 0.5 - math.pi], atol=1e-12)


@pytest.mark.parametrize("options", [
    {"q_wrench": 0.0}, {"q_wrench": -1.0}, {"q_wrench": math.nan}, {"q_wrench": math.inf},
    {"q_wrench": (1.0, 2.0, 3.0)}, {"q_eta": (1e-6,) * 7}, {"r_eta": (1e-6,) * 5 + (0.0,)},
    {"r_eta_dot": "big"}, {"p0_wrench": None}, {"q_eta_dot": ((1.0,) * 6,)},
])
def test_config_refuses_bad_values(options):
    with pytest.raises(ValueError, match="EkfConfig"):
        EkfConfig(**options)


def test_config_accepts_scalar_or_six_values():
    assert EkfConfig(q_wrench=10.0).q_wrench == (10.0,) * 6
    assert EkfConfig(q_wrench=np.arange(1.0, 7.0)).q_wrench == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    defaults = EkfConfig()
    np.testing.assert_allclose(defaults.r_eta, [0.003**2] * 6)
    np.testing.assert_allclose(defaults.r_eta_dot, [0.02**2] * 3 + [0.01**2] * 3)


def test_registry_builds_the_ekf():
    est = make_estimator("ekf", dt=0.01, q_wrench=10.0)
    assert isinstance(est, WrenchEstimator) and isinstance(est, ExtendedKalmanFilter)
    assert est.name == "ekf" and est.config.q_wrench == (10.0,) * 6
    with pytest.raises(ValueError, match="unknown option"):
        make_estimator("ekf", q_force=1.0)
    with pytest.raises(ValueError, match="dt"):
        ExtendedKalmanFilter(PARAMS, 0.0, EkfConfig())


def test_first_sample_diagnostics_and_reset():
    est = make_estimator("ekf")
    eta = np.zeros(6)
    assert np.all(est.update(0.0, eta, np.zeros(6), HOVER) == 0.0)
    initial_trace = est.diagnostics()["trace_p_wrench"]
    assert initial_trace == pytest.approx(3 * 100.0 + 3 * 10.0) and math.isnan(est.diagnostics()["nis"])
    est.update(0.01, eta + 0.001, np.zeros(6), HOVER)
    diag = est.diagnostics()
    assert diag["nis"] > 0 and diag["trace_p_wrench"] < initial_trace
    with pytest.raises(ValueError, match="time must increase"):
        est.update(0.01, eta, np.zeros(6), HOVER)
    est.reset()
    assert np.all(est.update(0.0, eta, np.zeros(6), HOVER) == 0.0)
    assert math.isnan(est.diagnostics()["nis"])


def test_covariance_stays_symmetric_positive_definite_under_noise():
    rng = np.random.default_rng(6)
    sigma = np.array([0.003] * 6 + [0.02] * 3 + [0.01] * 3)
    est = ExtendedKalmanFilter(PARAMS, 0.01, EkfConfig())
    nis = []
    for k in range(500):
        noise = sigma * rng.standard_normal(12)
        est.update(0.01 * k, noise[:6], noise[6:], HOVER)
        if k:
            nis.append(est.diagnostics()["nis"])
    p = est._p
    np.testing.assert_array_equal(p, p.T)
    assert np.linalg.eigvalsh(p)[0] > 0
    assert 6.0 < np.mean(nis[100:]) < 14.0  # chi^2 with 12 dof has mean 12


# --- the scalar hot path against the dense matrix formulation --------------------------------------------


def matrix_acceleration_jacobian(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """Reference for acceleration_jacobian in matrices (model.py's Theta, its partials, skew)."""
    inertia = np.asarray(params.inertia)
    xi, xi_dot, thrust, tau = x[3:6], x[9:12], u[0], u[1:]
    acc, jac = np.empty(6), np.zeros((6, 18))
    rot = rotation_matrix(xi)
    acc[:3] = (x[12:15] + thrust * rot[:, 2]) / params.mass - params.g * np.array([0.0, 0.0, 1.0])
    # R = Rz(psi) Rx(phi) Ry(theta): d(R e3)/d(phi, theta, psi) = (-cos(theta) R e2, R e1, e3 x R e3).
    d_re3 = np.stack([-math.cos(xi[1]) * rot[:, 1], rot[:, 0], np.cross([0.0, 0.0, 1.0], rot[:, 2])], axis=1)
    jac[:3, 3:6] = thrust / params.mass * d_re3
    jac[0, 12] = jac[1, 13] = jac[2, 14] = 1.0 / params.mass
    th = euler_rate_matrix(xi)
    j_inv = np.linalg.inv(inertia_tensor(xi, inertia))
    th_phi, th_theta = euler_rate_matrix_partials(xi)
    th_pp, th_pt, th_tt = euler_rate_matrix_second_partials(xi)
    omega = th @ xi_dot
    gyro = skew(omega) * inertia - skew(inertia * omega)
    th_dot = th_phi * xi_dot[0] + th_theta * xi_dot[1]
    b = inertia * (th_dot @ xi_dot) + skew(omega) @ (inertia * omega)
    xi_dd = j_inv @ (x[15:18] - th.T @ (b - tau))
    acc[3:] = xi_dd
    m_body = b - tau + inertia * (th @ xi_dd)
    d_rate = th_dot.copy()
    for k, (th_k, th_k_phi, th_k_theta) in enumerate(((th_phi, th_pp, th_pt), (th_theta, th_pt, th_tt))):
        b_k = inertia * ((th_k_phi * xi_dot[0] + th_k_theta * xi_dot[1]) @ xi_dot) + gyro @ th_k @ xi_dot
        jac[3:, 3 + k] = -j_inv @ (th_k.T @ m_body + th.T @ (b_k + inertia * (th_k @ xi_dd)))
        d_rate[:, k] += th_k @ xi_dot
    jac[3:, 9:12] = -j_inv @ (th.T @ (inertia[:, None] * d_rate + gyro @ th))
    jac[3:, 15:18] = j_inv
    return acc, jac


def reference_step(x, p, dt, eta, eta_dot, u, config: EkfConfig, params: VehicleParams):
    """One EKF step with dense matrices: Taylor step, Phi P Phi^T + Q dt, LU solve, literal Joseph form."""
    acc, jac = matrix_acceleration_jacobian(x, u, params)
    f_jac = np.zeros((18, 18))
    f_jac[:6, 6:12] = np.eye(6)
    f_jac[6:12] = jac
    half = 0.5 * dt * dt
    x = x + np.concatenate([dt * x[6:12] + half * acc,
                            dt * acc + half * (jac[:, :6] @ x[6:12] + jac[:, 6:12] @ acc), np.zeros(6)])
    phi = np.eye(18) + dt * f_jac + half * f_jac @ f_jac
    p = phi @ p @ phi.T + np.diag(np.array(config.q_eta + config.q_eta_dot + config.q_wrench) * dt)
    r = np.diag(config.r_eta + config.r_eta_dot)
    h = np.eye(12, 18)
    innovation = np.concatenate([eta, eta_dot]) - h @ x
    innovation[3:6] = wrap_angle(innovation[3:6])
    s = h @ p @ h.T + r
    gain = p @ h.T @ np.linalg.inv(s)
    x = x + gain @ innovation
    x[3:6] = wrap_angle(x[3:6])
    a = np.eye(18) - gain @ h
    p = a @ p @ a.T + gain @ r @ gain.T
    return x, 0.5 * (p + p.T), float(innovation @ np.linalg.solve(s, innovation)), body_wrench(x[12:], x[3:6])


def test_scalar_acceleration_jacobian_matches_the_matrix_formulation():
    rng = np.random.default_rng(7)
    for _ in range(50):
        x, u = random_state(rng), random_input(rng)
        acc, jac = acceleration_jacobian(x, u, PARAMS)
        ref_acc, ref_jac = matrix_acceleration_jacobian(x, u, PARAMS)
        np.testing.assert_allclose(acc, ref_acc, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(jac, ref_jac, rtol=1e-12, atol=1e-12)


def noisy_tumbling_samples(steps: int, seed: int = 8):
    """(t, eta, eta_dot, u) of a tumbling, yaw-spinning plant with motion-capture noise and jittered dt."""
    rng = np.random.default_rng(seed)
    plant = RigidBodyPlant(PARAMS, substeps=5)
    sigma = np.array([0.003] * 6 + [0.02] * 3 + [0.01] * 3)
    u_q = plant.allocator.allocate(HOVER + np.array([1.0, 0.02, -0.005, 0.3]))
    yield 0.0, plant.state.eta(), plant.state.eta_dot(), HOVER
    for _ in range(steps):
        u = plant.step(u_q, 0.01 * rng.uniform(0.8, 1.2), lambda _t: np.array([1.0, -0.5, 0.3, 0.01, 0.0, 0.05]))
        noise = sigma * rng.standard_normal(12)
        yield plant.time, wrap_angle(plant.state.eta() + noise[:6]), plant.state.eta_dot() + noise[6:], u


def test_update_matches_the_dense_reference_step():
    config = EkfConfig()
    est = ExtendedKalmanFilter(PARAMS, 0.01, config)
    t_prev = None
    for t, eta, eta_dot, u in noisy_tumbling_samples(400):
        x, p = est._x.copy(), est._p.copy()
        out = est.update(t, eta, eta_dot, u)
        if t_prev is not None:
            ref_x, ref_p, ref_nis, ref_out = reference_step(x, p, t - t_prev, eta, eta_dot, u, config, PARAMS)
            np.testing.assert_allclose(out, ref_out, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(est._x, ref_x, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(est._p, ref_p, rtol=0, atol=1e-12 * np.abs(ref_p).max())
            assert est.diagnostics()["nis"] == pytest.approx(ref_nis, rel=1e-9)
        t_prev = t
    assert abs(est._x[5]) <= math.pi and np.all(est._p == est._p.T)


def test_correct_falls_back_when_s_is_not_positive_definite():
    est = ExtendedKalmanFilter(PARAMS, 0.01, EkfConfig())
    est.update(0.0, np.zeros(6), np.zeros(6), HOVER)
    est._p = -np.eye(18)  # S = P[:12, :12] + R is negative definite: no Cholesky factor
    x, p = est._x.copy(), est._p.copy()
    eta, eta_dot = np.full(6, 0.01), np.full(6, -0.02)
    out = est.update(0.01, eta, eta_dot, HOVER)
    ref_x, ref_p, ref_nis, ref_out = reference_step(x, p, 0.01, eta, eta_dot, HOVER, est.config, PARAMS)
    np.testing.assert_allclose(out, ref_out, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(est._p, ref_p, rtol=1e-9, atol=1e-12)
    assert est.diagnostics()["nis"] == pytest.approx(ref_nis, rel=1e-9)
