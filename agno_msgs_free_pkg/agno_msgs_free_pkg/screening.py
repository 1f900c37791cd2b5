"""Screening of an estimator's inputs before they are used (ROS-free; the estimator node applies it).

A hostile input stream may carry impossible values, stamps that repeat, go back, crowd together or leave gaps,
and controls that are missing, old or beyond what the rotors can produce. This module decides, from numbers
only, what a sample may be used for:

* :class:`RejectedInput`: the ValueError a refused input raises; ``kind`` names its diagnostics counter.
* :class:`InputLimits`: the range of u = [T, tau] the two quadrotors can produce, widened by a margin.
* :func:`covariance_problem`: why a 6x6 covariance is garbage, or None. The estimators use no covariance, so
  garbage there is reported but the sample is still estimated.
* :class:`SampleTiming`: limits on the stamp step between two estimator updates (a gap re-initializes the
  estimator instead of integrating a huge dt; a step far below the nominal period is skipped) and on the age of
  the control an update may use.
* :class:`StampRate`: the measured rate and largest step of a stamp stream over a report period.

The singular band of the ZXY attitude is a property of the model: see model.check_attitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .allocation import RotorLimits, allocation_matrix
from .model import VehicleParams

# A measured odometry rate off the nominal 1/dt by more than this factor either way is reported (diagnostics WARN):
# a factor 2 is far outside clock jitter yet catches a source at half or double its configured rate.
RATE_WARN_FACTOR = 2.0
# Relative asymmetry |C - C^T| / max(1, |C|) a covariance may have: float32 round trips stay far below it.
COVARIANCE_SYMMETRY_TOLERANCE = 1e-6

Step = Literal["first", "update", "gap", "too_close"]


class RejectedInput(ValueError):
    """A refused input. kind: "non_finite", "out_of_range", "bad_quaternion", "bad_stamp" or "wrong_frame"."""

    def __init__(self, kind: str, reason: str) -> None:
        super().__init__(reason)
        self.kind = kind


@dataclass(frozen=True)
class InputLimits:
    """Range of the total input u = [T (N), tau_x, tau_y, tau_z (N m)] (body) that the two quadrotors can produce
    with every rotor force in [0, max_thrust_per_uav / 4] (allocation.RotorLimits), per channel, widened on each
    side by ``margin`` times the channel's span (controls are measured or rounded; a margin >= 0).

    With the default VehicleParams: T in [0, 70] N, tau_x in [-35, 35], tau_y in [-4.375, 4.375] and
    tau_z in [-1.4, 1.4] N m before the margin.
    """

    params: VehicleParams = field(default_factory=VehicleParams)
    margin: float = 0.1
    lower: tuple[float, ...] = field(init=False)
    upper: tuple[float, ...] = field(init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"InputLimits: margin must be finite and >= 0 (fraction of each channel's range), "
                             f"got {self.margin}")
        rotors = RotorLimits(self.params)
        # u = Gamma blkdiag(mixer, mixer) F is linear in the 8 rotor forces F in [0, F_max]: each channel's range
        # is F_max times the sum of its negative (lower) or positive (upper) coefficients.
        per_rotor = allocation_matrix(self.params.attachments) @ np.kron(np.eye(2), rotors.mixer)
        high = rotors.max_rotor_thrust * np.clip(per_rotor, 0.0, None).sum(axis=1)
        low = rotors.max_rotor_thrust * np.clip(per_rotor, None, 0.0).sum(axis=1)
        widen = self.margin * (high - low)
        object.__setattr__(self, "lower", tuple((low - widen).tolist()))
        object.__setattr__(self, "upper", tuple((high + widen).tolist()))

    def check(self, u) -> np.ndarray:
        """u (4,) as a float array; raises RejectedInput "non_finite" or "out_of_range" with the reason."""
        values = np.asarray(u, dtype=float)
        if values.shape != (4,):
            raise ValueError(f"InputLimits: expected u = [T, tau_x, tau_y, tau_z] (4,), got shape {values.shape}")
        items = values.tolist()
        if not math.isfinite(sum(items)):  # nan and inf propagate through a sum (and a sum overflow is absurd too)
            raise RejectedInput("non_finite", f"non-finite input {items}")
        for name, unit, x, lo, hi in zip(("T", "tau_x", "tau_y", "tau_z"), ("N", "N m", "N m", "N m"), items,
                                         self.lower, self.upper):
            if not lo <= x <= hi:
                raise RejectedInput("out_of_range", f"{name} = {x:.6g} {unit} is beyond the actuator "
                                    f"limits [{lo:.6g}, {hi:.6g}] (rotor range plus margin {self.margin:g})")
        return values


def covariance_problem(covariance) -> str | None:
    """Why a 6x6 covariance (36 values, row-major) is garbage (non-finite, a negative variance, asymmetric beyond
    COVARIANCE_SYMMETRY_TOLERANCE), or None. All zeros ("unknown") is fine."""
    c = np.asarray(covariance, dtype=float).reshape(6, 6)
    if not c.any():  # the common "unknown" (a nan is truthy, so it is not taken for zero)
        return None
    if not np.isfinite(c).all():
        return "non-finite entries"
    if (np.diagonal(c) < 0).any():
        return f"negative variance on the diagonal {np.diagonal(c).tolist()}"
    if np.abs(c - c.T).max() > COVARIANCE_SYMMETRY_TOLERANCE * max(1.0, float(np.abs(c).max())):
        return "not symmetric"
    return None


@dataclass(frozen=True)
class SampleTiming:
    """dt: nominal sample period (s). max_gap (s, > dt): an update more than this after the previous one starts the
    estimator afresh. min_period_fraction (0 < f < 1): an update less than f dt after the previous one is skipped
    (a burst or a second source; the next sample integrates over the whole interval). max_control_age (s, >= dt):
    the oldest control (odometry stamp - control stamp) an update may use; with an older one it is withheld."""

    dt: float = 0.01
    max_gap: float = 0.1
    min_period_fraction: float = 0.1
    max_control_age: float = 0.05

    def __post_init__(self) -> None:
        dt = self.dt
        checks = [
            (math.isfinite(dt) and dt > 0, f"dt must be finite and > 0 s, got {dt}"),
            (math.isfinite(self.max_gap) and self.max_gap > dt, f"max_gap must be finite and > dt = {dt} s, "
                                                                 f"got {self.max_gap}"),
            (0 < self.min_period_fraction < 1,
             f"min_period_fraction must be in (0, 1), got {self.min_period_fraction}"),
            (math.isfinite(self.max_control_age) and self.max_control_age >= dt,
             f"max_control_age must be finite and >= dt = {dt} s (the age of an on-time control), "
             f"got {self.max_control_age}"),
        ]
        for ok, reason in checks:
            if not ok:
                raise ValueError(f"SampleTiming: {reason}")

    def classify(self, step: float | None) -> Step:
        """What a sample step s after the estimator's previous update may do (None: the estimator is fresh):
        "first" (it only initializes), "update", "gap" (re-initialize; it is then "first"), "too_close" (skip)."""
        if step is None:
            return "first"
        if step > self.max_gap:
            return "gap"
        if not step >= self.min_period_fraction * self.dt:
            return "too_close"
        return "update"

    def control_usable(self, age: float) -> bool:
        """Whether a control age s old (odometry stamp - control stamp) may be used."""
        return age <= self.max_control_age

    def rate_plausible(self, rate: float) -> bool:
        """Whether a measured rate (Hz; nan = not measured) is within RATE_WARN_FACTOR of the nominal 1/dt."""
        return math.isnan(rate) or 1.0 / RATE_WARN_FACTOR <= rate * self.dt <= RATE_WARN_FACTOR


class StampRate:
    """Mean rate and largest step of a stamp stream (stamp time, s) over a report period. A stamp not after the
    previous one (a reset) only starts a new baseline."""

    def __init__(self) -> None:
        self._last: float | None = None
        self.new_period()

    def add(self, t: float) -> None:
        if self._last is not None and t > self._last:
            step = t - self._last
            self._steps += 1
            self._span += step
            self._largest = max(self._largest, step)
        self._last = t

    def measured(self) -> tuple[float, float]:
        """(rate Hz, largest step s) in the current period; nan when no step was seen."""
        return (self._steps / self._span, self._largest) if self._steps else (math.nan, math.nan)

    def new_period(self) -> None:
        self._steps, self._span, self._largest = 0, 0.0, 0.0
