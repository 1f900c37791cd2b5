"""Extended Kalman filter for the generalized external wrench (paper eq. 18, corrected by ERRATA 1-7).

State (18)
    x = [eta (6), eta_dot (6), w (6)]; w = [f_ex (world, N), Theta^T M_body (N m)] is the generalized
    wrench of eq. 18 (erratum 7), modelled as a random walk.

Model
    M(eta) eta_dd + C(eta, eta_dot) eta_dot + G + A(eta) u = w, so eta_dd = M^-1 (w - C eta_dot - G - A u):
    v_dot = (f_ex + T R e3) / m - g e3 and xi_dd = J^-1 (w[3:] - C_r xi_dot + Theta^T tau).

Discretization
    With the measured dt of each step and u held over (t_prev, t], the second-order Taylor step
    x+ = x + dt f + dt^2/2 F f and Phi = 1 + dt F + dt^2/2 F^2, F = df/dx. Its velocity prediction
    integrates the acceleration to O(dt^3) locally, so a turning thrust does not bias w by the half-step
    lag (O(dt)) that explicit Euler has. Phi omits the dt^2/2 (dF/dx) f term, which the covariance does
    not need.

Analytic Jacobian (no finite differences)
    d(eta_dd)/d(eta): through xi only (R e3, Theta, J, C; psi enters only R e3), using the first and second
    partials of Theta. d(eta_dd)/d(eta_dot): the Coriolis term. d(eta_dd)/dw = M^-1, with
    J^-1 = Theta^-1 I^-1 Theta^-T from the closed-form Theta^-1 (det Theta = cos phi). Only 33 entries
    depend on the state (rows of F: 3 + 3 + 3 + 8 + 8 + 8).

Noise (defaults in :class:`EkfConfig`)
    Q = diag(q_eta, q_eta_dot, q_wrench) dt: continuous white-noise spectral densities times dt.
    * q_eta = 1e-6 (m^2/s, rad^2/s): slack only, since d(eta)/dt = eta_dot is exact.
    * q_eta_dot = 1e-8 (m^2/s^3, rad^2/s^3): acceleration the filter may leave out of w (the model is
      exact here; any value <= 1e-6 scores the same).
    * q_wrench = (1, 1, 0.1 N^2/s, 0.01, 0.01, 0.01 (N m)^2/s): the wrench random walk, the tuning knob
      (larger tracks faster and passes more noise). These are the best of the documented sweep
      (test/bench/sweep_estimators.py: log grids, tuned on noisy paper70 seeds 1-2, x/y and z apart).
    R = diag(r_eta, r_eta_dot): variances of the measurements, by default the motion-capture model of
    ERRATA: (3 mm)^2, (3 mrad)^2, (0.02 m/s)^2, (0.01 rad/s)^2.
    P0 = diag(r_eta, r_eta_dot, p0_wrench): the first sample sets eta, eta_dot; w starts at 0 with
    p0_wrench = (100 N^2, 10 (N m)^2).

Update
    H = [1_12 0] measures eta and eta_dot, so S = P[:12, :12] + R and K = P[:, :12] S^-1 (Cholesky
    solve; Gaussian elimination if S is not numerically positive definite). Joseph form
    P = (1 - K H) P (1 - K H)^T + K R K^T keeps P positive semi-definite under rounding; it is evaluated
    expanded, as P - K H P + (K S - P H^T) K^T, which is the same polynomial in K for any K (not the
    optimal-gain shortcut P - K H P), and P is then symmetrized. Angle innovations are wrapped to
    (-pi, pi] (measured yaw jumps by 2 pi), and so are the estimated angles.

Output: [w[:3], Theta^-T w[3:]] = [f_ex world (N), M_body (N m)] at the estimated attitude.

Implementation
    An update is one compiled kernel (numba), ekf_kernels.update: the model, its Jacobian and the Taylor
    step (ekf_kernels.taylor: scalar closed forms per lane), the 18x18 covariance step (Phi, predict, solve,
    Joseph: ekf_kernels.predict_correct) and the output (ekf_kernels.wrench_output); one filter is the kernels'
    B = 1 (x (18, 1), P (1, 18, 18)). test_ekf checks the kernels against a dense matrix reference built on
    model.py. They (and numba) load when the first EKF is built, not with the registry.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .. import lanes
from ..bounds import Bound
from ..model import VehicleParams
from .base import check_sample

Variances = float | tuple[float, ...]


# Every variance and spectral density: > 0 keeps P and S positive definite (an S near 0 divides to inf), and the
# upper bound keeps P and its products finite in double precision (1e8 N^2 is a 10 kN standard deviation).
VARIANCE_BOUND = Bound(1e-12, 1e8, "(unit of the field)", "> 0 keeps the innovation covariance invertible; 1e8 "
                       "keeps P and its products finite (1e4 standard deviations of any channel's unit)")


def _six_variances(name: str, value: Variances) -> tuple[float, ...]:
    """A scalar (for all six channels) or six values, each within VARIANCE_BOUND."""
    return VARIANCE_BOUND.check_all(f"EkfConfig.{name}", value, 6)


@dataclass(frozen=True)
class EkfConfig:
    """Noise settings (see the module docstring for units). Each field takes a scalar or 6 values and is
    stored as a 6-tuple: q_* are spectral densities, r_* and p0_wrench variances."""

    q_eta: Variances = 1e-6
    q_eta_dot: Variances = 1e-8
    q_wrench: Variances = (1.0, 1.0, 0.1, 0.01, 0.01, 0.01)
    r_eta: Variances = (0.003**2,) * 3 + (0.003**2,) * 3
    r_eta_dot: Variances = (0.02**2,) * 3 + (0.01**2,) * 3
    p0_wrench: Variances = (100.0, 100.0, 100.0, 10.0, 10.0, 10.0)

    def __post_init__(self) -> None:
        for name in ("q_eta", "q_eta_dot", "q_wrench", "r_eta", "r_eta_dot", "p0_wrench"):
            object.__setattr__(self, name, _six_variances(name, getattr(self, name)))


def euler_rate_matrix_second_partials(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d2Theta/dphi2, d2Theta/dphi dtheta, d2Theta/dtheta2); Theta does not depend on psi."""
    sf, cf = math.sin(xi[0]), math.cos(xi[0])
    st, ct = math.sin(xi[1]), math.cos(xi[1])
    d_phi_phi = np.array([[0.0, 0.0, cf * st], [0.0, 0.0, -sf], [0.0, 0.0, -cf * ct]])
    d_phi_theta = np.array([[0.0, 0.0, sf * ct], [0.0, 0.0, 0.0], [0.0, 0.0, sf * st]])
    d_theta_theta = np.array([[-ct, 0.0, cf * st], [0.0, 0.0, 0.0], [-st, 0.0, -cf * ct]])
    return d_phi_phi, d_phi_theta, d_theta_theta


# Sparsity of d(eta_dd)/dx (6, 18) apart from its constant 1/m entries: translational rows depend on
# xi, rotational rows on (phi, theta) (not psi), xi_dot and w[3:]; ekf_kernels lists the values in this order.
_JAC_ROWS = np.repeat(np.arange(6), [3, 3, 3, 8, 8, 8])
_JAC_COLS = np.array([3, 4, 5] * 3 + [3, 4, 9, 10, 11, 15, 16, 17] * 3)
# F = df/dx: besides d eta/dt = eta_dot, _F_INDEX gives the flat indices of its 33 state-dependent entries, then
# of d v_dot/d f_ex = 1/m (per params).
_F_INDEX = np.r_[(_JAC_ROWS + 6) * 18 + _JAC_COLS, [6 * 18 + 12, 7 * 18 + 13, 8 * 18 + 14]]


@functools.cache
def _kernels():
    """The compiled kernels, imported and loaded when the first EKF is built: before a node subscribes, so that no
    sample waits on them (numba's import ~0.4 s, loading the cached machine code ~0.5 s, compiling it on a fresh
    install ~10 s), and not by a node that runs only AGNO."""
    from . import ekf_kernels
    ekf_kernels.warm_up(_F_INDEX)
    return ekf_kernels


def _body(params: VehicleParams) -> np.ndarray:
    """The kernels' rigid body: [mass, g, Ixx, Iyy, Izz]."""
    return np.array([params.mass, params.g, *params.inertia], dtype=float)


def acceleration_jacobian(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """eta_dd = M^-1 (w - C eta_dot - G - A u) at the filter state x (18,) and input u (4,), and its
    analytic Jacobian d(eta_dd)/dx (6, 18) (ekf_kernels.acceleration)."""
    acc, values = _kernels().acceleration(lanes.columns(x), lanes.columns(u), _body(params))
    jac = np.zeros((6, 18))
    jac[_JAC_ROWS, _JAC_COLS] = values[:, 0]
    jac[range(3), range(12, 15)] = 1.0 / params.mass
    return acc[:, 0], jac


def _dt_stack(dt) -> np.ndarray:
    """dt as the kernels' (B,) float64 array (B = 1 for one filter)."""
    return np.ascontiguousarray(dt, dtype=float).reshape(-1)


def taylor_step(x: np.ndarray, u: np.ndarray, dt: float, params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """(x+, Phi): the second-order Taylor step of the module docstring over dt with u held (ekf_kernels.taylor);
    Phi = 1 + F (dt 1 + dt^2/2 F) is the kernels' (ekf_kernels.transition)."""
    kernels, dts = _kernels(), _dt_stack(dt)
    x_next, f_jac = kernels.taylor(lanes.columns(x), lanes.columns(u), dts, _body(params), _F_INDEX)
    return x_next[:, 0], kernels.transition(f_jac, dts)[0]


class _Constants:
    """The diagonals q (18,) of Q = diag(q) dt and r (12,) of R and P0 (18, 18) of an EkfConfig, and the kernels'
    rigid body [mass, g, Ixx, Iyy, Izz]."""

    def __init__(self, config: EkfConfig, params: VehicleParams) -> None:
        self.q = np.array(config.q_eta + config.q_eta_dot + config.q_wrench)
        self.r = np.array(config.r_eta + config.r_eta_dot)
        self.p0 = np.diag(np.concatenate([self.r, config.p0_wrench]))
        self.body = _body(params)


class ExtendedKalmanFilter:
    """EKF on [eta, eta_dot, w]; see the module docstring. Construct with :func:`make_estimator` or directly.

    dt is the nominal sample period (validated for the interface); every step uses the measured dt.
    """

    def __init__(self, params: VehicleParams = VehicleParams(), dt: float = 0.01,
                 config: EkfConfig = EkfConfig()) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0 s, got {dt}")
        self.params, self.dt, self.config, self.name = params, dt, config, "ekf"
        self._constants, self._kernels = _Constants(config, params), _kernels()
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        self._x = np.zeros(18)
        self._p = self._constants.p0.copy()
        self._nis = math.nan

    def update(self, t: float, eta, eta_dot, u) -> np.ndarray:
        """One predict-correct step (see WrenchEstimator); returns [f_ex (world, N), M_body (body, N m)]."""
        dt, eta, eta_dot, u = check_sample(self._t, t, eta, eta_dot, u)
        first = self._t is None
        self._t = float(t)
        if first:
            self._x = np.array(eta + eta_dot + [0.0] * 6)
            self._p = self._constants.p0.copy()
            return np.zeros(6)
        c = self._constants
        x, p, nis, wrench = self._kernels.update(
            self._x[:, None], self._p[None], np.array(u)[:, None], np.array(eta + eta_dot)[:, None],
            np.array([dt]), c.body, _F_INDEX, c.q, c.r)
        self._x, self._p, self._nis = x[:, 0], p[0], float(nis[0])
        return wrench[:, 0]

    def diagnostics(self) -> dict[str, float]:
        """trace_p_wrench: trace of the wrench covariance (mixed N^2 and (N m)^2); nis: normalized innovation
        squared of the last update (chi^2 with 12 dof when consistent; nan before the first update)."""
        return {"trace_p_wrench": float(np.trace(self._p[12:, 12:])), "nis": self._nis}
