"""The flight controller's update (control.py's docstring), compiled (numba): one implementation for one run and for
B lanes.

Arrays are lanes last, as in lanes.py: the running state (8, B) [last t, d^ (3), tilt filter (4)], the signals
(30, B) [eta, eta_dot, reference eta, eta_dot, eta_ddot], the command (4, B) [T, tau_body]; one run is B = 1. Each lane
runs the scalar expressions of the Python forms they replaced (FlightController.update in Python floats: the same
operations in the same order, builtin min/max, CPython's math.hypot), bit for bit, so a lane's bits do not depend
on B. Why: ~40 float operations and math calls per axis cost ~17 us per update for one run, and ~1.3 us per lane in
numpy calls on (B,) arrays (now ~6.5 us, most of it the Python around the call, and ~0.7 us: 15 pow per lane).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .estimators.ekf_kernels import wrap_angle
from .kernel_support import JIT, builtin_max, builtin_min

# The constants vector (:func:`constants`): rigid body, position gains, attitude gains.
MASS, G, INERTIA = 0, 1, 2  # INERTIA..INERTIA + 2: Ixx, Iyy, Izz
C1, C2, GAMMA, SIGMA, D_MAX, TAN_TILT = 5, 8, 11, 12, 13, 14  # C1, C2: 3 each
WN, ALPHA, BETA, G1, G2, K1, K2, RHO, ACC_MAX = 15, 16, 19, 22, 23, 24, 27, 30, 31  # ALPHA, BETA, K1, K2, ACC_MAX: 3


def constants(params, position, attitude) -> np.ndarray:
    """The kernels' constants (34,) of a VehicleParams, PositionGains and AttitudeGains (control.py)."""
    return np.array([params.mass, params.g, *params.inertia, *position.c1, *position.c2, position.gamma,
                     position.sigma, position.d_max, math.tan(position.max_tilt), attitude.filter_bandwidth,
                     *attitude.alpha, *attitude.beta, attitude.g1, attitude.g2, *attitude.k1, *attitude.k2,
                     attitude.rho, *attitude.max_angular_acceleration], dtype=float)


@numba.njit(**JIT)
def hypot(x: float, y: float) -> float:
    """CPython 3.11's math.hypot(x, y) (Modules/mathmodule.c, vector_norm), step for step: libm's hypot, which numba
    calls, differs from it in the last bit now and then."""
    ax, ay = abs(x), abs(y)
    largest = 0.0
    if ax > largest:
        largest = ax
    if ay > largest:
        largest = ay
    if math.isinf(largest):
        return largest
    if math.isnan(ax) or math.isnan(ay):
        return math.nan
    if largest == 0.0:
        return largest
    _, max_e = math.frexp(largest)
    csum, frac1, frac2, frac3 = 1.0, 0.0, 0.0, 0.0
    if max_e < -1023:  # subnormal: divide by the largest instead of scaling
        for v in (ax, ay):
            x = v / largest
            x = x * x
            old = csum
            csum += x
            frac1 += (old - csum) + x
        return largest * math.sqrt(csum - 1.0 + frac1)
    t27 = 134217729.0  # 2^27 + 1: Veltkamp's split
    scale = math.ldexp(1.0, -max_e)
    for v in (ax, ay):
        x = v * scale
        t = x * t27
        hi = t - (t - x)
        lo = x - hi
        x = hi * hi
        old = csum
        csum += x
        frac1 += (old - csum) + x
        x = 2.0 * hi * lo
        old = csum
        csum += x
        frac2 += (old - csum) + x
        frac3 += lo * lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
    x = h
    t = x * t27
    hi = t - (t - x)
    lo = x - hi
    x = -hi * hi
    old = csum
    csum += x
    frac1 += (old - csum) + x
    x = -2.0 * hi * lo
    old = csum
    csum += x
    frac2 += (old - csum) + x
    x = -lo * lo
    old = csum
    csum += x
    frac3 += (old - csum) + x
    x = csum - 1.0 + (frac1 + frac2 + frac3)
    return (h + x / (2.0 * h)) / scale


@numba.njit(**JIT)
def sig(x: float, a: float) -> tuple[float, bool]:
    """(|x|^a sign(x), whether |x|^a overflowed from a finite |x|: Python's ``**`` raises OverflowError there)."""
    base = abs(x)
    p = base ** a
    return math.copysign(p, x), p == math.inf and base != math.inf


@numba.njit(**JIT)
def tilt_from_force(fx: float, fy: float, fz: float, yaw: float) -> tuple[float, float]:
    """(phi, theta) that point body z along the world force F at the yaw: b = Rz(yaw)^T F, phi = atan2(-b_y, b_z),
    theta = atan2(b_x, |(b_y, b_z)|)."""
    c, s = math.cos(yaw), math.sin(yaw)
    bx = c * fx + s * fy
    by = -s * fx + c * fy
    return math.atan2(-by, fz), math.atan2(bx, hypot(by, fz))


@numba.njit(**JIT)
def body_torque(k: np.ndarray, sf: float, cf: float, st: float, ct: float, dphi: float, dtheta: float, dpsi: float,
                ddphi: float, ddtheta: float, ddpsi: float) -> tuple[float, float, float]:
    """model.body_torque: tau = I (Theta xi_dd + Thetadot xi_dot) + omega x I omega (N m) for the Euler rates and
    accelerations at roll/pitch sines and cosines sf, cf, st, ct; the inertia is k's."""
    a, b, c = k[INERTIA], k[INERTIA + 1], k[INERTIA + 2]
    w1, w2, w3 = ct * dphi - cf * st * dpsi, dtheta + sf * dpsi, st * dphi + cf * ct * dpsi
    # omega_dot = Theta xi_ddot + Thetadot xi_dot
    v1 = ct * ddphi - cf * st * ddpsi - st * dtheta * dphi + (sf * st * dphi - cf * ct * dtheta) * dpsi
    v2 = ddtheta + sf * ddpsi + cf * dphi * dpsi
    v3 = st * ddphi + cf * ct * ddpsi + ct * dtheta * dphi - (sf * ct * dphi + cf * st * dtheta) * dpsi
    return a * v1 + (c - b) * w2 * w3, b * v2 + (a - c) * w3 * w1, c * v3 + (b - a) * w1 * w2


@numba.njit(**JIT)
def _position_axis(state: np.ndarray, signals: np.ndarray, k: np.ndarray, b: int, i: int, dt: float
                   ) -> tuple[float, float]:
    """Axis i of the adaptive backstepping law at lane b: (d^ advanced by dt within +-d_max, the force F_i (N))."""
    e_v = signals[6 + i, b] - signals[18 + i, b]
    e1 = signals[i, b] - signals[12 + i, b]
    e2 = e_v + k[C1 + i] * e1
    d = state[2 + i, b]
    d = builtin_min(builtin_max(d + dt * (k[GAMMA] * (e2 - k[SIGMA] * d)), -k[D_MAX]), k[D_MAX])
    return d, k[MASS] * (signals[24 + i, b] - k[C1 + i] * e_v - e1 - k[C2 + i] * e2) - d


@numba.njit(**JIT)
def _attitude_axis(k: np.ndarray, i: int, e: float, e_dot: float, xi_d_ddot: float) -> tuple[float, bool]:
    """Axis i of the NFTSMC: (the commanded Euler acceleration within +-max_angular_acceleration, whether a power
    overflowed) for the error e (wrapped for yaw), its rate e_dot and the filtered command's acceleration."""
    alpha, beta, g1, g2 = k[ALPHA + i], k[BETA + i], k[G1], k[G2]
    p1, o1 = sig(e, g1)
    p2, o2 = sig(e_dot, g2)
    s = e + alpha * p1 + beta * p2
    p3, o3 = sig(e_dot, 2 - g2)
    base = abs(e)
    p4 = base ** (g1 - 1)
    equivalent = p3 * (1 + alpha * g1 * p4) / (beta * g2)
    p5, o5 = sig(s, k[RHO])
    cmd = xi_d_ddot - equivalent - k[K1 + i] * s - k[K2 + i] * p5
    # Stay inside what the rotors can deliver: a saturated NFTSMC loses its reaching property and drags the position
    # loop with it.
    bound = k[ACC_MAX + i]
    return builtin_min(builtin_max(cmd, -bound), bound), o1 or o2 or o3 or (p4 == math.inf and base != math.inf) or o5


# Where Python's float math raises and these give inf or nan (FlightController.update raises for one run, as its
# float form did; the controller node resets on an ArithmeticError):
OVERFLOW = 1  # a power overflowed from finite values (``**``: OverflowError, after the whole state was advanced)
DOMAIN = 2  # sin or cos of an infinite angle (ValueError, after t and d^ were advanced, before the tilt filter)


@numba.njit(**JIT)
def _lane(state: np.ndarray, signals: np.ndarray, first: bool, k: np.ndarray, b: int, out: np.ndarray) -> int:
    """One lane's update (control.py's docstring) into out[:, b] (:func:`update`'s layout); returns 0, or DOMAIN or
    OVERFLOW where Python's math would raise (DOMAIN first: its sines come before the powers)."""
    t = state[0, b]
    dt = 0.0 if first else builtin_max(0.0, t - state[1, b])
    out[4, b] = t
    m, g = k[MASS], k[G]
    out[5, b], fx = _position_axis(state, signals, k, b, 0, dt)
    out[6, b], fy = _position_axis(state, signals, k, b, 1, dt)
    out[7, b], fz = _position_axis(state, signals, k, b, 2, dt)
    # Keep thrust up and tilt bounded: scale the horizontal demand, never the vertical.
    fz = builtin_max(fz + m * g, 0.2 * m * g)
    horizontal = hypot(fx, fy)
    limit = k[TAN_TILT] * fz
    if horizontal > limit:
        scale = limit / horizontal
        fx, fy = fx * scale, fy * scale
    phi, theta, psi, yaw = signals[3, b], signals[4, b], signals[5, b], signals[17, b]
    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    # T = F . (R e3): thrust along the current body z.
    thrust = builtin_max(0.0, fx * (cp * st + sp * sf * ct) + fy * (sp * st - cp * sf * ct) + fz * (cf * ct))
    # Command filter on (phi, theta), critically damped; semi-implicit Euler keeps it stable for wn dt up to ~1.
    cmd0, cmd1 = tilt_from_force(fx, fy, fz, yaw)
    wn = k[WN]
    if first:
        a0, a1, r0, r1 = cmd0, cmd1, 0.0, 0.0
    else:
        a0, a1, r0, r1 = state[5, b], state[6, b], state[7, b], state[8, b]
    if dt > 0:  # a time that did not advance keeps the filter state
        r0 = r0 + dt * (wn * wn * (cmd0 - a0) - 2 * wn * r0)
        r1 = r1 + dt * (wn * wn * (cmd1 - a1) - 2 * wn * r1)
        a0, a1 = a0 + dt * r0, a1 + dt * r1
    out[8, b], out[9, b], out[10, b], out[11, b] = a0, a1, r0, r1
    # Attitude: NFTSMC on e = xi - xi_d, xi_d = [filtered tilt, reference yaw].
    dd0, o0 = _attitude_axis(k, 0, phi - a0, signals[9, b] - r0, wn * wn * (cmd0 - a0) - 2 * wn * r0)
    dd1, o1 = _attitude_axis(k, 1, theta - a1, signals[10, b] - r1, wn * wn * (cmd1 - a1) - 2 * wn * r1)
    dd2, o2 = _attitude_axis(k, 2, wrap_angle(psi - yaw), signals[11, b] - signals[23, b], signals[29, b])
    out[0, b] = thrust
    out[1, b], out[2, b], out[3, b] = body_torque(k, sf, cf, st, ct, signals[9, b], signals[10, b], signals[11, b],
                                                  dd0, dd1, dd2)
    if math.isinf(phi) or math.isinf(theta) or math.isinf(psi) or math.isinf(yaw):
        return DOMAIN
    return OVERFLOW if o0 or o1 or o2 else 0


@numba.njit(**JIT)
def update(state: np.ndarray, signals: np.ndarray, first: bool, k: np.ndarray, out: np.ndarray) -> None:
    """FlightController.update per lane, into out (13, B): [T, tau] (4), the running state after it (8) and the
    status (0, DOMAIN or OVERFLOW); from state (9, B): [t of this update, the running state [last t, d^, tilt filter
    angles and rates] (on the first update only d^)], the signals (30, B) [eta, eta_dot, reference eta, eta_dot,
    eta_ddot] and the constants k (34,). One output array that the caller allocates: boxing each returned array
    costs ~0.6 us, more than one lane's update."""
    for b in range(signals.shape[1]):
        out[12, b] = _lane(state, signals, first, k, b, out)


def warm_up(k: np.ndarray) -> None:
    """Load (or, the first time, compile) :func:`update` for the argument types control.py passes, on one dummy
    lane (and tilt_from_force and sig, which control.py's helpers call from Python)."""
    update(np.zeros((9, 1)), np.zeros((30, 1)), True, k, np.empty((13, 1)))
    tilt_from_force(0.0, 0.0, 1.0, 0.0)
    sig(1.0, 0.5)
