"""Integrated rigid-body plant (paper eq. 5) with rotor saturation and the component view (eqs. 2-4).

State: position p and velocity v (world ENU, m, m/s), attitude quaternion q (body FLU -> world, [w, x, y, z]),
body rate omega (rad/s). Integration: classical RK4 with ``substeps`` per call, commands held constant, compiled
(plant_kernels, numba; loaded when the first plant is built).

What the plant may do that the flight stack does not know (model mismatch, each off by default): a rigid body other
than the model's (pass it as ``params`` with the nominal actuators), a CoM away from the point the actuators' [T, tau]
refer to, static or sliding (:class:`ShiftingCom`), and rotors whose thrust coefficient is off or whose thrust lags the
command (:class:`RotorErrors`). ``step`` always reports the nominal [T, tau] of the commands: what the stack believes.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import allocation
from .allocation import CarrierActuators
from .bounds import Bound
from .model import (
    E3,
    VehicleParams,
    quad_inertia,
    quaternion_from_euler,
    rotation_from_quaternion,
)
from .vehicles import RotorAllocator

HumanWrench = Callable[[float], np.ndarray]
"""t (s) -> [f_world (N), torque_world (N m)] (6,): what the person applies, in the world frame."""


def no_push(_t: float) -> np.ndarray:
    return np.zeros(6)


COM_LIMIT = 1.0  # m: |c_i| of a CoM offset; beyond it the body frame is no longer "at the CoM" in any sense


def _com(owner: str, name: str, value) -> tuple[float, float, float]:
    offset = np.asarray(value, dtype=float)
    if offset.shape != (3,) or not np.all(np.isfinite(offset)) or np.abs(offset).max() > COM_LIMIT:
        raise ValueError(f"{owner}: {name} must be 3 finite values within {COM_LIMIT:g} m, got {value}")
    return tuple(offset.tolist())


@dataclass(frozen=True)
class ShiftingCom:
    """A payload that slides: the CoM offset (body FLU, m) is ``start`` until ``t0`` (s), moves linearly to ``end``
    over ``ramp`` s (0: a jump), then stays at ``end``. Only where the thrust acts moves: the rigid body's mass and
    inertia stay (a first-order model of a shifting payload: its thrust moment, which no model has)."""

    start: tuple[float, float, float]
    end: tuple[float, float, float]
    t0: float
    ramp: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _com("ShiftingCom", "start", self.start))
        object.__setattr__(self, "end", _com("ShiftingCom", "end", self.end))
        for name in ("t0", "ramp"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"ShiftingCom: {name} must be finite and >= 0 s, got {value!r}")
            object.__setattr__(self, name, float(value))

    def at(self, t: float) -> tuple[float, float, float]:
        """The CoM offset (body m) at time t (s) (plant_kernels.com_at, which the compiled loop calls too)."""
        out = np.empty(3)
        _kernels().com_at(*self._ends, self.t0, self.ramp, float(t), out)
        return tuple(out.tolist())

    @functools.cached_property
    def _ends(self) -> tuple[np.ndarray, np.ndarray]:
        """start and end as the kernel's arrays (built once: ``at`` runs at every plant step)."""
        return np.array(self.start), np.array(self.end)


ROTOR_ERROR_BOUNDS = {
    "thrust_scale": Bound(0.5, 2.0, "", "true / modelled thrust coefficient; > 0 (a rotor without thrust is a "
                          "failure, not a model error); 0.5..2 covers a wrong propeller"),
    "time_constant": Bound(0.0, 1.0, "s", "first-order motor lag (0 = none); 1 s is 10x any multirotor motor's"),
}


@dataclass(frozen=True)
class RotorErrors:
    """Rotors that differ from what the flight stack assumes.

    thrust_scale: k_t,true / k_t,model per rotor (a vehicles.RotorAllocator plant) or per quadrotor (the carrier's
    CarrierActuators: its four rotors share one scale), () = none: a commanded thrust f gives s f, and the range too
    (the limit is the motor's top speed); the rotor's yaw drag k_m w^2 follows its speed, so it stays. time_constant
    (s): every rotor's thrust (and drag) follows its command through a first-order lag (0 = none)."""

    thrust_scale: tuple[float, ...] = ()
    time_constant: float = 0.0

    def __post_init__(self) -> None:
        scales = self.thrust_scale
        if not (isinstance(scales, tuple | list) and len(scales) == 0):
            scales = ROTOR_ERROR_BOUNDS["thrust_scale"].check_all("RotorErrors.thrust_scale", scales)
        object.__setattr__(self, "thrust_scale", tuple(scales))
        object.__setattr__(self, "time_constant",
                           ROTOR_ERROR_BOUNDS["time_constant"].check("RotorErrors.time_constant", self.time_constant))


class ImperfectRotors:
    """Nominal actuators (allocation.CarrierActuators or vehicles.RotorAllocator) with :class:`RotorErrors`.

    ``produced(command)``: the nominal [T, tau] (what the stack believes, reported by the plant). ``acting(command,
    dt)``: the [T, tau] the body feels over the next dt s: per rotor, the nominally clipped thrust through the lag
    (exact first-order response to a command held over dt, averaged over it; the first call starts at the command),
    times its thrust scale in the thrust rows (T, tau_x, tau_y) and unscaled in the drag row (tau_z): one compiled
    kernel (plant_kernels.rotor_acting; loop_kernels.run calls it too)."""

    def __init__(self, nominal, errors: RotorErrors) -> None:
        if isinstance(nominal, CarrierActuators):
            limits = nominal.limits
            self.matrix = nominal.allocator.gamma @ np.kron(np.eye(2), limits.mixer)
            to_rotors, top = limits._to_rotors, limits.max_rotor_thrust
            kernels = allocation._kernels()

            def forces(command: np.ndarray) -> np.ndarray:  # rotor-major (8, 1)
                out = np.empty((8, 1))
                kernels.carrier_forces(command, to_rotors, top, out)
                return out
            self._forces = forces
            per_scale, what = 4, "2 (one per quadrotor)"
        elif isinstance(nominal, RotorAllocator):
            rotors = nominal.vehicle.rotors
            lo, hi = (np.array([getattr(r, bound) for r in rotors])[:, None] for bound in ("min_thrust", "max_thrust"))
            self.matrix = np.ascontiguousarray(nominal.vehicle.rotor_matrix())
            self._forces = lambda command: np.clip(command, lo, hi)
            per_scale, what = 1, f"{len(rotors)} (one per rotor)"
        else:
            raise ValueError(f"ImperfectRotors: needs CarrierActuators or a vehicles.RotorAllocator, got {nominal!r}")
        n = self.matrix.shape[1]
        scale = errors.thrust_scale or (1.0,) * (n // per_scale)
        if len(scale) * per_scale != n:
            raise ValueError(f"RotorErrors.thrust_scale: expected {what} values, got {len(scale)}")
        self.nominal, self.errors = nominal, errors
        # The kernel's one lane: the thrust scales (n, 1), whether the thrust lags and its time constant (1 s without
        # lag: the unused quotients stay finite).
        tau = errors.time_constant
        self.scale = np.repeat(scale, per_scale)[:, None]
        self.lag, self.tau = np.array([tau > 0]), np.array([tau if tau > 0 else 1.0])
        self._lagged = np.zeros((n, 1))  # per-rotor thrust (N, nominal units) at the end of the last step
        self._primed = False
        self._kernels = _kernels()

    def produced(self, command) -> np.ndarray:
        return self.nominal.produced(command)

    def acting(self, command, dt: float) -> np.ndarray:
        target = self._forces(np.ascontiguousarray(command, dtype=float).reshape(-1, 1))
        out = np.empty((4, 1))
        self._kernels.rotor_acting(target, self.matrix, self.scale, self.lag, self.tau, self._lagged, self._primed,
                                   float(dt), out)
        self._primed = True
        return out[:, 0]


@dataclass(frozen=True)
class PlantState:
    """Each field (n,)."""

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
    def from_columns(cls, x: np.ndarray) -> PlantState:
        """The state of the flat x (13,) [p, v, q, omega] whose quaternion is normalized already (the RK4's output):
        views of x, not copies."""
        return cls(x[0:3], x[3:6], x[6:10], x[10:13])

    def measurement(self) -> tuple[np.ndarray, np.ndarray]:
        """(eta(), eta_dot()), compiled (plant_kernels.measure_lane: one quaternion -> Euler conversion)."""
        eta, eta_dot = np.empty(6), np.empty(6)
        _kernels().measure_lane(self.as_vector()[:, None], 0, eta, eta_dot)
        return eta, eta_dot

    @classmethod
    def at_rest(cls, eta: np.ndarray | None = None) -> PlantState:
        eta = np.zeros(6) if eta is None else np.asarray(eta, dtype=float)
        return cls(eta[:3].copy(), np.zeros(3), quaternion_from_euler(eta[3:]), np.zeros(3))

    def eta(self) -> np.ndarray:
        """[x, y, z, phi, theta, psi] (world ENU, ZXY Euler)."""
        return self.measurement()[0]

    def eta_dot(self) -> np.ndarray:
        """[v_world, Euler rates] (m/s, rad/s)."""
        return self.measurement()[1]


@functools.cache
def _kernels():
    """The compiled RK4 (plant_kernels), imported and loaded when the first plant is built: ~1 s with numba's import
    and its cached machine code, ~9 s on a fresh install, which compiles it first."""
    from . import plant_kernels
    plant_kernels.warm_up()
    return plant_kernels


def _rigid_body(params) -> tuple[float, ...]:
    """(mass, g, Ixx, Iyy, Izz) of a rigid body: the constants of eq. 5."""
    return (float(params.mass), float(params.g), *(float(i) for i in params.inertia))


class RigidBodyPlant:
    """Eq. 5: m p'' = R T e3 - m g e3 + f_ex ; I w' = tau - w x I w + M_body, M_body = R^T torque_world."""

    def __init__(self, params: VehicleParams = VehicleParams(), state: PlantState | None = None,
                 substeps: int = 2, actuators=None, com_offset=(0.0, 0.0, 0.0),
                 rotor_errors: RotorErrors | None = None) -> None:
        """params: the rigid body (mass, inertia, g: a model.VehicleParams, or a vehicles.RigidBodyParams with
        ``actuators`` given); actuators: ``produced(command) -> [T, tau]`` after saturation (default: the paper's two
        quadrotors of params, allocation.CarrierActuators; a vehicles.RotorAllocator for any multirotor, commanded
        with per-rotor thrusts). com_offset (body FLU, m), 3 values or a :class:`ShiftingCom` (evaluated at the start
        of each step): where the true CoM is relative to the point the actuators' [T, tau] refer to (a shifted
        payload): about the CoM the thrust then has the moment -c x (0, 0, T), which the body feels but ``step`` does
        not report (it returns the [T, tau] produced about the nominal point: what the flight stack knows).
        rotor_errors: what the rotors really produce (:class:`ImperfectRotors`); ``step`` still reports the nominal."""
        if substeps < 1:
            raise ValueError(f"RigidBodyPlant: substeps must be >= 1, got {substeps}")
        self.substeps = substeps
        self.params = params
        self.com_offset = com_offset if isinstance(com_offset, ShiftingCom) else _com(
            "RigidBodyPlant", "com_offset", com_offset)
        self.actuators = CarrierActuators(params) if actuators is None else actuators
        self.rotors = None if rotor_errors is None else ImperfectRotors(self.actuators, rotor_errors)
        self._constants = np.array(_rigid_body(params))[:, None]  # (5, 1): the kernels' one lane
        self.state = state if state is not None else PlantState.at_rest()
        if isinstance(self.actuators, CarrierActuators):  # the carrier's rotors and allocator (component view)
            self.limits, self.allocator = self.actuators.limits, self.actuators.allocator
        self._kernels = _kernels()
        self.time = 0.0
        self._last_push: tuple | None = None  # (human, t, human(t)): see _push

    def derivative(self, x, u, wrench_world) -> list:
        """d/dt of the flat state [p, v, q, omega] (13 values) under total u = [T, tau_body] and the world wrench
        [f, torque] (N, N m) (plant_kernels.derivative)."""
        x, u, w = (np.array(v, dtype=float)[:, None] for v in (x, u, wrench_world))
        return self._kernels.derivative(x, u, w, self._constants)[:, 0].tolist()

    def step(self, u_q: np.ndarray, dt: float, human: HumanWrench = no_push) -> np.ndarray:
        """Advance by dt (s) under the actuator commands u_q (the carrier: per-UAV, eq. 7); returns the total
        [T, tau] produced after rotor saturation, as the flight stack knows it: what acted on the body unless
        rotor_errors or a CoM offset make the body feel something else."""
        u = self.actuators.produced(u_q)
        uf = (u if self.rotors is None else self.rotors.acting(u_q, dt)).tolist()
        com = self.com_offset
        cx, cy, _ = com.at(self.time) if isinstance(com, ShiftingCom) else com
        if cx or cy:  # torque about the true CoM: tau - c x (0, 0, T) (a shift may not have begun)
            uf = [uf[0], uf[1] - cy * uf[0], uf[2] + cx * uf[0], uf[3]]
        h = dt / self.substeps
        t = self.time
        times = [t]  # t, t + h/2, t + h, ...: the RK4's stages
        for _ in range(self.substeps):
            times += [t + h / 2, t + h]
            t += h
        wrenches = np.array([self._push(human, s) for s in times], dtype=float).reshape(len(times), 6, 1)
        x = self._kernels.rk4(self.state.as_vector()[:, None], np.array(uf)[:, None], wrenches, self._constants, h)
        self.state = PlantState.from_columns(x[:, 0])
        self.time = t
        return u

    def _push(self, human: HumanWrench, t: float) -> np.ndarray:
        """human(t) as a float (6,) array. The last one is kept: a step's last stage is the next step's
        first and true_wrench's time (a push costs ~4 us; human must be a function of t alone, as HumanWrench is)."""
        last = self._last_push
        if last is not None and last[1] == t and last[0] == human:
            return last[2]
        value = np.asarray(human(t), dtype=float)
        self._last_push = (human, t, value)
        return value

    def true_wrench(self, human: HumanWrench) -> np.ndarray:
        """[f_ex world (N), M_ex body (N m)] acting now: the quantities of eq. 5."""
        push = self._push(human, self.time)
        quaternion = np.ascontiguousarray(self.state.quaternion.reshape(4, 1))
        body = self._kernels.body_torque(quaternion, push[3:, None].copy())
        return np.concatenate([push[:3], body[:, 0]])

    def attachment_wrenches(self, u_q: np.ndarray, human: HumanWrench = no_push) -> np.ndarray:
        """Forces f_j (world, N) and torques mu_j (body, N m) each quadrotor exerts on the beam (eq. 3),
        as rows [f_j, mu_j], given the current state and the commands u_q (saturated as in step). The carrier only."""
        produced = self.limits.produced(u_q).reshape(2, 4)
        x = self.state.as_vector()
        d = self.derivative(x.tolist(), self.allocator.total(produced.reshape(8)).tolist(), human(self.time).tolist())
        rot = rotation_from_quaternion(self.state.quaternion)
        omega, omega_dot = self.state.body_rate, np.array(d[10:13])
        inertia_q, m_q, g = quad_inertia(self.params), self.params.quad_mass, self.params.g
        rows = []
        for (thrust, *tau), s in zip(produced, self.params.attachments):
            s = np.asarray(s)
            # Body-frame rigid-body acceleration of the attachment point, rotated to world.
            rel = np.cross(omega_dot, s) + np.cross(omega, np.cross(omega, s))
            accel_q = np.array(d[3:6]) + rot @ rel
            f_j = thrust * rot[:, 2] - m_q * g * E3 - m_q * accel_q
            mu_j = np.asarray(tau) - inertia_q * omega_dot - np.cross(omega, inertia_q * omega)
            rows.append(np.concatenate([f_j, mu_j]))
        return np.array(rows)
