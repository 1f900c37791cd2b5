"""The one interface every wrench estimator implements, and the shared input checks."""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from .. import lanes
from ..model import check_attitude, outside_singular_band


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

    Lanes (B independent runs, see lanes.py): t (B,), eta (6, B), eta_dot (6, B), u (4, B) return (6, B); the
    first call initializes every lane. Nothing is refused by value (see refused_lanes) and the caller keeps each
    lane's dt > 0; the state stays lanes.gather / scatter compatible for masked steps.
    """

    name: str

    def reset(self) -> None: ...

    def update(self, t: float, eta: np.ndarray, eta_dot: np.ndarray, u: np.ndarray) -> np.ndarray: ...

    def diagnostics(self) -> dict[str, float]: ...


# The one rule for a sample, shared by check_sample (floats) and refused_lanes (lanes): every value finite, tested as
# their sum (finite only if every term is: nan and inf propagate; cheaper than an isfinite per value), and the roll
# outside model.check_attitude's singular band (model.outside_singular_band).
def _total(t, eta: list, eta_dot: list, u: list) -> float | np.ndarray:
    return t + sum(eta) + sum(eta_dot) + sum(u)


def refused_lanes(t, eta, eta_dot, u) -> np.ndarray:
    """Per lane (t (B,), eta (6, B), eta_dot (6, B), u (4, B)): True where check_sample would refuse the sample
    (non-finite values, or a roll within the singular band). The estimators compute garbage in those lanes."""
    eta, eta_dot, u = (lanes.rows(np.asarray(v, dtype=float)) for v in (eta, eta_dot, u))
    with np.errstate(invalid="ignore"):  # cos(inf) is nan, refused either way
        finite = np.isfinite(_total(np.asarray(t, dtype=float), eta, eta_dot, u))
        return ~(finite & outside_singular_band(np.cos(eta[3])))


def sample_time(t) -> float | np.ndarray:
    """t as an estimator keeps it: a float, or for lanes a float copy (the caller may reuse its array)."""
    return np.array(t, dtype=float) if type(t) is np.ndarray and t.ndim else float(t)


def check_sample(t_prev: float | np.ndarray | None, t: float | np.ndarray, eta, eta_dot, u
                 ) -> tuple[float | np.ndarray, list, list, list]:
    """Validate one sample; returns (dt or 0.0 on the first call, eta, eta_dot, u) as lists of Python floats (the
    estimators' scalar updates run on them: arithmetic on numpy scalars costs several times more).

    Raises ValueError with the reason: non-finite values, wrong shapes, time not increasing, or (the subclass
    model.SingularAttitudeError) a roll within the ZXY singular band, where no estimate is computed.

    Lanes (B runs): t (B,), eta (6, B), eta_dot (6, B), u (4, B) give dt (B,) and lists of (B,) arrays; only the
    shapes are checked, a refused lane (see refused_lanes) computes garbage, and the caller keeps dt > 0.
    """
    if type(t) is np.ndarray and t.ndim:
        return _check_lanes(t_prev, t, eta, eta_dot, u)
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


def _check_lanes(t_prev: np.ndarray | None, t: np.ndarray, eta, eta_dot, u) -> tuple:
    # Copies: the estimators keep rows of them as state, and the caller may reuse its arrays.
    eta, eta_dot, u = (np.array(v, dtype=float) for v in (eta, eta_dot, u))
    b = len(t)
    if t.ndim != 1 or eta.shape != (6, b) or eta_dot.shape != (6, b) or u.shape != (4, b):
        raise ValueError(f"expected lanes t (B,), eta (6, B), eta_dot (6, B), u (4, B); got {t.shape}, "
                         f"{eta.shape}, {eta_dot.shape}, {u.shape}")
    dt = 0.0 if t_prev is None else np.asarray(t, dtype=float) - t_prev
    return dt, list(eta), list(eta_dot), list(u)
