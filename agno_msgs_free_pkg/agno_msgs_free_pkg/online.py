"""An estimator behind the estimator node's screening rules, ROS-free: one implementation for the live node
(agno_estimator.estimator_node) and offline evaluation (evaluation.evaluate), so that a log evaluated offline gives
the estimates the node publishes when the same log is replayed into it.

Per odometry sample the caller (node or evaluator) first applies the stream's time rule (screening.StreamClock:
duplicates ignored, backwards / confirmed jumps restart via :meth:`ScreenedEstimator.restart`, far stamps refused),
then :meth:`ScreenedEstimator.admit` (finite values, the ZXY singular band, plausibility and jumps:
screening.MotionGate), pairs the sample with the control it needs (u applied over (t_{k-1}, t_k]) and calls
:meth:`ScreenedEstimator.estimate` (timing: too close / gap; the control's age; the update; the estimate's bounds).

Every event is reported through ``note(counter, text)`` (the node's counters and throttled warnings; offline, a
counting function), with the counter names the node has on /diagnostics.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from .estimators.base import WrenchEstimator
from .model import SingularAttitudeError, check_attitude
from .screening import MotionGate, RejectedInput, SampleTiming, WrenchBounds

Note = Callable[[str, str], None]
Sample = tuple[float, np.ndarray, np.ndarray]
Control = tuple[int, Any]  # (stamp ns, u (4,) or None when the control was refused)


class ScreenedEstimator:
    """``estimator`` behind the node's rules; ``hover`` is the input of an initializing update (unused by it).

    ``reject(stream, err)`` reports a refused input (default: ``note(f"{stream}_{kind}", text)``; the node also
    counts them all in rejected_inputs). ``last_update_ns`` is the stamp of the estimator's last update (None: fresh:
    the next sample initializes it); ``input_age`` the age (s) of the control it used (nan: an initializing update).
    """

    def __init__(self, estimator: WrenchEstimator, hover, note: Note,
                 reject: Callable[[str, ValueError], None] | None = None,
                 wrench_bounds: WrenchBounds = WrenchBounds()) -> None:
        self.estimator, self.note, self.wrench_bounds = estimator, note, wrench_bounds
        self.reject = reject or self._note_rejected
        self.hover = np.asarray(hover, dtype=float)
        self.motion = MotionGate()
        self.last_update_ns: int | None = None
        self.input_age = math.nan

    def restart(self) -> None:
        """Time went back or jumped (StreamClock's RESTART verdicts): start afresh."""
        self.estimator.reset()
        self.motion.reset()
        self.last_update_ns = None

    def reinitialize(self) -> None:
        """The estimator's state is suspect or its time base broke: the next sample initializes it."""
        self.estimator.reset()
        self.last_update_ns = None

    def withhold_singular(self, key: int, err: SingularAttitudeError) -> None:
        self.note("withheld_singular_attitude", f"odometry at {key / 1e9:.9f} s: {err}; no estimate, the estimator "
                  "holds its state")

    def admit(self, key: int, t: float, eta, eta_dot, finite_checked: bool = False) -> Sample | None:
        """The sample (t s, eta, eta_dot) if it may be estimated, else None (reported). A node's conversion has
        already refused non-finite fields and singular attitudes (``finite_checked``); a log's rows are checked
        here with the same verdicts."""
        eta, eta_dot = np.asarray(eta, dtype=float), np.asarray(eta_dot, dtype=float)
        try:
            if not finite_checked:  # in the node's order: the pose, the singular band, then the twist
                if not math.isfinite(sum(eta.tolist())):
                    raise RejectedInput("non_finite", "non-finite pose")
                check_attitude(eta[3])
                if not math.isfinite(sum(eta_dot.tolist())):
                    raise RejectedInput("non_finite", "non-finite twist")
            if self.motion.check(t, eta, eta_dot) == "jumped":
                self.note("relocations", f"odometry at {t:.9f} s: the source moved further than a vehicle can, "
                          "confirmed by consistent samples (a re-origin?): estimator re-initialized")
                self.reinitialize()
        except SingularAttitudeError as err:
            self.withhold_singular(key, err)
            return None
        except RejectedInput as err:
            self.reject("odometry", err)
            return None
        return t, eta, eta_dot

    def _note_rejected(self, stream: str, err: ValueError) -> None:
        kind = err.kind if isinstance(err, RejectedInput) else "refused"
        self.note(f"{stream}_{kind}", f"rejected {stream}: {err}")

    def estimate(self, key: int, sample: Sample, control: Control | None, timing: SampleTiming) -> np.ndarray | None:
        """The estimate [f world N, M body N m] for the admitted ``sample`` stamped ``key`` (ns) with the control
        paired to it (None: none received), or None when it is skipped, withheld or refused (reported)."""
        t, eta, eta_dot = sample
        last = self.last_update_ns
        step = timing.classify(None if last is None else (key - last) / 1e9)
        if step == "too_close":
            self.note("too_close", f"odometry at {t:.9f} s is {(key - last) / 1e9:.6f} s after the last update "
                      f"(< {timing.min_period_fraction:g} dt): skipped")
            return None
        if step == "gap":
            self.note("gap_reinits", f"odometry at {t:.9f} s is {(key - last) / 1e9:.6f} s after the last update "
                      f"(> max_gap {timing.max_gap:g} s): estimator re-initialized")
            self.estimator.reset()
        if step == "update":
            u = self._usable(key, control, timing)
            if u is None:
                return None
            age = (key - control[0]) / 1e9
        else:  # the estimator is fresh: this update only initializes it
            u, age = self.hover, math.nan
        try:
            wrench = self.estimator.update(t, eta, eta_dot, u)
        except ValueError as err:
            self.reject("estimate", err)
            return None
        except ArithmeticError as err:  # an overflow or division the screening let through: state is suspect
            wrench, why = None, f"{type(err).__name__}: {err}"
        else:
            why = None
        if wrench is None or not self.wrench_bounds.within(wrench):  # within() is False for NaN/inf too
            kind = "out_of_range" if why is None and math.isfinite(sum(wrench.tolist())) else "non_finite"
            shown = why or f"estimate {[float(f'{v:.6g}') for v in wrench.tolist()]}"
            self.reject("estimate", RejectedInput(kind, f"{shown} at t={t} (eta {eta.tolist()}): not published, "
                                                        "estimator reset"))
            self.reinitialize()
            return None
        self.last_update_ns, self.input_age = key, age
        return wrench

    def _usable(self, key: int, control: Control | None, timing: SampleTiming):
        at = f"odometry at {key / 1e9:.9f} s"
        if control is None:
            self.note("withheld_no_control", f"{at}: no control received yet: estimate withheld")
            return None
        control_key, u = control
        if u is None:
            self.note("withheld_rejected_control", f"{at}: its control was refused: estimate withheld")
            return None
        age = (key - control_key) / 1e9
        if not timing.control_usable(age):
            self.note("withheld_stale_control", f"{at}: the latest control is {age:.6f} s old (> max_control_age "
                      f"{timing.max_control_age:g} s): estimate withheld")
            return None
        return u
