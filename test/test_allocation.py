"""Unit tests of ``allocation.py``: Gamma (eq. 8), weighted minimum-norm allocation (eqs. 9-12),
rotor mixer (eq. 4) and per-rotor saturation (erratum 14: 35 N per UAV, so 35/4 N per rotor)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from agno_msgs_free_pkg.allocation import (
    ControlAllocator,
    RotorLimits,
    allocation_matrix,
    rotor_mixer,
)
from agno_msgs_free_pkg.model import VehicleParams
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

MG = 3.9 * 9.81
R_ARM = 0.25
K_DRAG = 4.8e-7 / 1.2e-5  # 0.04 m
F_MAX = 35.0 / 4

GAMMA_HAND = np.array([
    [1, 0, 0, 0, 1, 0, 0, 0],
    [1, 1, 0, 0, -1, 1, 0, 0],   # s1(2) = +1, s2(2) = -1
    [0, 0, 1, 0, 0, 0, 1, 0],    # -s1(1) = -s2(1) = 0
    [0, 0, 0, 1, 0, 0, 0, 1],
], dtype=float)


def hand_rotor_forces(t, tx, ty, tz, r=R_ARM, k=K_DRAG):
    """Inverse of eq. 4 by hand: tau_x = r(F2 - F4), tau_y = r(F3 - F1), tau_z = k(F1 - F2 + F3 - F4)."""
    return np.array([
        t / 4 - ty / (2 * r) + tz / (4 * k),
        t / 4 + tx / (2 * r) - tz / (4 * k),
        t / 4 + ty / (2 * r) + tz / (4 * k),
        t / 4 - tx / (2 * r) - tz / (4 * k),
    ])


def hand_mix(f, r=R_ARM, k=K_DRAG):
    """Eq. 4 written out."""
    return np.array([f.sum(), r * (f[1] - f[3]), r * (f[2] - f[0]), k * (f[0] - f[1] + f[2] - f[3])])


# ----------------------------------------------------------------------------- Gamma (eq. 8)


def test_gamma_matches_eq8_for_beam_along_y():
    np.testing.assert_array_equal(allocation_matrix(((0.0, 1.0, 0.0), (0.0, -1.0, 0.0))), GAMMA_HAND)
    np.testing.assert_array_equal(ControlAllocator().gamma, GAMMA_HAND)


def test_gamma_thrust_columns_are_lever_arm_torques_for_general_attachments():
    rng = np.random.default_rng(10)
    for _ in range(10):
        s1, s2 = rng.uniform(-1.5, 1.5, (2, 3))
        gamma = allocation_matrix((tuple(s1), tuple(s2)))
        assert gamma.shape == (4, 8)
        for j, s in enumerate((s1, s2)):
            col = gamma[:, 4 * j]
            assert col[0] == 1.0
            np.testing.assert_allclose(col[1:], np.cross(s, [0.0, 0.0, 1.0]), atol=1e-15)  # s x (T e3), T=1
            np.testing.assert_array_equal(gamma[:, 4 * j + 1:4 * j + 4], np.vstack([np.zeros(3), np.eye(3)]))


@settings(max_examples=50, deadline=None, derandomize=True)
@given(st.lists(st.floats(-20, 20), min_size=8, max_size=8).map(np.array))
def test_total_is_force_and_torque_sum(u_q):
    """[T, tau] = sum_j [T_j, tau_j + s_j x T_j e3] computed directly from the physics."""
    total = ControlAllocator().total(u_q)
    s = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
    thrust = u_q[0] + u_q[4]
    torque = sum(u_q[4 * j + 1:4 * j + 4] + np.cross(s[j], [0, 0, u_q[4 * j]]) for j in range(2))
    np.testing.assert_allclose(total, np.concatenate([[thrust], torque]), atol=1e-12)


# ----------------------------------------------------------------------------- weighted allocation (eqs. 9-12)


def test_allocate_hand_values_default_weights():
    """Unit weights: tau_y, tau_z split evenly; roll is shared equally by differential thrust and
    the two quadrotors' own roll torques: T_1,2 = T/2 +- tau_x/4, tau_11 = tau_21 = tau_x/4."""
    t, tx, ty, tz = 40.0, 0.8, -0.6, 0.3
    u = ControlAllocator().allocate(np.array([t, tx, ty, tz]))
    expected = [t / 2 + tx / 4, tx / 4, ty / 2, tz / 2, t / 2 - tx / 4, tx / 4, ty / 2, tz / 2]
    np.testing.assert_allclose(u, expected, atol=1e-12)
    np.testing.assert_allclose(ControlAllocator().allocate(np.array([MG, 0, 0, 0])),
                               [MG / 2, 0, 0, 0, MG / 2, 0, 0, 0], atol=1e-12)


def _weighted_cost(u, d):
    return float(np.sum(d * u * u))


def test_allocate_reproduces_demand_and_minimizes_weighted_cost_vs_slsqp():
    rng = np.random.default_rng(11)
    gamma = GAMMA_HAND
    for _ in range(6):
        d = rng.uniform(0.2, 5.0, 8)
        w = np.array([rng.uniform(10, 60), *rng.uniform(-2, 2, 3)])
        u = ControlAllocator(weights=tuple(d)).allocate(w)
        np.testing.assert_allclose(gamma @ u, w, atol=1e-10)
        res = minimize(lambda x: _weighted_cost(x, d), x0=np.zeros(8), jac=lambda x: 2 * d * x,
                       constraints=[{"type": "eq", "fun": lambda x: gamma @ x - w, "jac": lambda x: gamma}],
                       method="SLSQP", options={"ftol": 1e-14, "maxiter": 500})
        assert res.success, res.message
        np.testing.assert_allclose(u, res.x, atol=1e-5)
        assert _weighted_cost(u, d) <= _weighted_cost(res.x, d) + 1e-9


def test_allocate_matches_kkt_solution_and_beats_feasible_perturbations():
    rng = np.random.default_rng(12)
    gamma = GAMMA_HAND
    null = np.linalg.svd(gamma)[2][4:]  # basis of the null space of Gamma
    for _ in range(10):
        d = rng.uniform(0.1, 10.0, 8)
        w = rng.uniform(-30, 30, 4)
        kkt = np.block([[2 * np.diag(d), gamma.T], [gamma, np.zeros((4, 4))]])
        u_ref = np.linalg.solve(kkt, np.concatenate([np.zeros(8), w]))[:8]
        u = ControlAllocator(weights=tuple(d)).allocate(w)
        np.testing.assert_allclose(u, u_ref, atol=1e-9)
        for _ in range(5):
            v = u + null.T @ rng.normal(size=4) * 0.1
            np.testing.assert_allclose(gamma @ v, w, atol=1e-9)
            assert _weighted_cost(v, d) > _weighted_cost(u, d)


def test_heavier_weight_shifts_effort_away():
    """Penalizing the quadrotors' own roll torques pushes roll onto differential thrust."""
    w = np.array([MG, 1.0, 0.0, 0.0])
    cheap = ControlAllocator().allocate(w)
    costly = ControlAllocator(weights=(1, 100, 1, 1, 1, 100, 1, 1)).allocate(w)
    assert abs(costly[1]) < abs(cheap[1]) / 10
    assert costly[0] - costly[4] > cheap[0] - cheap[4]


@pytest.mark.parametrize("weights", [
    (1.0,) * 7,
    (1.0,) * 9,
    (1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0),
    (1.0, -1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0),
    (1.0, 1.0, float("nan"), 1.0, 1.0, 1.0, 1.0, 1.0),
    (1.0, 1.0, 1.0, 1.0, float("inf"), 1.0, 1.0, 1.0),
])
def test_invalid_weights_refused(weights):
    with pytest.raises(ValueError, match="weights"):
        ControlAllocator(weights=weights)


def test_allocator_is_frozen():
    alloc = ControlAllocator()
    with pytest.raises(dataclasses.FrozenInstanceError):
        alloc.weights = (2.0,) * 8  # type: ignore[misc]


# ----------------------------------------------------------------------------- rotor mixer (eq. 4)


def test_rotor_mixer_matches_eq4():
    r, k = 0.25, 0.04
    expected = np.array([[1, 1, 1, 1], [0, r, 0, -r], [-r, 0, r, 0], [k, -k, k, -k]])
    np.testing.assert_allclose(rotor_mixer(r, k), expected, atol=0)
    rng = np.random.default_rng(13)
    for _ in range(10):
        f = rng.uniform(0, 9, 4)
        np.testing.assert_allclose(rotor_mixer(R_ARM, K_DRAG) @ f, hand_mix(f), atol=1e-13)


def test_rotor_limits_uses_vehicle_geometry():
    lim = RotorLimits(VehicleParams())
    np.testing.assert_allclose(lim.mixer, rotor_mixer(0.25, 0.04), atol=1e-15)
    assert lim.max_rotor_thrust == pytest.approx(8.75, abs=0)
    np.testing.assert_allclose(lim.mixer_inverse @ lim.mixer, np.eye(4), atol=1e-12)


# ----------------------------------------------------------------------------- saturation


def test_unsaturated_command_reproduced_exactly():
    lim = RotorLimits(VehicleParams())
    rng = np.random.default_rng(14)
    for _ in range(20):
        u_q = np.concatenate([[rng.uniform(12, 25), *rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.02, 0.02)]
                              for _ in range(2)])
        forces = lim.rotor_forces(u_q)
        ref = np.array([hand_rotor_forces(*u_q[4 * j:4 * j + 4]) for j in range(2)])
        assert np.all((ref > 0) & (ref < F_MAX))  # the case is really unsaturated
        np.testing.assert_allclose(forces, ref, atol=1e-12)
        np.testing.assert_allclose(lim.produced(u_q), u_q, atol=1e-12)


def test_hover_rotor_forces_and_speeds():
    lim = RotorLimits(VehicleParams())
    u_q = np.array([MG / 2, 0, 0, 0, MG / 2, 0, 0, 0])
    np.testing.assert_allclose(lim.rotor_forces(u_q), np.full((2, 4), MG / 8), atol=1e-12)
    np.testing.assert_allclose(lim.rotor_speeds(u_q), np.full((2, 4), np.sqrt(MG / 8 / 1.2e-5)), rtol=1e-12)


def test_saturated_thrust_clipped_per_rotor():
    lim = RotorLimits(VehicleParams())
    u_q = np.array([100.0, 0, 0, 0, 100.0, 0, 0, 0])
    np.testing.assert_allclose(lim.rotor_forces(u_q), np.full((2, 4), F_MAX), atol=1e-12)
    produced = lim.produced(u_q)
    np.testing.assert_allclose(produced, [35.0, 0, 0, 0, 35.0, 0, 0, 0], atol=1e-12)


def test_negative_rotor_demand_clipped_to_zero():
    lim = RotorLimits(VehicleParams())
    # Pure roll torque with no thrust: F2 = +2 N, F4 = -2 N -> F4 clipped to 0.
    u_q = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    forces = lim.rotor_forces(u_q)
    np.testing.assert_allclose(forces[0], [0.0, 2.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(forces[1], 0.0, atol=1e-12)
    np.testing.assert_allclose(lim.produced(u_q)[:4], [2.0, 0.5, 0.0, -0.08], atol=1e-12)


@settings(max_examples=80, deadline=None, derandomize=True)
@given(st.lists(st.floats(-200, 200), min_size=8, max_size=8).map(np.array))
def test_saturation_bounds_and_produced_reflects_clipped_forces(u_q):
    lim = RotorLimits(VehicleParams())
    forces = lim.rotor_forces(u_q)
    assert forces.shape == (2, 4)
    assert np.all(forces >= 0.0) and np.all(forces <= F_MAX)
    ref = np.clip(np.array([hand_rotor_forces(*u_q[4 * j:4 * j + 4]) for j in range(2)]), 0.0, F_MAX)
    np.testing.assert_allclose(forces, ref, atol=1e-9)
    produced = lim.produced(u_q)
    np.testing.assert_allclose(produced, np.concatenate([hand_mix(ref[0]), hand_mix(ref[1])]), atol=1e-9)
    assert produced[0] <= 35.0 + 1e-12 and produced[4] <= 35.0 + 1e-12
    assert produced[0] >= -1e-12 and produced[4] >= -1e-12
    np.testing.assert_allclose(lim.rotor_speeds(u_q), np.sqrt(ref / 1.2e-5), atol=1e-6)


def test_saturation_respects_custom_max_thrust():
    lim = RotorLimits(VehicleParams(max_thrust_per_uav=24.0))
    assert lim.max_rotor_thrust == 6.0
    np.testing.assert_allclose(lim.produced(np.array([50.0, 0, 0, 0, 10.0, 0, 0, 0])),
                               [24.0, 0, 0, 0, 10.0, 0, 0, 0], atol=1e-12)


# ----------------------------------------------------------------------------- allocate_within (no rotor saturates)


def _rotor_forces_by_hand(u_q):
    return np.array([hand_rotor_forces(*u_q[4 * j:4 * j + 4]) for j in range(2)])


def test_allocate_within_keeps_feasible_demand_unchanged():
    alloc = ControlAllocator()
    rng = np.random.default_rng(15)
    for _ in range(20):
        w = np.array([rng.uniform(30, 50), *rng.uniform(-0.5, 0.5, 2), rng.uniform(-0.1, 0.1)])
        f = _rotor_forces_by_hand(alloc.allocate(w))
        assert np.all((f >= 0) & (f <= F_MAX))
        np.testing.assert_allclose(alloc.allocate_within(w), alloc.allocate(w), atol=1e-12)


@settings(max_examples=80, deadline=None, derandomize=True)
@given(st.tuples(st.floats(-20, 120), st.floats(-20, 20), st.floats(-20, 20), st.floats(-5, 5)).map(np.array))
def test_allocate_within_never_saturates_a_rotor(w):
    alloc = ControlAllocator()
    u_q = alloc.allocate_within(w)
    f = _rotor_forces_by_hand(u_q)
    assert np.all(f >= -1e-9) and np.all(f <= F_MAX + 1e-9)
    np.testing.assert_allclose(RotorLimits(VehicleParams()).produced(u_q), u_q, atol=1e-8)
    # What is produced is the demand with each channel scaled by a factor in [0, 1] (tilt: one common factor).
    total = GAMMA_HAND @ u_q
    for k in (0, 3):
        if abs(w[k]) > 1e-9:
            assert -1e-9 <= total[k] / w[k] <= 1 + 1e-9
    tilt = w[1:3]
    if np.linalg.norm(tilt) > 1e-6:
        scale = total[1:3] @ tilt / (tilt @ tilt)
        assert -1e-9 <= scale <= 1 + 1e-9
        np.testing.assert_allclose(total[1:3], scale * tilt, atol=1e-8)


def test_allocate_within_yaw_gives_way_first_hand_value():
    """50 N thrust: every rotor at 6.25 N. A yaw demand tau_z moves each rotor by +-tau_z / (8 k) =
    +-tau_z / 0.32, so the upper limit 8.75 N allows at most 2.5 * 0.32 = 0.8 N m; thrust is kept."""
    total = GAMMA_HAND @ ControlAllocator().allocate_within(np.array([50.0, 0.0, 0.0, 5.0]))
    np.testing.assert_allclose(total, [50.0, 0.0, 0.0, 0.8], atol=1e-9)


def test_allocate_within_thrust_beyond_limit_leaves_no_torque_authority():
    total = GAMMA_HAND @ ControlAllocator().allocate_within(np.array([100.0, 0.5, -0.2, 0.1]))
    np.testing.assert_allclose(total, [70.0, 0.0, 0.0, 0.0], atol=1e-9)
    total = GAMMA_HAND @ ControlAllocator().allocate_within(np.array([-5.0, 0.5, -0.2, 0.1]))
    np.testing.assert_allclose(total, 0.0, atol=1e-12)


def test_allocate_within_tilt_scale_is_the_largest_feasible():
    """Independent bisection on the common tilt factor, thrust kept, yaw zero."""
    alloc = ControlAllocator()
    w = np.array([40.0, 8.0, 4.0, 0.0])

    def feasible(s):
        f = _rotor_forces_by_hand(alloc.allocate(np.array([40.0, 8.0 * s, 4.0 * s, 0.0])))
        return np.all(f >= -1e-12) and np.all(f <= F_MAX + 1e-12)

    lo, hi = 0.0, 1.0
    assert not feasible(1.0)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
    total = GAMMA_HAND @ alloc.allocate_within(w)
    assert 0.5 < lo < 1.0
    np.testing.assert_allclose(total, [40.0, 8.0 * lo, 4.0 * lo, 0.0], atol=1e-9)


def test_saturates_flags_exactly_the_commands_clipping_changes():
    limits = RotorLimits(VehicleParams())
    hover = ControlAllocator().allocate([3.9 * 9.81, 0.0, 0.0, 0.0])
    assert not limits.saturates(hover)
    assert limits.saturates(ControlAllocator().allocate([80.0, 0.0, 0.0, 0.0]))  # 40 N per UAV > 35 N
    assert limits.saturates(ControlAllocator().allocate([3.9 * 9.81, 0.0, 0.0, 3.0]))  # yaw beyond the drag
    for u_q in (hover, ControlAllocator().allocate([80.0, 0.0, 0.0, 0.0])):
        assert limits.saturates(u_q) == (not np.allclose(limits.produced(u_q), u_q))
