"""The admittance's compiled step (admittance_kernels.py): hand-derived steps, the Python float form it replaced
(written out here) bit for bit, lane independence, and no specialization compiled after a filter is built."""

from __future__ import annotations

import math

import numpy as np
import pytest
from agno_msgs_free_pkg.admittance import CHANNELS, AdmittanceConfig, AdmittanceFilter, _Constants
from agno_msgs_free_pkg.control import Reference

from agno_msgs_free_pkg import admittance_kernels as kernels

CONFIG = AdmittanceConfig(workspace=(0.4, 0.4, 1.0))
START = np.array([0.1, -0.2, 1.0, 0.0, 0.0, 0.3])
AT_REST = np.zeros((3, 6))
ROWS = list(CHANNELS)


def constants(config: AdmittanceConfig = CONFIG, start: np.ndarray = START) -> np.ndarray:
    return _Constants(config, start[ROWS]).table


def step(pos, vel, wrench, dt, primed=True, desired=AT_REST, config=CONFIG, start=START):
    """One kernel step of B lanes: pos, vel (6, B), wrench (4, B), dt (B,); returns (pos, vel, acc), each (6, B)."""
    pos, vel = np.array(pos, dtype=float), np.array(vel, dtype=float)
    acc = np.zeros_like(pos)
    kernels.update(pos, vel, acc, np.array(wrench, dtype=float), np.array(dt, dtype=float), primed,
                   np.asarray(desired, dtype=float), constants(config, start))
    return pos, vel, acc


def float_step(pos, vel, wrench, dt, primed, desired, config, start):
    """The step in Python floats, as admittance.py computed it for one run before the kernel (builtin min and max);
    pos, vel and start on the 4 channels, desired (3, 4)."""
    def stopping(distance, a_max):
        if 0 < distance < math.inf:
            return 2 * distance / (dt + math.sqrt(dt * dt + 2 * distance / a_max))
        return 0.0 if distance <= 0 else distance

    hold = not all(abs(w) <= bound for w, bound in zip(wrench, config.wrench_bound))
    pos, vel, accs = list(pos), list(vel), [0.0] * 4
    for i in range(4):
        m, b, k = config.mass[i], config.damping[i], config.stiffness[i]
        v_max, a_max = config.velocity_limit[i], config.acceleration_limit[i]
        d_pos, d_vel, d_acc = desired[0][i], desired[1][i], desired[2][i]
        err_v = vel[i] - d_vel
        if hold:
            acc, target = 0.0, err_v - math.copysign(min(a_max * dt, abs(err_v)), err_v)
        else:
            acc = min(max((wrench[i] - b * err_v - k * (pos[i] - d_pos)) / m, -a_max), a_max)
            target = err_v + dt * acc
        if primed:
            lo, hi = -v_max, v_max
            if i < 3:
                box = config.workspace[i]
                hi = min(hi, stopping(start[i] + box - pos[i], a_max) - d_vel)
                lo = max(lo, -stopping(pos[i] - start[i] + box, a_max) - d_vel)
            new_err_v = min(max(min(max(target, lo), hi), err_v - a_max * dt), err_v + a_max * dt)
            acc = (new_err_v - err_v) / dt
            vel[i] = d_vel + new_err_v
            pos[i] = pos[i] + dt * vel[i]
            if i < 3 and abs(pos[i] - start[i]) > config.workspace[i]:
                pos[i] = start[i] + math.copysign(config.workspace[i], pos[i] - start[i])
        accs[i] = d_acc + acc
    return pos, vel, accs


def test_a_push_from_rest_is_semi_implicit_euler_of_f_over_m():
    pos, vel, acc = step(START[:, None], np.zeros((6, 1)), [[1.0], [-2.0], [0.5], [0.2]], [0.01])
    for i, e in enumerate(ROWS):
        a = [1.0, -2.0, 0.5, 0.2][i] / 0.95  # the damping acts on a velocity of 0 yet
        v = 0.01 * a
        assert vel[e, 0] == v and acc[e, 0] == (v - 0.0) / 0.01 and pos[e, 0] == START[e] + 0.01 * v
    assert not pos[[3, 4], 0].any() and not vel[[3, 4], 0].any() and not acc[[3, 4], 0].any()  # phi, theta: 0


def test_the_first_update_moves_nothing_and_gives_the_limited_acceleration():
    pos, vel, acc = step(START[:, None], np.zeros((6, 1)), [[40.0], [-1.0], [0.0], [0.0]], [0.0], primed=False)
    assert pos[:, 0].tolist() == START.tolist() and not vel.any()
    assert acc[0, 0] == 3.0 and acc[1, 0] == -1.0 / 0.95  # 40 N / 0.95 kg is beyond the 3 m/s^2 limit


@pytest.mark.parametrize("wrench", [[0.5, 0.0, 0.0, math.nan], [0.5, 0.0, math.inf, 0.0], [50.1, 0.0, 0.0, 0.0],
                                    [0.0, 0.0, 0.0, -20.01]])
def test_an_unusable_estimate_brakes_at_the_acceleration_limit(wrench):
    assert not kernels.usable(np.array(wrench)[:, None], 0, constants())
    vel0 = np.zeros((6, 1))
    vel0[ROWS, 0] = [0.5, -0.01, 0.0, 0.2]
    pos, vel, acc = step(START[:, None], vel0, np.array(wrench)[:, None], [0.01])
    np.testing.assert_array_equal(vel[ROWS, 0], [0.5 - 3.0 * 0.01, 0.0, 0.0, 0.2 - 0.3 * 0.01])  # -0.01: rest
    np.testing.assert_array_equal(pos[ROWS, 0], START[ROWS] + 0.01 * vel[ROWS, 0])


def test_towards_a_wall_the_speed_is_the_stopping_speed_and_outside_is_back_on_it():
    # x 0.3 m before its wall at 1.3 m/s, pushed beyond the acceleration limit: capped at the speed that still stops
    # before the wall (1.31 m/s, below 1.3 + 0.03). y 0.1 m beyond its wall at rest: put back on it.
    pos0, vel0 = START[:, None].copy(), np.zeros((6, 1))
    pos0[0, 0], vel0[0, 0] = START[0] + 0.1, 1.3
    pos0[1, 0] = START[1] - 0.5
    pos, vel, _ = step(pos0, vel0, [[40.0], [0.0], [0.0], [0.0]], [0.01])
    distance = (START[0] + 0.4) - pos0[0, 0]
    assert vel[0, 0] == 2 * distance / (0.01 + math.sqrt(0.01 * 0.01 + 2 * distance / 3.0))
    assert vel[0, 0] == pytest.approx(3.0 * (math.sqrt(0.01 ** 2 + 0.2) - 0.01), rel=1e-13)  # distance 0.3 m
    assert vel[0, 0] < 1.3 + 3.0 * 0.01 and pos[0, 0] == pos0[0, 0] + 0.01 * vel[0, 0]
    assert pos[1, 0] == START[1] - 0.4 and vel[1, 0] == 0.0  # on the wall, not pushed further out
    assert kernels.stopping_speed(0.0, 3.0, 0.01) == 0.0 and kernels.stopping_speed(math.inf, 3.0, 0.01) == math.inf
    assert math.isnan(kernels.stopping_speed(math.nan, 3.0, 0.01))


def random_cases(rng: np.random.Generator, count: int) -> list:
    """(pos, vel (4,), wrench (4,), dt, desired (3, 4), config, start (4,)): random and at the edges (non-finite
    state and estimates, estimates at the bound, tiny and huge steps, a moving eta_d)."""
    specials = [math.nan, math.inf, -math.inf, 1e300, 0.0, -0.0, 50.0, 50.0000001]
    cases = []
    for _ in range(count):
        config = AdmittanceConfig(
            mass=tuple(np.clip(10 ** rng.uniform(-3, 4, 4), 1e-3, 1e4).tolist()),
            damping=tuple(rng.choice([0.0, 1.54, 1e4], 4).tolist()),
            stiffness=tuple(rng.choice([0.0, 2.0], 4).tolist()),
            velocity_limit=tuple(rng.uniform(1e-3, 3.0, 4).tolist()),
            acceleration_limit=tuple(rng.uniform(1e-3, 5.0, 4).tolist()),
            workspace=tuple(rng.choice([1e-3, 0.4, 2.0, 1e4], 3).tolist()))
        start = rng.normal(size=4)
        pos, vel = start + rng.normal(scale=1.0, size=4), rng.normal(scale=2.0, size=4)
        wrench = rng.normal(scale=20.0, size=4)
        for values in (pos, vel, wrench):
            if rng.uniform() < 0.1:
                values[rng.integers(4)] = specials[rng.integers(len(specials))]
        dt = float(rng.choice([0.01, 1e-9, 5e-324, 300.0, 1e300, rng.uniform(1e-3, 0.05)]))
        desired = rng.normal(size=(3, 4)) * (rng.uniform() < 0.3)
        cases.append((pos, vel, wrench, dt, desired, config, start))
    return cases


def test_the_kernel_is_the_python_float_step_bit_for_bit():
    for primed in (True, False):
        for pos, vel, wrench, dt, desired, config, start in random_cases(np.random.default_rng(1), 3000):
            eta_start, eta_d, state = np.zeros(6), np.zeros((3, 6)), np.zeros((2, 6))
            eta_start[ROWS], eta_d[:, ROWS], state[0, ROWS], state[1, ROWS] = start, desired, pos, vel
            got = step(state[0, :, None], state[1, :, None], wrench[:, None], [dt], primed, eta_d, config, eta_start)
            want = float_step(pos.tolist(), vel.tolist(), wrench.tolist(), dt, primed, desired.tolist(), config,
                              start.tolist())
            for g, w in zip(got, want):
                np.testing.assert_array_equal(g[ROWS, 0], w)
                assert np.array_equal(np.signbit(g[ROWS, 0]), np.signbit(w))


def test_a_lane_does_not_depend_on_its_batch():
    rng = np.random.default_rng(2)
    count = 64
    cases = random_cases(rng, count)
    pos, vel, wrench = (np.zeros((6, count)), np.zeros((6, count)), np.zeros((4, count)))
    for b, case in enumerate(cases):
        pos[ROWS, b], vel[ROWS, b], wrench[:, b] = case[0], case[1], case[2]
    dt = np.array([case[3] for case in cases])
    together = step(pos, vel, wrench, dt)
    for b in range(count):
        alone = step(pos[:, b:b + 1], vel[:, b:b + 1], wrench[:, b:b + 1], dt[b:b + 1])
        for a, c in zip(together, alone):
            np.testing.assert_array_equal(a[:, b], c[:, 0])
    with pytest.raises(ValueError, match="lanes"):
        step(pos, vel, wrench[:, :3], dt)


def test_building_a_filter_loads_every_kernel_for_the_types_its_updates_pass():
    """No sample of a node waits on numba: the first filter built loads (or compiles) the kernels, and its updates
    (with and without eta_d, hold, the dead band, an estimate of the wrong length) add no specialization (a new one
    would compile on the first sample)."""
    one, banded = AdmittanceFilter(CONFIG, START), AdmittanceFilter(AdmittanceConfig(dead_band=(0.5,) * 4))
    loaded = [len(k.signatures) for k in (kernels.update, kernels.usable)]
    assert min(loaded) >= 1
    desired = Reference.hold(START + 0.1)
    for k in range(3):
        one.update(0.01 * k, [1.0, 2.0, 3.0, 0.1], desired if k else None, hold=k == 2)
        one.update(0.01 * k + 0.005, [1.0, 2.0], desired)
        banded.update(0.01 * k, np.array([1.0, 0.2, -3.0, 0.1], dtype=np.float32))
        assert one.usable([1.0, 2.0, 3.0, 0.1]) and not one.usable([math.nan] * 4)
    one.update(0.05, np.ones((4, 2))[::-1, 0])
    assert [len(k.signatures) for k in (kernels.update, kernels.usable)] == loaded
