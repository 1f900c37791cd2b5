"""Any multirotor described by data: mass and inertia for the estimators, rotors for rotor-level inputs.

A :class:`Vehicle` is a rigid body (mass, principal inertia about its CoM, gravity) with an optional tuple of
:class:`Rotor` s. The estimators need only the rigid body (:meth:`Vehicle.to_params`); the rotors turn
per-rotor inputs (speeds, thrusts, PX4-style normalized commands) into the total input
``u = [T, tau_x, tau_y, tau_z]`` the estimators take (:meth:`Vehicle.rotor_matrix`), and give the range of u
the rotors can produce (:meth:`Vehicle.input_limits`). :func:`load_vehicle` reads a YAML file or one of the
presets in ``vehicle_presets/`` (:func:`available_vehicles`).

Conventions
-----------
* Body frame FLU (x forward, y left, z up, REP-103) at the CoM; inertia (Ixx, Iyy, Izz) is principal, about the
  CoM, in that frame (kg m^2). Every rotor thrusts along +z body.
* ``position``: the rotor hub from the CoM (m, body FLU); its z does not enter u (a thrust along z at height z
  has no torque from z).
* ``spin = +1``: the rotor turns counter-clockwise seen from above (its angular velocity is +z body); the
  reaction (drag) torque on the body is then ``-k_m w^2`` about body z, i.e. ``-(k_m / k_f) f`` for its thrust
  f. ``spin = -1`` (clockwise) gives ``+(k_m / k_f) f``. This is gz-sim's MulticopterMotorModel law
  (``dragTorque = -turningDirection * thrust * momentConstant``, turningDirection ccw = +1, cw = -1), so a
  Gazebo model's ``turningDirection`` maps to ``spin`` directly. A PX4 FRD model flips y and z: its rotor
  (x, y) is (x, -y) here, and its CCW rotor is still +1 here (seen from above is the same view).
* ``u = A f``: ``T = sum f_i``, ``tau = sum r_i x (0, 0, f_i) + (0, 0, -spin_i (k_m/k_f)_i f_i)``, so
  ``A[:, i] = [1, y_i, -x_i, -spin_i moment_ratio_i]``.

Rotor inputs: thrust ``f = k_f w^2`` (N, w in rad/s), drag ``k_m w^2`` (N m). A rotor without
``thrust_coefficient`` (a simulator that models thrust per normalized command, e.g. jMAVSim) has no speed model:
it takes thrusts and normalized commands only. ``min_thrust``/``max_thrust`` bound the thrust
(:meth:`Vehicle.input_limits`); ``time_constant`` is an optional first-order motor lag (s), stored for simulators
(the wrench methods map a steady input to its steady wrench; they do not integrate the lag).

Core module: numpy only (PyYAML in the loader); no ROS, no I/O except :func:`load_vehicle` reading its file.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from .allocation import feasible_scale
from .control import AttitudeGains, PositionGains
from .model import VehicleParams

PRESET_PACKAGE = __package__ or "agno_msgs_free_pkg"
PRESET_DIR = "vehicle_presets"
# Commands come from float32 topics and rounding: within this of [0, 1] they are taken (and clipped).
COMMAND_TOLERANCE = 1e-6
# A rotor thrust this far below 0 N (rounding of an allocation) is still taken as given; below it is refused.
THRUST_TOLERANCE = 1e-9
# Two values given for one quantity (max_speed and max_thrust, k_m and moment_ratio) must agree this closely.
CONSISTENCY_TOLERANCE = 1e-6
# Smallest singular value of the row-normalized rotor matrix, relative to its largest, for "full rank 4".
RANK_TOLERANCE = 1e-9
CHANNELS = ("T", "tau_x", "tau_y", "tau_z")


def _owner_error(owner: str, name: str, reason: str) -> ValueError:
    return ValueError(f"{owner}: field {name!r}: {reason}")


def _number(owner: str, name: str, value, unit: str, *, low: float | None = None, positive: bool = False) -> float:
    """A finite real number (bool and str refused) as float, > 0 if positive, >= low if low is given."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _owner_error(owner, name, f"must be a finite number ({unit}), got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise _owner_error(owner, name, f"must be a finite number ({unit}), got {value!r}")
    if positive and not x > 0:
        raise _owner_error(owner, name, f"must be > 0 {unit}, got {value!r}")
    if low is not None and not x >= low:
        raise _owner_error(owner, name, f"must be >= {low:g} {unit}, got {value!r}")
    return x


def _optional(owner: str, name: str, value, unit: str, **kw) -> float | None:
    return None if value is None else _number(owner, name, value, unit, **kw)


def _triple(owner: str, name: str, value, unit: str, *, positive: bool = False) -> tuple[float, float, float]:
    if isinstance(value, str | bytes | Mapping):
        items = None
    else:
        try:
            items = list(value)
        except TypeError:
            items = None
    if items is None or len(items) != 3:
        raise _owner_error(owner, name, f"must be 3 numbers ({unit}), got {value!r}")
    return tuple(_number(owner, f"{name}[{i}]", v, unit, positive=positive) for i, v in enumerate(items))


def _agree(a: float, b: float) -> bool:
    return abs(a - b) <= CONSISTENCY_TOLERANCE * max(abs(a), abs(b))


@dataclass(frozen=True)
class Rotor:
    """One rotor; see the module docstring for the frame and the spin convention.

    name: unique within its vehicle. position: (x, y, z) from the CoM, m, body FLU. spin: +1 (CCW seen from
    above: drag torque -k_m w^2 about body z) or -1 (CW: +k_m w^2).
    thrust_coefficient k_f (N/(rad/s)^2), optional: without it the rotor has no speed model (thrusts and
    normalized commands only) and max_thrust is required.
    moment_coefficient k_m (N m/(rad/s)^2) or moment_ratio k_m/k_f (m): give either (both if they agree); after
    construction both are set (moment_coefficient stays None without k_f).
    max_speed (rad/s) and/or max_thrust (N): one is enough with k_f (max_thrust = k_f max_speed^2; both must
    agree); after construction both are set (max_speed None without k_f). min_speed/min_thrust likewise, default 0.
    time_constant (s): first-order motor lag, 0 = none.
    """

    name: str
    position: tuple[float, float, float]
    spin: int
    thrust_coefficient: float | None = None
    moment_coefficient: float | None = None
    moment_ratio: float | None = None
    max_speed: float | None = None
    max_thrust: float | None = None
    min_speed: float | None = None
    min_thrust: float | None = None
    time_constant: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"Rotor: field 'name': must be a non-empty string, got {self.name!r}")
        owner = f"Rotor {self.name!r}"
        put = object.__setattr__
        put(self, "position", _triple(owner, "position", self.position, "m, body FLU from the CoM"))
        if isinstance(self.spin, bool) or self.spin not in (1, -1):
            raise _owner_error(owner, "spin", f"must be +1 (counter-clockwise seen from above) or -1 (clockwise), "
                                              f"got {self.spin!r}")
        put(self, "spin", int(self.spin))
        k_f = _optional(owner, "thrust_coefficient", self.thrust_coefficient, "N/(rad/s)^2", positive=True)
        k_m = _optional(owner, "moment_coefficient", self.moment_coefficient, "N m/(rad/s)^2", low=0.0)
        ratio = _optional(owner, "moment_ratio", self.moment_ratio, "m", low=0.0)
        put(self, "thrust_coefficient", k_f)
        if k_m is None and ratio is None:
            raise _owner_error(owner, "moment_coefficient", "give moment_coefficient k_m (N m/(rad/s)^2) or "
                                                             "moment_ratio k_m/k_f (m): neither was given")
        if k_m is not None:
            if k_f is None:
                raise _owner_error(owner, "moment_coefficient", "needs thrust_coefficient (to convert it to "
                                                                 "N m per N); give moment_ratio instead")
            if ratio is not None and not _agree(ratio, k_m / k_f):
                raise _owner_error(owner, "moment_ratio", f"{ratio!r} m disagrees with moment_coefficient / "
                                                          f"thrust_coefficient = {k_m / k_f!r} m")
            ratio = k_m / k_f if ratio is None else ratio
        else:
            k_m = None if k_f is None else ratio * k_f
        put(self, "moment_coefficient", k_m)
        put(self, "moment_ratio", ratio)
        min_speed_given = self.min_speed is not None and self.min_thrust is None
        for bound, default in (("max", None), ("min", 0.0)):
            speed = _optional(owner, f"{bound}_speed", getattr(self, f"{bound}_speed"), "rad/s", low=0.0)
            thrust = _optional(owner, f"{bound}_thrust", getattr(self, f"{bound}_thrust"), "N", low=0.0)
            if speed is not None and k_f is None:
                raise _owner_error(owner, f"{bound}_speed", f"needs thrust_coefficient; give {bound}_thrust instead")
            if speed is not None and thrust is not None and not _agree(thrust, k_f * speed * speed):
                raise _owner_error(owner, f"{bound}_thrust", f"{thrust!r} N disagrees with thrust_coefficient * "
                                                             f"{bound}_speed^2 = {k_f * speed * speed!r} N")
            if thrust is None:
                thrust = default if speed is None else k_f * speed * speed
            if thrust is None:
                raise _owner_error(owner, "max_thrust", "give max_thrust (N)" if k_f is None
                                   else "give max_speed (rad/s) or max_thrust (N)")
            if speed is None and k_f is not None:
                speed = math.sqrt(thrust / k_f)
            put(self, f"{bound}_speed", speed)
            put(self, f"{bound}_thrust", thrust)
        if not self.max_thrust > 0:
            raise _owner_error(owner, "max_thrust", f"must be > 0 N, got {self.max_thrust!r}")
        if self.min_thrust > self.max_thrust:
            which = "min_speed" if min_speed_given else "min_thrust"
            raise _owner_error(owner, which, f"min_thrust {self.min_thrust!r} N (min_speed {self.min_speed!r} "
                                             f"rad/s) exceeds max_thrust {self.max_thrust!r} N (max_speed "
                                             f"{self.max_speed!r} rad/s)")
        put(self, "time_constant", _number(owner, "time_constant", self.time_constant, "s", low=0.0))


ROTOR_FIELDS = tuple(f.name for f in fields(Rotor))


@dataclass(frozen=True)
class RigidBodyParams:
    """What the estimators read from a vehicle: mass (kg), principal inertia (Ixx, Iyy, Izz) about the CoM
    (kg m^2, body FLU) and g (m/s^2). estimators/agno.py and estimators/ekf.py use params.mass, params.inertia and
    params.g only (model.hover_input and model.generalized_inertia too), so this stands in for
    model.VehicleParams wherever only the rigid body is needed; a consumer of the carrier's geometry
    (attachments, arm_length, ...: allocation.RotorLimits, screening.InputLimits) fails loudly on it instead of
    silently using a fictitious carrier."""

    mass: float
    inertia: tuple[float, float, float]
    g: float = 9.81

    def __post_init__(self) -> None:
        owner = "RigidBodyParams"
        object.__setattr__(self, "mass", _number(owner, "mass", self.mass, "kg", positive=True))
        object.__setattr__(self, "inertia", _triple(owner, "inertia", self.inertia, "kg m^2", positive=True))
        object.__setattr__(self, "g", _number(owner, "g", self.g, "m/s^2", positive=True))


def _level_inertia_norm(mass: float, inertia) -> float:
    """|M|_2 of M = blkdiag(m 1_3, J) at level attitude (J(0) = diag(I)): the largest of m, Ixx, Iyy, Izz."""
    return max(float(mass), *(float(i) for i in inertia))


def _freeze_value(value):
    if isinstance(value, list | tuple):
        return tuple(_freeze_value(v) for v in value)
    if isinstance(value, np.ndarray):
        return tuple(value.tolist())
    return value


@dataclass(frozen=True)
class Vehicle:
    """A multirotor: rigid body plus rotors; see the module docstring.

    name: label. mass (kg) > 0. inertia (Ixx, Iyy, Izz) > 0 about the CoM, kg m^2, body FLU. g (m/s^2) > 0.
    rotors: tuple of Rotor (may be empty: then only wrench-level input [T, tau] is known); with rotors the
    rotor matrix must have rank 4 and the rotors must lift m g. gains: estimator name -> options of that
    estimator (its config fields, e.g. {"agno": {"k0": 0.5}}), validated by building the estimator; they override
    :meth:`scaled_estimator_options`' rule per option.
    """

    name: str
    mass: float
    inertia: tuple[float, float, float]
    g: float = 9.81
    rotors: tuple[Rotor, ...] = ()
    gains: Mapping[str, Mapping[str, Any]] = field(default_factory=dict, hash=False)
    _matrix: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"Vehicle: field 'name': must be a non-empty string, got {self.name!r}")
        owner = f"Vehicle {self.name!r}"
        put = object.__setattr__
        put(self, "mass", _number(owner, "mass", self.mass, "kg", positive=True))
        put(self, "inertia", _triple(owner, "inertia", self.inertia, "kg m^2 (Ixx, Iyy, Izz)", positive=True))
        put(self, "g", _number(owner, "g", self.g, "m/s^2", positive=True))
        if isinstance(self.rotors, str | bytes | Mapping) or not hasattr(self.rotors, "__iter__"):
            raise _owner_error(owner, "rotors", f"must be a sequence of Rotor, got {self.rotors!r}")
        rotors = tuple(self.rotors)
        seen: set[str] = set()
        for i, rotor in enumerate(rotors):
            if not isinstance(rotor, Rotor):
                raise _owner_error(owner, f"rotors[{i}]", f"must be a Rotor, got {rotor!r}")
            if rotor.name in seen:
                raise _owner_error(owner, f"rotors[{i}].name", f"duplicate rotor name {rotor.name!r}")
            seen.add(rotor.name)
        put(self, "rotors", rotors)
        # Columns [1, y, -x, -spin k_m/k_f] (0.0 - v: a +0.0 where a rotor has x = 0 or no drag, not -0.0).
        columns = [[1.0, r.position[1] + 0.0, 0.0 - r.position[0], 0.0 - r.spin * r.moment_ratio] for r in rotors]
        matrix = np.array(columns, dtype=float).reshape(len(rotors), 4).T
        matrix.setflags(write=False)
        put(self, "_matrix", matrix)
        if rotors:
            self._check_rotors(owner)
        put(self, "gains", self._checked_gains(owner))

    def _check_rotors(self, owner: str) -> None:
        a = self._matrix
        scale = np.abs(a).max(axis=1)
        dead = [CHANNELS[i] for i in range(4) if scale[i] == 0]
        if dead:
            raise _owner_error(owner, "rotors", f"rotors cannot produce independent [T, tau]: no rotor produces "
                                                f"{', '.join(dead)} (rotor_matrix rank < 4)")
        normalized = a / scale[:, None]
        u, s, _ = np.linalg.svd(normalized)  # u is 4x4: its last column spans what no thrusts reach if rank < 4
        rank = int(np.sum(s >= RANK_TOLERANCE * s[0]))
        if rank < 4:
            missing = u[:, -1] / scale
            missing = missing / np.abs(missing).max()
            combo = " ".join(f"{c:+.3g} {ch}" for c, ch in zip(missing, CHANNELS) if abs(c) > 1e-9)
            raise _owner_error(owner, "rotors", f"rotors cannot produce independent [T, tau]: rotor_matrix has rank "
                                                f"{rank} < 4 with {len(self.rotors)} rotors ({combo} = 0 for any "
                                                "thrusts: e.g. all rotors on one line, or yaw drag that cancels)")
        lift = sum(r.max_thrust for r in self.rotors)
        if not lift > self.mass * self.g:
            raise _owner_error(owner, "rotors", f"the rotors' total max_thrust {lift:.6g} N cannot lift mass * g = "
                                                f"{self.mass * self.g:.6g} N (units? mass in kg, thrust in N)")

    def _checked_gains(self, owner: str) -> Mapping[str, Mapping[str, Any]]:
        if self.gains is None:
            return MappingProxyType({})
        if not isinstance(self.gains, Mapping):
            raise _owner_error(owner, "gains", f"must map estimator names to option mappings, got {self.gains!r}")
        from .estimators import make_estimator  # lazy: the estimators never need this module at import

        params = self.to_params()
        frozen = {}
        for name, options in self.gains.items():
            if not isinstance(options, Mapping):
                raise _owner_error(owner, f"gains[{name!r}]", f"must map option names to values, got {options!r}")
            opts = {str(k): _freeze_value(v) for k, v in options.items()}
            try:
                make_estimator(name, params, 0.01, **opts)  # the estimator's own config class validates them
            except (TypeError, ValueError) as err:
                raise _owner_error(owner, f"gains[{name!r}]", str(err)) from None
            frozen[name] = MappingProxyType(opts)
        return MappingProxyType(frozen)

    # ----------------------------------------------------------------------------------------- rigid body

    def to_params(self) -> RigidBodyParams:
        """mass, inertia and g for the estimators (see RigidBodyParams)."""
        return RigidBodyParams(self.mass, self.inertia, self.g)

    @property
    def inertia_norm(self) -> float:
        """|M|_2 at level attitude, M = blkdiag(m 1_3, diag(I)): max(m, Ixx, Iyy, Izz) (kg, kg m^2)."""
        return _level_inertia_norm(self.mass, self.inertia)

    # ----------------------------------------------------------------------------------------- rotors

    def rotor_matrix(self) -> np.ndarray:
        """A (4, n): [T, tau_x, tau_y, tau_z] = A @ f for per-rotor thrusts f (N), rotors in order (a copy)."""
        return self._matrix.copy()

    def _inputs(self, what: str, values, unit: str) -> np.ndarray:
        owner = f"Vehicle {self.name!r}"
        try:
            x = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{owner}: {what} must be {len(self.rotors)} numbers ({unit}), got {values!r}") from None
        if x.shape != (len(self.rotors),):
            raise ValueError(f"{owner}: {what} must be {len(self.rotors)} numbers ({unit}) in rotor order "
                             f"{[r.name for r in self.rotors]}, got shape {x.shape}")
        for i, (rotor, v) in enumerate(zip(self.rotors, x.tolist())):
            if not math.isfinite(v):
                raise ValueError(f"{owner}: {what}[{i}] (rotor {rotor.name!r}) must be finite, got {v!r}")
        return x

    def wrench_from_thrusts(self, thrusts) -> np.ndarray:
        """[T, tau] (4,) for per-rotor thrusts (N): A @ f. A thrust below 0 N (beyond THRUST_TOLERANCE) is
        refused naming the rotor. Thrusts beyond max_thrust are taken (range screening: input_limits)."""
        f = self._inputs("thrusts", thrusts, "N")
        for i, (rotor, v) in enumerate(zip(self.rotors, f.tolist())):
            if v < -THRUST_TOLERANCE:
                raise ValueError(f"Vehicle {self.name!r}: thrusts[{i}] (rotor {rotor.name!r}) = {v!r} N is negative")
        return self._matrix @ f

    def wrench_from_speeds(self, speeds) -> np.ndarray:
        """[T, tau] (4,) for rotor speeds w (rad/s, >= 0) in rotor order: thrust k_f w^2, drag k_m w^2 (about
        -spin z). Refuses wrong lengths, non-finite and negative speeds, and rotors without thrust_coefficient."""
        w = self._inputs("speeds", speeds, "rad/s")
        for i, (rotor, v) in enumerate(zip(self.rotors, w.tolist())):
            if rotor.thrust_coefficient is None:
                raise ValueError(f"Vehicle {self.name!r}: rotor {rotor.name!r} has no thrust_coefficient, so its "
                                 "speed means no thrust: use wrench_from_thrusts or wrench_from_normalized")
            if v < 0:
                raise ValueError(f"Vehicle {self.name!r}: speeds[{i}] (rotor {rotor.name!r}) = {v!r} rad/s is "
                                 "negative (rotors turn one way: spin gives the direction)")
        k_f = np.array([r.thrust_coefficient for r in self.rotors])
        return self._matrix @ (k_f * w * w)

    def wrench_from_normalized(self, commands, thrust_model_factor: float = 0.0) -> np.ndarray:
        """[T, tau] (4,) for per-rotor commands s in [0, 1] (PX4 output semantics).

        Relative thrust rel = f s^2 + (1 - f) s with f = thrust_model_factor (PX4's THR_MDL_FAC, in [0, 1];
        src/lib/mixer_module/motor_params.c: "rel_thrust = factor * rel_signal^2 + (1-factor) * rel_signal");
        thrust_i = rel_i * max_thrust_i (min_thrust is not used: rel = 0 is no thrust). Note where PX4 applies
        the curve: actuator_motors.control[] is already the relative *thrust* (FunctionMotors.hpp inverts the curve
        to get the motor signal), so pass actuator_motors values with f = 0, and motor signals (actuator_outputs
        mapped to [0, 1]) with the vehicle's THR_MDL_FAC. Commands outside [0, 1] by more than COMMAND_TOLERANCE,
        non-finite values and wrong lengths are refused naming the rotor."""
        factor = _number(f"Vehicle {self.name!r}.wrench_from_normalized", "thrust_model_factor",
                         thrust_model_factor, "THR_MDL_FAC in [0, 1]", low=0.0)
        if factor > 1.0:
            raise ValueError(f"Vehicle {self.name!r}.wrench_from_normalized: field 'thrust_model_factor': must be "
                             f"in [0, 1] (THR_MDL_FAC), got {thrust_model_factor!r}")
        s = self._inputs("commands", commands, "normalized, [0, 1]")
        for i, (rotor, v) in enumerate(zip(self.rotors, s.tolist())):
            if not -COMMAND_TOLERANCE <= v <= 1.0 + COMMAND_TOLERANCE:
                raise ValueError(f"Vehicle {self.name!r}: commands[{i}] (rotor {rotor.name!r}) = {v!r} is outside "
                                 f"[0, 1] (tolerance {COMMAND_TOLERANCE:g})")
        s = np.clip(s, 0.0, 1.0)
        rel = factor * s * s + (1.0 - factor) * s
        return self._matrix @ (rel * np.array([r.max_thrust for r in self.rotors]))

    def input_limits(self) -> np.ndarray:
        """(4, 2): per channel of [T, tau_x, tau_y, tau_z], [lo, hi] over rotor thrusts in [min_thrust, max_thrust].

        u = A f is linear and the thrust set is a box, so each channel's exact range is the sum over rotors of
        min/max(A_ij lo_j, A_ij hi_j) (as screening.InputLimits does for the carrier). It is the per-channel
        bounding box of the reachable set, not the set itself (the channels share the rotors). No margin."""
        if not self.rotors:
            raise ValueError(f"Vehicle {self.name!r} has no rotors: its input range is unknown (wrench-level only)")
        lo = np.array([r.min_thrust for r in self.rotors])
        hi = np.array([r.max_thrust for r in self.rotors])
        a = self._matrix
        return np.stack([np.minimum(a * lo, a * hi).sum(axis=1), np.maximum(a * lo, a * hi).sum(axis=1)], axis=1)

    # ----------------------------------------------------------------------------------------- estimator gains

    def scaled_estimator_options(self, estimator_name: str) -> dict[str, Any]:
        """make_estimator options for this vehicle: the rule below, then the vehicle's own gains (per option).

        Table I's kappa gains (k0 0.78, k1 0.3, k2 0.35) and the EKF's Q (EkfConfig defaults) are absolute numbers
        tuned for the paper's 3.9-kg carrier (model.VehicleParams()). The rule keeps the paper's time constants.

        agno, agno_literal. The error dynamics are de/dt = -kappa M^-1 e (eq. 34), whose slowest mode has the time
        constant tau = lambda_max(M) / kappa = |M|_2 / kappa, with kappa = k0 + k1 |eta_dot| + k2 |M|_2 (eq. 39).
        Let s = |M|_vehicle / |M|_paper (level attitude: |M|_2 = max(m, Ixx, Iyy, Izz); 3.9 for the carrier, and
        the mass for every multirotor preset). With k0' = s k0, k1' = s k1, k2' = k2:
            kappa' = s k0 + s k1 |eta_dot| + k2 s |M|_paper = s kappa   (k2 multiplies |M| already),
            tau'   = |M|_vehicle / kappa' = s |M|_paper / (s kappa) = tau
        for the same motion |eta_dot|: the same convergence as on the paper's vehicle. A scalar gain keeps only the
        slowest mode's time constant; mode i runs at lambda_i(M) / kappa, so where I/m is small the torque channels
        are fast: Crazyflie roll 1.66e-5 / 0.0149 = 1.1 ms (the carrier's pitch: 0.061 / 2.14 = 28 ms), i.e. the
        torque estimate passes the rate noise (semi-implicit update: stable; explicit, semi_implicit=False, would
        need dt kappa / I_min < 2, erratum 10, and is unstable there). That is eq. 39's scalar kappa, not the rule:
        agno_tuned's per-channel bandwidths do not have it.
        agno_tuned. Its bandwidths are per channel in rad/s and K = diag(w) M(eta) uses this vehicle's M, so the
        same bandwidths are the same time constants on any vehicle: no options (its preset stays).
        ekf. At level attitude M = diag(m, m, m, Ixx, Iyy, Izz) and channel i of the generalized wrench w enters
        only eta_dd_i = (w_i - ...) / M_ii. In the scaled variable w_i / M_ii (an acceleration) the filter of this
        vehicle is the paper's filter exactly when its random walk and prior scale with M_ii^2:
            q_wrench'_i = q_wrench_i (M_ii' / M_ii)^2,  p0_wrench'_i = p0_wrench_i (M_ii' / M_ii)^2,
        the mass ratio for the force channels and the per-axis inertia ratio for the torque channels; the
        measurement noises r_eta, r_eta_dot (a sensor property) and q_eta, q_eta_dot (kinematic slack, m and rad
        units) are unchanged. Same gains in the scaled variables: the same time constants and the same relative
        noise (exact for forces at any attitude; for torques at level attitude, where J(0) = diag(I)). A scaled
        value is clipped into the bound its config enforces (ekf.VARIANCE_BOUND, agno.AGNO_BOUNDS): e.g. the
        Crazyflie's roll channel would get 0.01 (1.66e-5 / 3.227)^2 = 2.6e-13 < 1e-12.

        For the paper's carrier the rule returns Table I / EkfConfig's defaults exactly (every ratio is 1.0). An
        estimator without a rule takes only the vehicle's own gains (ValueError if it has none).
        """
        own = dict(self.gains.get(estimator_name, {}))
        paper = VehicleParams()
        if estimator_name in ("agno", "agno_literal"):
            from .estimators.agno import AGNO_BOUNDS, AgnoConfig

            base = AgnoConfig()
            s = self.inertia_norm / _level_inertia_norm(paper.mass, paper.inertia)
            rule = {"k0": _clip(AGNO_BOUNDS["k0"], base.k0 * s), "k1": _clip(AGNO_BOUNDS["k1"], base.k1 * s),
                    "k2": base.k2}
        elif estimator_name == "agno_tuned":
            rule = {}
        elif estimator_name == "ekf":
            from .estimators.ekf import VARIANCE_BOUND, EkfConfig

            base = EkfConfig()
            ratios = (self.mass / paper.mass,) * 3 + tuple(a / b for a, b in zip(self.inertia, paper.inertia))
            rule = {name: tuple(_clip(VARIANCE_BOUND, v * r * r) for v, r in zip(getattr(base, name), ratios))
                    for name in ("q_wrench", "p0_wrench")}
        elif own:
            rule = {}
        else:
            from .estimators import available_estimators

            raise ValueError(f"Vehicle {self.name!r}: no scaling rule for estimator {estimator_name!r} (rules: agno, "
                             f"agno_literal, agno_tuned, ekf; estimators: {', '.join(available_estimators())}); "
                             "give its options in the vehicle's gains")
        return {**rule, **own}


class RotorAllocator:
    """A vehicle's rotors as the controller's allocator and the plant's actuators (commands: per-rotor thrusts in
    N, rotor order). ``allocate_within(desired)``: the minimum-norm thrusts (pseudo-inverse of the rotor matrix) for
    a desired [T, tau], the demand shrunk so that no rotor leaves [min_thrust, max_thrust]: yaw torque gives way
    first, then roll/pitch torque, thrust last (as allocation.ControlAllocator for the carrier). ``produced(f)``:
    the total [T, tau] of the thrusts after saturation."""

    def __init__(self, vehicle: Vehicle) -> None:
        if not vehicle.rotors:
            raise ValueError(f"RotorAllocator: vehicle {vehicle.name!r} has no rotors")
        self.vehicle = vehicle
        self._matrix = vehicle.rotor_matrix()
        self._per_channel = np.linalg.pinv(self._matrix)  # (n, 4): thrusts per unit of each demand channel
        self._lo = [r.min_thrust for r in vehicle.rotors]
        self._hi = [r.max_thrust for r in vehicle.rotors]

    def allocate_within(self, desired) -> np.ndarray:
        w = np.asarray(desired, dtype=float)
        per = self._per_channel
        thrust, tilt, yaw = (per[:, 0] * w[0]).tolist(), (per[:, 1:3] @ w[1:3]).tolist(), (per[:, 3] * w[3]).tolist()
        zero = [0.0] * len(thrust)
        s_thrust = feasible_scale(zero, thrust, self._hi, [min(0.0, lo) for lo in self._lo])
        base = [s_thrust * x for x in thrust]
        s_tilt = feasible_scale(base, tilt, self._hi, self._lo)
        base = [x + s_tilt * y for x, y in zip(base, tilt)]
        s_yaw = feasible_scale(base, yaw, self._hi, self._lo)
        return per @ (w * np.array([s_thrust, s_tilt, s_tilt, s_yaw]))

    def produced(self, thrusts) -> np.ndarray:
        return self._matrix @ np.clip(np.asarray(thrusts, dtype=float), self._lo, self._hi)

    def total(self, thrusts) -> np.ndarray:
        return self._matrix @ np.asarray(thrusts, dtype=float)


def scaled_controller_gains(vehicle: Vehicle) -> tuple[PositionGains, AttitudeGains]:
    """The flight controller's gains for a vehicle, from the paper vehicle's (control.PositionGains/AttitudeGains
    defaults) by one rule: the loop gains c1, c2 and the NFTSMC gains are rates (1/s) and stay; the adapted
    disturbance bound d_max scales with the weight (30 N is 0.78 m g on the carrier); the bound on the commanded
    Euler accelerations is the same fraction of each axis' torque authority (the vehicle's torque range over its
    inertia) as on the carrier: 6, 40, 0.25 rad/s^2 are 0.56, 0.56 and 0.58 of the carrier's 10.8, 71.7, 0.43."""
    paper, position, attitude = cached_vehicle("paper_carrier"), PositionGains(), AttitudeGains()
    if vehicle.rotors and not _same_body(vehicle, paper):
        authority = vehicle.input_limits()[1:, 1] / np.asarray(vehicle.inertia)
        paper_authority = paper.input_limits()[1:, 1] / np.asarray(paper.inertia)
        fraction = np.asarray(attitude.max_angular_acceleration) / paper_authority
        position = dataclasses.replace(position, d_max=position.d_max * vehicle.mass / paper.mass)
        attitude = dataclasses.replace(attitude, max_angular_acceleration=tuple((fraction * authority).tolist()))
    return position, attitude


def push_scale(vehicle: Vehicle) -> tuple[float, float]:
    """(force, torque) factors that carry the paper's pushes (scenarios, for the 3.9-kg carrier) over to a vehicle:
    the same fraction of its weight and of its yaw-torque authority (Scenario.scaled)."""
    paper = cached_vehicle("paper_carrier")
    if not vehicle.rotors:
        raise ValueError(f"push_scale: vehicle {vehicle.name!r} has no rotors, so no torque authority to scale by")
    return vehicle.mass / paper.mass, float(vehicle.input_limits()[3, 1] / paper.input_limits()[3, 1])


def _same_body(a: Vehicle, b: Vehicle) -> bool:
    return (a.mass, tuple(a.inertia), a.g) == (b.mass, tuple(b.inertia), b.g)


CONTROL_SOURCES = ("wrench", "rotor_speeds", "normalized_thrust", "normalized_signal")
"""What a node's control input is: the total [T, tau] (WrenchStamped), or per rotor (JointState, names = the
vehicle's rotor names in any order): speeds in rad/s (``velocity``: ESC telemetry, Gazebo's motor model), relative
thrust in [0, 1] (``effort``: PX4 actuator_motors semantics, thrust = c max_thrust), or a relative motor signal in
[0, 1] (``effort``, mapped through PX4's curve rel = f s^2 + (1 - f) s, f = THR_MDL_FAC)."""


def in_rotor_order(vehicle: Vehicle, names, values) -> np.ndarray:
    """values (one per name) in the vehicle's rotor order; ValueError naming a missing/unknown/repeated name."""
    rotors = [r.name for r in vehicle.rotors]
    names, values = list(names), list(values)
    if len(names) != len(values):
        raise ValueError(f"rotor input: {len(names)} names but {len(values)} values")
    unknown = sorted(set(names) - set(rotors))
    repeated = sorted({n for n in names if names.count(n) > 1})
    missing = [n for n in rotors if n not in names]
    if unknown or repeated or missing:
        raise ValueError(f"rotor input: names {names} do not match the rotors {rotors} of vehicle "
                         f"{vehicle.name!r} (unknown {unknown}, repeated {repeated}, missing {missing})")
    return np.array([float(values[names.index(n)]) for n in rotors])


class RotorInput:
    """Per-rotor input -> the total [T, tau] the estimators take, for one vehicle and CONTROL_SOURCES entry (not
    "wrench"). ``total(t, names, values)``: the values matched to the vehicle's rotors by name (any order; a missing,
    unknown or repeated name is refused naming it), converted (Vehicle.wrench_from_speeds / wrench_from_normalized
    semantics), and, with ``motor_lag``, each rotor's thrust passed through its first-order lag (Rotor.time_constant,
    exact discretization over the stamp step; the first sample and a time going back start at the command)."""

    def __init__(self, vehicle: Vehicle, source: str, thrust_model_factor: float = 0.0,
                 motor_lag: bool = False) -> None:
        if source not in CONTROL_SOURCES[1:]:
            raise ValueError(f"RotorInput: source must be one of {list(CONTROL_SOURCES[1:])}, got {source!r}")
        if not vehicle.rotors:
            raise ValueError(f"RotorInput: vehicle {vehicle.name!r} has no rotors: a {source} input needs them")
        if source == "rotor_speeds" and any(r.thrust_coefficient is None for r in vehicle.rotors):
            raise ValueError(f"RotorInput: vehicle {vehicle.name!r} gives no thrust_coefficient: speeds mean no thrust")
        self.vehicle, self.source, self.motor_lag = vehicle, source, motor_lag
        self.thrust_model_factor = thrust_model_factor
        vehicle.wrench_from_normalized(np.zeros(len(vehicle.rotors)), thrust_model_factor)  # validates the factor
        self._k_f = np.array([r.thrust_coefficient or 0.0 for r in vehicle.rotors])
        self._max = np.array([r.max_thrust for r in vehicle.rotors])
        self._tau = np.array([r.time_constant for r in vehicle.rotors])
        self.reset()

    def reset(self) -> None:
        self._t: float | None = None
        self._thrust: np.ndarray | None = None  # lagged per-rotor thrust (N)

    def ordered(self, names, values) -> np.ndarray:
        return in_rotor_order(self.vehicle, names, values)

    def total(self, t: float, names, values) -> np.ndarray:
        """[T, tau] (4,) applied from time t (s) on; ValueError (state unchanged) for a bad input."""
        x = self.ordered(names, values)
        if self.source == "rotor_speeds":
            self.vehicle.wrench_from_speeds(x)  # its checks: finite, >= 0
            thrust = self._k_f * x * x
        else:
            self.vehicle.wrench_from_normalized(x, self.thrust_model_factor if self.source == "normalized_signal"
                                                else 0.0)
            s = np.clip(x, 0.0, 1.0)
            f = self.thrust_model_factor if self.source == "normalized_signal" else 0.0
            thrust = (f * s * s + (1.0 - f) * s) * self._max
        if self.motor_lag:
            if self._thrust is None or self._t is None or not t > self._t:
                self._thrust = thrust
            else:
                with np.errstate(divide="ignore"):
                    step = np.where(self._tau > 0, -np.expm1(-(t - self._t) / np.where(self._tau > 0, self._tau, 1.0)),
                                    1.0)
                self._thrust = self._thrust + step * (thrust - self._thrust)
            thrust = self._thrust
        self._t = t
        return self.vehicle.wrench_from_thrusts(thrust)


def _clip(bound, value: float) -> float:
    return min(max(value, bound.lo), bound.hi)


# --------------------------------------------------------------------------------------------- YAML loading

_TOP_FIELDS = {
    "name": "a non-empty string",
    "mass": "a number, kg",
    "inertia": "[Ixx, Iyy, Izz] kg m^2 about the CoM, body FLU",
    "g": "a number, m/s^2 (default 9.81)",
    "rotors": "a list of rotor mappings (fields: " + ", ".join(ROTOR_FIELDS) + ")",
    "rotor_defaults": "a mapping of rotor fields every rotor takes unless it gives its own",
    "gains": "a mapping estimator name -> its options",
}
_REQUIRED = ("name", "mass", "inertia")
_ROTOR_REQUIRED = ("position", "spin")

# YAML 1.1 (PyYAML) reads 1e-5 or 2E3 (an exponent without a dot) as a string; this resolver reads them as the
# floats YAML 1.2 and every user expect (forms with a dot are PyYAML's own float already).
_EXPONENT_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$")


def _yaml():
    import yaml  # PyYAML only when a file is loaded (a core dependency)

    class Loader(yaml.SafeLoader):
        pass

    def mapping(loader, node, deep=False):
        loader.flatten_mapping(node)
        seen = set()
        for key_node, _ in node.value:
            key = loader.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
                seen.add(key)
            except TypeError:
                duplicate = False  # an unhashable key: the base constructor reports it
            if duplicate:
                raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
        return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)

    Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, mapping)
    Loader.add_implicit_resolver("tag:yaml.org,2002:float", _EXPONENT_FLOAT, list("-+0123456789."))
    return yaml, Loader


def _preset_root():
    return resources.files(PRESET_PACKAGE).joinpath(PRESET_DIR)


def available_vehicles() -> list[str]:
    """Names of the presets in vehicle_presets/ (files <name>.yaml), sorted."""
    return sorted(p.name[:-5] for p in _preset_root().iterdir() if p.name.endswith(".yaml"))


def load_vehicle(name_or_path: str | Path) -> Vehicle:
    """A Vehicle from a preset name (see available_vehicles) or a YAML file path.

    File format (the minimal file is the first three keys)::

        name: my_quad
        mass: 1.325                         # kg
        inertia: [0.036652, 0.025412, 0.060528]   # Ixx, Iyy, Izz about the CoM, kg m^2, body FLU
        g: 9.81                             # optional
        rotor_defaults: {thrust_coefficient: 8.54858e-06, moment_ratio: 0.016, max_speed: 1000.0}
        rotors:                             # optional; each takes Rotor's fields (name defaults to rotor_<i>)
          - {name: m1, position: [0.174, -0.174, 0.0], spin: 1}
          ...
        gains: {agno: {k0: 0.5}}            # optional: estimator name -> options

    Errors (ValueError) name the file and the field: unknown keys, missing fields, wrong types, the constructors'
    checks (Rotor, Vehicle), malformed YAML (with its line).
    """
    if isinstance(name_or_path, str) and name_or_path in available_vehicles():
        source = f"{PRESET_DIR}/{name_or_path}.yaml"
        text = _preset_root().joinpath(f"{name_or_path}.yaml").read_text(encoding="utf-8")
    elif isinstance(name_or_path, str | Path):
        path = Path(name_or_path)
        source = str(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as err:
            hint = "" if isinstance(name_or_path, Path) or "/" in str(name_or_path) or path.suffix else (
                f"; not a preset either (available: {', '.join(available_vehicles())})")
            raise ValueError(f"vehicle file {source!r}: cannot read it ({err.strerror}){hint}") from None
    else:
        raise ValueError(f"load_vehicle: expected a preset name or a path, got {name_or_path!r}")
    try:
        return _vehicle_from_yaml(text)
    except ValueError as err:
        raise ValueError(f"vehicle file {source!r}: {err}") from None


cached_vehicle = functools.lru_cache(maxsize=16)(load_vehicle)
"""load_vehicle for code that loads the same description again and again (a node's table re-validates on every
set_parameters, the simulator's config on every change): one read per name or path per process. A Vehicle is frozen,
so sharing one is safe; a file changed on disk is read again only by a new process."""


def _vehicle_from_yaml(text: str) -> Vehicle:
    yaml, loader = _yaml()
    try:
        data = yaml.load(text, Loader=loader)  # a SafeLoader subclass
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None) or getattr(err, "context_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise ValueError(f"not valid YAML{where}: {getattr(err, 'problem', None) or err}") from None
    if not isinstance(data, dict):
        raise ValueError(f"expected a mapping with the fields {', '.join(_TOP_FIELDS)}, got {type(data).__name__}")
    unknown = sorted(map(str, set(data) - set(_TOP_FIELDS)))
    if unknown:
        raise ValueError(f"unknown field(s) {unknown}; expected: " + "; ".join(f"{k} ({v})" for k, v in
                                                                             _TOP_FIELDS.items()))
    for key in _REQUIRED:
        if key not in data:
            raise ValueError(f"missing field {key!r}: expected {_TOP_FIELDS[key]}")
    defaults = data.get("rotor_defaults") or {}
    if not isinstance(defaults, dict):
        raise ValueError(f"field 'rotor_defaults': expected {_TOP_FIELDS['rotor_defaults']}, got {defaults!r}")
    bad = sorted(map(str, set(defaults) - set(ROTOR_FIELDS)))
    if bad:
        raise ValueError(f"field 'rotor_defaults': unknown rotor field(s) {bad}; expected: {', '.join(ROTOR_FIELDS)}")
    entries = data.get("rotors") or []
    if not isinstance(entries, list):
        raise ValueError(f"field 'rotors': expected {_TOP_FIELDS['rotors']}, got {entries!r}")
    rotors = []
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise ValueError(f"field 'rotors[{i}]': expected a mapping of rotor fields, got {entry!r}")
        bad = sorted(map(str, set(entry) - set(ROTOR_FIELDS)))
        if bad:
            raise ValueError(f"field 'rotors[{i}]': unknown rotor field(s) {bad}; expected: {', '.join(ROTOR_FIELDS)}")
        merged = {"name": f"rotor_{i}", **defaults, **entry}
        missing = [k for k in _ROTOR_REQUIRED if k not in merged]
        if missing:
            raise ValueError(f"field 'rotors[{i}]': missing field(s) {missing}")
        try:
            rotors.append(Rotor(**merged))
        except ValueError as err:
            raise ValueError(f"field 'rotors[{i}]': {err}") from None
    gains = data.get("gains")
    return Vehicle(name=data["name"], mass=data["mass"], inertia=data["inertia"], g=data.get("g", 9.81),
                   rotors=tuple(rotors), gains={} if gains is None else gains)


__all__ = ["COMMAND_TOLERANCE", "CONTROL_SOURCES", "RigidBodyParams", "Rotor", "RotorAllocator", "RotorInput",
           "Vehicle", "available_vehicles", "cached_vehicle", "in_rotor_order", "load_vehicle", "push_scale",
           "scaled_controller_gains"]
