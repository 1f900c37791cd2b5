"""The one interface every wrench estimator implements, and the shared input checks."""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from ..model import check_attitude


@runtime_checkable
class WrenchEstimator(Protocol):
    """Estimates the external wrench of paper eq. 5 from measured motion and the applied input.

    update(t, eta, eta_dot, u):
      t: sample time (s), strictly increasing between resets.
      eta: [x, y, z, phi, theta, psi] (world ENU m, ZXY Euler rad).
      eta_dot: d(eta)/dt (m/s, Euler rates rad/s; not body rates).
      u: [T, tau_x, tau_y, tau_z] (N, N m, body frame) applied over (t_prev, t].
    Returns [f_ex (world, N), M_ex (body, N m)], shape (6,). The first call after construction or
    reset() only initializes and returns the initial estimate (zeros). A refused sample (see check_sample)
    raises ValueError and leaves the state unchanged.
    diagnostics() returns named scalars for monitoring (gain, time constant, ...).
    """

    name: str

    def reset(self) -> None: ...

    def update(self, t: float, eta: np.ndarray, eta_dot: np.ndarray, u: np.ndarray) -> np.ndarray: ...

    def diagnostics(self) -> dict[str, float]: ...


def _total(t, eta: list, eta_dot: list, u: list) -> float:
    """Every value finite is their sum finite (nan and inf propagate; cheaper than an isfinite per value)."""
    return t + sum(eta) + sum(eta_dot) + sum(u)


def check_sample(t_prev: float | None, t: float, eta, eta_dot, u) -> tuple[float, list, list, list]:
    """Validate one sample; returns (dt or 0.0 on the first call, eta, eta_dot, u) as lists of Python floats.

    Raises ValueError with the reason: non-finite values, wrong shapes, time not increasing, or (the subclass
    model.SingularAttitudeError) a roll within the ZXY singular band, where no estimate is computed.
    """
    eta = np.asarray(eta, dtype=float)
    eta_dot = np.asarray(eta_dot, dtype=float)
    u = np.asarray(u, dtype=float)
    if eta.shape != (6,) or eta_dot.shape != (6,) or u.shape != (4,):
        raise ValueError(f"expected eta (6,), eta_dot (6,), u (4,); got {eta.shape}, {eta_dot.shape}, {u.shape}")
    eta, eta_dot, u = eta.tolist(), eta_dot.tolist(), u.tolist()
    if not math.isfinite(_total(float(t), eta, eta_dot, u)):
        raise ValueError("non-finite input sample")
    check_attitude(eta[3])
    if t_prev is None:
        return 0.0, eta, eta_dot, u
    dt = float(t) - t_prev
    if dt <= 0:
        raise ValueError(f"time must increase: t={float(t)} after t={t_prev}; call reset() after a time jump")
    return dt, eta, eta_dot, u
