"""Admittance filter (paper eq. 40 with the sign of erratum 13).

    M_a (eta_r_dd - eta_d_dd) + B_a (eta_r_d - eta_d_d) + K_a (eta_r - eta_d) = T^

on the channels x, y, z (world ENU, m) and psi (rad), driven by the estimated [f_x, f_y, f_z] (world, N)
and the world-z torque m_z (N m). The reference moves *with* the push. Defaults are Table I
(M_a = 0.95 kg, B_a = 1.54 N s/m, K_a = 0 N/m; the same numbers in rotational units for psi).

Safety, whatever the estimates and their timing:

* Hold: with ``hold=True``, or an estimate that is not 4 finite values each within ``wrench_bound``
  (implausible), the wrench is ignored and the reference brakes to rest (relative to eta_d) at the
  acceleration limit, then stays put.
* The velocity relative to eta_d stays within ``velocity_limit`` and changes by at most
  ``acceleration_limit * dt`` per update. The acceleration limit has the last word: when a live
  config change lowers the velocity limit below the current speed, the reference brakes down to it.
* The position stays inside the ``workspace`` box around the start: towards a wall the speed is capped
  at the speed from which braking at the acceleration limit still stops before the wall, so the
  reference slows down to the wall instead of hitting it (with eta_d at rest this never needs more than
  the acceleration limit). A reference found outside (after a workspace change, or an eta_d moving
  out) is put back on the wall; its velocity then brakes within the acceleration limit.
* ``update`` times must be finite and increase: otherwise ValueError and the state is unchanged.

Implementation: the step is one compiled kernel (numba), admittance_kernels.update (one filter is its B = 1). It
(and numba) loads when the first filter is built.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .bounds import Bound, check_fields
from .contact import DEAD_BAND_BOUNDS, dead_band
from .control import Reference

CHANNELS = (0, 1, 2, 5)  # x, y, z, psi in eta


# The largest workspace half-width and wrench bound: "none" in practice, yet finite, so positions and
# accelerations computed from them stay finite.
WORKSPACE_MAX = 1e4  # m: the odometry plausibility bound (screening.StateBounds.max_position)
ADMITTANCE_BOUNDS = {
    "mass": Bound(1e-3, 1e4, "kg | kg m^2", "virtual mass: acc = (w - B v - K e) / M; > 1e-3 keeps it finite"),
    "damping": Bound(0.0, 1e4, "N s/m | N m s/rad", "virtual damping (0 = none); 1e4 keeps B v finite"),
    "stiffness": Bound(0.0, 1e4, "N/m | N m/rad", "virtual stiffness (0 = none); 1e4 keeps K e finite"),
    "velocity_limit": Bound(1e-3, 100.0, "m/s | rad/s", "reference speed limit; > 0 (the reference must move)"),
    "acceleration_limit": Bound(1e-3, 1e3, "m/s^2 | rad/s^2", "reference acceleration limit, also the braking rate; "
                                "> 0: the stopping distance v^2 / (2 a) divides by it"),
    "workspace": Bound(1e-3, WORKSPACE_MAX, "m", "half-width of the box around the start; 1e4 m = the odometry "
                       "plausibility bound (no box in practice)"),
    "wrench_bound": Bound(1e-3, 1e4, "N | N m", "largest plausible |estimate|; 1e4 = no bound in practice"),
}


def _pose(name: str, eta) -> np.ndarray:
    """The admittance channels (4,) of a pose eta (6 finite values); ValueError naming it otherwise."""
    pose = np.asarray(eta, dtype=float).reshape(-1)
    if pose.shape != (6,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"AdmittanceFilter: {name} must be eta, 6 finite values, got {pose.tolist()}")
    return pose[list(CHANNELS)]


@functools.cache
def _kernels():
    """The compiled step (admittance_kernels), imported and loaded when the first filter is built: before a node's
    first sample (numba's import ~0.4 s, loading the cached machine code ~0.45 s, ~20 ms after another kernel's,
    compiling it on a fresh install ~2 s), and not by a process that builds none."""
    from . import admittance_kernels
    admittance_kernels.warm_up()
    return admittance_kernels


def stopping_speed(distance: float, a_max: float, dt: float) -> float:
    """Largest speed (m/s) towards a wall ``distance`` m away that an update of dt s may command and still stop
    before the wall braking at a_max (m/s^2); 0 on or beyond the wall, inf at none (admittance_kernels)."""
    return _kernels().stopping_speed(float(distance), float(a_max), float(dt))


@dataclass(frozen=True)
class AdmittanceConfig:
    """Virtual mass (kg | kg m^2), damping (N s/m | N m s/rad), stiffness (N/m | N m/rad), velocity limit
    (m/s | rad/s), acceleration limit (m/s^2 | rad/s^2), each for (x, y, z, psi); workspace: half-widths of
    the allowed box around the start pose for (x, y, z) in m (up to WORKSPACE_MAX); wrench_bound: largest
    plausible |f_x|, |f_y|, |f_z| (N) and |m_z| (N m) of an estimate (up to 1e4). dead_band, dead_band_softness:
    per channel (N | N m), a smooth dead-band on the estimate (contact.dead_band: 0 below dead_band, slope 1 beyond
    dead_band + softness) so an uncalibrated residual below it moves nothing; 0 = off (the default).

    The default bound, 50 N and 20 N m, is well beyond a hand push and beyond what the carrier can
    balance (2 x 35 N of thrust against 38 N of weight; about 26 N sideways at the 0.6 rad tilt limit):
    such an estimate is an estimator fault, and following it would throw the reference at its limits.
    The paper70 run's estimates stay below 7 N and 1.6 N m."""

    mass: tuple[float, ...] = (0.95, 0.95, 0.95, 0.95)
    damping: tuple[float, ...] = (1.54, 1.54, 1.54, 1.54)
    stiffness: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    velocity_limit: tuple[float, ...] = (2.0, 2.0, 1.5, 0.6)
    acceleration_limit: tuple[float, ...] = (3.0, 3.0, 3.0, 0.3)
    workspace: tuple[float, float, float] = (WORKSPACE_MAX,) * 3
    wrench_bound: tuple[float, ...] = (50.0, 50.0, 50.0, 20.0)
    dead_band: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    dead_band_softness: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        check_fields(self, ADMITTANCE_BOUNDS, {name: 3 if name == "workspace" else 4 for name in ADMITTANCE_BOUNDS})
        check_fields(self, {"dead_band": DEAD_BAND_BOUNDS["width"], "dead_band_softness": DEAD_BAND_BOUNDS["softness"]},
                     dict.fromkeys(("dead_band", "dead_band_softness"), 4))


class _Constants:
    """A config and start pose (4,) as the kernels' constants (8, 4) (admittance_kernels' rows), the start as eta
    and eta_d at rest at the start (3, 6) (the default desired)."""

    def __init__(self, config: AdmittanceConfig, start: np.ndarray) -> None:
        self.table = np.array([config.mass, config.damping, config.stiffness, config.velocity_limit,
                               config.acceleration_limit, config.wrench_bound, (*config.workspace, math.inf), start])
        self.start = np.zeros(6)
        self.start[list(CHANNELS)] = start
        self.at_start = np.array([self.start, np.zeros(6), np.zeros(6)])


def _desired(desired: Reference) -> np.ndarray:
    """eta_d, eta_d_dot, eta_d_ddot as (3, 6); ValueError if a channel of them is not finite."""
    values = np.array([desired.eta, desired.eta_dot, desired.eta_ddot], dtype=float)
    if not np.all(np.isfinite(values[:, list(CHANNELS)])):
        raise ValueError("AdmittanceFilter: desired trajectory must be finite")
    return values


class AdmittanceFilter:
    """Generates the compliant reference from the wrench estimate; see the module docstring."""

    def __init__(self, config: AdmittanceConfig = AdmittanceConfig(), start: np.ndarray | None = None) -> None:
        self.config = config
        self._dead_band = any(config.dead_band)
        self._kernels = _kernels()
        self.reset(np.zeros(6) if start is None else start)

    def reset(self, start: np.ndarray) -> None:
        """Start at rest at the pose ``start`` (eta, 6 finite values)."""
        self._constants = _Constants(self.config, _pose("start", start))
        self.rest_at()
        self._t: float | np.ndarray | None = None

    def rest_at(self, pose: np.ndarray | None = None) -> None:
        """Stop at rest at ``pose`` (eta, 6 finite values; default the start), keeping the workspace and the time
        base: the recovery of a reference state that is no longer finite."""
        pos = self._constants.start.copy()
        if pose is not None:
            pos[list(CHANNELS)] = _pose("pose", pose)  # a bad pose raises before the state changes
        self._pos, self._vel, self._acc = pos, np.zeros(6), np.zeros(6)

    @property
    def time(self) -> float | None:
        """Time (s) of the last update; None before the first or after :meth:`restart_time`."""
        return self._t

    def restart_time(self) -> None:
        """Forget the time base (the input's clock went back or jumped), keeping the reference: the next update
        at any time t only sets it (dt = 0)."""
        self._t = None

    def healthy(self) -> bool:
        """Whether the reference state is finite."""
        return math.isfinite(sum(self._pos.tolist()) + sum(self._vel.tolist()) + sum(self._acc.tolist()))

    def with_config(self, config: AdmittanceConfig) -> AdmittanceFilter:
        """A filter with ``config`` that continues this one's reference (start pose, state, time)."""
        new = AdmittanceFilter(config, self._constants.start)
        new._pos, new._vel, new._acc = self._pos.copy(), self._vel.copy(), self._acc.copy()
        new._t = self._t
        return new

    def usable(self, wrench) -> bool:
        """True if ``wrench`` is an estimate the reference may follow: 4 finite values, each within wrench_bound."""
        values = np.array(wrench, dtype=float).reshape(-1)
        return len(values) == 4 and self._kernels.usable(values.reshape(4, 1), 0, self._constants.table)

    def update(self, t: float, wrench, desired: Reference | None = None, hold: bool = False) -> Reference:
        """Advance to time t (s) with the estimate wrench = [f_x, f_y, f_z, m_z] (world, N, N m).

        desired: eta_d trajectory (default: hold the start pose). hold: ignore the wrench and brake to rest.
        An unusable wrench (see ``usable``) is a hold. Raises ValueError (state unchanged) if t is not finite
        or not after the previous update, or desired is not finite.
        """
        primed = self._t is not None
        t = float(t)
        if not math.isfinite(t) or (primed and not t > self._t):
            raise ValueError(f"AdmittanceFilter: time must be finite and increase, got t={t} after {self._t}")
        dt = np.array([t - self._t if primed else 0.0])
        # A hold reaches the kernel as an unusable (NaN) estimate, which it holds: a hold never reads the estimate.
        estimate = np.array(wrench, dtype=float).reshape(-1)
        if len(estimate) != 4 or hold:
            estimate = np.full(4, math.nan)
        elif self._dead_band and self.usable(estimate):
            estimate = dead_band(estimate, self.config.dead_band, self.config.dead_band_softness)
        eta_d = self._constants.at_start if desired is None else _desired(desired)
        self._t = t
        # Views of the (6,) state, which the kernel updates in place.
        self._kernels.update(self._pos[:, None], self._vel[:, None], self._acc[:, None], estimate[:, None], dt, primed,
                             eta_d, self._constants.table)
        return self.reference()

    def reference(self) -> Reference:
        """The reference now: eta_r and its two derivatives, zero in phi and theta (world ENU m, rad)."""
        return Reference(self._pos.copy(), self._vel.copy(), self._acc.copy())
