"""Flight control: adaptive backstepping position control and NFTSMC attitude control.

Following the authors' cited works (Naser et al., Results in Engineering 2025; ACC 2025) in structure;
the equations below are our derivation for the integrated model of eq. 5 / eq. 13 (errata 4-6).

Position (world ENU), per axis vector form, with m p_dd = F - m g e3 + d (d: push and model error):
    e1 = p - p_r,  e2 = v - v_r + c1 e1
    F  = m (a_r - c1 (v - v_r) - e1 - c2 e2) + m g e3 - d^
    d^_dot = gamma (e2 - sigma d^),  |d^_i| <= d_max
With V = |e1|^2/2 + |e2|^2/2 + |d - d^|^2 / (2 gamma m):  V_dot = -c1 |e1|^2 - c2 |e2|^2 (sigma = 0, d const),
so the loop is stable and d^ absorbs a constant push. Thrust T = F . (R e3); the desired tilt points body z
along F (limited to ``max_tilt``), with yaw from the reference; the ZXY angles follow from
b = Rz(psi_r)^T F/|F| = [s(theta), -s(phi) c(theta), c(phi) c(theta)].

Attitude (Euler coordinates, J xi_dd + C_r xi_dot = Theta^T tau), per axis with e = xi - xi_d:
    s = e + alpha sig(e)^g1 + beta sig(e_dot)^g2,     sig(x)^a = |x|^a sign(x),  g1 > g2, 1 < g2 < 2
    xi_dd_cmd = xi_dd_d - sig(e_dot)^(2-g2) (1 + alpha g1 |e|^(g1-1)) / (beta g2) - k1 s - k2 sig(s)^rho
    tau = Theta^-T (J xi_dd_cmd + C_r xi_dot) = I (Theta xi_dd_cmd + Thetadot xi_dot) + omega x I omega
so s_dot = beta g2 |e_dot|^(g2-1) (-k1 s - k2 sig(s)^rho): s reaches 0 and e then converges in finite
time (nonsingular: no negative powers of e_dot). xi_d, xi_d_dot, xi_dd_d come from a critically damped
second-order command filter on the tilt commands (command-filtered backstepping).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from . import lanes
from .bounds import Bound, check_fields
from .model import VehicleParams, body_torque, wrap_angle


@dataclass(frozen=True)
class Reference:
    """Reference trajectory in eta coordinates: eta (m, rad), eta_dot, eta_ddot, each (6,) in world ENU / ZXY, or
    (6, B) for B lanes (lanes.py).

    Only x, y, z and psi are commanded; phi and theta entries are zero (the position loop sets the tilt).
    """

    eta: np.ndarray
    eta_dot: np.ndarray
    eta_ddot: np.ndarray

    @classmethod
    def hold(cls, eta: np.ndarray) -> Reference:
        pose = np.zeros(6)
        pose[[0, 1, 2, 5]] = np.asarray(eta, dtype=float)[[0, 1, 2, 5]]
        return cls(pose, np.zeros(6), np.zeros(6))


def sig(x: float | np.ndarray, a: float, ops: ModuleType = lanes.floats) -> float | np.ndarray:
    """|x|^a sign(x) of a float, or per lane with ops=lanes."""
    return ops.copysign(ops.power(abs(x), a), x)


_GAIN = "a gain this large turns one sample of sensor noise into a saturated command"
POSITION_BOUNDS = {
    "c1": Bound(1e-2, 100.0, "1/s", f"backstepping gain; > 0 for stability; {_GAIN}"),
    "c2": Bound(1e-2, 100.0, "1/s", f"backstepping gain; > 0 for stability; {_GAIN}"),
    "gamma": Bound(1e-6, 1e3, "", "disturbance adaptation rate; > 0; beyond 1e3 one noisy sample winds d^ up"),
    "sigma": Bound(0.0, 100.0, "1/s", "adaptation leakage (0 = none); 100/s forgets within a step"),
    "d_max": Bound(1e-3, 1e3, "N", "bound of each adapted disturbance component; 1e3 N is beyond any vehicle here"),
    "max_tilt": Bound(0.01, 1.5, "rad", "tilt limit in (0, pi/2): at pi/2 the vertical force vanishes"),
}


@dataclass(frozen=True)
class PositionGains:
    """Adaptive backstepping gains: c1, c2 (1/s, per axis), gamma (adaptation rate, N s/m per s),
    sigma (leakage, 1/s), d_max (bound on the adapted force, N), max_tilt (rad)."""

    c1: tuple[float, float, float] = (1.2, 1.2, 2.0)
    c2: tuple[float, float, float] = (2.0, 2.0, 3.0)
    gamma: float = 2.0
    sigma: float = 0.02
    d_max: float = 30.0
    max_tilt: float = 0.6

    def __post_init__(self) -> None:
        check_fields(self, POSITION_BOUNDS, dict.fromkeys(("c1", "c2"), 3))


ATTITUDE_BOUNDS = {
    "alpha": Bound(1e-3, 1e3, "", f"NFTSMC surface weight; > 0 (the surface must contain e); {_GAIN}"),
    "beta": Bound(1e-3, 1e3, "", "NFTSMC rate weight; the equivalent control divides by beta g2"),
    # g1 bounded: |e|^g1 explodes for errors above 1 rad (float overflow past g1 ~ 620 at e = pi); the NFTSMC
    # literature uses g1 of 1.5-3.
    "g1": Bound(1.01, 10.0, "", "NFTSMC exponent, > g2; |e|^g1 grows without bound for errors above 1 rad"),
    "g2": Bound(1.01, 1.99, "", "NFTSMC exponent in (1, 2): |e_dot|^(2 - g2) and |e_dot|^(g2 - 1) stay nonsingular"),
    "k1": Bound(1e-3, 1e4, "1/s^2", f"NFTSMC reaching gain; > 0 for the reaching law; {_GAIN}"),
    "k2": Bound(1e-3, 1e4, "1/s^2", f"NFTSMC reaching gain; > 0 for finite-time reaching; {_GAIN}"),
    "rho": Bound(0.01, 0.99, "", "NFTSMC reaching exponent in (0, 1)"),
    "filter_bandwidth": Bound(0.1, 50.0, "rad/s", "tilt command filter: the semi-implicit update is stable for "
                              "wn dt up to ~1, so 50 rad/s keeps it stable for control periods up to 20 ms"),
    "max_angular_acceleration": Bound(1e-3, 1e3, "rad/s^2", "bound on the commanded Euler accelerations; 1e3 is "
                                      "beyond any multirotor's torque authority"),
}


@dataclass(frozen=True)
class AttitudeGains:
    """NFTSMC gains per axis (phi, theta, psi): alpha, beta (>0), g1 > g2 in (1, 2), k1 (1/s^2 per rad... ),
    k2, rho in (0, 1); filter_bandwidth: command filter natural frequency (rad/s); max_angular_acceleration:
    bound on the commanded Euler accelerations (rad/s^2), set below the rotors' authority per axis."""

    alpha: tuple[float, float, float] = (1.0, 1.0, 1.0)
    beta: tuple[float, float, float] = (0.25, 0.15, 1.2)
    g1: float = 1.5
    g2: float = 1.2
    k1: tuple[float, float, float] = (36.0, 100.0, 1.5)
    k2: tuple[float, float, float] = (1.0, 2.0, 0.1)
    rho: float = 0.7
    filter_bandwidth: float = 10.0
    max_angular_acceleration: tuple[float, float, float] = (6.0, 40.0, 0.25)

    def __post_init__(self) -> None:
        check_fields(self, ATTITUDE_BOUNDS, dict.fromkeys(("alpha", "beta", "k1", "k2", "max_angular_acceleration"), 3))
        if not self.g2 < self.g1:
            raise ValueError(f"AttitudeGains: need g1 > g2, got g1={self.g1}, g2={self.g2}")


class FlightController:
    """Position (adaptive backstepping) + attitude (NFTSMC) control: measured state and reference ->
    desired total [T, tau_x, tau_y, tau_z] (N, N m, body FLU).

    The update is written in Python floats (no small numpy arrays): it runs at every control step of the ROS node
    and of every offline run; test_kernels_speedup checks it against the vector forms of the module docstring."""

    def __init__(self, params: VehicleParams = VehicleParams(), position: PositionGains = PositionGains(),
                 attitude: AttitudeGains = AttitudeGains()) -> None:
        self.params, self.position_gains, self.attitude_gains = params, position, attitude
        self._c1, self._c2 = tuple(position.c1), tuple(position.c2)
        self._alpha, self._beta = tuple(attitude.alpha), tuple(attitude.beta)
        self._k1, self._k2 = tuple(attitude.k1), tuple(attitude.k2)
        self._acc_max = tuple(attitude.max_angular_acceleration)
        self._tan_tilt = math.tan(position.max_tilt)
        self.reset()

    def reset(self) -> None:
        self._disturbance = [0.0] * 3
        self._tilt: list | None = None  # command filter state [phi, theta, phi_dot, theta_dot]
        self._t: float | None = None

    @property
    def disturbance(self) -> np.ndarray:
        """The adapted disturbance d^ (world ENU, N), (3,)."""
        return np.array(self._disturbance)

    @disturbance.setter
    def disturbance(self, value) -> None:
        self._disturbance = np.asarray(value, dtype=float).reshape(3).tolist()

    def healthy(self) -> bool | np.ndarray:
        """Whether the running state (adapted disturbance, tilt command filter, time) is finite (per lane)."""
        return lanes.isfinite(sum(self._disturbance) + sum(self._tilt or ()) + (0.0 if self._t is None else self._t))

    def with_gains(self, position: PositionGains, attitude: AttitudeGains) -> FlightController:
        """A controller with new gains that continues this one's state (the adapted disturbance, re-clipped to
        the new d_max on its next update, the tilt command filter and the last update time) if it is healthy;
        a non-finite state is not carried over (the new controller starts afresh)."""
        new = FlightController(self.params, position, attitude)
        if self.healthy():
            new._disturbance = list(self._disturbance)
            new._tilt = None if self._tilt is None else list(self._tilt)
            new._t = self._t
        return new

    def update(self, t: float | np.ndarray, eta: np.ndarray, eta_dot: np.ndarray, ref: Reference) -> np.ndarray:
        """Desired [T (N), tau (N m, body FLU)] (4,) at time t (s) for the measured eta, eta_dot (6,) and the
        reference; or (4, B) for B lanes: t (B,), eta, eta_dot and the reference's arrays (6, B)."""
        if type(t) is np.ndarray and t.ndim:
            ops = lanes
        else:  # a numpy scalar time would turn every state update below into slow numpy-scalar arithmetic
            ops, t = lanes.floats, float(t)
        dt = 0.0 if self._t is None else ops.maximum(0.0, t - self._t)
        self._t = t
        eta, eta_dot = ops.rows(np.asarray(eta, dtype=float)), ops.rows(np.asarray(eta_dot, dtype=float))
        r_eta, r_dot, r_ddot = ops.rows(ref.eta), ops.rows(ref.eta_dot), ops.rows(ref.eta_ddot)
        force = self._position(ops, dt, eta, eta_dot, r_eta, r_dot, r_ddot)
        xi, xi_dot = eta[3:], eta_dot[3:]
        phi, theta, psi = xi
        sf, cf, st, ct, sp, cp = ops.sin(phi), ops.cos(phi), ops.sin(theta), ops.cos(theta), ops.sin(psi), ops.cos(psi)
        # T = F . (R e3): thrust along the current body z.
        body_z = (cp * st + sp * sf * ct, sp * st - cp * sf * ct, cf * ct)
        thrust = ops.maximum(0.0, force[0] * body_z[0] + force[1] * body_z[1] + force[2] * body_z[2])
        tilt_cmd = self._tilt_from_force(force, r_eta[5], ops)
        xi_d, xi_d_dot, xi_d_ddot = self._filter(ops, dt, tilt_cmd, r_eta, r_dot, r_ddot)
        return np.array([thrust, *self._attitude(ops, xi, xi_dot, xi_d, xi_d_dot, xi_d_ddot)])

    def _position(self, ops: ModuleType, dt, eta: list, eta_dot: list, r_eta: list, r_dot: list, r_ddot: list) -> list:
        """World force F (N) of the adaptive backstepping law, tilt-limited; advances d^ by dt (s)."""
        g, m = self.position_gains, self.params.mass
        force, disturbance = [], []
        for i in range(3):
            e_v = eta_dot[i] - r_dot[i]
            e1 = eta[i] - r_eta[i]
            e2 = e_v + self._c1[i] * e1
            d = self._disturbance[i]
            d = ops.minimum(ops.maximum(d + dt * (g.gamma * (e2 - g.sigma * d)), -g.d_max), g.d_max)
            disturbance.append(d)
            force.append(m * (r_ddot[i] - self._c1[i] * e_v - e1 - self._c2[i] * e2) - d)
        self._disturbance = disturbance
        # Keep thrust up and tilt bounded: scale the horizontal demand, never the vertical.
        force[2] = ops.maximum(force[2] + m * self.params.g, 0.2 * m * self.params.g)
        horizontal = ops.hypot(force[0], force[1])
        limit = self._tan_tilt * force[2]
        over = horizontal > limit
        if over is not False:  # lanes, or one run over the limit
            scale = ops.where(over, limit / ops.where(over, horizontal, 1.0), 1.0)  # x 1.0 leaves a value as it is
            force[0], force[1] = force[0] * scale, force[1] * scale
        return force

    @staticmethod
    def _tilt_from_force(force, yaw, ops: ModuleType = lanes.floats) -> tuple:
        c, s = ops.cos(yaw), ops.sin(yaw)
        bx = c * force[0] + s * force[1]
        by = -s * force[0] + c * force[1]
        bz = force[2]
        return ops.atan2(-by, bz), ops.atan2(bx, ops.hypot(by, bz))

    def _filter(self, ops: ModuleType, dt, tilt_cmd: tuple, r_eta: list, r_dot: list, r_ddot: list):
        """Critically damped 2nd-order command filter on (phi, theta); yaw comes from the reference."""
        wn = self.attitude_gains.filter_bandwidth
        if self._tilt is None:
            self._tilt = [*tilt_cmd, 0.0, 0.0]
        angle, rate = self._tilt[:2], self._tilt[2:]
        # Semi-implicit Euler keeps the filter stable for wn dt up to ~1.
        rate = [r + dt * (wn * wn * (c - a) - 2 * wn * r) for a, r, c in zip(angle, rate, tilt_cmd)]
        angle = [a + dt * r for a, r in zip(angle, rate)]
        state, step = [*angle, *rate], dt > 0
        if step is not True:  # lanes, or one run whose time did not advance: those keep their filter state
            state = [ops.where(step, new, old) for new, old in zip(state, self._tilt)]
        self._tilt = state
        angle, rate = state[:2], state[2:]
        accel = [wn * wn * (c - a) - 2 * wn * r for a, r, c in zip(angle, rate, tilt_cmd)]
        return [*angle, r_eta[5]], [*rate, r_dot[5]], [*accel, r_ddot[5]]

    def _attitude(self, ops: ModuleType, xi: list, xi_dot: list, xi_d: list, xi_d_dot: list, xi_d_ddot: list) -> list:
        g = self.attitude_gains
        g1, g2 = g.g1, g.g2
        xi_ddot_cmd = []
        for i in range(3):
            e = xi[i] - xi_d[i]
            if i == 2:
                e = wrap_angle(e)
            e_dot = xi_dot[i] - xi_d_dot[i]
            alpha, beta = self._alpha[i], self._beta[i]
            s = e + alpha * sig(e, g1, ops) + beta * sig(e_dot, g2, ops)
            equivalent = sig(e_dot, 2 - g2, ops) * (1 + alpha * g1 * ops.power(abs(e), g1 - 1)) / (beta * g2)
            cmd = xi_d_ddot[i] - equivalent - self._k1[i] * s - self._k2[i] * sig(s, g.rho, ops)
            # Stay inside what the rotors can deliver: a saturated NFTSMC loses its reaching property and
            # drags the position loop with it.
            xi_ddot_cmd.append(ops.minimum(ops.maximum(cmd, -self._acc_max[i]), self._acc_max[i]))
        return body_torque(xi, xi_dot, xi_ddot_cmd, self.params.inertia, ops)
