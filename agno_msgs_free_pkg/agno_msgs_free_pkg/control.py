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

import errno
import functools
import math
import os
from dataclasses import dataclass

import numpy as np

from .bounds import Bound, check_fields
from .model import VehicleParams, wrap_angle  # noqa: F401 (wrap_angle: imported from here too)


@dataclass(frozen=True)
class Reference:
    """Reference trajectory in eta coordinates: eta (m, rad), eta_dot, eta_ddot, each (6,) in world ENU / ZXY.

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


@functools.cache
def _kernels():
    """The compiled update (control_kernels), imported and loaded when the first controller is built: before a node
    subscribes, so that no sample waits on numba (measured: its import ~0.7 s, then ~0.7 s for the first cached
    kernel a process loads and ~0.02-0.08 s for these after another's; compiling them on a fresh install ~5.5 s)."""
    from . import control_kernels
    control_kernels.warm_up(control_kernels.constants(VehicleParams(), PositionGains(), AttitudeGains()))
    return control_kernels


def _overflow() -> OverflowError:
    """The error Python's float ``**`` raises on overflow."""
    return OverflowError(errno.ERANGE, os.strerror(errno.ERANGE))


def sig(x: float, a: float) -> float:
    """|x|^a sign(x) (control_kernels.sig); OverflowError as Python's ``**`` where |x|^a overflows."""
    value, overflowed = _kernels().sig(float(x), float(a))
    if overflowed:
        raise _overflow()
    return value


class FlightController:
    """Position (adaptive backstepping) + attitude (NFTSMC) control: measured state and reference ->
    desired total [T, tau_x, tau_y, tau_z] (N, N m, body FLU).

    An update is one compiled kernel (control_kernels.update, its one lane); the running state is kept as lists of
    floats; test_control_kernels checks the kernel against the vector forms of the module docstring."""

    def __init__(self, params: VehicleParams = VehicleParams(), position: PositionGains = PositionGains(),
                 attitude: AttitudeGains = AttitudeGains()) -> None:
        self.params, self.position_gains, self.attitude_gains = params, position, attitude
        self._kernels = _kernels()
        self._gains = self._kernels.constants(params, position, attitude)  # the kernel's (34,): rigid body and gains
        self.reset()

    def reset(self) -> None:
        self._disturbance = [0.0] * 3
        self._tilt: list | None = None  # command filter state [phi, theta, phi_dot, theta_dot]
        self._t: float | np.ndarray | None = None

    @property
    def disturbance(self) -> np.ndarray:
        """The adapted disturbance d^ (world ENU, N), (3,)."""
        return np.array(self._disturbance)

    @disturbance.setter
    def disturbance(self, value) -> None:
        self._disturbance = np.asarray(value, dtype=float).reshape(3).tolist()

    def healthy(self) -> bool:
        """Whether the running state (adapted disturbance, tilt command filter, time) is finite."""
        return math.isfinite(sum(self._disturbance) + sum(self._tilt or ()) + (0.0 if self._t is None else self._t))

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

    def update(self, t: float, eta: np.ndarray, eta_dot: np.ndarray, ref: Reference) -> np.ndarray:
        """Desired [T (N), tau (N m, body FLU)] (4,) at time t (s) for the measured eta, eta_dot (6,) and the
        reference.

        Raises where Python's float math does (the controller node resets on an ArithmeticError): ValueError for an
        infinite measured or reference angle (math.sin, cos: after t and d^ advanced, not the tilt filter),
        OverflowError where a power of the NFTSMC overflows from finite values (``**``: after the whole state
        advanced)."""
        first = self._t is None
        state = np.array([t, 0.0 if first else self._t, *self._disturbance, *(self._tilt or (0.0,) * 4)],
                         dtype=float)[:, None]
        vectors = (eta, eta_dot, ref.eta, ref.eta_dot, ref.eta_ddot)
        signals = np.concatenate(vectors)[:, None]
        if signals.shape != (30, 1):
            raise ValueError("FlightController.update: eta, eta_dot and the reference's arrays (6,), got "
                             f"{[np.shape(v) for v in vectors]}")
        if signals.dtype != np.float64:
            signals = signals.astype(float)
        kernels, out = self._kernels, np.empty((13, 1))
        kernels.update(state, signals, first, self._gains, out)
        self._t, *state, status = out[4:, 0].tolist()
        self._disturbance = state[:3]
        if status == kernels.DOMAIN:
            raise ValueError("math domain error")
        self._tilt = state[3:]
        if status == kernels.OVERFLOW:
            raise _overflow()
        return out[:4, 0]

    @staticmethod
    def _tilt_from_force(force, yaw: float) -> tuple[float, float]:
        """(phi, theta) that point body z along the world force (3,) at the yaw (control_kernels.tilt_from_force)."""
        fx, fy, fz = np.asarray(force, dtype=float).tolist()
        return _kernels().tilt_from_force(fx, fy, fz, float(yaw))
