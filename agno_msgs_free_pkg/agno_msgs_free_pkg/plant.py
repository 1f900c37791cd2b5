"""Integrated rigid-body plant (paper eq. 5) with rotor saturation and the component view (eqs. 2-4).

State: position p and velocity v (world ENU, m, m/s), attitude quaternion q (body FLU -> world, [w, x, y, z]),
body rate omega (rad/s). Integration: classical RK4 with ``substeps`` per call, commands held constant.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .allocation import ControlAllocator, RotorLimits
from .model import (
    E3,
    VehicleParams,
    body_rates_to_euler_rates,
    euler_from_quaternion,
    quad_inertia,
    quaternion_from_euler,
    quaternion_multiply,
    rotation_from_quaternion,
)

HumanWrench = Callable[[float], np.ndarray]
"""t (s) -> [f_world (N), torque_world (N m)]: what the person applies, in the world frame."""


def no_push(_t: float) -> np.ndarray:
    return np.zeros(6)


@dataclass(frozen=True)
class PlantState:
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    body_rate: np.ndarray

    def as_vector(self) -> np.ndarray:
        return np.concatenate([self.position, self.velocity, self.quaternion, self.body_rate])

    @classmethod
    def from_vector(cls, x: np.ndarray) -> PlantState:
        return cls(x[0:3].copy(), x[3:6].copy(), x[6:10] / np.linalg.norm(x[6:10]), x[10:13].copy())

    @classmethod
    def at_rest(cls, eta: np.ndarray | None = None) -> PlantState:
        eta = np.zeros(6) if eta is None else np.asarray(eta, dtype=float)
        return cls(eta[:3].copy(), np.zeros(3), quaternion_from_euler(eta[3:]), np.zeros(3))

    def eta(self) -> np.ndarray:
        """[x, y, z, phi, theta, psi] (world ENU, ZXY Euler)."""
        return np.concatenate([self.position, euler_from_quaternion(self.quaternion)])

    def eta_dot(self) -> np.ndarray:
        """[v_world, Euler rates] (m/s, rad/s)."""
        xi = euler_from_quaternion(self.quaternion)
        return np.concatenate([self.velocity, body_rates_to_euler_rates(xi, self.body_rate)])


class RigidBodyPlant:
    """Eq. 5: m p'' = R T e3 - m g e3 + f_ex ; I w' = tau - w x I w + M_body, M_body = R^T torque_world."""

    def __init__(self, params: VehicleParams = VehicleParams(), state: PlantState | None = None,
                 substeps: int = 4) -> None:
        if substeps < 1:
            raise ValueError(f"RigidBodyPlant: substeps must be >= 1, got {substeps}")
        self.params = params
        self.substeps = substeps
        self.limits = RotorLimits(params)
        self.allocator = ControlAllocator(params)
        self._inertia = np.asarray(params.inertia, dtype=float)
        self.state = state if state is not None else PlantState.at_rest()
        self.time = 0.0

    def derivative(self, x: np.ndarray, u: np.ndarray, wrench_world: np.ndarray) -> np.ndarray:
        """d/dt of the flat state [p, v, q, omega] under total u = [T, tau_body] and the world wrench."""
        q, omega = x[6:10], x[10:13]
        rot = rotation_from_quaternion(q / np.linalg.norm(q))
        accel = (u[0] * rot[:, 2] + wrench_world[:3]) / self.params.mass - self.params.g * E3
        torque = u[1:] + rot.T @ wrench_world[3:] - np.cross(omega, self._inertia * omega)
        q_dot = 0.5 * quaternion_multiply(q, np.concatenate([[0.0], omega]))
        return np.concatenate([x[3:6], accel, q_dot, torque / self._inertia])

    def step(self, u_q: np.ndarray, dt: float, human: HumanWrench = no_push) -> np.ndarray:
        """Advance by dt (s) under per-UAV commands u_q (eq. 7); returns the total [T, tau] produced after
        rotor saturation, which is what acted on the body."""
        u = self.allocator.total(self.limits.produced(u_q))
        h = dt / self.substeps
        x, t = self.state.as_vector(), self.time
        for _ in range(self.substeps):
            w0, wh, w1 = human(t), human(t + h / 2), human(t + h)
            k1 = self.derivative(x, u, w0)
            k2 = self.derivative(x + h / 2 * k1, u, wh)
            k3 = self.derivative(x + h / 2 * k2, u, wh)
            k4 = self.derivative(x + h * k3, u, w1)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            x[6:10] /= np.linalg.norm(x[6:10])
            t += h
        self.state = PlantState.from_vector(x)
        self.time = t
        return u

    def true_wrench(self, human: HumanWrench) -> np.ndarray:
        """[f_ex world (N), M_ex body (N m)] acting now: the quantities of eq. 5."""
        w = human(self.time)
        return np.concatenate([w[:3], rotation_from_quaternion(self.state.quaternion).T @ w[3:]])

    def attachment_wrenches(self, u_q: np.ndarray, human: HumanWrench = no_push) -> np.ndarray:
        """Forces f_j (world, N) and torques mu_j (body, N m) each quadrotor exerts on the beam (eq. 3),
        as rows [f_j, mu_j], given the current state and the commands u_q (saturated as in step)."""
        produced = self.limits.produced(u_q).reshape(2, 4)
        x = self.state.as_vector()
        d = self.derivative(x, self.allocator.total(produced.reshape(8)), human(self.time))
        rot = rotation_from_quaternion(self.state.quaternion)
        omega, omega_dot = self.state.body_rate, d[10:13]
        inertia_q, m_q, g = quad_inertia(self.params), self.params.quad_mass, self.params.g
        rows = []
        for (thrust, *tau), s in zip(produced, self.params.attachments):
            s = np.asarray(s)
            # Body-frame rigid-body acceleration of the attachment point, rotated to world.
            rel = np.cross(omega_dot, s) + np.cross(omega, np.cross(omega, s))
            accel_q = d[3:6] + rot @ rel
            f_j = thrust * rot[:, 2] - m_q * g * E3 - m_q * accel_q
            mu_j = np.asarray(tau) - inertia_q * omega_dot - np.cross(omega, inertia_q * omega)
            rows.append(np.concatenate([f_j, mu_j]))
        return np.array(rows)
