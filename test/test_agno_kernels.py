"""The AGNO family's compiled update (estimators/agno_kernels.py) against the model's matrix forms, lane by lane."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest
from agno_msgs_free_pkg.estimators import agno_kernels as k
from agno_msgs_free_pkg.estimators import make_estimator
from agno_msgs_free_pkg.estimators.agno import AgnoConfig
from agno_msgs_free_pkg.model import (
    VehicleParams,
    body_wrench,
    generalized_coriolis,
    generalized_inertia,
    gravity_vector,
    input_matrix,
)

from agno_msgs_free_pkg import lanes

P = VehicleParams()
# A body whose lambda_max(J) exceeds m, so that |M|_2 is J's eigenvalue (for the carrier it is m).
WIDE = types.SimpleNamespace(mass=0.5, inertia=(1.2, 0.4, 2.5), g=9.81)
W, WF = (8.0, 3.0, 5.0, 0.5, 20.0, 4.0), (11.0, 0.0, 6.0, 5.0, 0.0, 2.0)
FORMS = {"paper": {}, "literal": dict(kappa_rate_compensation=False), "explicit": dict(semi_implicit=False),
         "literal_explicit": dict(kappa_rate_compensation=False, semi_implicit=False),
         "bandwidth": dict(bandwidth=W), "bandwidth_literal": dict(bandwidth=W, kappa_rate_compensation=False),
         "bandwidth_explicit": dict(bandwidth=W, semi_implicit=False), "damped": dict(bandwidth=W, damping=0.6),
         "damped_explicit": dict(bandwidth=W, damping=0.6, semi_implicit=False),
         "filtered": dict(output_filter=WF), "tuned_like": dict(bandwidth=W, damping=0.5, output_filter=WF)}
B = 6


def samples(rng: np.random.Generator, count: int = B) -> np.ndarray:
    """z = [eta, eta_dot, u, dt] (17, count): attitudes up to 1.2 rad, carrier-like inputs, dt around 10 ms."""
    eta = np.r_[rng.normal(size=(3, count)), rng.uniform(-1.2, 1.2, (3, count))]
    u = np.r_[P.mass * P.g + rng.normal(size=(1, count)), rng.normal(size=(3, count))]
    return np.r_[eta, rng.normal(size=(6, count)), u, rng.uniform(0.005, 0.02, (1, count))]


def primed(z0: np.ndarray, c: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The state after the first sample z0, with a random estimate, output and integral put in (a running observer)."""
    x = np.zeros((k.STATE_ROWS, z0.shape[1]))
    out = k.update(x, z0, c, True)
    np.testing.assert_array_equal(out, 0.0)  # the first sample only primes
    np.testing.assert_array_equal(x[:k.RATES], 0.0)
    np.testing.assert_array_equal(x[k.RATES:k.RATES + 6], z0[6:12])
    x[:k.RATES] = rng.normal(size=(18, z0.shape[1]))
    return x


def paper_gain(eta, eta_dot, params, cfg: AgnoConfig) -> float:
    """kappa = k0 + k1 |eta_dot| + k2 |M|_2 (eq. 39) with model.py's M."""
    return cfg.k0 + cfg.k1 * np.linalg.norm(eta_dot) + cfg.k2 * np.linalg.norm(generalized_inertia(eta, params), 2)


def expected_step(cfg: AgnoConfig, params, z0, z1, x0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T^_1, output filter state, z_1) of one lane in matrix form (agno.py's docstring), from its state x0 after z0."""
    eta0, eta_dot0, eta1, eta_dot1, u, dt = z0[:6], z0[6:12], z1[:6], z1[6:12], z1[12:16], z1[16]
    m0, m1 = generalized_inertia(eta0, params), generalized_inertia(eta1, params)
    n = generalized_coriolis(eta1, eta_dot1, params) @ eta_dot1 + gravity_vector(params) + input_matrix(eta1) @ u
    e0, f0, z = x0[:6], x0[6:12], x0[12:18]
    if cfg.bandwidth is None:
        kappa0, kappa1 = paper_gain(eta0, eta_dot0, params, cfg), paper_gain(eta1, eta_dot1, params, cfg)
        if cfg.kappa_rate_compensation:
            step, kappa = kappa0 * (eta_dot1 - eta_dot0), kappa0
        else:
            step, kappa = kappa1 * eta_dot1 - kappa0 * eta_dot0, kappa1
        if cfg.semi_implicit:  # (M_1 + dt kappa 1) T^_1 = M_1 (T^_0 + step) + dt kappa n
            e1 = np.linalg.solve(m1 + dt * kappa * np.eye(6), m1 @ (e0 + step) + dt * kappa * n)
        else:
            e1 = e0 + step + dt * kappa * np.linalg.solve(m1, n - e0)
    else:
        w = np.array(cfg.bandwidth)
        step = m0 @ (eta_dot1 - eta_dot0) if cfg.kappa_rate_compensation else m1 @ eta_dot1 - m0 @ eta_dot0
        r = step + dt * n
        g = w if cfg.damping is None else 2 * cfg.damping * w + dt * w * w
        e1 = (e0 + g * r + dt * z) / (1 + dt * g) if cfg.semi_implicit else e0 + g * (r - dt * e0) + dt * z
        if cfg.damping is not None:
            z = z + w * w * (r - dt * (e1 if cfg.semi_implicit else e0))
    if cfg.output_filter is None:
        return e1, e1, z
    wf = np.array(cfg.output_filter)  # 0: that channel unfiltered
    return e1, f0 + np.where(wf > 0, 1 - np.exp(-wf * dt), 1.0) * (e1 - f0), z


@pytest.mark.parametrize("params", [P, WIDE], ids=["carrier", "wide"])
@pytest.mark.parametrize("form", FORMS)
def test_a_step_is_the_matrix_form(form, params):
    rng = np.random.default_rng(len(form))
    cfg = AgnoConfig(**FORMS[form])
    c = k.constants(params, cfg)
    z0, z1 = samples(rng), samples(rng)
    x = primed(z0, c, rng)
    x0 = x.copy()
    out = k.update(x, z1, c, False)
    for lane in range(B):
        e1, f1, z = expected_step(cfg, params, z0[:, lane], z1[:, lane], x0[:, lane])
        scale = 1 + np.abs(e1).max()
        np.testing.assert_allclose(x[k.ESTIMATE:k.ESTIMATE + 6, lane], e1, rtol=0, atol=1e-11 * scale)
        np.testing.assert_allclose(x[k.FILTERED:k.FILTERED + 6, lane], f1, rtol=0, atol=1e-11 * scale)
        np.testing.assert_allclose(x[k.INTEGRAL:k.INTEGRAL + 6, lane], z, rtol=0, atol=1e-9 * (1 + np.abs(z).max()))
        np.testing.assert_allclose(out[:, lane], body_wrench(f1, z1[3:6, lane]), rtol=0, atol=1e-10 * scale)
        np.testing.assert_array_equal(x[k.RATES:k.RATES + 6, lane], z1[6:12, lane])
        if cfg.bandwidth is None:
            kappa = paper_gain(z1[:6, lane], z1[6:12, lane], params, cfg)
            norm = np.linalg.norm(generalized_inertia(z1[:6, lane], params), 2)
            assert x[k.KAPPA, lane] == pytest.approx(kappa, rel=1e-13)
            assert x[k.TAU_C, lane] == pytest.approx(norm / kappa, rel=1e-13)  # eq. 34
        else:
            assert (x[k.KAPPA, lane], x[k.TAU_C, lane]) == (0.0, np.inf)  # agno.py reports the envelope
    if params is WIDE and cfg.bandwidth is None:  # the eigenvalue, not m, set the gain
        assert all(np.linalg.norm(generalized_inertia(z1[:6, b], WIDE), 2) > WIDE.mass for b in range(B))


def test_max_eigenvalues_is_numpys_and_exact_for_an_isotropic_j():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(200, 3, 3))
    spd = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(3)
    spd[:, 0, 1] = spd[:, 1, 0] = 0.0  # J12 = 0
    spd[0] = 2.5 * np.eye(3)
    j = np.ascontiguousarray(spd[:, [0, 0, 1, 1, 2], [0, 2, 1, 2, 2]].T)
    largest = k.max_eigenvalues(j, k.TWO)
    assert largest[0] == 2.5
    np.testing.assert_allclose(largest, np.linalg.eigvalsh(spd)[:, -1], rtol=1e-12)


def closed_form(j11, j13, j22, j23, j33):
    """lambda_max(J) in the closed form, in lane values: Python floats, where x ** 2 is libm's pow (the float form the
    kernel replaced), or numpy arrays, where x ** 2 is x * x (no isotropic guard: not needed for these J)."""
    sqrt, cos, acos = (math.sqrt, math.cos, math.acos) if isinstance(j11, float) else (np.sqrt, np.cos, np.arccos)
    q = (j11 + j22 + j33) / 3
    p2 = (j11 - q) ** 2 + (j22 - q) ** 2 + (j33 - q) ** 2 + 2 * (j13 * j13 + j23 * j23)
    p = sqrt(p2 / 6)
    b11, b22, b33, b13, b23 = (j11 - q) / p, (j22 - q) / p, (j33 - q) / p, j13 / p, j23 / p
    r = lanes.minimum(lanes.maximum((b11 * (b22 * b33 - b23 * b23) - b13 * (b13 * b22)) / 2, -1.0), 1.0)
    return q + 2 * p * cos(acos(r) / 3)


def test_the_squares_have_pythons_pow_bits():
    """pow(x, 2) and x * x differ in the last bit now and then (about one lambda_max in 5000 here); the kernel's are
    pow's, the bits of one observer before the kernel (LLVM would make a constant 2 a product)."""
    rng = np.random.default_rng(2)
    phi, theta = rng.uniform(-1.4, 1.4, (2, 50000))
    sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    a, b, c = WIDE.inertia
    j = np.array([a * ct * ct + c * st * st, (c - a) * cf * st * ct, np.full_like(phi, b), b * sf,
                  a * cf * cf * st * st + b * sf * sf + c * cf * cf * ct * ct])
    in_floats = np.array([closed_form(*lane) for lane in j.T.tolist()])
    assert (closed_form(*j) != in_floats).any()  # x * x: the check below has teeth
    np.testing.assert_array_equal(k.max_eigenvalues(j, k.TWO), in_floats)


@pytest.mark.parametrize("form", FORMS)
def test_a_lane_does_not_depend_on_its_batch(form):
    rng = np.random.default_rng(3)
    c = k.constants(P, AgnoConfig(**FORMS[form]))
    z0, z1 = samples(rng), samples(rng)
    z1[3, 2] = np.nan  # a garbage lane spoils only itself
    together = primed(z0, c, rng)
    alone = [together[:, b:b + 1].copy() for b in range(B)]
    with np.errstate(invalid="ignore"):
        out = k.update(together, z1, c, False)
    for b in range(B):
        out_b = k.update(alone[b], np.ascontiguousarray(z1[:, b:b + 1]), c, False)
        np.testing.assert_array_equal(out[:, b], out_b[:, 0])
        np.testing.assert_array_equal(together[:, b], alone[b][:, 0])
    assert np.isnan(out[:, 2]).any() and np.isfinite(np.delete(out, 2, axis=1)).all()


def test_building_an_observer_loads_every_kernel_for_the_types_its_updates_pass():
    """No sample of a node waits on numba: the first observer built loads (or compiles) the kernel, and an observer's
    updates add no specialization."""
    one, tuned = make_estimator("agno"), make_estimator("agno_tuned")
    loaded = len(k.update.signatures)
    assert loaded >= 1
    hover = np.array([P.mass * P.g, 0.0, 0.0, 0.0])
    for step in range(3):
        one.update(0.01 * step, np.zeros(6), np.zeros(6), hover)
        tuned.update(np.float64(0.01 * step), [0.0] * 6, np.zeros(6), hover.tolist())
    assert len(k.update.signatures) == loaded
