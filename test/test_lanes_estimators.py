"""The estimators on lanes (B runs side by side, lanes.py) against one scalar estimator per run.

Each lane gets its own noisy trajectory and its own clock (an offset start, jittered periods), and must reproduce the
scalar estimator fed the same samples: AGNO bit for bit (elementwise operations in the same order), the EKF to the
last bits of its matrix products and solves (batched LU instead of one Cholesky). A masked step (lanes.step_where)
must leave the lanes that did not step exactly where a scalar estimator that never saw the sample is.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from agno_msgs_free_pkg.estimators import make_estimator
from agno_msgs_free_pkg.estimators.agno import _max_eigenvalue
from agno_msgs_free_pkg.estimators.base import check_sample, refused_lanes
from agno_msgs_free_pkg.metrics import world_channels
from agno_msgs_free_pkg.model import SINGULAR_COS_PHI, SingularAttitudeError, VehicleParams, wrap_angle

from agno_msgs_free_pkg import lanes

P = VehicleParams()
B, STEPS = 4, 300
ESTIMATORS = [("agno", {}), ("agno_literal", {}), ("agno_tuned", {}), ("ekf", {}), ("agno", {"semi_implicit": False})]
# Exact: AGNO is elementwise arithmetic in the scalar order, and the EKF's covariance kernel runs the same loops per
# lane whatever B is.


def trajectories(seed: int = 7) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """t (B, STEPS), eta, eta_dot (B, STEPS, 6), u (B, STEPS, 4): noisy sinusoids per lane. Lane 0 is near level
    at a fixed 10 ms; lane 1 jitters its period; lane 2 starts 3 ms late; lane 3 tilts by up to 0.45 rad and yaws
    through +-pi (the measured yaw wraps) with periods of 5..15 ms."""
    rng = np.random.default_rng(seed)
    periods = np.full((B, STEPS), 0.01)
    periods[1] *= rng.uniform(0.8, 1.2, STEPS)
    periods[3] *= rng.uniform(0.5, 1.5, STEPS)
    t = np.cumsum(periods, axis=1) - periods[:, :1]
    t[2] += 0.003
    amplitude = np.array([[0.2, 0.2, 0.1, 0.01, 0.01, 0.05], [1.0, 0.5, 0.3, 0.1, 0.1, 0.3],
                          [0.5, 1.0, 0.2, 0.2, 0.05, 0.5], [2.0, 1.0, 0.5, 0.45, 0.3, 0.2]])[:, None]
    frequency = rng.uniform(0.5, 2.0, (B, 1, 6))
    phase = rng.uniform(0.0, 2 * np.pi, (B, 1, 6))
    angle = frequency * t[:, :, None] + phase
    eta = amplitude * np.sin(angle)
    eta_dot = amplitude * frequency * np.cos(angle)
    yaw_rate = np.array([0.0, 0.2, -0.5, 1.5])[:, None]
    eta[:, :, 5] += np.array([0.0, 0.5, -1.0, 2.0])[:, None] + yaw_rate * t
    eta_dot[:, :, 5] += yaw_rate
    eta += rng.normal(0.0, 0.003, eta.shape)
    eta[:, :, 5] = wrap_angle(eta[:, :, 5])
    eta_dot += rng.normal(0.0, 0.02, eta_dot.shape)
    u = np.array([P.mass * P.g, 0.0, 0.0, 0.0]) + rng.normal(0.0, 1.0, (B, STEPS, 4)) * [2.0, 0.3, 0.05, 0.3]
    assert eta[3, :, 5].min() < -3.0 and eta[3, :, 5].max() > 3.0  # lane 3's yaw wraps
    return t, eta, eta_dot, u


def lane_sample(t, eta, eta_dot, u, step: int) -> tuple:
    """Step ``step`` of every lane in the lanes layout: t (B,), eta (6, B), eta_dot (6, B), u (4, B)."""
    return t[:, step], eta[:, step].T, eta_dot[:, step].T, u[:, step].T


@pytest.mark.parametrize(("name", "options"), ESTIMATORS)
def test_lanes_reproduce_one_scalar_estimator_per_run(name, options):
    t, eta, eta_dot, u = trajectories()
    batch = make_estimator(name, **options)
    single = [make_estimator(name, **options) for _ in range(B)]
    worst = 0.0
    for step in range(STEPS):
        out = batch.update(*lane_sample(t, eta, eta_dot, u, step))
        assert out.shape == (6, B)
        expected = np.array([est.update(t[k, step], eta[k, step], eta_dot[k, step], u[k, step])
                             for k, est in enumerate(single)]).T
        worst = max(worst, np.abs(out - expected).max())
    assert np.abs(expected).max() > 0.5  # the estimates are not all near zero
    assert worst == 0.0, worst
    diagnostics = batch.diagnostics()
    for key, value in diagnostics.items():
        scalar = [est.diagnostics()[key] for est in single]
        np.testing.assert_allclose(np.broadcast_to(value, B), scalar, rtol=1e-12, atol=0)


@pytest.mark.parametrize(("name", "options"), ESTIMATORS)
def test_a_masked_step_leaves_the_waiting_lanes_as_if_they_never_saw_the_sample(name, options):
    t, eta, eta_dot, u = trajectories(seed=11)
    # Lanes 1 and 3 wait at step 40 and receive garbage there (a refused sample: nan thrust, roll at 90 deg); lane 0
    # waits at step 41 with a nan rate. The caller masks them out with refused_lanes.
    u[1, 40, 0] = math.nan
    eta[3, 40, 3] = math.pi / 2
    eta_dot[0, 41, 2] = math.nan
    batch = make_estimator(name, **options)
    single = [make_estimator(name, **options) for _ in range(B)]
    worst = 0.0
    batch.update(*lane_sample(t, eta, eta_dot, u, 0))  # primes every lane at once (step_where needs a state)
    for k, est in enumerate(single):
        est.update(t[k, 0], eta[k, 0], eta_dot[k, 0], u[k, 0])
    for step in range(1, 80):
        sample = lane_sample(t, eta, eta_dot, u, step)
        stepping = ~refused_lanes(*sample)
        assert stepping.sum() == {40: 2, 41: 3}.get(step, B)
        with np.errstate(divide="ignore", invalid="ignore"):  # the refused lanes compute garbage
            out = lanes.step_where([batch], stepping, lambda: batch.update(*sample))  # never raises on lanes
        if step == 40:
            assert np.isnan(out[:, 1]).any()  # the garbage that step_where put aside
        for k, est in enumerate(single):
            if stepping[k]:
                expected = est.update(t[k, step], eta[k, step], eta_dot[k, step], u[k, step])
                worst = max(worst, np.abs(out[:, k] - expected).max())
    assert stepping.all()
    assert worst == 0.0, worst


def test_refused_lanes_is_check_samples_verdict_lane_by_lane():
    band = math.acos(SINGULAR_COS_PHI)  # |phi| beyond this is refused
    phi = [0.1, 0.1, 0.1, 0.1, band - 1e-9, band + 1e-9, -math.pi / 2, math.pi, 0.2]
    t = np.array([0.0, 0.0, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    eta = np.zeros((6, 9))
    eta[3] = phi
    eta_dot = np.zeros((6, 9))
    eta_dot[4, 1] = math.inf
    u = np.zeros((4, 9))
    u[0, 3] = math.nan
    u[2, 8] = -math.inf
    expected = [False, True, True, True, False, True, True, False, True]
    np.testing.assert_array_equal(refused_lanes(t, eta, eta_dot, u), expected)
    for k, refused in enumerate(expected):
        args = (t[k], eta[:, k], eta_dot[:, k], u[:, k])
        if not refused:
            check_sample(None, *args)
        elif k in (5, 6):
            with pytest.raises(SingularAttitudeError):
                check_sample(None, *args)
        else:
            with pytest.raises(ValueError, match="non-finite"):
                check_sample(None, *args)


def test_lanes_check_shapes_but_not_values():
    est = make_estimator("agno")
    with pytest.raises(ValueError, match=r"expected lanes"):
        est.update(np.zeros(3), np.zeros((6, 4)), np.zeros((6, 4)), np.zeros((4, 4)))
    with pytest.raises(ValueError, match=r"expected lanes"):
        est.update(np.zeros(4), np.zeros(6), np.zeros(6), np.zeros(4))
    t, eta, eta_dot, u = np.zeros(2), np.zeros((6, 2)), np.zeros((6, 2)), np.zeros((4, 2))
    est.update(t, eta, eta_dot, u)
    # Time not increasing and a nan sample: no exception on lanes (the caller keeps dt > 0 and masks).
    eta_dot[0, 1] = math.nan
    out = est.update(t, eta, eta_dot, u)
    assert np.isnan(out[:, 1]).any()


def test_step_where_restores_every_state_entry():
    t, eta, eta_dot, u = trajectories()
    for name, options in ESTIMATORS:
        est = make_estimator(name, **options)
        for step in range(3):
            est.update(*lane_sample(t, eta, eta_dot, u, step))
        before = {key: copy.deepcopy(value) for key, value in vars(est).items()
                  if isinstance(value, np.ndarray | list | tuple | float)}  # the state (constants: the object's own)
        lanes.step_where([est], np.zeros(B, dtype=bool), lambda: est.update(*lane_sample(t, eta, eta_dot, u, 3)))
        for key, value in before.items():
            assert_same(getattr(est, key), value, f"{name}.{key}")
        if name == "ekf":
            assert est._x.shape == (18, B) and est._p.shape == (B, 18, 18)


@pytest.mark.parametrize(("name", "options"), ESTIMATORS)
def test_gather_step_scatter_is_the_masked_step(name, options):
    """Stepping a gather of the stepping lanes and scattering it back leaves every lane where the masked step
    (lanes.step_where: an update on all lanes, then the waiting lanes put back) does, bit for bit, and gives the
    stepping lanes the same output."""
    t, eta, eta_dot, u = trajectories(seed=3)
    masked, compact = make_estimator(name, **options), make_estimator(name, **options)
    for est in (masked, compact):
        est.update(*lane_sample(t, eta, eta_dot, u, 0))
    rng = np.random.default_rng(4)
    for step in range(1, 60):
        index = np.sort(rng.choice(B, rng.integers(1, B + 1), replace=False))
        mask = np.isin(np.arange(B), index)
        sample = lane_sample(t, eta, eta_dot, u, step)
        out = lanes.step_where([masked], mask, lambda: masked.update(*sample))
        sub = lanes.gather(compact, index, B)
        sub_out = sub.update(sample[0][index], *(v[:, index] for v in sample[1:]))
        lanes.scatter(compact, sub, index, B)
        np.testing.assert_array_equal(sub_out, out[:, index])
        for key, value in vars(masked).items():
            if isinstance(value, np.ndarray | list | tuple | float):  # the state (constants: each object's own)
                assert_same(getattr(compact, key), value, f"{name}.{key} at step {step}")
    with pytest.raises(TypeError, match="not a state of 5 lanes"):
        lanes.gather(compact, index, B + 1)


def assert_same(value, expected, where: str) -> None:
    """value equals expected entry by entry, through lists and tuples (scatter turns a float that the lanes no longer
    share into lanes, and keeps one that every lane shares)."""
    if isinstance(expected, list | tuple):
        assert type(value) is type(expected) and len(value) == len(expected), where
        for v, e in zip(value, expected):
            assert_same(v, e, where)
    elif isinstance(value, np.ndarray) or isinstance(expected, np.ndarray):
        shape = np.broadcast_shapes(np.shape(value), np.shape(expected))
        np.testing.assert_array_equal(np.broadcast_to(value, shape), np.broadcast_to(expected, shape), err_msg=where)
    else:
        assert value is expected or value == expected, where


def test_world_channels_on_lanes_is_the_scalar_per_lane():
    rng = np.random.default_rng(5)
    wrench, xi = rng.normal(size=(6, B)), rng.uniform(-1.0, 1.0, (3, B))
    out = world_channels(wrench, xi)
    assert out.shape == (4, B)
    np.testing.assert_array_equal(out, np.array([world_channels(wrench[:, k], xi[:, k]) for k in range(B)]).T)
    # A level body: m_z is the body's z torque.
    np.testing.assert_array_equal(world_channels(wrench, np.zeros((2, B)))[3], wrench[5])


def test_max_eigenvalue_per_lane_with_an_isotropic_lane():
    # Lane 0: J = 2 1 (the closed form's p = 0 branch); lanes 1, 2: carrier-like J (J11, J33 ~ 3.2, J22 ~ 0.06).
    j = [np.array([2.0, 3.2, 3.0]), np.array([0.0, 0.01, -0.2]), np.array([2.0, 0.061, 0.061]),
         np.array([0.0, 0.005, 0.03]), np.array([2.0, 3.27, 3.1])]
    out = _max_eigenvalue(j)
    assert out[0] == 2.0
    for k in range(3):
        lane = tuple(float(v[k]) for v in j)
        assert out[k] == _max_eigenvalue(lane)
        j11, j13, j22, j23, j33 = lane
        dense = [[j11, 0.0, j13], [0.0, j22, j23], [j13, j23, j33]]
        assert out[k] == pytest.approx(np.linalg.eigvalsh(dense)[-1], rel=1e-12)
