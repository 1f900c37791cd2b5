"""The admittance filter's step (paper eq. 40 and its limits, admittance.py), compiled (numba): one implementation for
one run and for B lanes.

Arrays are lanes last, as in lanes.py: the reference state eta_r, eta_r_dot, eta_r_ddot is (6, B) in eta coordinates
(x, y, z, phi, theta, psi; phi and theta stay 0), the estimate [f_x, f_y, f_z, m_z] (4, B), the time steps (B,); one
run is B = 1. eta_d is one (3, 6) array [eta_d, eta_d_dot, eta_d_ddot] for every lane, and the filter's constants one
(8, 4) array on the channels (x, y, z, psi), its rows named below. Each lane runs the scalar expressions of the Python
float forms they replaced, in the same order (min and max by builtin min's and max's rule), so a lane's bits are that
one run's and do not depend on B. Why compiled: the Python forms took ~15 us per sample in floats and ~0.78 us per
lane-step on (B,) arrays (B = 500), mostly call overhead; with this kernel an update takes ~6 us per sample, its array
handling included, and ~0.1 us per lane-step.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .kernel_support import JIT, builtin_max, builtin_min

# Rows of the constants (x, y, z, psi each): admittance._Constants builds them in this order. WORKSPACE's psi entry is
# unused (no wall in yaw); START is the pose the workspace box is centred on.
MASS, DAMPING, STIFFNESS, VELOCITY_LIMIT, ACCELERATION_LIMIT, WRENCH_BOUND, WORKSPACE, START = range(8)


@numba.njit(**JIT)
def stopping_speed(distance: float, a_max: float, dt: float) -> float:
    """Largest speed (m/s) towards a wall ``distance`` m away that a step of dt s may command and still stop before
    the wall braking at a_max (m/s^2): the root of dt v + v^2 / (2 a_max) = distance (this step moves dt v; braking
    afterwards takes at most v^2 / (2 a_max)). 0 on or beyond the wall, inf at none (nan stays nan)."""
    if distance > 0 and distance < math.inf:
        return 2 * distance / (dt + math.sqrt(dt * dt + 2 * distance / a_max))  # cancellation-free form
    return 0.0 if distance <= 0 else distance


@numba.njit(**JIT)
def usable(wrench: np.ndarray, lane: int, constants: np.ndarray) -> bool:
    """Whether the estimate of ``lane`` in wrench (4, B) may move the reference: each value within wrench_bound, which
    fails for nan and inf (the bounds are finite)."""
    for i in range(4):
        if not abs(wrench[i, lane]) <= constants[WRENCH_BOUND, i]:
            return False
    return True


@numba.njit(**JIT)
def update(pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, wrench: np.ndarray, dt: np.ndarray, primed: bool,
           desired: np.ndarray, constants: np.ndarray) -> None:
    """One admittance step per lane, in place (admittance.py's docstring): the reference state pos, vel, acc (6, B)
    after dt (B,) s under the estimate wrench (4, B); an unusable estimate holds its lane (brakes to rest). Not
    primed (the first update): the acceleration only, nothing moves. desired: eta_d (3, 6)."""
    count = dt.shape[0]
    if pos.shape[1] != count or vel.shape[1] != count or acc.shape[1] != count or wrench.shape[1] != count:
        raise ValueError("admittance_kernels.update: every lane array needs the same number of lanes")
    for b in range(count):
        d = dt[b]
        holding = not usable(wrench, b, constants)
        for i in range(4):
            e = i if i < 3 else 5  # the channel's row in eta
            m, damping, k = constants[MASS, i], constants[DAMPING, i], constants[STIFFNESS, i]
            v_max, a_max = constants[VELOCITY_LIMIT, i], constants[ACCELERATION_LIMIT, i]
            start, box = constants[START, i], constants[WORKSPACE, i]
            d_pos, d_vel, d_acc = desired[0, e], desired[1, e], desired[2, e]
            p = pos[e, b]
            err_v = vel[e, b] - d_vel
            if holding:  # brake at the acceleration limit, landing exactly on rest
                a = 0.0
                target = err_v - math.copysign(builtin_min(a_max * d, abs(err_v)), err_v)
            else:
                a = builtin_min(builtin_max((wrench[i, b] - damping * err_v - k * (p - d_pos)) / m, -a_max), a_max)
                target = err_v + d * a
            if primed:
                lo, hi = -v_max, v_max
                if i < 3:  # towards each wall no faster than the speed that still stops before it
                    hi = builtin_min(hi, stopping_speed(start + box - p, a_max, d) - d_vel)
                    lo = builtin_max(lo, -stopping_speed(p - start + box, a_max, d) - d_vel)
                # Semi-implicit Euler: velocity first (the acceleration limit has the last word), then position.
                limited = builtin_min(builtin_max(target, lo), hi)
                new_err_v = builtin_min(builtin_max(limited, err_v - a_max * d), err_v + a_max * d)
                a = (new_err_v - err_v) / d
                vel[e, b] = d_vel + new_err_v
                p = p + d * vel[e, b]
                if i < 3 and abs(p - start) > box:  # back on the wall
                    p = start + math.copysign(box, p - start)
                pos[e, b] = p
            acc[e, b] = d_acc + a


def warm_up() -> None:
    """Load (or, the first time, compile) the kernels a filter calls (update, usable; stopping_speed and usable load
    with update, which calls them), for the argument types admittance.py passes, on one dummy lane."""
    state, wrench, constants = np.zeros((6, 1)), np.zeros((4, 1)), np.ones((8, 4))
    update(state, state.copy(), state.copy(), wrench, np.full(1, 0.01), True, np.zeros((3, 6)), constants)
    usable(wrench, 0, constants)
