"""Adaptive Gain Nonlinear Observer (paper eqs. 20-27, 38-39) and our tuned member of its family.

Continuous form (eq. 20 with B = K M^-1, eq. 38):  dT^/dt = B (M eta_dd + n - T^),
n = C eta_d + G + A u. Acceleration-free (eqs. 22-26): T^ = delta + K eta_d with K = B M, so

    T^_k = T^_{k-1} + K_{k-1} (eta_d_k - eta_d_{k-1}) + dt B_k (n_k - T^_k)        (erratum 8)

solved semi-implicitly, (1 + dt B_k) T^_k = ..., which is stable for any gain (erratum 10); the
explicit form uses T^_{k-1} on the right. The literal eq. 26 integrates delta alone, which adds the
spurious (K_k - K_{k-1}) eta_d_k each step (a bias M kappa_dot eta_d / kappa in steady state).

Gain policies
* ``bandwidth=None`` (paper): K = kappa 1, kappa = k0 + k1 |eta_d|_2 + k2 |M|_2 (eq. 39). |eta_d| is the
  Euclidean norm of the 6-vector, mixing m/s and rad/s as the paper does (erratum 9); |M|_2 is the
  spectral norm. Error dynamics de/dt = -kappa M^-1 e, time constant lambda_max(M)/kappa (eq. 34).
* ``bandwidth=(w_1..w_6)`` (ours): B = diag(w) in rad/s, K = diag(w) M(eta). Every channel of the
  generalized wrench converges at its own rate w_i regardless of attitude; the K-rate compensation
  is then the momentum-observer term diag(w) dM/dt eta_d.
* ``output_filter=(w_f1..w_f6)``: a first-order low-pass (rad/s) on the generalized estimate. It makes
  the map from velocity noise to the estimate strictly proper (the observer alone passes noise
  through K with no roll-off); 0 turns a channel's filter off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model import VehicleParams, coriolis_matrix, euler_rate_matrix, gravity_vector, inertia_tensor, rotation_matrix
from .base import check_sample


@dataclass(frozen=True)
class AgnoConfig:
    """Observer settings. Defaults: Table I gains, erratum 8 compensation, semi-implicit update."""

    k0: float = 0.78
    k1: float = 0.3
    k2: float = 0.35
    bandwidth: tuple[float, ...] | None = None
    output_filter: tuple[float, ...] | None = None
    kappa_rate_compensation: bool = True
    semi_implicit: bool = True

    def __post_init__(self) -> None:
        for name in ("k0", "k1", "k2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"AgnoConfig: {name} must be finite and >= 0, got {value}")
        if self.k0 <= 0:
            raise ValueError(f"AgnoConfig: k0 must be > 0 (minimum gain), got {self.k0}")
        for name, positive in (("bandwidth", True), ("output_filter", False)):
            value = getattr(self, name)
            if value is None:
                continue
            arr = np.asarray(value, dtype=float)
            if arr.shape != (6,) or not np.all(np.isfinite(arr)) or np.any(arr < 0) or (positive and np.any(arr == 0)):
                bound = "> 0" if positive else ">= 0"
                raise ValueError(f"AgnoConfig: {name} must be 6 finite values {bound} rad/s, got {value}")
            object.__setattr__(self, name, tuple(float(v) for v in arr))


class AdaptiveGainObserver:
    """AGNO; see the module docstring. Construct with :func:`make_estimator` or directly."""

    def __init__(self, params: VehicleParams = VehicleParams(), dt: float = 0.01, config: AgnoConfig = AgnoConfig(),
                 name: str = "agno") -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0 s, got {dt}")
        self.params, self.dt, self.config, self.name = params, dt, config, name
        self._inertia = np.asarray(params.inertia, dtype=float)
        self._gravity = gravity_vector(params)
        self._w = None if config.bandwidth is None else np.asarray(config.bandwidth)
        self._wf = None if config.output_filter is None else np.asarray(config.output_filter)
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        self._estimate = np.zeros(6)
        self._filtered = np.zeros(6)
        self._gain_prev = np.zeros((6, 6))
        self._eta_dot_prev = np.zeros(6)
        self._kappa = 0.0
        self._tau_c = math.inf

    def _gains(self, inertia: np.ndarray, eta_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K, B) at this sample, with K = B M."""
        j = inertia[3:, 3:]
        if self._w is None:
            spectral = max(self.params.mass, float(np.linalg.eigvalsh(j)[-1]))
            kappa = self.config.k0 + self.config.k1 * float(np.linalg.norm(eta_dot)) + self.config.k2 * spectral
            self._kappa, self._tau_c = kappa, spectral / kappa
            b = np.zeros((6, 6))
            b[:3, :3] = np.eye(3) * (kappa / self.params.mass)
            b[3:, 3:] = kappa * np.linalg.inv(j)
            return kappa * np.eye(6), b
        self._kappa, self._tau_c = float(np.max(self._w)), float(1.0 / np.min(self._w))
        return self._w[:, None] * inertia, np.diag(self._w)

    def update(self, t: float, eta, eta_dot, u) -> np.ndarray:
        dt, eta, eta_dot, u = check_sample(self._t, t, eta, eta_dot, u)
        xi, xi_dot = eta[3:], eta_dot[3:]
        inertia = np.zeros((6, 6))
        inertia[0, 0] = inertia[1, 1] = inertia[2, 2] = self.params.mass
        inertia[3:, 3:] = inertia_tensor(xi, self._inertia)
        gain, b = self._gains(inertia, eta_dot)
        if self._t is not None:
            theta = euler_rate_matrix(xi)
            n = self._gravity.copy()
            n[:3] -= u[0] * rotation_matrix(xi)[:, 2]
            n[3:] += coriolis_matrix(xi, xi_dot, self._inertia) @ xi_dot - theta.T @ u[1:]
            k_step = self._gain_prev if self.config.kappa_rate_compensation else gain
            rhs = self._estimate + k_step @ eta_dot - self._gain_prev @ self._eta_dot_prev
            if self.config.semi_implicit:
                self._estimate = np.linalg.solve(np.eye(6) + dt * b, rhs + dt * b @ n)
            else:
                self._estimate = rhs + dt * b @ (n - self._estimate)
            if self._wf is None:
                self._filtered = self._estimate
            else:
                alpha = np.where(self._wf > 0, -np.expm1(-self._wf * dt), 1.0)
                self._filtered = self._filtered + alpha * (self._estimate - self._filtered)
        self._t, self._gain_prev, self._eta_dot_prev = float(t), gain, eta_dot
        out = self._filtered.copy()
        out[3:] = np.linalg.solve(euler_rate_matrix(xi).T, out[3:])
        return out

    def diagnostics(self) -> dict[str, float]:
        """kappa: scalar gain (or the largest bandwidth, rad/s); tau_c: convergence time constant (s, eq. 34)."""
        return {"kappa": self._kappa, "tau_c": self._tau_c}
