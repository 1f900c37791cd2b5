"""Adaptive Gain Nonlinear Observer (paper eqs. 20-27, 38-39) and our tuned member of its family.

Continuous form (eq. 20 with B = K M^-1, eq. 38):  dT^/dt = B (M eta_dd + n - T^),
n = C eta_d + G + A u. Acceleration-free (eqs. 22-26): T^ = delta + K eta_d with K = B M, so

    T^_k = T^_{k-1} + K_{k-1} (eta_d_k - eta_d_{k-1}) + dt B (n_k - T^_k)        (erratum 8)

with B = kappa_{k-1} M_k^-1 (paper) or diag(w), solved semi-implicitly, (1 + dt B) T^_k = ..., which is
stable for any gain (erratum 10); the
explicit form uses T^_{k-1} on the right. The literal eq. 26 integrates delta alone, which adds the
spurious (K_k - K_{k-1}) eta_d_k each step (a bias M kappa_dot eta_d / kappa in steady state).

Gain policies
* ``bandwidth=None`` (paper): K = kappa 1, kappa = k0 + k1 |eta_d|_2 + k2 |M|_2 (eq. 39). |eta_d| is the
  Euclidean norm of the 6-vector, mixing m/s and rad/s as the paper does (erratum 9); |M|_2 is the
  spectral norm. Error dynamics de/dt = -kappa M^-1 e, time constant lambda_max(M)/kappa (eq. 34).
* ``bandwidth=(w_1..w_6)`` (ours): B = diag(w) in rad/s, K = diag(w) M(eta). Every channel of the
  generalized wrench converges at its own rate w_i regardless of attitude; the K-rate compensation
  is then the momentum-observer term diag(w) dM/dt eta_d.
* ``damping=zeta`` (with a bandwidth; ours): integral action, the error obeys e_dd + 2 zeta w e_d + w^2 e = 0,
  so a ramping push is tracked without lag (type 2). With r = M_{k-1} (eta_d_k - eta_d_{k-1}) + dt n_k and
  g = 2 zeta w + dt w^2:  (1 + dt g) T^_k = T^_{k-1} + g r + dt z_{k-1},  z_k = z_{k-1} + w^2 (r - dt T^_k).
  Without damping g = w and z = 0: the first-order form above.
* ``output_filter=(w_f1..w_f6)``: a first-order low-pass (rad/s) on the generalized estimate. It makes
  the map from velocity noise to the estimate strictly proper (the observer alone passes noise
  through K with no roll-off); 0 turns a channel's filter off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import lanes
from ..bounds import Bound
from ..model import VehicleParams
from .base import check_sample, sample_time

# Ranges of the settings (the node's parameter descriptors use the same). The semi-implicit update is stable for
# any gain, so the upper bounds only keep products finite; the lower bounds keep the time constants finite.
_RATE = "far beyond any sample rate: an observer faster than the samples only passes their noise through"
AGNO_BOUNDS = {
    "k0": Bound(1e-6, 1e6, "", f"eq. 39 minimum gain; > 0 keeps tau_c = lambda_max(M)/kappa finite; 1e6: {_RATE}"),
    "k1": Bound(0.0, 1e6, "", f"eq. 39 speed gain (>= 0); 1e6: {_RATE}"),
    "k2": Bound(0.0, 1e6, "", f"eq. 39 inertia gain (>= 0); 1e6: {_RATE}"),
    "bandwidth": Bound(1e-3, 1e4, "rad/s", "1/min(w) is the time constant (a denormal w divides to inf); "
                       f"1e4 rad/s is above the Nyquist rate of a 1 kHz source: {_RATE}"),
    "damping": Bound(1e-3, 100.0, "", "integral-action damping ratio zeta; 1/(zeta w) is a time constant; "
                     "beyond 100 the integral action is negligible"),
    "output_filter": Bound(0.0, 1e4, "rad/s", "0 = off; 1e4 rad/s is above the Nyquist rate of a 1 kHz source"),
}


@dataclass(frozen=True)
class AgnoConfig:
    """Observer settings. Defaults: Table I gains, erratum 8 compensation, semi-implicit update."""

    k0: float = 0.78
    k1: float = 0.3
    k2: float = 0.35
    bandwidth: tuple[float, ...] | None = None
    damping: float | None = None
    output_filter: tuple[float, ...] | None = None
    kappa_rate_compensation: bool = True
    semi_implicit: bool = True

    def __post_init__(self) -> None:
        for name in ("k0", "k1", "k2"):
            AGNO_BOUNDS[name].check(f"AgnoConfig.{name}", getattr(self, name))
        for name in ("bandwidth", "output_filter"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, AGNO_BOUNDS[name].check_all(f"AgnoConfig.{name}", value, 6))
        if self.damping is not None:
            AGNO_BOUNDS["damping"].check("AgnoConfig.damping", self.damping)
            if self.bandwidth is None:
                raise ValueError(f"AgnoConfig: damping needs a bandwidth, got damping={self.damping} without one")


class AdaptiveGainObserver:
    """AGNO; see the module docstring. Construct with :func:`make_estimator` or directly.

    The update is written out in scalars (J has J12 = 0, Theta^T is solved in closed form) because it
    runs at every sample beside a flight stack; test_agno checks it against the model's matrix functions.
    The same code steps B runs at once on lanes (see WrenchEstimator, lanes.py).
    """

    def __init__(self, params: VehicleParams = VehicleParams(), dt: float = 0.01, config: AgnoConfig = AgnoConfig(),
                 name: str = "agno") -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0 s, got {dt}")
        self.params, self.dt, self.config, self.name = params, dt, config, name
        self._w = None if config.bandwidth is None else tuple(config.bandwidth)
        self._wf = None if config.output_filter is None else tuple(config.output_filter)
        self._inertia = tuple(float(i) for i in params.inertia)
        self.reset()

    def reset(self) -> None:
        self._t: float | np.ndarray | None = None
        self._estimate = [0.0] * 6
        self._filtered = [0.0] * 6
        self._eta_dot_prev = [0.0] * 6
        self._j_prev = (0.0,) * 5
        self._kappa_prev = 0.0
        self._integral = [0.0] * 6
        self._kappa = 0.0
        self._tau_c = math.inf

    def _apply_gain(self, kappa: float, j: tuple, v: list) -> list:
        """kappa v (paper) or the momentum M(eta) v (bandwidth, whose gains act in _observer_step);
        j = (J11, J13, J22, J23, J33)."""
        if self._w is None:
            return [kappa * x for x in v]
        m = self.params.mass
        j11, j13, j22, j23, j33 = j
        return [m * v[0], m * v[1], m * v[2], j11 * v[3] + j13 * v[5], j22 * v[4] + j23 * v[5],
                j13 * v[3] + j23 * v[4] + j33 * v[5]]

    def update(self, t: float | np.ndarray, eta, eta_dot, u) -> np.ndarray:
        dt, eta, rates, u = check_sample(self._t, t, eta, eta_dot, u)
        first = self._t is None
        cfg, m = self.config, self.params.mass
        a, b, c = self._inertia
        phi, theta, psi = eta[3:]
        r1, r2, r3, dphi, dtheta, dpsi = rates
        thrust, tau1, tau2, tau3 = u
        ops = lanes.of(phi)
        sf, cf, st, ct = ops.sin(phi), ops.cos(phi), ops.sin(theta), ops.cos(theta)
        # J = Theta^T I Theta (eq. 17 with the corrected Theta); J12 = 0.
        j = (a * ct * ct + c * st * st, (c - a) * cf * st * ct, b, b * sf,
             a * cf * cf * st * st + b * sf * sf + c * cf * cf * ct * ct)
        if self._w is None:
            inertia_norm = ops.maximum(m, _max_eigenvalue(j, ops))  # |M|_2 = max(m, lambda_max(J))
            speed = ops.sqrt(r1 * r1 + r2 * r2 + r3 * r3 + dphi * dphi + dtheta * dtheta + dpsi * dpsi)
            kappa = cfg.k0 + cfg.k1 * speed + cfg.k2 * inertia_norm
            self._kappa, self._tau_c = kappa, inertia_norm / kappa
        else:
            kappa = 0.0
            # Envelope time constant: 1/w (first order) or 1/(zeta w) (with integral action).
            self._kappa, self._tau_c = max(self._w), 1.0 / (min(self._w) * (cfg.damping or 1.0))
        if not first:
            sp, cp = ops.sin(psi), ops.cos(psi)
            # omega = Theta xi_dot; Thetadot xi_dot; h = I Thetadot xi_dot + omega x I omega - tau (body).
            w1, w2, w3 = ct * dphi - cf * st * dpsi, dtheta + sf * dpsi, st * dphi + cf * ct * dpsi
            d1 = -st * dtheta * dphi + (sf * st * dphi - cf * ct * dtheta) * dpsi
            d2 = cf * dphi * dpsi
            d3 = ct * dtheta * dphi - (sf * ct * dphi + cf * st * dtheta) * dpsi
            h1 = a * d1 + (c - b) * w2 * w3 - tau1
            h2 = b * d2 + (a - c) * w3 * w1 - tau2
            h3 = c * d3 + (b - a) * w1 * w2 - tau3
            # n = C eta_dot + G + A u (erratum 5/6): translational -R e3 T + m g e3, rotational Theta^T h.
            n = (-thrust * (cp * st + sp * sf * ct), -thrust * (sp * st - cp * sf * ct),
                 m * self.params.g - thrust * cf * ct,
                 ct * h1 + st * h3, h2, -cf * st * h1 + sf * h2 + cf * ct * h3)
            prev_gain = self._kappa_prev, self._j_prev
            if cfg.kappa_rate_compensation:
                # One gain, kappa_{k-1}, in both terms: a constant wrench is then a fixed point exactly.
                step = self._apply_gain(*prev_gain, [x - y for x, y in zip(rates, self._eta_dot_prev)])
                step_kappa = self._kappa_prev
            else:
                now = self._apply_gain(kappa, j, rates)
                before = self._apply_gain(*prev_gain, self._eta_dot_prev)
                step = [x - y for x, y in zip(now, before)]
                step_kappa = kappa
            self._estimate = self._observer_step(dt, step_kappa, j, step, n)
            self._filtered = self._output_filter(dt, self._estimate)
        self._t, self._kappa_prev, self._j_prev, self._eta_dot_prev = sample_time(t), kappa, j, rates
        g1, g2, g3 = self._filtered[3:]
        # M_body = Theta^-T M_gen (erratum 7); det Theta = cos(phi).
        g3p = g3 - sf * g2
        out = [*self._filtered[:3], ct * g1 - st * g3p / cf, g2, st * g1 + ct * g3p / cf]
        return lanes.stack(out) if first else np.array(out)  # first: reset's float zeros beside lanes

    def _observer_step(self, dt: float, kappa: float, j: tuple, step: list, n: tuple) -> list:
        """T^_k from step = K_{k-1} (eta_dot_k - eta_dot_{k-1}) (paper) or M_{k-1} (...) (bandwidth) and n_k."""
        prev = self._estimate
        if self._w is not None:
            # r = M_{k-1} (eta_dot_k - eta_dot_{k-1}) + dt n_k ~ dt T_ex, with no acceleration measured.
            residual = [p + dt * x for p, x in zip(step, n)]
            zeta = self.config.damping
            gains = self._w if zeta is None else [2 * zeta * w + dt * w * w for w in self._w]
            if self.config.semi_implicit:
                out = [(e + g * r + dt * z) / (1.0 + dt * g)
                       for e, g, r, z in zip(prev, gains, residual, self._integral)]
                base = out
            else:
                out = [e + g * (r - dt * e) + dt * z for e, g, r, z in zip(prev, gains, residual, self._integral)]
                base = prev
            if zeta is not None:
                self._integral = [z + w * w * (r - dt * e)
                                  for z, w, r, e in zip(self._integral, self._w, residual, base)]
            return out
        rhs = [x + y for x, y in zip(prev, step)]
        m = self.params.mass
        j11, j13, j22, j23, j33 = j
        if self.config.semi_implicit:
            # (M + dt kappa 1) T^ = M rhs + dt kappa n, block by block.
            s = dt * kappa
            trans = [(m * r + s * x) / (m + s) for r, x in zip(rhs[:3], n[:3])]
            r4, r5, r6 = rhs[3:]
            mr = (j11 * r4 + j13 * r6 + s * n[3], j22 * r5 + j23 * r6 + s * n[4],
                  j13 * r4 + j23 * r5 + j33 * r6 + s * n[5])
            return trans + _solve_inertia((j11 + s, j13, j22 + s, j23, j33 + s), mr)
        e = prev
        trans = [r + dt * kappa / m * (x - y) for r, x, y in zip(rhs[:3], n[:3], e[:3])]
        rot = _solve_inertia(j, [x - y for x, y in zip(n[3:], e[3:])])
        return trans + [r + dt * kappa * x for r, x in zip(rhs[3:], rot)]

    def _output_filter(self, dt: float, estimate: list) -> list:
        if self._wf is None:
            return estimate
        expm1 = lanes.of(dt).expm1
        return [f + (-expm1(-w * dt) if w > 0 else 1.0) * (x - f)
                for f, w, x in zip(self._filtered, self._wf, estimate)]

    def diagnostics(self) -> dict[str, float]:
        """kappa: scalar gain (or the largest bandwidth, rad/s); tau_c: convergence time constant (s, eq. 34)."""
        return {"kappa": self._kappa, "tau_c": self._tau_c}


def _solve_inertia(j: tuple, v) -> list:
    """x with [[j11, 0, j13], [0, j22, j23], [j13, j23, j33]] x = v (block elimination of the zero)."""
    j11, j13, j22, j23, j33 = j
    v1, v2, v3 = v
    x3 = (v3 - j13 * v1 / j11 - j23 * v2 / j22) / (j33 - j13 * j13 / j11 - j23 * j23 / j22)
    return [(v1 - j13 * x3) / j11, (v2 - j23 * x3) / j22, x3]


def _max_eigenvalue(j: tuple, ops=lanes) -> float | np.ndarray:
    """Largest eigenvalue of the symmetric J (closed form for 3x3 symmetric matrices), per lane."""
    j11, j13, j22, j23, j33 = j
    q = (j11 + j22 + j33) / 3
    p1 = j13 * j13 + j23 * j23
    p2 = (j11 - q) ** 2 + (j22 - q) ** 2 + (j33 - q) ** 2 + 2 * p1
    isotropic = p2 <= 1e-30  # J = q 1, where the closed form would divide by p = 0
    p = ops.sqrt(p2 / 6) + isotropic  # p = 1 there instead, so the unused closed form stays finite
    b11, b22, b33 = (j11 - q) / p, (j22 - q) / p, (j33 - q) / p
    b13, b23 = j13 / p, j23 / p
    det = b11 * (b22 * b33 - b23 * b23) - b13 * (b13 * b22)
    r = ops.clip(det / 2, -1.0, 1.0)
    # x (not isotropic) selects exactly (x 1, or x 0 of a finite value), per lane and cheaper than lanes.where.
    return q + 2 * p * ops.cos(ops.acos(r) / 3) * (p2 > 1e-30)
