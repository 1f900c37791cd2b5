"""AGNO family: erratum 8 (kappa-rate compensation), erratum 10 (discrete stability), the scalar kernel
against the model's matrix functions, and the shared estimator contract for every registered name."""

import numpy as np
import pytest
from agno_msgs_free_pkg.control import FlightController, Reference
from agno_msgs_free_pkg.estimators import AgnoConfig, available_estimators, make_estimator
from agno_msgs_free_pkg.model import (
    VehicleParams,
    body_wrench,
    generalized_coriolis,
    generalized_inertia,
    gravity_vector,
    input_matrix,
)
from agno_msgs_free_pkg.plant import PlantState, RigidBodyPlant

P = VehicleParams()
HOVER_U = [P.mass * P.g, 0.0, 0.0, 0.0]


def speed_ramp(estimator, push=1.0, final_speed=5.0, dt=0.01):
    """Level body, hover thrust, constant push along x: v = push t / m (exact data). Returns the last estimate."""
    steps = int(round(final_speed * P.mass / push / dt))
    for k in range(steps + 1):
        t = k * dt
        out = estimator.update(t, [push * t * t / (2 * P.mass), 0, 0, 0, 0, 0], [push * t / P.mass, 0, 0, 0, 0, 0],
                               HOVER_U)
    return out


def test_erratum8_literal_form_is_biased_by_kappa_rate():
    # Erratum 8: 1 N push while speed ramps to 5 m/s -> the literal eq. 26 reads 1.40 N.
    assert speed_ramp(make_estimator("agno_literal"))[0] == pytest.approx(1.40, abs=0.01)


@pytest.mark.parametrize("semi_implicit", [True, False])
def test_erratum8_compensated_form_is_exact(semi_implicit):
    assert speed_ramp(make_estimator("agno", semi_implicit=semi_implicit))[0] == pytest.approx(1.0, abs=1e-5)


def test_erratum10_explicit_update_diverges_beyond_the_bound_semi_implicit_does_not():
    # Forward Euler needs dt kappa lambda_max(M^-1) < 2, i.e. kappa < 2 Iyy / dt = 12.2 at dt = 0.01.
    dt, k0 = 0.01, 20.0
    explicit = make_estimator("agno", dt=dt, k0=k0, k1=0.0, k2=0.0, semi_implicit=False)
    implicit = make_estimator("agno", dt=dt, k0=k0, k1=0.0, k2=0.0)
    rng = np.random.default_rng(3)
    for k in range(300):
        eta_dot = np.r_[0, 0, 0, 1e-3 * rng.standard_normal(3)]
        last_e = explicit.update(k * dt, np.zeros(6), eta_dot, HOVER_U)
        last_i = implicit.update(k * dt, np.zeros(6), eta_dot, HOVER_U)
    assert np.abs(last_e).max() > 1e3
    assert np.abs(last_i).max() < 1.0
    stable = make_estimator("agno", dt=dt, k0=10.0, k1=0.0, k2=0.0, semi_implicit=False)
    for k in range(300):
        out = stable.update(k * dt, np.zeros(6), np.r_[0, 0, 0, 1e-3 * rng.standard_normal(3)], HOVER_U)
    assert np.abs(out).max() < 1.0


def test_scalar_kernel_matches_matrix_form():
    """One explicit step from a known estimate equals eq. 26 written with model.py's M, C, G, A."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        eta0 = np.r_[rng.normal(size=3), rng.uniform(-0.6, 0.6, 3)]
        eta_dot0, eta_dot1 = rng.normal(size=6) * 0.5, rng.normal(size=6) * 0.5
        eta1 = eta0 + 0.01 * eta_dot1
        u = np.r_[P.mass * P.g + rng.normal(), rng.normal(size=3)]
        cfg = dict(k0=0.9, k1=0.4, k2=0.2, semi_implicit=False)
        est = make_estimator("agno", **cfg)
        est.update(0.0, eta0, eta_dot0, u)
        out = est.update(0.01, eta1, eta_dot1, u)
        m0, m1 = generalized_inertia(eta0, P), generalized_inertia(eta1, P)
        kappa0 = 0.9 + 0.4 * np.linalg.norm(eta_dot0) + 0.2 * np.linalg.norm(m0, 2)
        n = generalized_coriolis(eta1, eta_dot1, P) @ eta_dot1 + gravity_vector(P) + input_matrix(eta1) @ u
        # From T^_0 = 0: T^_1 = kappa_0 (eta_dot1 - eta_dot0) + dt kappa_0 M_1^-1 n.
        expected = kappa0 * (eta_dot1 - eta_dot0) + 0.01 * kappa0 * np.linalg.solve(m1, n)
        np.testing.assert_allclose(out, body_wrench(expected, eta1[3:]), rtol=1e-10, atol=1e-10)


def test_diagnostics_report_gain_and_time_constant():
    est = make_estimator("agno")
    est.update(0.0, np.zeros(6), np.zeros(6), HOVER_U)
    d = est.diagnostics()
    # At rest: kappa = k0 + k2 |M|_2 = 0.78 + 0.35 * 3.9; tau_c = lambda_max(M) / kappa (eq. 34) ~ 1.8 s.
    assert d["kappa"] == pytest.approx(0.78 + 0.35 * 3.9)
    assert d["tau_c"] == pytest.approx(3.9 / (0.78 + 0.35 * 3.9))


@pytest.mark.parametrize("bad", [dict(k0=0.0), dict(k1=-1.0), dict(k2=float("nan")), dict(bandwidth=(1.0,) * 5),
                                 dict(bandwidth=(1.0, 1.0, 1.0, 1.0, 1.0, 0.0)), dict(output_filter=(-1.0,) * 6)])
def test_invalid_config_is_refused(bad):
    with pytest.raises(ValueError):
        AgnoConfig(**bad)


def test_registry_refuses_unknown_names_and_options():
    with pytest.raises(ValueError, match="unknown estimator"):
        make_estimator("kalman9000")
    with pytest.raises(ValueError, match="unknown option"):
        make_estimator("agno", gain=3.0)


def test_registry_names():
    assert {"agno", "agno_literal", "agno_tuned", "ekf"} <= set(available_estimators())


# --- the shared contract, for every registered estimator ----------------------------------------


@pytest.mark.parametrize("name", available_estimators())
def test_hover_without_push_estimates_zero(name):
    est = make_estimator(name)
    for k in range(500):
        out = est.update(k * 0.01, np.zeros(6), np.zeros(6), HOVER_U)
    assert np.abs(out).max() < 1e-6


def constant_push(_t):
    return np.array([1.0, -0.5, 0.3, 0.0, 0.0, 0.05])


@pytest.mark.parametrize("name", sorted(set(available_estimators()) - {"agno_literal"}))
def test_constant_wrench_is_recovered_while_drifting(name):
    """Exact plant data, constant world push and yaw torque, no control: the body accelerates away and the
    estimate must still converge to < 1e-3. (agno_literal is biased here by design: erratum 8.)"""
    plant = RigidBodyPlant(P, PlantState.at_rest(), substeps=10)
    est = make_estimator(name)
    u_q = plant.allocator.allocate(HOVER_U)
    u = np.array(HOVER_U)
    for k in range(2001):
        out = est.update(k * 0.01, plant.state.eta(), plant.state.eta_dot(), u)
        if k < 2000:
            u = plant.step(u_q, 0.01, constant_push)
    np.testing.assert_allclose(out, plant.true_wrench(constant_push), atol=1e-3)


@pytest.mark.parametrize("name", available_estimators())
def test_constant_wrench_is_recovered_in_position_hold(name):
    """Closed loop holding the start pose against the same push: every estimator converges to < 1e-3."""
    plant = RigidBodyPlant(P, PlantState.at_rest(), substeps=4)
    controller, hold = FlightController(P), Reference.hold(np.zeros(6))
    est = make_estimator(name)
    u = np.array(HOVER_U)
    for k in range(4001):
        eta, eta_dot = plant.state.eta(), plant.state.eta_dot()
        out = est.update(k * 0.01, eta, eta_dot, u)
        u = plant.step(plant.allocator.allocate_within(controller.update(k * 0.01, eta, eta_dot, hold)), 0.01,
                       constant_push)
    np.testing.assert_allclose(out, plant.true_wrench(constant_push), atol=1e-3)


@pytest.mark.parametrize("name", available_estimators())
def test_contract_first_call_reset_and_time(name):
    est = make_estimator(name)
    assert np.array_equal(est.update(0.0, np.zeros(6), np.ones(6), HOVER_U), np.zeros(6))
    est.update(0.01, np.zeros(6), np.ones(6), HOVER_U)
    with pytest.raises(ValueError, match="time must increase"):
        est.update(0.01, np.zeros(6), np.ones(6), HOVER_U)
    with pytest.raises(ValueError, match="non-finite"):
        est.update(0.02, np.r_[np.nan, np.zeros(5)], np.ones(6), HOVER_U)
    with pytest.raises(ValueError):
        est.update(0.02, np.zeros(5), np.ones(6), HOVER_U)
    est.reset()
    assert np.array_equal(est.update(0.0, np.zeros(6), np.ones(6), HOVER_U), np.zeros(6))
    assert isinstance(est.diagnostics(), dict)


def ramp_push_error(**options):
    """Free body, hover thrust, push f_x = 0.5 t N (exact plant data): estimate minus truth after 8 s."""
    plant = RigidBodyPlant(P, PlantState.at_rest(), substeps=10)

    def push(t):
        return np.array([0.5 * t, 0.0, 0.0, 0.0, 0.0, 0.0])

    est = make_estimator("agno", **options)
    u_q, u = plant.allocator.allocate(HOVER_U), np.array(HOVER_U)
    for k in range(801):
        out = est.update(k * 0.01, plant.state.eta(), plant.state.eta_dot(), u)
        if k < 800:
            u = plant.step(u_q, 0.01, push)
    return out[0] - 0.5 * 8.0


# A sample sees the momentum change over (t_{k-1}, t_k]: the interval's mean push, half a step late,
# i.e. 0.5 N/s * 0.005 s = 0.0025 N on this ramp, on top of the observer's own lag.
HALF_STEP = 0.5 * 0.005


def test_bandwidth_form_lags_a_ramp_by_slope_over_bandwidth():
    # First order: e_dot = -w e + f_dot -> steady lag f_dot / w = 0.5 / 4 N (hand-derived).
    assert ramp_push_error(bandwidth=(4.0,) * 6) == pytest.approx(-0.125 - HALF_STEP, abs=1e-4)


def test_integral_action_tracks_a_ramp_without_lag():
    # With damping the error obeys e_dd + 2 zeta w e_d + w^2 e = f_dd = 0: no steady lag on a ramp.
    assert ramp_push_error(bandwidth=(4.0,) * 6, damping=0.7) == pytest.approx(-HALF_STEP, abs=1e-4)


def test_damping_needs_a_bandwidth():
    with pytest.raises(ValueError, match="damping"):
        AgnoConfig(damping=0.5)
    with pytest.raises(ValueError, match="damping"):
        AgnoConfig(bandwidth=(1.0,) * 6, damping=0.0)
