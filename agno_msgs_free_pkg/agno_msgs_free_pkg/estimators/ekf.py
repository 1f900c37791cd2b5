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
    update runs at every sample beside a flight stack, so the nonlinear model, its Jacobian, the state
    step and the output are Python scalars in closed form, and the 18x18 covariance step (Phi, predict,
    solve, Joseph) is one compiled kernel, ekf_kernels.predict_correct. test_ekf checks them against a
    dense matrix reference built on model.py. On lanes (B runs, lanes.py) the same scalar code runs on (B,)
    arrays, x is (18, B) and P a (B, 18, 18) stack, and the kernel loops over the lanes; one filter is its
    B = 1. The kernels (and numba, ~1 s to import) load when the first EKF is built, not with the registry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import lanes
from ..bounds import Bound
from ..model import VehicleParams, wrap_angle
from .base import check_sample, sample_time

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


def _theta_inv(ct: float, st: float, cf: float, tf: float, v1: float, v2: float, v3: float) -> tuple:
    """Theta^-1 v (det Theta = cos phi; tf = tan phi)."""
    return ct * v1 + st * v3, v2 + tf * (st * v1 - ct * v3), (ct * v3 - st * v1) / cf


def _theta_inv_t(ct: float, st: float, cf: float, tf: float, v1: float, v2: float, v3: float) -> tuple:
    """Theta^-T v: the body torque of a generalized torque v."""
    return ct * v1 + st * (tf * v2 - v3 / cf), v2, st * v1 + ct * (v3 / cf - tf * v2)


# Sparsity of d(eta_dd)/dx (6, 18) apart from its constant 1/m entries: translational rows depend on
# xi, rotational rows on (phi, theta) (not psi), xi_dot and w[3:]; _acceleration_terms lists the values
# in this order.
_JAC_ROWS = np.repeat(np.arange(6), [3, 3, 3, 8, 8, 8])
_JAC_COLS = np.array([3, 4, 5] * 3 + [3, 4, 9, 10, 11, 15, 16, 17] * 3)
# F = df/dx with its constant entries (d eta/dt = eta_dot); _F_INDEX: the flat indices of its 33 state-dependent
# entries, then of d v_dot/d f_ex = 1/m (per params).
_F_TEMPLATE = np.zeros((18, 18))
_F_TEMPLATE[range(6), range(6, 12)] = 1.0
_F_INDEX = np.r_[(_JAC_ROWS + 6) * 18 + _JAC_COLS, [6 * 18 + 12, 7 * 18 + 13, 8 * 18 + 14]]


def _kernels():
    """The compiled covariance kernels, imported on first use: numba costs ~1 s per process, which a node
    running only AGNO should not pay."""
    from . import ekf_kernels
    return ekf_kernels


def _acceleration_terms(x: list, u: list, params: VehicleParams) -> tuple[list, list]:
    """Scalar core of :func:`acceleration_jacobian` on lists x (18) and u (4) of lane values: (eta_dd (6), the 33
    state-dependent entries of d(eta_dd)/dx in the _JAC_ROWS/_JAC_COLS order)."""
    m = params.mass
    a, b, c = params.inertia
    _, _, _, phi, theta, psi, _, _, _, r1, r2, r3, f1, f2, f3, n1, n2, n3 = x
    thrust, tau1, tau2, tau3 = u
    ops = lanes.of(phi)
    sf, cf = ops.sin(phi), ops.cos(phi)
    st, ct = ops.sin(theta), ops.cos(theta)
    sp, cp = ops.sin(psi), ops.cos(psi)
    tf = sf / cf

    # v_dot = (f_ex + T R e3) / m - g e3 and its partials d(R e3)/d(phi, theta, psi) T / m.
    k = thrust / m
    acc = [(f1 + thrust * (cp * st + sp * sf * ct)) / m, (f2 + thrust * (sp * st - cp * sf * ct)) / m,
           (f3 + thrust * (cf * ct)) / m - params.g]
    values = [k * (sp * cf * ct), k * (cp * ct - sp * sf * st), k * (cp * sf * ct - sp * st),
              k * (-cp * cf * ct), k * (sp * ct + cp * sf * st), k * (cp * st + sp * sf * ct),
              k * (-sf * ct), k * (-cf * st), 0.0]

    # Body rates omega = Theta xi_dot and Thetadot xi_dot (rad/s, rad/s^2).
    sfst, sfct, cfst, cfct = sf * st, sf * ct, cf * st, cf * ct
    w1, w2, w3 = ct * r1 - cfst * r3, r2 + sf * r3, st * r1 + cfct * r3
    d1 = -st * r1 * r2 + (sfst * r1 - cfct * r2) * r3
    d2 = cf * r1 * r3
    d3 = ct * r1 * r2 - (sfct * r1 + cfst * r2) * r3
    # Euler: I (Theta xi_dd + Thetadot xi_dot) + omega x I omega = tau + m_body, m_body = Theta^-T w[3:].
    b1, b2, b3 = a * d1 + (c - b) * w2 * w3, b * d2 + (a - c) * w3 * w1, c * d3 + (b - a) * w1 * w2
    g1, g2, g3 = _theta_inv_t(ct, st, cf, tf, n1, n2, n3)
    q1, q2, q3 = _theta_inv(ct, st, cf, tf, (g1 - b1 + tau1) / a, (g2 - b2 + tau2) / b, (g3 - b3 + tau3) / c)
    acc += (q1, q2, q3)

    # Partials: J d(xi_dd) = -Theta^T u_body, so d(xi_dd) = -Theta^-1 I^-1 u_body; column() takes u = I^-1 u_body
    # (body, rad/s^2 per unit of the perturbed state entry).
    ia, ib, ic = 1.0 / a, 1.0 / b, 1.0 / c
    ka, kb, kc = (c - b) * ia, (a - c) * ib, (b - a) * ic

    def gyro(v1: float, v2: float, v3: float) -> tuple:
        """I^-1 d(omega x I omega)/d(omega) v."""
        return ka * (w2 * v3 + w3 * v2), kb * (w3 * v1 + w1 * v3), kc * (w1 * v2 + w2 * v1)

    def column(u1: float, u2: float, u3: float) -> tuple:
        """-Theta^-1 u."""
        s13 = st * u1 - ct * u3
        return -ct * u1 - st * u3, -u2 - tf * s13, s13 / cf

    # d/d(xi_k), k = phi, theta: u_body = Theta^-T dTheta_k^T m_body + I (d(Thetadot xi_dot)/dxi_k + dTheta_k xi_dd)
    # + d(omega x I omega)/d(omega) dTheta_k xi_dot.
    e3 = (sfst * g1 + cf * g2 - sfct * g3) / cf  # Theta^-T dTheta_phi^T m_body = (-st, 0, ct) e3
    o1, o2, o3 = gyro(sfst * r3, cf * r3, -sfct * r3)
    col_phi = column(-st * e3 * ia + (cfst * r1 + sfct * r2) * r3 + sfst * q3 + o1,
                     cf * q3 - sf * r1 * r3 + o2,
                     ct * e3 * ic + (sfst * r2 - cfct * r1) * r3 - sfct * q3 + o3)
    h1, _, h3 = _theta_inv_t(ct, st, cf, tf, ct * g3 - st * g1, 0.0, -cf * (ct * g1 + st * g3))
    om1, om3 = -st * r1 - cfct * r3, ct * r1 - cfst * r3  # omega_theta; its 2nd entry is 0
    o1, o2, o3 = gyro(om1, 0.0, om3)
    col_theta = column(h1 * ia - ct * r1 * r2 + (sfct * r1 + cfst * r2) * r3 - st * q1 - cfct * q3 + o1,
                       o2,
                       h3 * ic - st * r1 * r2 + (sfst * r1 - cfct * r2) * r3 + ct * q1 - cfst * q3 + o3)
    # d/d(xi_dot_j): u_body = I d(Thetadot xi_dot)/dxi_dot_j + d(omega x I omega)/d(omega) Theta e_j.
    o1, o2, o3 = gyro(ct, 0.0, st)
    col_r1 = column(sfst * r3 - st * r2 + o1, cf * r3 + o2, ct * r2 - sfct * r3 + o3)
    col_r2 = column(om1 + ka * w3, 0.0, om3 + kc * w1)  # gyro(0, 1, 0) = (ka w3, 0, kc w1)
    o1, o2, o3 = gyro(-cfst, sf, cfct)
    col_r3 = column(sfst * r1 - cfct * r2 + o1, cf * r1 + o2, -(sfct * r1 + cfst * r2) + o3)
    # J^-1 = Theta^-1 I^-1 Theta^-T (symmetric).
    j11 = ct * ct * ia + st * st * ic
    j12 = tf * st * ct * (ia - ic)
    j13 = st * ct * (ic - ia) / cf
    j22 = tf * tf * (st * st * ia + ct * ct * ic) + ib
    j23 = -tf * (st * st * ia + ct * ct * ic) / cf
    j33 = (st * st * ia + ct * ct * ic) / (cf * cf)
    values += (col_phi[0], col_theta[0], col_r1[0], col_r2[0], col_r3[0], j11, j12, j13,
               col_phi[1], col_theta[1], col_r1[1], col_r2[1], col_r3[1], j12, j22, j23,
               col_phi[2], col_theta[2], col_r1[2], col_r2[2], col_r3[2], j13, j23, j33)
    return acc, values


def acceleration_jacobian(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """eta_dd = M^-1 (w - C eta_dot - G - A u) at the filter state x (18,) and input u (4,), and its
    analytic Jacobian d(eta_dd)/dx (6, 18)."""
    acc, values = _acceleration_terms(x.tolist(), u.tolist(), params)
    jac = np.zeros((6, 18))
    jac[_JAC_ROWS, _JAC_COLS] = values
    jac[range(3), range(12, 15)] = 1.0 / params.mass
    return np.array(acc), jac


def _taylor(x: list, u: list, dt, params: VehicleParams) -> tuple[list, np.ndarray]:
    """The state step of :func:`taylor_step` on lists of lane values: (x+ (18), F = df/dx as a (B, 18, 18) stack,
    B = 1 for floats)."""
    acc, values = _acceleration_terms(x, u, params)
    r1, r2, r3 = x[9:12]
    a4, a5, a6 = acc[3:]
    v = values
    # F f in the velocity rows (w is constant): d(eta_dd)/d(eta) eta_dot + d(eta_dd)/d(eta_dot) eta_dd.
    jerk = (v[0] * r1 + v[1] * r2 + v[2] * r3, v[3] * r1 + v[4] * r2 + v[5] * r3, v[6] * r1 + v[7] * r2 + v[8] * r3,
            v[9] * r1 + v[10] * r2 + v[11] * a4 + v[12] * a5 + v[13] * a6,
            v[17] * r1 + v[18] * r2 + v[19] * a4 + v[20] * a5 + v[21] * a6,
            v[25] * r1 + v[26] * r2 + v[27] * a4 + v[28] * a5 + v[29] * a6)
    half = 0.5 * dt * dt
    x_next = [p + (dt * q + half * w) for p, q, w in zip(x[:6], x[6:12], acc)]
    x_next += [q + (dt * w + half * j) for q, w, j in zip(x[6:12], acc, jerk)]
    x_next += x[12:]
    entries = values + [1.0 / params.mass] * 3
    if lanes.is_lanes(dt):
        f_jac = np.repeat(_F_TEMPLATE[None], len(dt), axis=0)
        f_jac.reshape(len(dt), 324)[:, _F_INDEX] = lanes.stack(entries).T
    else:
        f_jac = _F_TEMPLATE.copy()
        f_jac.put(_F_INDEX, entries)
        f_jac = f_jac[None]
    return x_next, f_jac


def _dt_stack(dt) -> np.ndarray:
    """dt as the kernels' (B,) float64 array (B = 1 for one filter)."""
    return np.ascontiguousarray(dt, dtype=float).reshape(-1)


def taylor_step(x: np.ndarray, u: np.ndarray, dt: float, params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """(x+, Phi): the second-order Taylor step of the module docstring over dt with u held; Phi = 1 + F (dt 1 +
    dt^2/2 F) is the kernels' (ekf_kernels.transition)."""
    x_next, f_jac = _taylor(x.tolist(), u.tolist(), dt, params)
    return np.array(x_next), _kernels().transition(f_jac, _dt_stack(dt))[0]


class _Noise:
    """The diagonals q (18,) of Q = diag(q) dt and r (12,) of R, and P0 (18, 18) of an EkfConfig: constants in one
    object, which lanes.snapshot and keep_where pass over (they merge arrays per lane)."""

    def __init__(self, config: EkfConfig) -> None:
        self.q = np.array(config.q_eta + config.q_eta_dot + config.q_wrench)
        self.r = np.array(config.r_eta + config.r_eta_dot)
        self.p0 = np.diag(np.concatenate([self.r, config.p0_wrench]))


class ExtendedKalmanFilter:
    """EKF on [eta, eta_dot, w]; see the module docstring. Construct with :func:`make_estimator` or directly.

    dt is the nominal sample period (validated for the interface); every step uses the measured dt.
    """

    def __init__(self, params: VehicleParams = VehicleParams(), dt: float = 0.01,
                 config: EkfConfig = EkfConfig()) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0 s, got {dt}")
        self.params, self.dt, self.config, self.name = params, dt, config, "ekf"
        self._noise = _Noise(config)
        self._kernels = _kernels()
        self.reset()

    def reset(self) -> None:
        self._t: float | np.ndarray | None = None
        self._x = np.zeros(18)
        self._p = self._noise.p0.copy()
        self._nis = math.nan

    def update(self, t: float | np.ndarray, eta, eta_dot, u) -> np.ndarray:
        """One predict-correct step (see WrenchEstimator); returns [f_ex (world, N), M_body (body, N m)]."""
        dt, eta, eta_dot, u = check_sample(self._t, t, eta, eta_dot, u)
        first = self._t is None
        self._t = sample_time(t)
        if first:
            self._x = lanes.stack(eta + eta_dot + [0.0] * 6)
            self._p = np.broadcast_to(self._noise.p0, (*np.shape(t), 18, 18)).copy()
            return np.zeros((6, *np.shape(t)))
        x, f_jac = _taylor(lanes.rows(self._x), u, dt, self.params)
        x = self._correct(x, f_jac, dt, eta + eta_dot)
        self._x = np.array(x)
        roll, pitch = x[3], x[4]
        ops = lanes.of(roll)
        cf = ops.cos(roll)
        m_body = _theta_inv_t(ops.cos(pitch), ops.sin(pitch), cf, ops.sin(roll) / cf, *x[15:])
        return np.array(x[12:15] + list(m_body))

    def _correct(self, x: list, f_jac: np.ndarray, dt, z: list) -> list:
        """Covariance step (predict and correct, ekf_kernels.predict_correct) and measurement update of the
        predicted x (18) with z = [eta, eta_dot]; sets P and nis, returns x."""
        innovation = [zi - xi for zi, xi in zip(z, x)]
        innovation[3:6] = [wrap_angle(a) for a in innovation[3:6]]
        one = self._p.ndim == 2
        y = np.array([innovation]) if one else np.ascontiguousarray(lanes.stack(innovation).T)
        p, dx_nis = self._kernels.predict_correct(self._p[None] if one else self._p, f_jac, _dt_stack(dt),
                                                  self._noise.q, self._noise.r, y)
        if one:
            self._p, (*dx, self._nis) = p[0], dx_nis[0].tolist()
        else:
            self._p, (*dx, self._nis) = p, dx_nis.T
        x = [xi + d for xi, d in zip(x, dx)]
        x[3:6] = [wrap_angle(a) for a in x[3:6]]
        return x

    def diagnostics(self) -> dict[str, float]:
        """trace_p_wrench: trace of the wrench covariance (mixed N^2 and (N m)^2); nis: normalized innovation
        squared of the last update (chi^2 with 12 dof when consistent; nan before the first update). Arrays (B,)
        on lanes."""
        trace = np.trace(self._p[..., 12:, 12:], axis1=-2, axis2=-1)
        return {"trace_p_wrench": trace if trace.ndim else float(trace), "nis": self._nis}
