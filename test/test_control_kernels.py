"""The controller's and the allocation's compiled kernels (control_kernels.py, allocation_kernels.py): against the
vector forms and model.py's Python functions, CPython's math where the float forms used it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from agno_msgs_free_pkg.allocation import ControlAllocator, feasible_scale
from agno_msgs_free_pkg.control import AttitudeGains, FlightController, PositionGains, Reference, sig
from agno_msgs_free_pkg.model import VehicleParams, body_torque, coriolis_matrix, euler_rate_matrix, inertia_tensor
from test_kernels_speedup import assert_update_is_the_vector_form, reference_scale

from agno_msgs_free_pkg import allocation_kernels, control_kernels

P = VehicleParams()
SPECIAL = [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1e-310, 1e-200, 1.0, 1e154, 1e200, 1e308, 1.7e308,
           math.inf, -math.inf, math.nan]


def test_hypot_is_cpythons_math_hypot_bit_for_bit():
    """The float form's math.hypot (CPython's own vector_norm), which libm's hypot (numpy's) is not always."""
    rng = np.random.default_rng(1)
    x = np.r_[rng.normal(size=20000) * np.exp(rng.uniform(-30, 30, 20000)), SPECIAL * len(SPECIAL)]
    y = np.r_[rng.normal(size=20000), np.repeat(SPECIAL, len(SPECIAL))]
    compiled = np.array([control_kernels.hypot(a, b) for a, b in zip(x.tolist(), y.tolist())])
    expected = np.array([math.hypot(a, b) for a, b in zip(x.tolist(), y.tolist())])
    assert compiled.tobytes() == expected.tobytes()
    with np.errstate(over="ignore"):
        assert np.count_nonzero(np.hypot(x, y) != expected) > 0  # why it is not libm's


def test_sig_hand_values_and_overflow_flag():
    assert control_kernels.sig(-4.0, 0.5) == (-2.0, False) and control_kernels.sig(9.0, 0.5) == (3.0, False)
    assert control_kernels.sig(-0.0, 1.5) == (-0.0, False) and math.copysign(1.0, control_kernels.sig(-0.0, 1.5)[0]) < 0
    assert control_kernels.sig(1e200, 2.0) == (math.inf, True)  # Python's 1e200 ** 2.0 raises OverflowError
    assert control_kernels.sig(-math.inf, 2.0) == (-math.inf, False)  # and inf ** 2.0 does not
    value, flag = control_kernels.sig(math.nan, 1.2)
    assert math.isnan(value) and not flag
    assert sig(-4.0, 0.5) == -2.0
    with pytest.raises(OverflowError):  # control.sig, as 1e200 ** 2.0
        sig(1e200, 2.0)


def test_body_torque_is_models_bit_for_bit_and_the_generalized_torque_form():
    rng = np.random.default_rng(2)
    k = control_kernels.constants(P, PositionGains(), AttitudeGains())
    for _ in range(2000):
        xi, xi_dot, xi_ddot = rng.uniform(-1.4, 1.4, 3), rng.normal(size=3) * 3, rng.normal(size=3) * 30
        sf, cf, st, ct = math.sin(xi[0]), math.cos(xi[0]), math.sin(xi[1]), math.cos(xi[1])
        tau = control_kernels.body_torque(k, sf, cf, st, ct, *xi_dot.tolist(), *xi_ddot.tolist())
        assert list(tau) == body_torque(xi.tolist(), xi_dot.tolist(), xi_ddot.tolist(), P.inertia)
    # tau = Theta^-T (J xi_dd + C_r xi_dot), for the last draw.
    generalized = inertia_tensor(xi, P.inertia) @ xi_ddot + coriolis_matrix(xi, xi_dot, P.inertia) @ xi_dot
    np.testing.assert_allclose(tau, np.linalg.solve(euler_rate_matrix(xi).T, generalized), rtol=1e-12, atol=1e-12)


def test_hover_at_the_reference_is_weight_and_no_torque():
    """Level, at rest, on the reference, d^ = 0: F = m g e3, T = m g, no tilt command, no torque (hand-derived)."""
    ctl = FlightController(P)
    for t in (0.0, 0.01):
        out = ctl.update(t, np.zeros(6), np.zeros(6), Reference.hold(np.zeros(6)))
        np.testing.assert_array_equal(out, [P.mass * P.g, 0.0, 0.0, 0.0])
    assert ctl._tilt == [0.0] * 4 and ctl._disturbance == [0.0] * 3


def random_step(rng: np.random.Generator) -> tuple:
    eta = np.r_[rng.normal(size=3), rng.uniform(-0.4, 0.4, 2), rng.uniform(-3, 3)]
    eta_dot = rng.normal(size=6) * 0.5
    ref = Reference(np.r_[rng.normal(size=3) * 3, 0, 0, rng.uniform(-3, 3)], rng.normal(size=6) * 0.3,
                    rng.normal(size=6) * 0.3)
    return eta, eta_dot, ref


def test_update_matches_the_vector_form_with_the_tilt_limit_and_other_gains():
    rng = np.random.default_rng(3)
    for n in range(200):
        gains = (PositionGains(), AttitudeGains()) if n % 2 else (
            PositionGains(c1=(0.5, 3.0, 1.0), gamma=5.0, max_tilt=0.2),
            AttitudeGains(g1=2.5, g2=1.6, rho=0.4, filter_bandwidth=20.0))
        ctl = FlightController(P, *gains)
        ctl.update(0.0, *random_step(rng))
        ctl.disturbance = rng.normal(size=3) * 5
        dt = rng.uniform(0.005, 0.02)
        eta, eta_dot, ref = random_step(rng)
        if n % 4 < 2:
            eta[:2] += 30.0  # far off: beyond the tilt limit
        assert_update_is_the_vector_form(ctl, dt, eta, eta_dot, ref)


def test_one_run_raises_where_the_float_form_raised():
    hold = Reference.hold(np.zeros(6))
    ctl = FlightController(P)
    ctl.update(0.0, np.zeros(6), np.zeros(6), hold)
    ctl._tilt = [1e210, 0.0, 0.0, 0.0]  # |e|^g1 overflows
    with pytest.raises(OverflowError):
        ctl.update(0.01, np.zeros(6), np.zeros(6), hold)
    assert ctl._t == 0.01 and 0.0 < ctl._tilt[0] < 1e210  # the state advanced first
    fresh = FlightController(P)
    with pytest.raises(ValueError, match="math domain error"):  # math.sin(inf)
        fresh.update(0.0, np.r_[0, 0, 0, math.inf, 0, 0], np.zeros(6), hold)
    assert fresh._t == 0.0 and fresh._tilt is None  # t and d^ advanced, not the tilt filter


def test_feasible_scale_matches_the_vectorized_rule_with_per_element_bounds():
    rng = np.random.default_rng(5)
    for _ in range(2000):
        n = int(rng.integers(1, 9))
        lower = -rng.uniform(0, 1, n)
        upper = rng.uniform(0.5, 2, n)
        base = rng.uniform(lower, upper)
        direction = rng.normal(size=n) * 2
        expected = reference_scale(base, direction, upper, lower)
        assert feasible_scale(base.tolist(), direction.tolist(), upper.tolist(), lower.tolist()) == expected
    assert feasible_scale([0.0, 0.5], [2.0, -1.0], 1.0) == 0.5  # hand value: rotor 0 binds at its upper bound


def test_allocation_stays_within_the_rotor_limits():
    rng = np.random.default_rng(6)
    alloc = ControlAllocator(P)
    w = np.stack([rng.uniform(-10, 90, 300), *(rng.normal(size=(2, 300)) * 3), rng.normal(size=300) * 0.5])
    u_q = np.stack([alloc.allocate_within(w[:, b]) for b in range(300)], axis=1)
    assert u_q.shape == (alloc.matrix.shape[0], 300)
    rotor = np.kron(np.eye(2), np.linalg.inv(np.array([[1, 1, 1, 1], [0, P.arm_length, 0, -P.arm_length],
                                                       [-P.arm_length, 0, P.arm_length, 0],
                                                       [P.drag_ratio, -P.drag_ratio, P.drag_ratio, -P.drag_ratio]])))
    f = rotor @ u_q
    assert f.min() >= -1e-9 and f.max() <= P.max_thrust_per_uav / 4 + 1e-9
    with pytest.raises(ValueError, match=r"\(4,\)"):
        alloc.allocate_within(np.zeros(3))


def test_building_them_loads_every_kernel_for_the_types_their_calls_pass():
    """No sample of a node waits on numba: a controller and an allocator load (or compile) their kernels when built,
    and their calls (a strided demand among them) add no specialization."""
    ctl, alloc = FlightController(P), ControlAllocator(P)
    kernels = [control_kernels.update, allocation_kernels.allocate_within, allocation_kernels.feasible_scale,
               control_kernels.tilt_from_force, control_kernels.sig]
    loaded = [len(k.signatures) for k in kernels]
    assert min(loaded) >= 1
    hold = Reference.hold(np.zeros(6))
    for k in range(3):
        alloc.allocate_within(ctl.update(np.float64(0.01 * k), [0.0] * 6, np.zeros(6), hold))
    alloc.allocate_within(np.zeros((4, 3))[:, 1])
    feasible_scale([0.0] * 4, [1.0] * 4, 0.5)
    FlightController._tilt_from_force(np.array([0.0, 1.0, 9.0]), 0.3)
    assert [len(k.signatures) for k in kernels] == loaded
