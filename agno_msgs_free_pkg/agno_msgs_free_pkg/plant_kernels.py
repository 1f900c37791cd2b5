"""The plant's RK4 (paper eq. 5), compiled (numba): one implementation for one run and for B lanes.

Arrays are lanes last, as in lanes.py: the state (13, B) [p, v, q, omega], inputs (4, B) [T, tau_body], world
wrenches (6, B) [f, torque], the rigid body (5, B) [m, g, Ixx, Iyy, Izz]; one run is B = 1. Each lane runs the
same scalar expressions in the same order as the Python forms they replaced (RigidBodyPlant.derivative and step,
bit for bit), so a lane's bits do not depend on B. Why: the RK4 is 8 derivative evaluations per step in Python
floats (~120 us per step for one run) or ~500 numpy calls on (B,) arrays.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .kernel_support import JIT, builtin_max, builtin_min


@numba.njit(**JIT)
def body_z_and_torque(qw, qx, qy, qz, mx, my, mz) -> tuple:
    """(R e3, R^T m) for the unit quaternion q (body -> world) and a world torque m: body z in world and the torque
    in body axes."""
    zx, zy, zz = 2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy)
    r00, r01 = 1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz)
    r10, r11 = 2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz)
    r20, r21 = 2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx)
    return zx, zy, zz, r00 * mx + r10 * my + r20 * mz, r01 * mx + r11 * my + r21 * mz, zx * mx + zy * my + zz * mz


@numba.njit(**JIT)
def body_torque(q: np.ndarray, m: np.ndarray) -> np.ndarray:
    """R^T m per lane: world torques m (3, B) in body axes for unit quaternions q (4, B) (body -> world)."""
    out = np.empty(m.shape)
    for b in range(m.shape[1]):
        _, _, _, out[0, b], out[1, b], out[2, b] = body_z_and_torque(q[0, b], q[1, b], q[2, b], q[3, b], m[0, b],
                                                                     m[1, b], m[2, b])
    return out


@numba.njit(**JIT)
def _derivative_lane(x: np.ndarray, u: np.ndarray, w: np.ndarray, body: np.ndarray, b: int, out: np.ndarray) -> None:
    """out (13,) = d/dt of x (13,) under u[:, b] and the world wrench w[:, b], with lane b's body."""
    m, g, ia, ib, ic = body[0, b], body[1, b], body[2, b], body[3, b], body[4, b]
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    norm = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw * norm, qx * norm, qy * norm, qz * norm
    p_, q_, r_ = x[10], x[11], x[12]
    thrust = u[0, b]
    zx, zy, zz, bx, by, bz = body_z_and_torque(qw, qx, qy, qz, w[3, b], w[4, b], w[5, b])
    out[0], out[1], out[2] = x[3], x[4], x[5]
    out[3], out[4], out[5] = (thrust * zx + w[0, b]) / m, (thrust * zy + w[1, b]) / m, (thrust * zz + w[2, b]) / m - g
    out[6], out[7] = 0.5 * (-qx * p_ - qy * q_ - qz * r_), 0.5 * (qw * p_ + qy * r_ - qz * q_)
    out[8], out[9] = 0.5 * (qw * q_ - qx * r_ + qz * p_), 0.5 * (qw * r_ + qx * q_ - qy * p_)
    out[10] = (u[1, b] + bx - (ic - ib) * q_ * r_) / ia
    out[11] = (u[2, b] + by - (ia - ic) * r_ * p_) / ib
    out[12] = (u[3, b] + bz - (ib - ia) * p_ * q_) / ic


@numba.njit(**JIT)
def derivative(x: np.ndarray, u: np.ndarray, w: np.ndarray, body: np.ndarray) -> np.ndarray:
    """d/dt of the states x (13, B) under u (4, B) and world wrenches w (6, B): (13, B)."""
    out = np.empty(x.shape)
    lane, d = np.empty(13), np.empty(13)
    for b in range(x.shape[1]):
        lane[:] = x[:, b]
        _derivative_lane(lane, u, w, body, b, d)
        out[:, b] = d
    return out


@numba.njit(**JIT)
def rk4(x: np.ndarray, u: np.ndarray, wrenches: np.ndarray, body: np.ndarray, h: float) -> np.ndarray:
    """Classical RK4 of x (13, B) over len(wrenches) // 2 substeps of h s with u (4, B) held; wrenches
    (2 n + 1, 6, B): the world wrench at t, t + h/2, t + h, t + 3h/2, ... Returns the state (13, B), its quaternion
    normalized."""
    half, sixth = h / 2, h / 6
    out = np.empty(x.shape)
    a, y, k1, k2, k3, k4 = np.empty(13), np.empty(13), np.empty(13), np.empty(13), np.empty(13), np.empty(13)
    for b in range(x.shape[1]):
        a[:] = x[:, b]
        for s in range(len(wrenches) // 2):
            w0, wh, wn = wrenches[2 * s], wrenches[2 * s + 1], wrenches[2 * s + 2]
            _derivative_lane(a, u, w0, body, b, k1)
            for i in range(13):
                y[i] = a[i] + half * k1[i]
            _derivative_lane(y, u, wh, body, b, k2)
            for i in range(13):
                y[i] = a[i] + half * k2[i]
            _derivative_lane(y, u, wh, body, b, k3)
            for i in range(13):
                y[i] = a[i] + h * k3[i]
            _derivative_lane(y, u, wn, body, b, k4)
            for i in range(13):
                a[i] = a[i] + sixth * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])
        norm = math.sqrt(a[6] * a[6] + a[7] * a[7] + a[8] * a[8] + a[9] * a[9])
        for i in range(6, 10):
            a[i] = a[i] / norm
        out[:, b] = a
    return out


@numba.njit(**JIT)
def rotor_acting(target: np.ndarray, matrix: np.ndarray, scale: np.ndarray, lag: np.ndarray, tau: np.ndarray,
                 lagged: np.ndarray, primed: bool, dt: float, out: np.ndarray) -> None:
    """plant.ImperfectRotors.acting per lane: out (4, B) = [T, tau_x, tau_y] of the thrust-scaled and [tau_z] of the
    unscaled mean rotor thrusts over dt (s), rows of matrix (4, n) @ thrusts (summed in column order). The thrusts
    follow the clipped commands target (n, B) through a first-order lag of tau (B,) s where lag (B,) (exact response
    to a command held over dt, averaged over it; lagged (n, B): the thrusts at the last step's end, advanced in
    place); unprimed (the first step), or without lag, they are the commands."""
    n = len(target)
    mean = np.empty(n)
    for b in range(target.shape[1]):
        if lag[b] and primed:
            decay = math.exp(-dt / tau[b])
            factor = tau[b] / dt * -math.expm1(-dt / tau[b])
            for i in range(n):
                mean[i] = target[i, b] + (lagged[i, b] - target[i, b]) * factor
                lagged[i, b] = target[i, b] + (lagged[i, b] - target[i, b]) * decay
        else:
            for i in range(n):
                mean[i] = lagged[i, b] = target[i, b]
        for row in range(4):
            total = 0.0
            for i in range(n):
                total += matrix[row, i] * (scale[i, b] * mean[i] if row < 3 else mean[i])
            out[row, b] = total


@numba.njit(**JIT)
def measure_lane(x: np.ndarray, b: int, eta: np.ndarray, eta_dot: np.ndarray) -> None:
    """eta (6,) and eta_dot (6,) of lane b of the states x (13, B): position and ZXY Euler angles, world velocity
    and Euler rates (model.euler_from_quaternion and body_rates_to_euler_rates, the same float operations)."""
    w, qx, qy, qz = x[6, b], x[7, b], x[8, b], x[9, b]
    r21 = 2 * (qy * qz + w * qx)
    phi = math.asin(builtin_max(-1.0, builtin_min(1.0, r21)))
    theta = math.atan2(-2 * (qx * qz - w * qy), 1 - 2 * (qx * qx + qy * qy))
    psi = math.atan2(-2 * (qx * qy - w * qz), 1 - 2 * (qx * qx + qz * qz))
    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    w1, w2, w3 = x[10, b], x[11, b], x[12, b]
    psi_dot = (ct * w3 - st * w1) / cf
    for i in range(3):
        eta[i], eta_dot[i] = x[i, b], x[3 + i, b]
    eta[3], eta[4], eta[5] = phi, theta, psi
    eta_dot[3], eta_dot[4], eta_dot[5] = ct * w1 + st * w3, w2 - sf * psi_dot, psi_dot


@numba.njit(**JIT)
def com_at(start: np.ndarray, end: np.ndarray, t0: float, ramp: float, t: float, out: np.ndarray) -> None:
    """out (3,) = plant.ShiftingCom's offset at time t (s): start (3,) until t0, linear to end (3,) over ramp s (0: a
    jump), then end."""
    if t <= t0:
        out[:] = start
    elif t >= t0 + ramp:
        out[:] = end
    else:
        a = (t - t0) / ramp
        for i in range(3):
            out[i] = start[i] + a * (end[i] - start[i])


def warm_up() -> None:
    """Load (or, the first time, compile) the kernels a plant's step and true_wrench call, for the argument types
    plant.py passes, on one dummy lane (derivative, for the component view, loads when first called)."""
    x, body = np.zeros((13, 1)), np.ones((5, 1))
    x[6] = 1.0
    rk4(x, np.zeros((4, 1)), np.zeros((5, 6, 1)), body, 0.005)
    body_torque(x[6:10].copy(), np.zeros((3, 1)))
    measure_lane(x, 0, np.empty(6), np.empty(6))
    com_at(np.zeros(3), np.ones(3), 0.5, 1.0, 1.0, np.empty(3))
    rotor_acting(np.zeros((8, 1)), np.ones((4, 8)), np.ones((8, 1)), np.ones(1, dtype=np.bool_), np.ones(1),
                 np.zeros((8, 1)), True, 0.01, np.empty((4, 1)))
