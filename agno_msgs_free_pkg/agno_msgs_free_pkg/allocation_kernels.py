"""The prioritized allocation within the rotor limits (allocation.py), compiled (numba): one implementation for one
run and for B lanes.

Arrays are lanes last, as in lanes.py: demands (4, B) [T, tau], commands (m, B); one run is B = 1. Each lane runs
the scalar expressions of the Python forms they replaced (ControlAllocator.allocate_within and feasible_scale in
Python floats: the same operations in the same order, builtin min/max), bit for bit, so a lane's bits do not depend
on B. Why: three feasible-scale passes over 8 rotors and an 8x4 product cost ~15 us per call for one run in Python
floats, and ~1 us per lane in numpy calls on (B,) arrays (now ~2.5 us and ~0.08 us).

:func:`carrier_produced` is the carrier's actuators (CarrierActuators.produced): the rotor forces of the commands,
clipped, and the total they produce. Its sums run in column order (numpy's matrix products, BLAS, summed in another
order, which is why one run and the lanes both call this kernel).
"""

from __future__ import annotations

import numba
import numpy as np

from .kernel_support import JIT


@numba.njit(**JIT)
def feasible_scale(base: np.ndarray, direction: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Largest s in [0, 1] with lower <= base + s direction <= upper elementwise (base assumed feasible), all (n,)."""
    scale = 1.0
    for i in range(len(base)):
        x, d = base[i], direction[i]
        reach = x + d
        up, down = d > 0 and reach > upper[i], d < 0 and reach < lower[i]
        if up or down:
            limit = ((upper[i] if up else lower[i]) - x) / d
            if limit < scale:  # builtin min(scale, limit): a NaN limit leaves the scale
                scale = limit
    return 0.0 if 0.0 > scale else scale


@numba.njit(**JIT)
def allocate_within(demand: np.ndarray, per_rotor: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                    matrix: np.ndarray, out: np.ndarray) -> None:
    """out (m, B) = matrix (m, 4) times each lane's demand (4, B) shrunk so that the n rotor forces per_rotor (n, 4)
    @ demand stay within [lower, upper] (n,): thrust first (from zero thrust, so its floor is min(0, lower)), then
    roll/pitch torque, then yaw torque, each scaled by its largest feasible factor on what the earlier ones left.
    The caller allocates out: boxing a returned array costs ~0.6 us, a third of a call."""
    n, lanes = len(per_rotor), demand.shape[1]
    floor, zero = np.minimum(lower, 0.0), np.zeros(n)
    thrust, tilt, yaw, base = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for b in range(lanes):
        w0, w1, w2, w3 = demand[0, b], demand[1, b], demand[2, b], demand[3, b]
        for i in range(n):
            thrust[i] = per_rotor[i, 0] * w0
            tilt[i] = per_rotor[i, 1] * w1 + per_rotor[i, 2] * w2
            yaw[i] = per_rotor[i, 3] * w3
        s_thrust = feasible_scale(zero, thrust, floor, upper)
        for i in range(n):
            base[i] = s_thrust * thrust[i]
        s_tilt = feasible_scale(base, tilt, lower, upper)
        for i in range(n):
            base[i] = base[i] + s_tilt * tilt[i]
        s_yaw = feasible_scale(base, yaw, lower, upper)
        v0, v1, v2, v3 = w0 * s_thrust, w1 * s_tilt, w2 * s_tilt, w3 * s_yaw
        for j in range(len(matrix)):
            out[j, b] = matrix[j, 0] * v0 + matrix[j, 1] * v1 + matrix[j, 2] * v2 + matrix[j, 3] * v3


@numba.njit(**JIT)
def _product_row(matrix: np.ndarray, i: int, v: np.ndarray) -> float:
    """(matrix @ v)[i], summed in column order."""
    total = 0.0
    for j in range(len(v)):
        total += matrix[i, j] * v[j]
    return total


@numba.njit(**JIT)
def _carrier_forces_lane(u_q: np.ndarray, b: int, to_rotors: np.ndarray, top: float, command: np.ndarray,
                         forces: np.ndarray) -> None:
    """forces (8,) = to_rotors @ u_q[:, b] clipped to [0, top] per rotor (N; a NaN stays NaN, as np.maximum and
    np.minimum keep it); command (8,) is scratch."""
    command[:] = u_q[:, b]
    for i in range(len(to_rotors)):
        f = _product_row(to_rotors, i, command)
        if f < 0.0:
            f = 0.0
        if f > top:
            f = top
        forces[i] = f


@numba.njit(**JIT)
def carrier_forces(u_q: np.ndarray, to_rotors: np.ndarray, top: float, out: np.ndarray) -> None:
    """out (8, B): the rotor forces of the per-UAV commands u_q (8, B), each clipped to [0, top] (N)."""
    command, forces = np.empty(u_q.shape[0]), np.empty(len(to_rotors))
    for b in range(u_q.shape[1]):
        _carrier_forces_lane(u_q, b, to_rotors, top, command, forces)
        out[:, b] = forces


@numba.njit(**JIT)
def carrier_produced(u_q: np.ndarray, to_rotors: np.ndarray, from_rotors: np.ndarray, gamma: np.ndarray, top: float,
                     out: np.ndarray) -> None:
    """out (4, B) = gamma @ (from_rotors @ F) per lane: the total [T, tau] the per-UAV commands u_q (8, B) produce,
    F their rotor forces (:func:`carrier_forces`)."""
    command, forces, per_uav = np.empty(u_q.shape[0]), np.empty(len(to_rotors)), np.empty(len(from_rotors))
    for b in range(u_q.shape[1]):
        _carrier_forces_lane(u_q, b, to_rotors, top, command, forces)
        for i in range(len(from_rotors)):
            per_uav[i] = _product_row(from_rotors, i, forces)
        for i in range(len(gamma)):
            out[i, b] = _product_row(gamma, i, per_uav)


def warm_up() -> None:
    """Load (or, the first time, compile) :func:`allocate_within` and :func:`feasible_scale` (which allocation's
    feasible_scale calls from Python) for the argument types allocation.py passes, on one dummy lane."""
    ones = np.ones(8)
    allocate_within(np.zeros((4, 1)), np.ones((8, 4)), np.zeros(8), ones, np.ones((8, 4)), np.empty((8, 1)))
    feasible_scale(np.zeros(8), ones, np.zeros(8), ones)
    carrier_produced(np.zeros((8, 1)), np.eye(8), np.eye(8), np.ones((4, 8)), 1.0, np.empty((4, 1)))
    carrier_forces(np.zeros((8, 1)), np.eye(8), 1.0, np.empty((8, 1)))
