"""The EKF's compiled covariance kernels (estimators/ekf_kernels.py) against numpy's dense algebra, lane by lane."""

from __future__ import annotations

import numpy as np
import pytest
from agno_msgs_free_pkg.estimators import ekf_kernels
from agno_msgs_free_pkg.estimators.ekf import _F_INDEX, EkfConfig, _Constants
from agno_msgs_free_pkg.estimators.ekf_kernels import predict_correct, transition
from agno_msgs_free_pkg.model import VehicleParams, wrap_angle

NOISE = _Constants(EkfConfig(), VehicleParams())
B = 5


def jacobians(rng: np.random.Generator, lanes: int = B) -> np.ndarray:
    """F stacks with the EKF's sparsity (d eta/dt = eta_dot, 36 state-dependent entries) and carrier-like sizes."""
    f = np.zeros((lanes, 18, 18))
    f[:, range(6), range(6, 12)] = 1.0
    f.reshape(lanes, 324)[:, _F_INDEX] = rng.normal(scale=3.0, size=(lanes, len(_F_INDEX)))
    return f


def covariances(rng: np.random.Generator, lanes: int = B) -> np.ndarray:
    """Symmetric positive definite P stacks spanning 6 decades."""
    a = rng.normal(size=(lanes, 18, 18)) * np.logspace(-3, 0, 18)
    return a @ a.transpose(0, 2, 1) + 1e-6 * np.eye(18)


def dense_reference(p, f, dt, y):
    """The step in numpy matrices: Phi P Phi^T + Q, S^-1 by np.linalg.solve, the Joseph form, symmetrized."""
    phi = np.eye(18) + f * dt + f @ f * (0.5 * dt * dt)
    pm = phi @ p @ phi.T + np.diag(NOISE.q * dt)
    s = pm[:12, :12] + np.diag(NOISE.r)
    sol = np.linalg.solve(s, np.column_stack([pm[:12], y]))
    gain = sol[:, :18].T
    joseph = pm - gain @ pm[:12] + (gain @ s - pm[:, :12]) @ gain.T
    return 0.5 * (joseph + joseph.T), np.r_[pm[:, :12] @ sol[:, 18], y @ sol[:, 18]]


def test_transition_is_one_plus_f_dt_plus_half_f_squared_dt_squared():
    rng = np.random.default_rng(0)
    f, dt = jacobians(rng), rng.uniform(0.002, 0.05, B)
    phi = transition(f, dt)
    for k in range(B):
        expected = np.eye(18) + f[k] * dt[k] + f[k] @ f[k] * (0.5 * dt[k] ** 2)
        np.testing.assert_allclose(phi[k], expected, rtol=1e-13, atol=1e-15)
        np.testing.assert_array_equal(phi[k, 12:], np.eye(18)[12:])  # w is a random walk


def test_predict_correct_matches_the_dense_algebra_and_is_symmetric():
    rng = np.random.default_rng(1)
    p, f, dt = covariances(rng), jacobians(rng), rng.uniform(0.002, 0.05, B)
    y = rng.normal(scale=0.01, size=(B, 12))
    p_plus, dx_nis = predict_correct(p, f, dt, NOISE.q, NOISE.r, y)
    for k in range(B):
        ref_p, ref_dx_nis = dense_reference(p[k], f[k], dt[k], y[k])
        np.testing.assert_allclose(p_plus[k], ref_p, rtol=0, atol=1e-12 * np.abs(ref_p).max())
        np.testing.assert_allclose(dx_nis[k], ref_dx_nis, rtol=1e-10, atol=1e-14)
        np.testing.assert_array_equal(p_plus[k], p_plus[k].T)
        assert np.linalg.eigvalsh(p_plus[k])[0] > 0
    assert dx_nis[:, 18].min() > 0  # the NIS of a positive definite S


def test_a_lane_does_not_depend_on_its_batch():
    rng = np.random.default_rng(2)
    p, f, dt = covariances(rng), jacobians(rng), rng.uniform(0.002, 0.05, B)
    y = rng.normal(scale=0.01, size=(B, 12))
    together = predict_correct(p, f, dt, NOISE.q, NOISE.r, y)
    for k in range(B):
        alone = predict_correct(p[k:k + 1], f[k:k + 1], dt[k:k + 1], NOISE.q, NOISE.r, y[k:k + 1])
        for a, b in zip(together, alone):
            np.testing.assert_array_equal(a[k], b[0])


def test_an_indefinite_s_falls_back_to_elimination_and_a_singular_one_spoils_its_lane_only():
    rng = np.random.default_rng(3)
    p, f, dt = covariances(rng, 3), jacobians(rng, 3), np.full(3, 0.01)
    f[:] = 0.0  # Phi = 1: S = P[:12, :12] + Q dt + R, set below
    y = rng.normal(scale=0.01, size=(3, 12))
    dt_q_r = NOISE.q[:12] * 0.01 + NOISE.r
    p[1, :12, :12] = np.diag(np.r_[-2.0, np.ones(11)]) - np.diag(dt_q_r)  # S = diag(-2, 1, ...): not definite
    p[2, :12, :12] = -np.diag(dt_q_r)
    p[2, 0, 0] += 1.0  # S = diag(1, 0, ...): exactly singular
    p_plus, dx_nis = predict_correct(p, f, dt, NOISE.q, NOISE.r, y)
    for k in (0, 1):
        ref_p, ref_dx_nis = dense_reference(p[k], f[k], dt[k], y[k])
        np.testing.assert_allclose(p_plus[k], ref_p, rtol=0, atol=1e-12 * np.abs(ref_p).max())
        np.testing.assert_allclose(dx_nis[k], ref_dx_nis, rtol=1e-10, atol=1e-14)
    with pytest.raises(np.linalg.LinAlgError):
        dense_reference(p[2], f[2], dt[2], y[2])
    assert np.isnan(p_plus[2]).any() and np.isnan(dx_nis[2]).all()
    assert np.isfinite(p_plus[:2]).all()


def test_building_an_ekf_loads_every_kernel_for_the_types_its_updates_pass():
    """No sample of a node waits on numba: the first EKF built loads (or compiles) the kernels, and a filter's updates
    add no specialization (a new one would compile on the first sample, ~10 s)."""
    from agno_msgs_free_pkg.estimators import make_estimator

    one = make_estimator("ekf")
    kernels = [ekf_kernels.update]  # the only one an update calls from Python
    loaded = [len(k.signatures) for k in kernels]
    assert min(loaded) >= 1
    hover = np.array([45.0, 0.0, 0.0, 0.0])
    for k in range(3):
        one.update(0.01 * k, np.zeros(6), np.zeros((6, 2))[:, 1], hover.tolist())
    assert [len(k.signatures) for k in kernels] == loaded


def test_the_compiled_wrap_angle_is_models_bit_for_bit():
    rng = np.random.default_rng(7)
    values = np.r_[rng.normal(scale=4.0, size=5000), rng.uniform(-1e6, 1e6, 1000), np.pi * np.arange(-8, 9),
                   [0.0, -0.0, 1e-300, -1e-300, np.nextafter(np.pi, 0), np.nextafter(-np.pi, 0), 1e300, np.inf,
                    np.nan]]
    compiled = np.array([ekf_kernels.wrap_angle(v) for v in values.tolist()])
    np.testing.assert_array_equal(compiled, [wrap_angle(v) for v in values.tolist()])  # Python floats
    with np.errstate(invalid="ignore"):  # inf and nan give nan
        np.testing.assert_array_equal(compiled, wrap_angle(values))  # numpy's remainder, as on lanes
