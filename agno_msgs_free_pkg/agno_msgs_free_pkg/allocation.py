"""Control allocation (paper eqs. 4, 6-12) and rotor saturation.

``u_q = [T_q1, tau_11, tau_12, tau_13, T_q2, tau_21, tau_22, tau_23]`` (eq. 7): per-quadrotor thrust
(N, along the common body z) and body torques (N m). The total ``[T, tau] = Gamma u_q`` (eq. 6).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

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
        """Unclipped rotor forces (8,: UAV 1's F_11..F_14, then UAV 2's) for the per-UAV commands u_q (N)."""
        return self._to_rotors @ np.reshape(np.asarray(u_q, dtype=float), 8)

    def _clipped(self, u_q) -> np.ndarray:
        """Rotor forces (8,), each clipped to its range."""
        forces = self._demanded(u_q)
        np.maximum(forces, 0.0, out=forces)  # in place: np.clip costs several times more on 8 values
        np.minimum(forces, self.max_rotor_thrust, out=forces)
        return forces

    def rotor_forces(self, u_q: np.ndarray) -> np.ndarray:
        """Rotor forces F (2x4, N) for the per-UAV commands, each clipped to its range
        (per-rotor clipping, as real ESCs do: a saturated command changes the other axes too; see
        ControlAllocator.allocate_within)."""
        forces = self._clipped(u_q)
        return forces.reshape(2, 4)

    def saturates(self, u_q: np.ndarray, tolerance: float = 1e-9) -> bool:
        """Whether clipping changes u_q: some rotor force outside [0, max] by more than tolerance (N)."""
        forces = self._demanded(u_q)
        return bool(forces.min() < -tolerance or forces.max() > self.max_rotor_thrust + tolerance)

    def produced(self, u_q: np.ndarray) -> np.ndarray:
        """Per-UAV [T_qj, tau_j] actually produced after rotor saturation (8,)."""
        return self._from_rotors @ self._clipped(u_q)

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
    # allocate_within's kernel arguments: the rotor forces per unit of each demand channel (8x4) and their range.
    _per_rotor: np.ndarray = field(init=False, repr=False, compare=False)
    _lower: np.ndarray = field(init=False, repr=False, compare=False)
    _upper: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        d = np.asarray(WEIGHT_BOUND.check_all("ControlAllocator.weights", self.weights, 8))
        gamma = allocation_matrix(self.params.attachments)
        o_inv2 = np.diag(1.0 / d)
        matrix = o_inv2 @ gamma.T @ np.linalg.inv(gamma @ o_inv2 @ gamma.T)
        mixer_inverse = np.linalg.inv(rotor_mixer(self.params.arm_length, self.params.drag_ratio))
        for name, value in (("gamma", gamma), ("matrix", matrix),
                            ("_per_rotor", np.ascontiguousarray(np.kron(np.eye(2), mixer_inverse) @ matrix)),
                            ("_lower", np.zeros(8)), ("_upper", np.full(8, self.params.max_thrust_per_uav / 4))):
            object.__setattr__(self, name, value)
        _kernels()  # loaded before a node's first sample

    def allocate(self, wrench_des: np.ndarray) -> np.ndarray:
        """u_q (8,) for the desired total [T, tau_x, tau_y, tau_z] (N, N m, body frame)."""
        return self.matrix @ np.asarray(wrench_des, dtype=float)

    def allocate_within(self, wrench_des: np.ndarray) -> np.ndarray:
        """Like :meth:`allocate`, but shrinks the demand so that no rotor leaves [0, max_thrust_per_uav / 4]:
        yaw torque gives way first, then roll/pitch torque, thrust last (yaw authority from rotor drag is
        the weakest). Returns u_q (8,) (allocation_kernels.allocate_within, its one lane)."""
        wrench_des = np.asarray(wrench_des, dtype=float)
        if wrench_des.shape != (4,):
            raise ValueError(f"ControlAllocator.allocate_within: expected [T, tau] (4,), got {wrench_des.shape}")
        u_q = np.empty((8, 1))
        demand = np.ascontiguousarray(wrench_des).reshape(4, 1)
        _kernels().allocate_within(demand, self._per_rotor, self._lower, self._upper, self.matrix, u_q)
        return u_q[:, 0]

    def total(self, u_q: np.ndarray) -> np.ndarray:
        """[T, tau] = Gamma u_q (eq. 6)."""
        return self.gamma @ np.asarray(u_q, dtype=float)


@functools.cache
def _kernels():
    """The compiled allocation (allocation_kernels), imported and loaded when the first ControlAllocator is built (or
    feasible_scale first called), before a node's first sample (measured: numba's import ~0.7 s, the first cached
    kernel of a process ~0.7 s, these ~0.01-0.02 s after another's; compiling them on a fresh install ~1.8 s)."""
    from . import allocation_kernels
    allocation_kernels.warm_up()
    return allocation_kernels


def feasible_scale(base, direction, upper, lower=0.0) -> float:
    """Largest s in [0, 1] with lower <= base + s direction <= upper elementwise (base assumed feasible); base and
    direction: n values; upper and lower: one bound for all, or n (allocation_kernels.feasible_scale)."""
    rows = np.empty((4, len(base)))
    rows[0], rows[1], rows[2], rows[3] = base, direction, lower, upper
    return _kernels().feasible_scale(rows[0], rows[1], rows[2], rows[3])


class CarrierActuators:
    """The paper's two quadrotors as a plant's actuators: per-UAV commands u_q (8,) -> the total [T, tau] they
    produce after rotor saturation (RotorLimits, eq. 6), one compiled kernel (allocation_kernels.carrier_produced:
    allocator.total(limits.produced(u_q)) to rounding)."""

    def __init__(self, params: VehicleParams = VehicleParams()) -> None:
        self.limits = RotorLimits(params)
        self.allocator = ControlAllocator(params)

    def produced(self, u_q: np.ndarray) -> np.ndarray:
        """[T, tau] (4,) for u_q (8,)."""
        out = np.empty((4, 1))
        # C order: the kernel was loaded for it (a strided u_q would compile another specialization).
        _kernels().carrier_produced(np.ascontiguousarray(u_q, dtype=float).reshape(8, 1), *self.matrices(),
                                    self.limits.max_rotor_thrust, out)
        return out[:, 0]

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(to_rotors, from_rotors, gamma): the kernel's matrices (8x8, 8x8, 4x8)."""
        return self.limits._to_rotors, self.limits._from_rotors, self.allocator.gamma
