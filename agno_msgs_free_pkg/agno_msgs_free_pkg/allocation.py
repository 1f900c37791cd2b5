"""Control allocation (paper eqs. 4, 6-12) and rotor saturation.

``u_q = [T_q1, tau_11, tau_12, tau_13, T_q2, tau_21, tau_22, tau_23]`` (eq. 7): per-quadrotor thrust
(N, along the common body z) and body torques (N m). The total ``[T, tau] = Gamma u_q`` (eq. 6).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import repeat
from types import ModuleType

import numpy as np

from . import lanes
from .bounds import Bound
from .model import VehicleParams


def allocation_matrix(attachments) -> np.ndarray:
    """Gamma (eq. 8), 4x8: thrust at s_j adds torque s_j x [0, 0, T] = [s_y T, -s_x T, 0]."""
    gamma = np.zeros((4, 8))
    for j, s in enumerate(attachments):
        c = 4 * j
        gamma[0, c] = 1.0
        gamma[1, c] = s[1]
        gamma[2, c] = -s[0]
        gamma[1:, c + 1:c + 4] = np.eye(3)
    return gamma


def rotor_mixer(arm_length: float, drag_ratio: float) -> np.ndarray:
    """Eq. 4: [T_qj, tau_j] = mixer @ [F_j1..F_j4] for a plus-configuration quadrotor (N, N m)."""
    r, k = arm_length, drag_ratio
    return np.array([[1.0, 1.0, 1.0, 1.0], [0.0, r, 0.0, -r], [-r, 0.0, r, 0.0], [k, -k, k, -k]])


@dataclass(frozen=True)
class RotorLimits:
    """Per-rotor thrust range [0, max_thrust_per_uav / 4] (N) and the mixer of eq. 4."""

    params: VehicleParams
    mixer: np.ndarray = field(init=False, repr=False)
    mixer_inverse: np.ndarray = field(init=False, repr=False)
    # The mixer and its inverse for both UAVs at once (block diagonal, 8x8): one product per call instead of a
    # reshape, two products and transposes; the plant calls it at every step.
    _to_rotors: np.ndarray = field(init=False, repr=False)
    _from_rotors: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        mixer = rotor_mixer(self.params.arm_length, self.params.drag_ratio)
        inverse = np.linalg.inv(mixer)
        for name, value in (("mixer", mixer), ("mixer_inverse", inverse), ("_to_rotors", np.kron(np.eye(2), inverse)),
                            ("_from_rotors", np.kron(np.eye(2), mixer))):
            object.__setattr__(self, name, value)

    @property
    def max_rotor_thrust(self) -> float:
        return self.params.max_thrust_per_uav / 4

    def _demanded(self, u_q) -> np.ndarray:
        """Unclipped rotor forces (8,: UAV 1's F_11..F_14, then UAV 2's; (8, B) for u_q (8, B)) for the per-UAV
        commands u_q (N)."""
        u_q = np.asarray(u_q, dtype=float)
        return lanes.matvec(self._to_rotors, u_q if u_q.ndim == 2 and len(u_q) == 8 else np.reshape(u_q, 8))

    def _clipped(self, u_q) -> np.ndarray:
        """Rotor forces (8, or (8, B)), each clipped to its range."""
        forces = self._demanded(u_q)
        np.maximum(forces, 0.0, out=forces)  # in place: np.clip costs several times more on 8 values
        np.minimum(forces, self.max_rotor_thrust, out=forces)
        return forces

    def rotor_forces(self, u_q: np.ndarray) -> np.ndarray:
        """Rotor forces F (2x4, N; 2x4xB for u_q (8, B)) for the per-UAV commands, each clipped to its range
        (per-rotor clipping, as real ESCs do: a saturated command changes the other axes too; see
        ControlAllocator.allocate_within)."""
        forces = self._clipped(u_q)
        return forces.reshape(2, 4, *forces.shape[1:])

    def saturates(self, u_q: np.ndarray, tolerance: float = 1e-9) -> bool:
        """Whether clipping changes u_q: some rotor force outside [0, max] by more than tolerance (N)."""
        forces = self._demanded(u_q)
        return bool(forces.min() < -tolerance or forces.max() > self.max_rotor_thrust + tolerance)

    def produced(self, u_q: np.ndarray) -> np.ndarray:
        """Per-UAV [T_qj, tau_j] actually produced after rotor saturation (8,; (8, B) for u_q (8, B))."""
        return lanes.matvec(self._from_rotors, self._clipped(u_q))

    def rotor_speeds(self, u_q: np.ndarray) -> np.ndarray:
        """Rotor angular speeds S_ji = sqrt(F_ji / k_t) (rad/s), 2x4."""
        return np.sqrt(self.rotor_forces(u_q) / self.params.thrust_coefficient)


# O^-2 = diag(1/d): a denormal weight divides to inf; weights within 1e-3..1e3 keep Gamma O^-2 Gamma^T (whose
# condition grows with the weight ratio, here at most 1e6) invertible in double precision.
WEIGHT_BOUND = Bound(1e-3, 1e3, "", "O^-2 = diag(1/d) (a denormal weight divides to inf); a weight ratio of at most "
                     "1e6 keeps Gamma O^-2 Gamma^T well conditioned")


@dataclass(frozen=True)
class ControlAllocator:
    """Weighted minimum-norm allocation (eqs. 9-12): u_q* = O^-2 Gamma^T (Gamma O^-2 Gamma^T)^-1 w_des.

    weights: d_ji of eq. 10, ordered like u_q; all > 0. The default (1, 1, 1, 1) per UAV makes each
    quadrotor's own roll torque and the differential thrust share roll control equally.
    """

    params: VehicleParams = field(default_factory=VehicleParams)
    weights: tuple[float, ...] = (1.0,) * 8
    gamma: np.ndarray = field(init=False, repr=False)
    matrix: np.ndarray = field(init=False, repr=False)
    _per_rotor: tuple[tuple[float, ...], ...] = field(init=False, repr=False)  # columns of the 8x4 rotor forces
    _rows: tuple[tuple[float, ...], ...] = field(init=False, repr=False)  # rows of matrix

    def __post_init__(self) -> None:
        d = np.asarray(WEIGHT_BOUND.check_all("ControlAllocator.weights", self.weights, 8))
        gamma = allocation_matrix(self.params.attachments)
        o_inv2 = np.diag(1.0 / d)
        object.__setattr__(self, "gamma", gamma)
        matrix = o_inv2 @ gamma.T @ np.linalg.inv(gamma @ o_inv2 @ gamma.T)
        object.__setattr__(self, "matrix", matrix)
        mixer_inverse = np.linalg.inv(rotor_mixer(self.params.arm_length, self.params.drag_ratio))
        per_rotor = np.kron(np.eye(2), mixer_inverse) @ matrix
        # allocate_within runs at every control step on 4 numbers: Python floats beat numpy calls on them.
        object.__setattr__(self, "_per_rotor", tuple(map(tuple, per_rotor.T.tolist())))
        object.__setattr__(self, "_rows", tuple(map(tuple, matrix.tolist())))

    def allocate(self, wrench_des: np.ndarray) -> np.ndarray:
        """u_q (8,) for the desired total [T, tau_x, tau_y, tau_z] (N, N m, body frame); (8, B) for B lanes'."""
        return lanes.matvec(self.matrix, wrench_des)

    def allocate_within(self, wrench_des: np.ndarray) -> np.ndarray:
        """Like :meth:`allocate`, but shrinks the demand so that no rotor leaves [0, max_thrust_per_uav / 4]:
        yaw torque gives way first, then roll/pitch torque, thrust last (yaw authority from rotor drag is
        the weakest). Returns u_q (8,); (8, B) for B lanes' demands (4, B)."""
        wrench_des = np.asarray(wrench_des, dtype=float)
        ops = lanes if wrench_des.ndim == 2 else lanes.floats
        w0, w1, w2, w3 = ops.rows(wrench_des)
        c0, c1, c2, c3 = self._per_rotor  # rotor forces per unit of each demand channel, 8 each
        hi = self.params.max_thrust_per_uav / 4
        thrust = [a * w0 for a in c0]
        tilt = [a * w1 + b * w2 for a, b in zip(c1, c2)]
        yaw = [a * w3 for a in c3]
        s_thrust = feasible_scale([0.0] * 8, thrust, hi, 0.0, ops)
        base = [s_thrust * x for x in thrust]
        s_tilt = feasible_scale(base, tilt, hi, 0.0, ops)
        base = [x + s_tilt * y for x, y in zip(base, tilt)]
        s_yaw = feasible_scale(base, yaw, hi, 0.0, ops)
        v0, v1, v2, v3 = w0 * s_thrust, w1 * s_tilt, w2 * s_tilt, w3 * s_yaw
        return np.array([a * v0 + b * v1 + c * v2 + d * v3 for a, b, c, d in self._rows])

    def total(self, u_q: np.ndarray) -> np.ndarray:
        """[T, tau] = Gamma u_q (eq. 6); (4, B) for B lanes'."""
        return lanes.matvec(self.gamma, u_q)


def feasible_scale(base: list, direction: list, upper, lower=0.0, ops: ModuleType = lanes.floats) -> float | np.ndarray:
    """Largest s in [0, 1] with lower <= base + s direction <= upper elementwise (base assumed feasible); upper
    and lower: one bound for all, or one per element. Per lane with ops=lanes (the elements lane values)."""
    uppers = upper if isinstance(upper, list | tuple) else repeat(upper)
    lowers = lower if isinstance(lower, list | tuple) else repeat(lower)
    scale = 1.0
    for x, d, hi, lo in zip(base, direction, uppers, lowers):
        reach = x + d
        if ops is lanes or not lo <= reach <= hi:  # lanes, or one element that may bind
            up, down = (d > 0) & (reach > hi), (d < 0) & (reach < lo)
            binds = up | down
            limit = (ops.where(up, hi, lo) - x) / ops.where(binds, d, 1.0)  # 1.0: no division by 0 where unused
            scale = ops.where(binds, ops.minimum(scale, limit), scale)
    return ops.maximum(scale, 0.0)


class CarrierActuators:
    """The paper's two quadrotors as a plant's actuators: per-UAV commands u_q (8,) -> the total [T, tau] they
    produce after rotor saturation (RotorLimits, eq. 6)."""

    def __init__(self, params: VehicleParams = VehicleParams()) -> None:
        self.limits = RotorLimits(params)
        self.allocator = ControlAllocator(params)

    def produced(self, u_q: np.ndarray) -> np.ndarray:
        return self.allocator.total(self.limits.produced(u_q))
