"""The AGNO family's update (estimators/agno.py's docstring), compiled (numba): one implementation for one observer
and for B lanes.

Arrays are lanes last, as in lanes.py: the observer state x (31, B), the sample z = [eta, eta_dot, u, dt] (17, B), the
output (6, B); one observer is B = 1. The settings are one float array (:func:`constants`). Each lane runs the scalar
expressions of the Python forms these replaced, in their order (J has J12 = 0, Theta^T is solved in closed form), so a
lane's bits do not depend on B. Why compiled: the Python floats took ~15 us per sample (now ~6 us, mostly the input
checks), the numpy forms on (B,) arrays ~200 calls: ~21 us per lane-step at B = 8 and ~0.57 at B = 500 (now ~2.4, 0.35).

State rows (per lane): the generalized estimate T^ (6), its low-passed output (6), the integral z of the damped form
(6; zeros without damping), eta_dot and J = (J11, J13, J22, J23, J33) of the last sample (6, 5), its gain kappa (0 in
the bandwidth form) and tau_c = |M|_2 / kappa (eq. 34; inf in the bandwidth form).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..kernel_support import JIT

# Rows of the state (see the module docstring).
ESTIMATE, FILTERED, INTEGRAL, RATES, INERTIA, KAPPA, TAU_C = 0, 6, 12, 18, 24, 29, 30
STATE_ROWS = 31

# Entries of the constants (see :func:`constants`); the switches of the forms are 1.0 (on) or 0.0.
MASS, G, IXX, IYY, IZZ, K0, K1, K2, BANDWIDTH, FILTER, DAMPING = 0, 1, 2, 3, 4, 5, 6, 7, 8, 14, 20
MOMENTUM, DAMPED, LOW_PASS, COMPENSATED, SEMI_IMPLICIT, SQUARE = 21, 22, 23, 24, 25, 26
TWO = 2.0  # the exponent of the squares in _max_eigenvalue, given at run time (see there)


def constants(params, config) -> np.ndarray:
    """The kernels' settings of a rigid body (mass, g, inertia) and an AgnoConfig as one float array: [m, g, Ixx, Iyy,
    Izz, k0, k1, k2, w (6), w_f (6), zeta], then the switches bandwidth given, damping given, output filter given,
    kappa-rate compensation, semi-implicit, and TWO."""
    values = np.zeros(SQUARE + 1)
    values[:IZZ + 1] = (params.mass, params.g, *params.inertia)
    values[K0:K2 + 1] = config.k0, config.k1, config.k2
    if config.bandwidth is not None:
        values[BANDWIDTH:BANDWIDTH + 6], values[MOMENTUM] = config.bandwidth, 1.0
    if config.output_filter is not None:
        values[FILTER:FILTER + 6], values[LOW_PASS] = config.output_filter, 1.0
    if config.damping is not None:
        values[DAMPING], values[DAMPED] = config.damping, 1.0
    values[COMPENSATED], values[SEMI_IMPLICIT] = float(config.kappa_rate_compensation), float(config.semi_implicit)
    values[SQUARE] = TWO
    return values


@numba.njit(**JIT)
def _max_eigenvalue(j11: float, j13: float, j22: float, j23: float, j33: float, two: float) -> float:
    """Largest eigenvalue of the symmetric J (closed form for 3x3 symmetric matrices). The squares are x ** two with
    two = 2.0 given at run time: CPython's x ** 2 is libm's pow, which differs from x * x in the last bit about once
    in a thousand, and LLVM would turn a pow by a constant 2 into x * x."""
    q = (j11 + j22 + j33) / 3
    p1 = j13 * j13 + j23 * j23
    p2 = (j11 - q) ** two + (j22 - q) ** two + (j33 - q) ** two + 2 * p1
    isotropic = 1.0 if p2 <= 1e-30 else 0.0  # J = q 1, where the closed form would divide by p = 0
    p = math.sqrt(p2 / 6) + isotropic  # p = 1 there instead, so the unused closed form stays finite
    b11, b22, b33 = (j11 - q) / p, (j22 - q) / p, (j33 - q) / p
    b13, b23 = j13 / p, j23 / p
    det = b11 * (b22 * b33 - b23 * b23) - b13 * (b13 * b22)
    r = det / 2
    r = -1.0 if r < -1.0 else (1.0 if r > 1.0 else r)  # NaN stays NaN
    # x (not isotropic) selects exactly (x 1, or x 0 of a finite value).
    return q + 2 * p * math.cos(math.acos(r) / 3) * (1.0 if p2 > 1e-30 else 0.0)


@numba.njit(**JIT)
def max_eigenvalues(j: np.ndarray, two: float) -> np.ndarray:
    """:func:`_max_eigenvalue` per lane of j (5, B) = (J11, J13, J22, J23, J33); two: TWO."""
    out = np.empty(j.shape[1])
    for lane in range(j.shape[1]):
        out[lane] = _max_eigenvalue(j[0, lane], j[1, lane], j[2, lane], j[3, lane], j[4, lane], two)
    return out


@numba.njit(**JIT)
def _solve_inertia(j11: float, j13: float, j22: float, j23: float, j33: float, v1: float, v2: float,
                   v3: float) -> tuple:
    """x with [[j11, 0, j13], [0, j22, j23], [j13, j23, j33]] x = v (block elimination of the zero)."""
    x3 = (v3 - j13 * v1 / j11 - j23 * v2 / j22) / (j33 - j13 * j13 / j11 - j23 * j23 / j22)
    return (v1 - j13 * x3) / j11, (v2 - j23 * x3) / j22, x3


@numba.njit(**JIT)
def _apply_gain(momentum: bool, m: float, kappa: float, j: tuple, v: tuple) -> tuple:
    """kappa v (paper) or the momentum M(eta) v (bandwidth, whose gains act in :func:`_observer_step`); v: 6 values,
    j = (J11, J13, J22, J23, J33)."""
    if not momentum:
        return kappa * v[0], kappa * v[1], kappa * v[2], kappa * v[3], kappa * v[4], kappa * v[5]
    j11, j13, j22, j23, j33 = j
    return (m * v[0], m * v[1], m * v[2], j11 * v[3] + j13 * v[5], j22 * v[4] + j23 * v[5],
            j13 * v[3] + j23 * v[4] + j33 * v[5])


@numba.njit(**JIT)
def _observer_step(c: np.ndarray, dt: float, kappa: float, j: tuple, step: tuple, n: tuple, x: np.ndarray,
                   lane: int) -> None:
    """T^_{k-1} -> T^_k (and z, damped bandwidth form) in place in the lane of x, from step = K_{k-1} (eta_dot_k -
    eta_dot_{k-1}) (paper) or M_{k-1} (...) (bandwidth) and n_k."""
    semi_implicit = c[SEMI_IMPLICIT] != 0.0
    if c[MOMENTUM] != 0.0:
        damped, zeta = c[DAMPED] != 0.0, c[DAMPING]
        for i in range(6):
            w, e, z = c[BANDWIDTH + i], x[ESTIMATE + i, lane], x[INTEGRAL + i, lane]
            # r = M_{k-1} (eta_dot_k - eta_dot_{k-1}) + dt n_k ~ dt T_ex, with no acceleration measured.
            r = step[i] + dt * n[i]
            g = 2 * zeta * w + dt * w * w if damped else w
            if semi_implicit:
                estimate = (e + g * r + dt * z) / (1.0 + dt * g)
                base = estimate
            else:
                estimate = e + g * (r - dt * e) + dt * z
                base = e
            x[ESTIMATE + i, lane] = estimate
            if damped:
                x[INTEGRAL + i, lane] = z + w * w * (r - dt * base)
        return
    m = c[MASS]
    j11, j13, j22, j23, j33 = j
    e = (x[ESTIMATE, lane], x[ESTIMATE + 1, lane], x[ESTIMATE + 2, lane], x[ESTIMATE + 3, lane],
         x[ESTIMATE + 4, lane], x[ESTIMATE + 5, lane])
    rhs = (e[0] + step[0], e[1] + step[1], e[2] + step[2], e[3] + step[3], e[4] + step[4], e[5] + step[5])
    if semi_implicit:
        # (M + dt kappa 1) T^ = M rhs + dt kappa n, block by block.
        s = dt * kappa
        for i in range(3):
            x[ESTIMATE + i, lane] = (m * rhs[i] + s * n[i]) / (m + s)
        r4, r5, r6 = rhs[3], rhs[4], rhs[5]
        rot = _solve_inertia(j11 + s, j13, j22 + s, j23, j33 + s, j11 * r4 + j13 * r6 + s * n[3],
                             j22 * r5 + j23 * r6 + s * n[4], j13 * r4 + j23 * r5 + j33 * r6 + s * n[5])
        for i in range(3):
            x[ESTIMATE + 3 + i, lane] = rot[i]
        return
    for i in range(3):
        x[ESTIMATE + i, lane] = rhs[i] + dt * kappa / m * (n[i] - e[i])
    rot = _solve_inertia(j11, j13, j22, j23, j33, n[3] - e[3], n[4] - e[4], n[5] - e[5])
    for i in range(3):
        x[ESTIMATE + 3 + i, lane] = rhs[3 + i] + dt * kappa * rot[i]


@numba.njit(**JIT)
def _observe(x: np.ndarray, z: np.ndarray, c: np.ndarray, first: bool, lane: int, out: np.ndarray) -> None:
    """One lane of :func:`update`."""
    m, a, b, cz = c[MASS], c[IXX], c[IYY], c[IZZ]
    phi, theta, psi = z[3, lane], z[4, lane], z[5, lane]
    rates = (z[6, lane], z[7, lane], z[8, lane], z[9, lane], z[10, lane], z[11, lane])
    r1, r2, r3, dphi, dtheta, dpsi = rates
    thrust, tau1, tau2, tau3, dt = z[12, lane], z[13, lane], z[14, lane], z[15, lane], z[16, lane]
    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    # J = Theta^T I Theta (eq. 17 with the corrected Theta); J12 = 0.
    j = (a * ct * ct + cz * st * st, (cz - a) * cf * st * ct, b, b * sf,
         a * cf * cf * st * st + b * sf * sf + cz * cf * cf * ct * ct)
    momentum = c[MOMENTUM] != 0.0
    if momentum:
        kappa, tau_c = 0.0, math.inf
    else:
        largest = _max_eigenvalue(j[0], j[1], j[2], j[3], j[4], c[SQUARE])
        inertia_norm = m if m >= largest else largest  # |M|_2 = max(m, lambda_max(J)); NaN stays NaN
        speed = math.sqrt(r1 * r1 + r2 * r2 + r3 * r3 + dphi * dphi + dtheta * dtheta + dpsi * dpsi)
        kappa = c[K0] + c[K1] * speed + c[K2] * inertia_norm
        tau_c = inertia_norm / kappa
    if not first:
        sp, cp = math.sin(psi), math.cos(psi)
        # omega = Theta xi_dot; Thetadot xi_dot; h = I Thetadot xi_dot + omega x I omega - tau (body).
        w1, w2, w3 = ct * dphi - cf * st * dpsi, dtheta + sf * dpsi, st * dphi + cf * ct * dpsi
        d1 = -st * dtheta * dphi + (sf * st * dphi - cf * ct * dtheta) * dpsi
        d2 = cf * dphi * dpsi
        d3 = ct * dtheta * dphi - (sf * ct * dphi + cf * st * dtheta) * dpsi
        h1 = a * d1 + (cz - b) * w2 * w3 - tau1
        h2 = b * d2 + (a - cz) * w3 * w1 - tau2
        h3 = cz * d3 + (b - a) * w1 * w2 - tau3
        # n = C eta_dot + G + A u (erratum 5/6): translational -R e3 T + m g e3, rotational Theta^T h.
        n = (-thrust * (cp * st + sp * sf * ct), -thrust * (sp * st - cp * sf * ct), m * c[G] - thrust * cf * ct,
             ct * h1 + st * h3, h2, -cf * st * h1 + sf * h2 + cf * ct * h3)
        kappa_prev = x[KAPPA, lane]
        j_prev = (x[INERTIA, lane], x[INERTIA + 1, lane], x[INERTIA + 2, lane], x[INERTIA + 3, lane],
                  x[INERTIA + 4, lane])
        before = (x[RATES, lane], x[RATES + 1, lane], x[RATES + 2, lane], x[RATES + 3, lane], x[RATES + 4, lane],
                  x[RATES + 5, lane])
        if c[COMPENSATED] != 0.0:
            # One gain, kappa_{k-1}, in both terms: a constant wrench is then a fixed point exactly.
            step = _apply_gain(momentum, m, kappa_prev, j_prev, (r1 - before[0], r2 - before[1], r3 - before[2],
                                                                 dphi - before[3], dtheta - before[4],
                                                                 dpsi - before[5]))
            step_kappa = kappa_prev
        else:
            now = _apply_gain(momentum, m, kappa, j, rates)
            then = _apply_gain(momentum, m, kappa_prev, j_prev, before)
            step = (now[0] - then[0], now[1] - then[1], now[2] - then[2], now[3] - then[3], now[4] - then[4],
                    now[5] - then[5])
            step_kappa = kappa
        _observer_step(c, dt, step_kappa, j, step, n, x, lane)
        for i in range(6):
            estimate = x[ESTIMATE + i, lane]
            if c[LOW_PASS] != 0.0:
                w, f = c[FILTER + i], x[FILTERED + i, lane]
                x[FILTERED + i, lane] = f + (-math.expm1(-w * dt) if w > 0 else 1.0) * (estimate - f)
            else:
                x[FILTERED + i, lane] = estimate
    for i in range(6):
        x[RATES + i, lane] = rates[i]
    for i in range(5):
        x[INERTIA + i, lane] = j[i]
    x[KAPPA, lane], x[TAU_C, lane] = kappa, tau_c
    g1, g2, g3 = x[FILTERED + 3, lane], x[FILTERED + 4, lane], x[FILTERED + 5, lane]
    # M_body = Theta^-T M_gen (erratum 7); det Theta = cos(phi).
    g3p = g3 - sf * g2
    out[0, lane], out[1, lane], out[2, lane] = x[FILTERED, lane], x[FILTERED + 1, lane], x[FILTERED + 2, lane]
    out[3, lane], out[4, lane], out[5, lane] = ct * g1 - st * g3p / cf, g2, st * g1 + ct * g3p / cf


@numba.njit(**JIT)
def update(x: np.ndarray, z: np.ndarray, c: np.ndarray, first: bool) -> np.ndarray:
    """One AGNO update per lane: advances the state x (31, B) in place by the sample z = [eta, eta_dot, u, dt]
    (17, B; dt (s) since the last sample) and returns the output [f_ex world (N), M_body (N m)] (6, B); c:
    :func:`constants`. ``first``: the first sample after a reset only primes the gain and the last sample (x zeros,
    T^ stays 0)."""
    out = np.empty((6, x.shape[1]))
    for lane in range(x.shape[1]):
        _observe(x, z, c, first, lane, out)
    return out


def warm_up(c: np.ndarray) -> None:
    """Load (or, the first time, compile) :func:`update`, the kernel an observer calls, for the argument types agno.py
    passes, on one dummy lane (max_eigenvalues, for tests, loads when first called)."""
    update(np.zeros((STATE_ROWS, 1)), np.zeros((17, 1)), c, True)
