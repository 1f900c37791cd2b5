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
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from . import lanes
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


def _pose(name: str, eta) -> list[float]:
    """The admittance channels of a pose eta (6 finite values); ValueError naming it otherwise."""
    pose = np.asarray(eta, dtype=float).reshape(-1)
    if pose.shape != (6,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"AdmittanceFilter: {name} must be eta, 6 finite values, got {pose.tolist()}")
    return pose[list(CHANNELS)].tolist()


def stopping_speed(distance: float | np.ndarray, a_max: float, dt: float | np.ndarray,
                   ops: ModuleType = lanes.floats) -> float | np.ndarray:
    """Largest speed (m/s) towards a wall ``distance`` m away that an update of dt s may command and still
    stop before the wall braking at a_max (m/s^2): the root of dt v + v^2 / (2 a_max) = distance (this
    update moves dt v; braking afterwards takes at most v^2 / (2 a_max)). 0 on or beyond the wall, inf at none.
    Per lane with ops=lanes."""
    before = (distance > 0) & (distance < math.inf)  # a bool for one run: it takes its branch, lanes both
    if before is True:
        room = distance
    else:
        other = ops.where(distance <= 0, 0.0, distance)  # on or beyond the wall 0, at none (inf) inf; nan stays nan
        if before is False:
            return other
        room = ops.where(before, distance, 1.0)  # 1.0 keeps the unused root finite
    root = 2 * room / (dt + ops.sqrt(dt * dt + 2 * room / a_max))  # cancellation-free form
    return root if before is True else ops.where(before, root, other)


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


class AdmittanceFilter:
    """Generates the compliant reference from the wrench estimate; see the module docstring."""

    def __init__(self, config: AdmittanceConfig = AdmittanceConfig(), start: np.ndarray | None = None) -> None:
        self.config = config
        self._m, self._b, self._k, self._v_max, self._a_max, self._box, self._bound = (
            getattr(config, name) for name in ADMITTANCE_BOUNDS)
        self._dead_band = any(config.dead_band)
        self.reset(np.zeros(6) if start is None else start)

    def reset(self, start: np.ndarray) -> None:
        """Start at rest at the pose ``start`` (eta, 6 finite values)."""
        self._start = _pose("start", start)
        self.rest_at()
        self._t: float | None = None

    def rest_at(self, pose: np.ndarray | None = None) -> None:
        """Stop at rest at ``pose`` (eta, 6 finite values; default the start), keeping the workspace and the time
        base: the recovery of a reference state that is no longer finite."""
        self._pos = list(self._start) if pose is None else _pose("pose", pose)
        self._vel = [0.0] * 4
        self._acc = [0.0] * 4

    @property
    def time(self) -> float | None:
        """Time (s) of the last update; None before the first or after :meth:`restart_time`."""
        return self._t

    def restart_time(self) -> None:
        """Forget the time base (the input's clock went back or jumped), keeping the reference: the next update
        at any time t only sets it (dt = 0)."""
        self._t = None

    def healthy(self) -> bool | np.ndarray:
        """Whether the reference state is finite (per lane)."""
        return lanes.isfinite(sum(self._pos) + sum(self._vel) + sum(self._acc))

    def with_config(self, config: AdmittanceConfig) -> AdmittanceFilter:
        """A filter with ``config`` that continues this one's reference (start pose, state, time)."""
        new = AdmittanceFilter(config)
        new._start, new._pos, new._vel, new._acc = list(self._start), list(self._pos), list(self._vel), list(self._acc)
        new._t = self._t
        return new

    def usable(self, wrench) -> bool:
        """True if ``wrench`` is an estimate the reference may follow: 4 finite values, each within wrench_bound."""
        return self._usable(np.asarray(wrench, dtype=float).reshape(-1).tolist())

    def _usable(self, values: list) -> bool | np.ndarray:
        """usable() per lane on the estimate's lane values (Python floats for one run, not numpy reductions: this
        runs every step). abs(v) <= bound also fails for nan and inf (the bounds are finite)."""
        if len(values) != 4:
            return False
        usable = True
        for v, bound in zip(values, self._bound):
            usable = usable & (abs(v) <= bound)
        return usable

    def update(self, t: float | np.ndarray, wrench, desired: Reference | None = None,
               hold: bool | np.ndarray = False) -> Reference:
        """Advance to time t (s) with the estimate wrench = [f_x, f_y, f_z, m_z] (world, N, N m).

        desired: eta_d trajectory (default: hold the start pose). hold: ignore the wrench and brake to rest.
        An unusable wrench (see ``usable``) is a hold. Raises ValueError (state unchanged) if t is not finite
        or not after the previous update, or desired is not finite.

        Lanes (B runs from the start pose, lanes.py): t (B,), wrench (4, B) and hold (a bool or (B,) bools) give a
        reference of (6, B) arrays; an unusable wrench holds its own lane. Nothing is checked (the caller keeps
        each lane's times increasing); desired must be None and the dead band off.
        """
        primed = self._t is not None
        if type(t) is np.ndarray and t.ndim:
            if desired is not None or self._dead_band:
                raise ValueError("AdmittanceFilter: lanes take desired=None and the dead band off only")
            ops, wrench = lanes, list(np.asarray(wrench, dtype=float))
            if not primed:  # every lane at rest at the start pose
                self._pos, self._vel, self._acc = ([np.full(t.shape, v) for v in part]
                                                   for part in (self._pos, self._vel, self._acc))
        else:
            ops, t = lanes.floats, float(t)
            if not math.isfinite(t) or (primed and not t > self._t):
                raise ValueError(f"AdmittanceFilter: time must be finite and increase, got t={t} after {self._t}")
            wrench = np.asarray(wrench, dtype=float).reshape(-1).tolist()
        hold = ops.where(self._usable(wrench), hold, True)
        if self._dead_band and not hold:
            wrench = dead_band(wrench, self.config.dead_band, self.config.dead_band_softness).tolist()
        d_pos, d_vel, d_acc = self._desired(desired)
        dt = t - self._t if primed else 0.0  # > 0: the times increase
        self._t = t
        pos, vel, accs, start, box = self._pos, self._vel, self._acc, self._start, self._box
        for i, (m, b, k, v_max, a_max) in enumerate(zip(self._m, self._b, self._k, self._v_max, self._a_max)):
            err_v = vel[i] - d_vel[i]
            # One run takes its branch (hold is a bool); lanes take both and pick per lane.
            acc = target = 0.0
            if hold is not True:
                acc = ops.minimum(ops.maximum((wrench[i] - b * err_v - k * (pos[i] - d_pos[i])) / m, -a_max), a_max)
                target = err_v + dt * acc
            if hold is not False:  # brake at the acceleration limit, landing exactly on rest
                brake = err_v - ops.copysign(ops.minimum(a_max * dt, abs(err_v)), err_v)
                acc, target = ops.where(hold, 0.0, acc), ops.where(hold, brake, target)
            if primed:
                lo, hi = -v_max, v_max
                if i < 3:  # towards each wall no faster than the speed that still stops before it
                    hi = ops.minimum(hi, stopping_speed(start[i] + box[i] - pos[i], a_max, dt, ops) - d_vel[i])
                    lo = ops.maximum(lo, -stopping_speed(pos[i] - start[i] + box[i], a_max, dt, ops) - d_vel[i])
                # Semi-implicit Euler: velocity first (the acceleration limit has the last word), then position.
                new_err_v = ops.minimum(ops.maximum(ops.minimum(ops.maximum(target, lo), hi), err_v - a_max * dt),
                                        err_v + a_max * dt)
                acc = (new_err_v - err_v) / dt
                vel[i] = d_vel[i] + new_err_v
                pos[i] = pos[i] + dt * vel[i]
                if i < 3:
                    outside = abs(pos[i] - start[i]) > box[i]
                    if outside is not False:  # back on the wall
                        pos[i] = ops.where(outside, start[i] + ops.copysign(box[i], pos[i] - start[i]), pos[i])
            accs[i] = d_acc[i] + acc
        return self.reference()

    def _desired(self, desired: Reference | None):
        if desired is None:
            return self._start, (0.0,) * 4, (0.0,) * 4
        values = tuple([part[i] for i in CHANNELS] for part in
                       (desired.eta.tolist(), desired.eta_dot.tolist(), desired.eta_ddot.tolist()))
        if not all(math.isfinite(v) for part in values for v in part):
            raise ValueError("AdmittanceFilter: desired trajectory must be finite")
        return values

    def reference(self) -> Reference:
        """The reference now: eta_r and its two derivatives, zero in phi and theta (world ENU m, rad)."""
        (x, y, z, psi), (vx, vy, vz, r), (ax, ay, az, dr) = self._pos, self._vel, self._acc
        stack = lanes.stack if type(x) is np.ndarray else np.array
        return Reference(stack([x, y, z, 0.0, 0.0, psi]), stack([vx, vy, vz, 0.0, 0.0, r]),
                         stack([ax, ay, az, 0.0, 0.0, dr]))
