"""Admittance filter (paper eq. 40 with the sign of erratum 13).

    M_a (eta_r_dd - eta_d_dd) + B_a (eta_r_d - eta_d_d) + K_a (eta_r - eta_d) = T^

on the channels x, y, z (world ENU, m) and psi (rad), driven by the estimated [f_x, f_y, f_z] (world, N)
and the world-z torque m_z (N m). The reference moves *with* the push. Defaults are Table I
(M_a = 0.95 kg, B_a = 1.54 N s/m, K_a = 0 N/m; the same numbers in rotational units for psi).

Safety: the reference velocity and acceleration (relative to the desired trajectory) are clipped to
limits, and the reference position is kept inside an optional box around the start. In ``hold`` mode
(stale or implausible estimate) the wrench is ignored and the reference brakes to rest at the
acceleration limit, then stays put.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .control import Reference

CHANNELS = (0, 1, 2, 5)  # x, y, z, psi in eta


def _vector4(name: str, values, allow_zero: bool) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 4)
    ok = arr.shape == (4,) and np.all(np.isfinite(arr)) and np.all(arr >= 0 if allow_zero else arr > 0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"AdmittanceConfig.{name} must be 4 finite values {bound} (x, y, z, psi), got {values}")
    return arr


@dataclass(frozen=True)
class AdmittanceConfig:
    """Virtual mass (kg | kg m^2), damping (N s/m | N m s/rad), stiffness (N/m | N m/rad), velocity limit
    (m/s | rad/s), acceleration limit (m/s^2 | rad/s^2), each for (x, y, z, psi); workspace: half-widths of
    the allowed box around the start pose for (x, y, z) in m (inf: unbounded)."""

    mass: tuple[float, ...] = (0.95, 0.95, 0.95, 0.95)
    damping: tuple[float, ...] = (1.54, 1.54, 1.54, 1.54)
    stiffness: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    velocity_limit: tuple[float, ...] = (2.0, 2.0, 1.5, 0.6)
    acceleration_limit: tuple[float, ...] = (3.0, 3.0, 3.0, 0.3)
    workspace: tuple[float, float, float] = (math.inf, math.inf, math.inf)

    def __post_init__(self) -> None:
        _vector4("mass", self.mass, allow_zero=False)
        _vector4("damping", self.damping, allow_zero=True)
        _vector4("stiffness", self.stiffness, allow_zero=True)
        _vector4("velocity_limit", self.velocity_limit, allow_zero=False)
        _vector4("acceleration_limit", self.acceleration_limit, allow_zero=False)
        box = np.asarray(self.workspace, dtype=float)
        if box.shape != (3,) or np.any(np.isnan(box)) or np.any(box <= 0):
            raise ValueError(f"AdmittanceConfig.workspace must be 3 values > 0 m (inf allowed), got {self.workspace}")


class AdmittanceFilter:
    """Generates the compliant reference from the wrench estimate; see the module docstring."""

    def __init__(self, config: AdmittanceConfig = AdmittanceConfig(), start: np.ndarray | None = None) -> None:
        self.config = config
        self._m, self._b, self._k, self._v_max, self._a_max = (
            tuple(_vector4(name, getattr(config, name), allow_zero).tolist()) for name, allow_zero in
            (("mass", False), ("damping", True), ("stiffness", True), ("velocity_limit", False),
             ("acceleration_limit", False)))
        self._box = tuple(float(v) for v in config.workspace)
        self.reset(np.zeros(6) if start is None else start)

    def reset(self, start: np.ndarray) -> None:
        """Start at rest at the pose ``start`` (eta, 6)."""
        self._start = np.asarray(start, dtype=float)[list(CHANNELS)].tolist()
        self._pos = list(self._start)
        self._vel = [0.0] * 4
        self._acc = [0.0] * 4
        self._t: float | None = None

    def with_config(self, config: AdmittanceConfig) -> AdmittanceFilter:
        """A filter with ``config`` that continues this one's reference (start pose, state, time)."""
        new = AdmittanceFilter(config)
        new._start, new._pos, new._vel, new._acc = list(self._start), list(self._pos), list(self._vel), list(self._acc)
        new._t = self._t
        return new

    def update(self, t: float, wrench, desired: Reference | None = None, hold: bool = False) -> Reference:
        """Advance to time t (s) with the estimate wrench = [f_x, f_y, f_z, m_z] (world, N, N m).

        desired: eta_d trajectory (default: hold the start pose). hold: ignore the wrench and brake to rest.
        Non-finite wrench entries are treated as hold.
        """
        wrench = np.asarray(wrench, dtype=float).reshape(-1).tolist()
        hold = hold or len(wrench) != 4 or not math.isfinite(sum(wrench))
        dt = 0.0 if self._t is None else t - self._t
        if self._t is not None and dt <= 0:
            raise ValueError(f"AdmittanceFilter: time must increase, got t={t} after {self._t}")
        self._t = t
        d_pos, d_vel, d_acc = self._desired(desired)
        for i in range(4):
            err_v = self._vel[i] - d_vel[i]
            if hold:
                # Brake at the acceleration limit, landing exactly on rest.
                acc = -math.copysign(min(self._a_max[i], abs(err_v) / dt), err_v) if dt > 0 else 0.0
            else:
                acc = (wrench[i] - self._b[i] * err_v - self._k[i] * (self._pos[i] - d_pos[i])) / self._m[i]
            acc = min(max(acc, -self._a_max[i]), self._a_max[i])
            if dt > 0:
                # Semi-implicit Euler: velocity first, then position with the new velocity.
                new_err_v = min(max(err_v + dt * acc, -self._v_max[i]), self._v_max[i])
                acc = (new_err_v - err_v) / dt
                self._vel[i] = d_vel[i] + new_err_v
                self._pos[i] += dt * self._vel[i]
                if i < 3 and abs(self._pos[i] - self._start[i]) > self._box[i]:
                    self._pos[i] = self._start[i] + math.copysign(self._box[i], self._pos[i] - self._start[i])
                    self._vel[i] = 0.0
            self._acc[i] = d_acc[i] + acc
        return self.reference()

    def _desired(self, desired: Reference | None):
        if desired is None:
            return self._start, (0.0,) * 4, (0.0,) * 4
        idx = list(CHANNELS)
        return desired.eta[idx].tolist(), desired.eta_dot[idx].tolist(), desired.eta_ddot[idx].tolist()

    def reference(self) -> Reference:
        eta, eta_dot, eta_ddot = np.zeros(6), np.zeros(6), np.zeros(6)
        idx = list(CHANNELS)
        eta[idx], eta_dot[idx], eta_ddot[idx] = self._pos, self._vel, self._acc
        return Reference(eta, eta_dot, eta_ddot)
