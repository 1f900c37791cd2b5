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

Implementation
    An update is one compiled kernel (numba), agno_kernels.update, for every form (one observer is its B = 1); the
    settings become agno_kernels.constants. It (and numba) loads when
    the first observer is built, not with the registry.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..bounds import Bound
from ..model import VehicleParams
from .base import check_sample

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


@functools.cache
def _kernels():
    """The compiled update (agno_kernels), imported and loaded when the first observer is built: before a node
    subscribes, so that no sample waits on it, and not by a process that builds none (numba's import ~0.6 s, loading
    the cached machine code ~0.5 s, ~0.02 s after the EKF's, compiling it on a fresh install ~4.5 s)."""
    from . import agno_kernels
    agno_kernels.warm_up(agno_kernels.constants(VehicleParams(), AgnoConfig()))
    return agno_kernels


class _Constants:
    """The kernels' settings of a rigid body and an AgnoConfig (agno_kernels.constants), and the bandwidth form's
    diagnostics (None in the paper form)."""

    def __init__(self, kernels, params: VehicleParams, config: AgnoConfig) -> None:
        self.values = kernels.constants(params, config)
        w = config.bandwidth
        # Envelope time constant: 1/w (first order) or 1/(zeta w) (with integral action).
        self.envelope = None if w is None else {"kappa": max(w), "tau_c": 1.0 / (min(w) * (config.damping or 1.0))}


class AdaptiveGainObserver:
    """AGNO; see the module docstring. Construct with :func:`make_estimator` or directly.

    An update is one compiled kernel, agno_kernels.update, in scalars per lane (J has J12 = 0, Theta^T is solved in
    closed form) because it runs at every sample beside a flight stack; test_agno checks it against the model's
    matrix functions. The state is the kernel's (31, 1) (agno_kernels' rows).
    """

    def __init__(self, params: VehicleParams = VehicleParams(), dt: float = 0.01, config: AgnoConfig = AgnoConfig(),
                 name: str = "agno") -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0 s, got {dt}")
        self.params, self.dt, self.config, self.name = params, dt, config, name
        self._kernels = _kernels()
        self._constants = _Constants(self._kernels, params, config)
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        self._state: np.ndarray | None = None  # (31, 1) once primed: the kernel's one lane

    def update(self, t: float, eta, eta_dot, u) -> np.ndarray:
        dt, eta, rates, u = check_sample(self._t, t, eta, eta_dot, u)
        first = self._t is None
        x = np.zeros((self._kernels.STATE_ROWS, 1)) if first else self._state
        out = self._kernels.update(x, np.array(eta + rates + u + [dt])[:, None], self._constants.values, first)
        self._t, self._state = float(t), x  # the kernel advanced x
        return out[:, 0]

    def diagnostics(self) -> dict[str, float]:
        """kappa: scalar gain (or the largest bandwidth, rad/s); tau_c: convergence time constant (s, eq. 34)."""
        if self._state is None:
            return {"kappa": 0.0, "tau_c": math.inf}
        if self._constants.envelope is not None:
            return dict(self._constants.envelope)
        state, kernels = self._state, self._kernels
        return {"kappa": float(state[kernels.KAPPA, 0]), "tau_c": float(state[kernels.TAU_C, 0])}
