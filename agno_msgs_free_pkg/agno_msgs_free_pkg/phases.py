"""Flight phases of a logged run (disarmed / on_ground / airborne, FLIGHT_PHASES), numpy only.

A flight stack's own flags say when the motors are armed and when its land detector thinks the vehicle has landed.
The land detector lags and leads: PX4's says "not landed" as soon as a take-off is commanded (the motors are still
spooling up on the ground) and "landed" only after 1-2 s of confirmation (ground_contact -> maybe_landed -> landed).
On the ground the estimator sees the ground's support (weight - thrust) as an external force, so
:func:`flight_phases` checks thrust and height too. The rule, per sample, with W = m g the weight (N):

* not armed -> ``disarmed``; arming unknown -> no label ("").
* At the first armed sample of an armed stretch the vehicle is ``on_ground`` and its height is the ground level,
  unless the land detector says "not landed" there (a log that starts in flight): then ``airborne``, with the
  ground level unknown until a touchdown.
* ``on_ground`` -> ``airborne`` when the thrust lifts (T >= airborne_thrust W), or the height is more than
  height_margin above the ground level while the land detector gives no ground evidence.
* ``airborne`` -> ``on_ground`` when the thrust does not lift (T < airborne_thrust W, or T unknown) and either the
  land detector gives ground evidence, or the thrust is well below the weight (T < ground_thrust W) with the height
  at most height_margin above the ground level (below it counts: an estimate drifts). The ground level is then
  re-taken at that sample (a landing elsewhere).
* otherwise the state holds (hysteresis between ground_thrust W and airborne_thrust W).

Defaults: airborne_thrust 0.9 (lift-off needs T >= W; 0.9 leaves room for a model mass a few % off), ground_thrust
0.75, height_margin 1.0 m (larger than a barometric height drift on the ground). A NaN thrust or height is no
evidence (its comparisons are false). Measured on PX4's jMAVSim sample log (test/data/ulog/sample_px4_events.ulg,
GPS: lift-off 18.9 s, touchdown 25.7 s): airborne 18.33-26.93 s, i.e. lift-off found 0.6 s early (the spool-up passes
0.9 W), touchdown 1.2 s late (PX4 holds hover thrust for ~0.6 s after contact, and the EKF height goes on
"descending" to 0.4 m below the ground); the land detector alone says 16.74-28.13 s.

Phases are ``((start s, end s, label), ...)``: contiguous runs of one label over the samples' times, each
covering ``[start, end)`` from its first sample to the next run's first sample; the last ends one sample step
after the last sample (so every phase has start < end and holds its samples). Samples without a label ("") are in
no phase. :func:`phase_at` gives the label of each time back.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .bounds import Bound

Phases = tuple[tuple[float, float, str], ...]

DISARMED, ON_GROUND, AIRBORNE = "disarmed", "on_ground", "airborne"
FLIGHT_PHASES = (DISARMED, ON_GROUND, AIRBORNE)
"""Labels of evaluation.RecordedRun.phases: disarmed (motors off), on_ground (armed, resting on the ground: the
estimate is the support force, not an external wrench), airborne."""

THRESHOLD_BOUNDS = {
    "airborne_thrust": Bound(0.1, 2.0, "x weight", "a fraction of m g: lift-off needs about 1"),
    "ground_thrust": Bound(0.0, 2.0, "x weight", "a fraction of m g, at most airborne_thrust (hysteresis)"),
    "height_margin": Bound(0.01, 100.0, "m", "above the ground level; below 1 cm any height noise is 'airborne'"),
    "weight": Bound(1e-6, 1e7, "N", "m g of a vehicle, > 0"),
}


def _times(t) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"phases: t must be a non-empty 1-D array of times (s), got shape {t.shape}")
    bad = ~np.isfinite(t)
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"phases: t[{k}] = {float(t[k])} is not finite")
    back = np.diff(t) < 0
    if back.any():
        k = int(np.argmax(back)) + 1
        raise ValueError(f"phases: t must be non-decreasing, t[{k}] = {float(t[k])} s < t[{k - 1}] = "
                         f"{float(t[k - 1])} s")
    return t


def _per_sample(name: str, values, n: int) -> np.ndarray:
    """values (n,) as float: flags 1/0 (bool or numbers; NaN = unknown), heights (m) or thrusts (N)."""
    x = np.asarray(values, dtype=float)
    if x.shape != (n,):
        raise ValueError(f"phases: {name} must have one value per sample, shape ({n},), got {x.shape}")
    return x


def flight_phase_labels(t, armed, landed, height, thrust, weight: float, *, airborne_thrust: float = 0.9,
                        ground_thrust: float = 0.75, height_margin: float = 1.0) -> np.ndarray:
    """Per-sample labels of :func:`flight_phases` (same arguments): an (N,) str array, "" where arming is unknown."""
    t = _times(t)
    n = t.size
    armed = _per_sample("armed", armed, n)
    landed = np.full(n, np.nan) if landed is None else _per_sample("landed", landed, n)
    height, thrust = _per_sample("height", height, n), _per_sample("thrust", thrust, n)
    b = THRESHOLD_BOUNDS
    weight = b["weight"].check("weight", weight)
    lift_at = b["airborne_thrust"].check("airborne_thrust", airborne_thrust) * weight
    low_at = b["ground_thrust"].check("ground_thrust", ground_thrust) * weight
    margin = b["height_margin"].check("height_margin", height_margin)
    if low_at > lift_at:
        raise ValueError(f"ground_thrust {ground_thrust} must be <= airborne_thrust {airborne_thrust} (hysteresis)")
    labels = np.full(n, "", dtype=f"<U{max(map(len, (DISARMED, ON_GROUND, AIRBORNE)))}")
    state, ground = None, float("nan")  # state None: not in an armed stretch
    for k, (arm, land, h, thr) in enumerate(zip(armed.tolist(), landed.tolist(), height.tolist(), thrust.tolist())):
        if arm != arm:  # NaN: arming unknown
            continue
        if not arm:
            labels[k], state = DISARMED, None
            continue
        if state is None:  # arming: on the ground, unless the detector says flying (a log started in flight)
            state, ground = (AIRBORNE, float("nan")) if land == 0.0 else (ON_GROUND, h)
        lifts = thr >= lift_at
        on_ground_evidence = land == 1.0
        if state == ON_GROUND:
            if lifts or (h > ground + margin and not on_ground_evidence):
                state = AIRBORNE
        elif not lifts and (on_ground_evidence or (thr < low_at and h <= ground + margin)):
            state, ground = ON_GROUND, (h if h == h else ground)
        labels[k] = state
    return labels


def flight_phases(t, armed, landed, height, thrust, weight: float, *, airborne_thrust: float = 0.9,
                  ground_thrust: float = 0.75, height_margin: float = 1.0) -> Phases:
    """Flight phases of the samples at times t (s, non-decreasing) by the module docstring's rule.

    Per sample (N,): ``armed`` 1/0 (bool or float, NaN = unknown); ``landed`` the land detector's ground evidence
    1/0 (NaN = unknown, or None: no land detector); ``height`` (m, world z up, any origin); ``thrust`` T (N, body z).
    ``weight`` m g (N). Thresholds: ``airborne_thrust`` and ``ground_thrust`` fractions of the weight
    (ground_thrust <= airborne_thrust), ``height_margin`` (m); ranges in THRESHOLD_BOUNDS (ValueError naming the
    value and its range). Returns ((start s, end s, label), ...) with labels in FLIGHT_PHASES."""
    labels = flight_phase_labels(t, armed, landed, height, thrust, weight, airborne_thrust=airborne_thrust,
                                 ground_thrust=ground_thrust, height_margin=height_margin)
    return phases_from_labels(t, labels)


def flag_phases(t, armed, landed) -> Phases:
    """Phases by the flight stack's flags alone, per sample (N,) at times t (s): not armed -> disarmed, armed and
    landed -> on_ground, armed and not landed -> airborne. ``armed`` / ``landed`` 1/0 (NaN = unknown; ``landed``
    None: no land detector). An unknown flag leaves the sample unlabelled (an armed sample without a land
    detector too: the flags cannot tell ground from air)."""
    t = _times(t)
    armed = _per_sample("armed", armed, t.size)
    landed = np.full(t.size, np.nan) if landed is None else _per_sample("landed", landed, t.size)
    labels = np.where(armed == 0.0, DISARMED, "")
    labels = np.where((armed == 1.0) & (landed == 1.0), ON_GROUND, labels)
    return phases_from_labels(t, np.where((armed == 1.0) & (landed == 0.0), AIRBORNE, labels))


def phases_from_labels(t, labels: Sequence[str]) -> Phases:
    """Contiguous runs of one label over the sample times t (s, non-decreasing) as ((start, end, label), ...):
    ``[start, end)`` from the run's first sample to the next run's first sample, the last run ending one sample step
    after the last sample (1 s for a single sample). Unlabelled samples ("") end a run and start none. A run of
    zero duration (repeated stamps) is dropped."""
    t = _times(t)
    labels = np.asarray(labels, dtype=str)
    if labels.shape != t.shape:
        raise ValueError(f"phases: {labels.size} labels for {t.size} samples")
    step = float(t[-1] - t[-2]) if t.size > 1 and t[-1] > t[-2] else 1.0
    change = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])
    ends = np.r_[t[change[1:]], t[-1] + step]
    out: list[tuple[float, float, str]] = []
    for start, end, label in zip(t[change].tolist(), ends.tolist(), labels[change].tolist()):
        if not label or not end > start:
            continue
        if out and out[-1][2] == label and out[-1][1] == start:  # rejoin a run split by a dropped one
            out[-1] = (out[-1][0], end, label)
        else:
            out.append((start, end, label))
    return tuple(out)


def phase_at(phases: Phases, t) -> np.ndarray:
    """The label (str) of each time in t (s): that of the phase with start <= t < end, "" outside every phase.
    ``phases`` must be ordered by start and not overlap (as flight_phases / flag_phases give them)."""
    t = np.asarray(t, dtype=float)
    starts = np.array([p[0] for p in phases], dtype=float)
    ends = np.array([p[1] for p in phases], dtype=float)
    if (np.diff(starts) < 0).any() or (ends[:-1] > starts[1:]).any() or (ends < starts).any():
        raise ValueError(f"phase_at: phases must be ordered (start <= end <= next start), got {phases!r}")
    names = np.array([""] + [p[2] for p in phases], dtype=str)
    index = np.searchsorted(starts, t, side="right")  # 1 + the phase starting at or before t; 0: before all
    inside = t < np.r_[-np.inf, ends][index]  # nan t: outside
    return names[np.where(inside, index, 0)]

