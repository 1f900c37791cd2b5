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

_JIT = dict(cache=True, nogil=True, error_model="numpy")  # numpy's error model: 1/0 is inf, no exception


@numba.njit(**_JIT)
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


@numba.njit(**_JIT)
def transition(f: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Phi (B, 18, 18) of F (B, 18, 18) over dt (B,) s: the EKF's state transition (ekf.py's docstring)."""
    phi = np.zeros(f.shape)
    g = np.empty((18, 18))
    for b in range(f.shape[0]):
        _transition_rows(f[b], dt[b], g, phi[b])
        for i in range(12, 18):
            phi[b, i, i] = 1.0
    return phi


@numba.njit(**_JIT)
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


@numba.njit(**_JIT)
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


@numba.njit(**_JIT)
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
