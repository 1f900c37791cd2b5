"""The EKF's covariance algebra, compiled (numba): one implementation for one filter and for B lanes.

Every function takes stacks, lane first: F and P are (B, 18, 18), dt (B,), the innovation (B, 12); one filter is
B = 1. Each lane is computed by the same loops whatever B is, so a lane's bits do not depend on its batch.

Why compiled: in numpy the 18x18 products and the 12x12 solve of one step are ~15 numpy calls: ~90 us per
sample for one filter, mostly call overhead (an update took 164 us, now 88 us), and 13-20 us per lane on
(B, 18, 18) stacks (small batched products, a batched inverse). These loops take ~12 us per sample and ~9 us
per lane-step.

Loops are in dot form (one scalar accumulator per output entry, the sum in index order): LLVM keeps the
accumulator in a register and needs no reassociation (no fastmath: NaN and inf propagate as in numpy).
``cache=True`` writes the machine code beside this file (__pycache__), so only the first process compiles (~3 s).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..kernel_support import JIT


@numba.njit(**JIT)
def _theta_inv(ct: float, st: float, cf: float, tf: float, v1: float, v2: float, v3: float) -> tuple:
    """Theta^-1 v (det Theta = cos phi; tf = tan phi)."""
    return ct * v1 + st * v3, v2 + tf * (st * v1 - ct * v3), (ct * v3 - st * v1) / cf


@numba.njit(**JIT)
def theta_inv_t(ct: float, st: float, cf: float, tf: float, v1: float, v2: float, v3: float) -> tuple:
    """Theta^-T v: the body torque of a generalized torque v."""
    return ct * v1 + st * (tf * v2 - v3 / cf), v2, st * v1 + ct * (v3 / cf - tf * v2)


@numba.njit(**JIT)
def _gyro(ka, kb, kc, w1, w2, w3, v1, v2, v3) -> tuple:
    """I^-1 d(omega x I omega)/d(omega) v (ka = (c - b) / a, ...)."""
    return ka * (w2 * v3 + w3 * v2), kb * (w3 * v1 + w1 * v3), kc * (w1 * v2 + w2 * v1)


@numba.njit(**JIT)
def _column(ct, st, cf, tf, u1, u2, u3) -> tuple:
    """-Theta^-1 u."""
    s13 = st * u1 - ct * u3
    return -ct * u1 - st * u3, -u2 - tf * s13, s13 / cf


@numba.njit(**JIT)
def _acceleration_lane(x: np.ndarray, u: np.ndarray, lane: int, body: np.ndarray, acc: np.ndarray,
                       values: np.ndarray) -> None:
    """eta_dd (acc, 6) and the 33 state-dependent entries of d(eta_dd)/dx (values, in ekf.py's _JAC_ROWS/_JAC_COLS
    order) at lane ``lane`` of x (18, B) and u (4, B); body = [mass, g, Ixx, Iyy, Izz]. ekf.py's model docstring."""
    m, g, a, b, c = body[0], body[1], body[2], body[3], body[4]
    phi, theta, psi = x[3, lane], x[4, lane], x[5, lane]
    r1, r2, r3 = x[9, lane], x[10, lane], x[11, lane]
    f1, f2, f3, n1, n2, n3 = x[12, lane], x[13, lane], x[14, lane], x[15, lane], x[16, lane], x[17, lane]
    thrust, tau1, tau2, tau3 = u[0, lane], u[1, lane], u[2, lane], u[3, lane]
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    tf = sf / cf

    # v_dot = (f_ex + T R e3) / m - g e3 and its partials d(R e3)/d(phi, theta, psi) T / m.
    k = thrust / m
    acc[0] = (f1 + thrust * (cp * st + sp * sf * ct)) / m
    acc[1] = (f2 + thrust * (sp * st - cp * sf * ct)) / m
    acc[2] = (f3 + thrust * (cf * ct)) / m - g
    values[0], values[1], values[2] = k * (sp * cf * ct), k * (cp * ct - sp * sf * st), k * (cp * sf * ct - sp * st)
    values[3], values[4], values[5] = k * (-cp * cf * ct), k * (sp * ct + cp * sf * st), k * (cp * st + sp * sf * ct)
    values[6], values[7], values[8] = k * (-sf * ct), k * (-cf * st), 0.0

    # Body rates omega = Theta xi_dot and Thetadot xi_dot (rad/s, rad/s^2).
    sfst, sfct, cfst, cfct = sf * st, sf * ct, cf * st, cf * ct
    w1, w2, w3 = ct * r1 - cfst * r3, r2 + sf * r3, st * r1 + cfct * r3
    d1 = -st * r1 * r2 + (sfst * r1 - cfct * r2) * r3
    d2 = cf * r1 * r3
    d3 = ct * r1 * r2 - (sfct * r1 + cfst * r2) * r3
    # Euler: I (Theta xi_dd + Thetadot xi_dot) + omega x I omega = tau + m_body, m_body = Theta^-T w[3:].
    b1, b2, b3 = a * d1 + (c - b) * w2 * w3, b * d2 + (a - c) * w3 * w1, c * d3 + (b - a) * w1 * w2
    g1, g2, g3 = theta_inv_t(ct, st, cf, tf, n1, n2, n3)
    q1, q2, q3 = _theta_inv(ct, st, cf, tf, (g1 - b1 + tau1) / a, (g2 - b2 + tau2) / b, (g3 - b3 + tau3) / c)
    acc[3], acc[4], acc[5] = q1, q2, q3

    # Partials: J d(xi_dd) = -Theta^T u_body, so d(xi_dd) = -Theta^-1 I^-1 u_body; _column takes u = I^-1 u_body
    # (body, rad/s^2 per unit of the perturbed state entry).
    ia, ib, ic = 1.0 / a, 1.0 / b, 1.0 / c
    ka, kb, kc = (c - b) * ia, (a - c) * ib, (b - a) * ic
    # d/d(xi_k), k = phi, theta: u_body = Theta^-T dTheta_k^T m_body + I (d(Thetadot xi_dot)/dxi_k + dTheta_k xi_dd)
    # + d(omega x I omega)/d(omega) dTheta_k xi_dot.
    e3 = (sfst * g1 + cf * g2 - sfct * g3) / cf  # Theta^-T dTheta_phi^T m_body = (-st, 0, ct) e3
    o1, o2, o3 = _gyro(ka, kb, kc, w1, w2, w3, sfst * r3, cf * r3, -sfct * r3)
    col_phi = _column(ct, st, cf, tf, -st * e3 * ia + (cfst * r1 + sfct * r2) * r3 + sfst * q3 + o1,
                      cf * q3 - sf * r1 * r3 + o2,
                      ct * e3 * ic + (sfst * r2 - cfct * r1) * r3 - sfct * q3 + o3)
    h1, _, h3 = theta_inv_t(ct, st, cf, tf, ct * g3 - st * g1, 0.0, -cf * (ct * g1 + st * g3))
    om1, om3 = -st * r1 - cfct * r3, ct * r1 - cfst * r3  # omega_theta; its 2nd entry is 0
    o1, o2, o3 = _gyro(ka, kb, kc, w1, w2, w3, om1, 0.0, om3)
    col_theta = _column(ct, st, cf, tf, h1 * ia - ct * r1 * r2 + (sfct * r1 + cfst * r2) * r3 - st * q1 - cfct * q3
                        + o1, o2,
                        h3 * ic - st * r1 * r2 + (sfst * r1 - cfct * r2) * r3 + ct * q1 - cfst * q3 + o3)
    # d/d(xi_dot_j): u_body = I d(Thetadot xi_dot)/dxi_dot_j + d(omega x I omega)/d(omega) Theta e_j.
    o1, o2, o3 = _gyro(ka, kb, kc, w1, w2, w3, ct, 0.0, st)
    col_r1 = _column(ct, st, cf, tf, sfst * r3 - st * r2 + o1, cf * r3 + o2, ct * r2 - sfct * r3 + o3)
    col_r2 = _column(ct, st, cf, tf, om1 + ka * w3, 0.0, om3 + kc * w1)  # _gyro(0, 1, 0) = (ka w3, 0, kc w1)
    o1, o2, o3 = _gyro(ka, kb, kc, w1, w2, w3, -cfst, sf, cfct)
    col_r3 = _column(ct, st, cf, tf, sfst * r1 - cfct * r2 + o1, cf * r1 + o2, -(sfct * r1 + cfst * r2) + o3)
    # J^-1 = Theta^-1 I^-1 Theta^-T (symmetric).
    j11 = ct * ct * ia + st * st * ic
    j12 = tf * st * ct * (ia - ic)
    j13 = st * ct * (ic - ia) / cf
    j22 = tf * tf * (st * st * ia + ct * ct * ic) + ib
    j23 = -tf * (st * st * ia + ct * ct * ic) / cf
    j33 = (st * st * ia + ct * ct * ic) / (cf * cf)
    rows = ((col_phi[0], col_theta[0], col_r1[0], col_r2[0], col_r3[0], j11, j12, j13),
            (col_phi[1], col_theta[1], col_r1[1], col_r2[1], col_r3[1], j12, j22, j23),
            (col_phi[2], col_theta[2], col_r1[2], col_r2[2], col_r3[2], j13, j23, j33))
    for row in range(3):
        for k in range(8):
            values[9 + 8 * row + k] = rows[row][k]


@numba.njit(**JIT)
def acceleration(x: np.ndarray, u: np.ndarray, body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(eta_dd (6, B), the 33 Jacobian entries (33, B)) at x (18, B) and u (4, B): :func:`_acceleration_lane` per
    lane (ekf.acceleration_jacobian's kernel)."""
    lanes = x.shape[1]
    acc, values = np.empty((6, lanes)), np.empty((33, lanes))
    a, v = np.empty(6), np.empty(33)
    for b in range(lanes):
        _acceleration_lane(x, u, b, body, a, v)
        acc[:, b], values[:, b] = a, v
    return acc, values


@numba.njit(**JIT)
def taylor(x: np.ndarray, u: np.ndarray, dt: np.ndarray, body: np.ndarray,
           f_index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The EKF's state step per lane (ekf.py's docstring): (x+ (18, B), F = df/dx (B, 18, 18)) from x (18, B) and u
    (4, B) held over dt (B,) s; f_index: the flat indices in F of the 33 entries and the three 1/m."""
    lanes = x.shape[1]
    x_next = np.empty((18, lanes))
    f = np.zeros((lanes, 18, 18))
    acc, v = np.empty(6), np.empty(33)
    for b in range(lanes):
        _acceleration_lane(x, u, b, body, acc, v)
        r1, r2, r3 = x[9, b], x[10, b], x[11, b]
        a4, a5, a6 = acc[3], acc[4], acc[5]
        # F f in the velocity rows (w is constant): d(eta_dd)/d(eta) eta_dot + d(eta_dd)/d(eta_dot) eta_dd.
        jerk = (v[0] * r1 + v[1] * r2 + v[2] * r3, v[3] * r1 + v[4] * r2 + v[5] * r3,
                v[6] * r1 + v[7] * r2 + v[8] * r3,
                v[9] * r1 + v[10] * r2 + v[11] * a4 + v[12] * a5 + v[13] * a6,
                v[17] * r1 + v[18] * r2 + v[19] * a4 + v[20] * a5 + v[21] * a6,
                v[25] * r1 + v[26] * r2 + v[27] * a4 + v[28] * a5 + v[29] * a6)
        d = dt[b]
        half = 0.5 * d * d
        for i in range(6):
            x_next[i, b] = x[i, b] + (d * x[6 + i, b] + half * acc[i])
            x_next[6 + i, b] = x[6 + i, b] + (d * acc[i] + half * jerk[i])
            x_next[12 + i, b] = x[12 + i, b]
        fb = f[b].reshape(324)
        for i in range(6):
            fb[19 * i + 6] = 1.0  # d eta/dt = eta_dot
        for k in range(33):
            fb[f_index[k]] = v[k]
        for k in range(33, 36):
            fb[f_index[k]] = 1.0 / body[0]
    return x_next, f


@numba.njit(**JIT)
def wrench_output(x: np.ndarray) -> np.ndarray:
    """The EKF's output per lane of x (18, B): [w[:3], Theta^-T w[3:]] = [f_ex world (N), M_body (N m)] at the
    estimated attitude, (6, B)."""
    out = np.empty((6, x.shape[1]))
    for b in range(x.shape[1]):
        sf, cf = math.sin(x[3, b]), math.cos(x[3, b])
        st, ct = math.sin(x[4, b]), math.cos(x[4, b])
        m1, m2, m3 = theta_inv_t(ct, st, cf, sf / cf, x[15, b], x[16, b], x[17, b])
        out[0, b], out[1, b], out[2, b], out[3, b], out[4, b], out[5, b] = x[12, b], x[13, b], x[14, b], m1, m2, m3
    return out


@numba.njit(**JIT)
def _transition_rows(f: np.ndarray, d: float, g: np.ndarray, phi: np.ndarray) -> None:
    """phi[:12] = rows 0..11 of Phi = 1 + F (d 1 + d^2/2 F) for one lane's F (18, 18); rows 12..17 of F are 0
    (w is a random walk), so those rows of Phi are the identity. g (18, 18) is scratch."""
    h = 0.5 * d * d
    for i in range(18):
        for j in range(18):
            g[i, j] = f[i, j] * h
        g[i, i] += d
    for i in range(12):
        for j in range(18):
            acc = 0.0
            for k in range(18):
                acc += f[i, k] * g[k, j]
            phi[i, j] = acc
        phi[i, i] += 1.0


@numba.njit(**JIT)
def transition(f: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Phi (B, 18, 18) of F (B, 18, 18) over dt (B,) s: the EKF's state transition (ekf.py's docstring)."""
    phi = np.zeros(f.shape)
    g = np.empty((18, 18))
    for b in range(f.shape[0]):
        _transition_rows(f[b], dt[b], g, phi[b])
        for i in range(12, 18):
            phi[b, i, i] = 1.0
    return phi


@numba.njit(**JIT)
def _cholesky_solve(s: np.ndarray, low: np.ndarray, x: np.ndarray) -> bool:
    """x (12, 19) = S^-1 x by Cholesky S = L L^T (low: scratch for L); False (x untouched) if S is not numerically
    positive definite."""
    for j in range(12):
        acc = s[j, j]
        for k in range(j):
            acc -= low[j, k] * low[j, k]
        if not acc > 0.0:  # also NaN
            return False
        diagonal = math.sqrt(acc)
        low[j, j] = diagonal
        for i in range(j + 1, 12):
            acc = s[i, j]
            for k in range(j):
                acc -= low[i, k] * low[j, k]
            low[i, j] = acc / diagonal
    for c in range(19):
        for i in range(12):
            acc = x[i, c]
            for k in range(i):
                acc -= low[i, k] * x[k, c]
            x[i, c] = acc / low[i, i]
        for i in range(11, -1, -1):
            acc = x[i, c]
            for k in range(i + 1, 12):
                acc -= low[k, i] * x[k, c]
            x[i, c] = acc / low[i, i]
    return True


@numba.njit(**JIT)
def _lu_solve(s: np.ndarray, work: np.ndarray, x: np.ndarray) -> None:
    """x (12, 19) = S^-1 x by Gaussian elimination with partial pivoting (work: scratch for S); NaN if S is exactly
    singular (a lane gone to garbage fails alone)."""
    work[:, :] = s
    for j in range(12):
        pivot = j
        for i in range(j + 1, 12):
            if abs(work[i, j]) > abs(work[pivot, j]):
                pivot = i
        if work[pivot, j] == 0.0:
            x[:, :] = math.nan
            return
        if pivot != j:
            for k in range(12):
                work[j, k], work[pivot, k] = work[pivot, k], work[j, k]
            for c in range(19):
                x[j, c], x[pivot, c] = x[pivot, c], x[j, c]
        for i in range(j + 1, 12):
            factor = work[i, j] / work[j, j]
            for k in range(j + 1, 12):
                work[i, k] -= factor * work[j, k]
            for c in range(19):
                x[i, c] -= factor * x[j, c]
    for c in range(19):
        for i in range(11, -1, -1):
            acc = x[i, c]
            for k in range(i + 1, 12):
                acc -= work[i, k] * x[k, c]
            x[i, c] = acc / work[i, i]


@numba.njit(**JIT)
def predict_correct(p: np.ndarray, f: np.ndarray, dt: np.ndarray, q: np.ndarray, r: np.ndarray,
                    innovation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One EKF covariance step per lane: (P+ (B, 18, 18), [K y (18), y^T S^-1 y] (B, 19)).

    p: P (B, 18, 18) before the step; f: F = df/dx (B, 18, 18); dt (B,) s; q (18,): Q = diag(q) dt; r (12,): R =
    diag(r); innovation: y = z - H x- (B, 12), angles wrapped. H = [1_12 0].

    Predict: P- = Phi P Phi^T + Q (its upper triangle mirrored: symmetric by construction; rows 12..17 of Phi are
    the identity, so the blocks with the wrench rows are copies). Correct: S = P-[:12, :12] + R, K^T = S^-1 P-[:12]
    (Cholesky; Gaussian elimination if S is not numerically positive definite), and the Joseph form expanded,
    P+ = P- - K H P- + (K S - P- H^T) K^T (the same polynomial in K for any K), then symmetrized (in full: a
    triangular loop does not vectorize, and took 1.4x as long)."""
    lanes = p.shape[0]
    p_plus = np.empty(p.shape)
    dx_nis = np.empty((lanes, 19))
    g = np.empty((18, 18))
    phi = np.empty((12, 18))
    a = np.empty((12, 18))
    pm = np.empty((18, 18))
    s = np.empty((12, 12))
    work = np.empty((12, 12))
    x = np.empty((12, 19))
    residual = np.empty((18, 12))
    joseph = np.empty((18, 18))
    for b in range(lanes):
        pb = p[b]
        d = dt[b]
        _transition_rows(f[b], d, g, phi)
        for i in range(12):  # a = Phi[:12] P
            for j in range(18):
                acc = 0.0
                for k in range(18):
                    acc += phi[i, k] * pb[k, j]
                a[i, j] = acc
        for i in range(12):
            for j in range(i, 12):
                acc = 0.0
                for k in range(18):
                    acc += a[i, k] * phi[j, k]
                pm[i, j] = acc
                pm[j, i] = acc
            for j in range(12, 18):
                pm[i, j] = a[i, j]
                pm[j, i] = a[i, j]
        for i in range(12, 18):
            for j in range(12, 18):
                pm[i, j] = pb[i, j]
        for i in range(18):
            pm[i, i] += q[i] * d
        for i in range(12):
            for j in range(12):
                s[i, j] = pm[i, j]
            s[i, i] += r[i]
            for j in range(18):
                x[i, j] = pm[i, j]
            x[i, 18] = innovation[b, i]
        if not _cholesky_solve(s, work, x):
            _lu_solve(s, work, x)
        # x = [K^T, S^-1 y]: K y = P-[:, :12] S^-1 y (P- symmetric) and the NIS.
        for j in range(18):
            acc = 0.0
            for i in range(12):
                acc += x[i, 18] * pm[i, j]
            dx_nis[b, j] = acc
        acc = 0.0
        for i in range(12):
            acc += x[i, 18] * innovation[b, i]
        dx_nis[b, 18] = acc
        for i in range(18):  # K S - P- H^T (rounding-sized for the optimal K)
            for j in range(12):
                acc = -pm[i, j]
                for k in range(12):
                    acc += x[k, i] * s[k, j]
                residual[i, j] = acc
        for i in range(18):
            for j in range(18):
                acc = pm[i, j]
                for k in range(12):
                    acc -= x[k, i] * pm[k, j]
                for k in range(12):
                    acc += residual[i, k] * x[k, j]
                joseph[i, j] = acc
        out = p_plus[b]
        for i in range(18):
            for j in range(18):
                out[i, j] = 0.5 * (joseph[i, j] + joseph[j, i])
    return p_plus, dx_nis


@numba.njit(**JIT)
def wrap_angle(a: float) -> float:
    """model.wrap_angle: a (rad) wrapped to (-pi, pi], with Python's float modulo."""
    return math.pi - (math.pi - a) % (2 * math.pi)


@numba.njit(**JIT)
def update(x: np.ndarray, p: np.ndarray, u: np.ndarray, z: np.ndarray, dt: np.ndarray, body: np.ndarray,
           f_index: np.ndarray, q: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One EKF update per lane (ekf.py's docstring): (x+ (18, B), P+ (B, 18, 18), NIS (B,), the output (6, B)) from
    x (18, B), P (B, 18, 18), u (4, B) held over dt (B,) s and the measurement z = [eta, eta_dot] (12, B); angle
    innovations and estimated angles wrapped to (-pi, pi]."""
    x_next, f = taylor(x, u, dt, body, f_index)
    lanes = x.shape[1]
    innovation = np.empty((lanes, 12))
    for b in range(lanes):
        for i in range(12):
            innovation[b, i] = z[i, b] - x_next[i, b]
        for i in range(3, 6):
            innovation[b, i] = wrap_angle(innovation[b, i])
    p_plus, dx_nis = predict_correct(p, f, dt, q, r, innovation)
    for b in range(lanes):
        for i in range(18):
            x_next[i, b] += dx_nis[b, i]
        for i in range(3, 6):
            x_next[i, b] = wrap_angle(x_next[i, b])
    return x_next, p_plus, dx_nis[:, 18].copy(), wrench_output(x_next)


def warm_up(f_index: np.ndarray) -> None:
    """Load (or, the first time, compile) :func:`update`, the kernel a filter calls, for the argument types ekf.py
    passes, on one dummy lane (acceleration and transition, for analysis and tests, load when first called)."""
    update(np.zeros((18, 1)), np.eye(18)[None], np.zeros((4, 1)), np.zeros((12, 1)), np.full(1, 0.01), np.ones(5),
           f_index, np.ones(18), np.ones(12))
