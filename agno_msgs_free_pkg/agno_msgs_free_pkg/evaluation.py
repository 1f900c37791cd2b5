"""Offline evaluation of a recorded run: any registered estimator on logged samples, scored against truth.

A recorded run is what an estimator node sees, one row per odometry sample k:

* ``t`` (N,) s, strictly increasing (the odometry stamps);
* ``eta`` (N, 6) [x, y, z (m, world ENU), phi, theta, psi (rad, ZXY Euler)] and ``eta_dot`` (N, 6) (world velocity,
  Euler rates), as measured;
* ``u`` (N, 4) [T (N, body z), tau (N m, body)]: the input applied over (t_{k-1}, t_k] (the closed loop's
  convention, :func:`agno_msgs_free_pkg.simulation.run_closed_loop`); :func:`inputs_applied` builds it from a
  separately stamped control stream;
* ``truth`` (N, 4) optional [f_x, f_y, f_z (N), m_z (N m)] in the world frame (:data:`metrics.CHANNELS`).

Logs from other stacks come as NPZ (arrays under these names) or CSV (one column per component, header names
``t``, ``eta_x .. eta_psi``, ``eta_dot_x .. eta_dot_psi``, ``u_T, u_tau_x, u_tau_y, u_tau_z``,
``truth_fx .. truth_mz``); ``columns`` renames groups, e.g. ``{"eta": "eta_meas"}`` reads ``eta_meas`` (NPZ) or
``eta_meas_x ..`` (CSV). An ``agno-sim`` log.npz is read with
``{"eta": "eta_meas", "eta_dot": "eta_dot_meas", "truth": "truth_world"}``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .estimators import make_estimator
from .estimators.base import WrenchEstimator
from .metrics import CHANNELS, world_channels
from .model import VehicleParams, euler_rate_matrix, hover_input, rotation_matrix
from .online import ScreenedEstimator
from .phases import AIRBORNE, phase_at
from .screening import InputLimits, RejectedInput, SampleTiming, StreamClock

AXES = ("x", "y", "z", "phi", "theta", "psi")
COMPONENTS: dict[str, tuple[str, ...]] = {
    "eta": AXES,
    "eta_dot": AXES,
    "u": ("T", "tau_x", "tau_y", "tau_z"),
    "truth": CHANNELS,
}
"""CSV column suffixes per group (NPZ: one (N, width) array per group)."""


@dataclass(frozen=True)
class RecordedRun:
    """Logged samples of one run (see the module docstring); validated on construction (ValueError naming the
    field and the first bad row). Samples are kept as logged: a non-finite state or input, a repeated or backward
    stamp is screened by :func:`evaluate` as the estimator node screens it, not refused here.

    ``phases``: flight phases [start s, end s) with a label of phases.FLIGHT_PHASES, where known; ``sources``:
    (role, description) of where each stream came from (e.g. ("odometry", "vehicle_odometry, timestamp_sample")),
    printed by eval; ``control_t`` (N,) s: the stamp of the control u[k] came from (nan: none yet, u is the hover
    input), for the node's control-age rule; default: the previous row's t (the closed loop's convention)."""

    t: np.ndarray
    eta: np.ndarray
    eta_dot: np.ndarray
    u: np.ndarray
    truth: np.ndarray | None = None
    name: str = "recorded"
    phases: tuple[tuple[float, float, str], ...] = ()
    sources: tuple[tuple[str, str], ...] = ()
    control_t: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = np.shape(self.t)[0] if np.ndim(self.t) == 1 else -1
        if n < 2:
            raise ValueError(f"{self.name}: t must be a 1-D array of at least 2 samples, got shape {np.shape(self.t)}")
        for name, width in (("t", None), ("eta", 6), ("eta_dot", 6), ("u", 4), ("truth", 4), ("control_t", None)):
            value = getattr(self, name)
            if value is None:
                continue
            value = np.asarray(value, dtype=float)
            expected = (n,) if width is None else (n, width)
            if value.shape != expected:
                raise ValueError(f"{self.name}: {name} must have shape {expected}, got {value.shape}")
            if name in ("t", "truth"):  # control_t is nan where no control was in force yet
                bad = ~np.isfinite(value).reshape(n, -1).all(axis=1)
                if bad.any():
                    raise ValueError(f"{self.name}: {name} is not finite at row {int(np.argmax(bad))}")
            object.__setattr__(self, name, value)

    @property
    def duration(self) -> float:
        return float(np.max(self.t) - np.min(self.t))


@dataclass(frozen=True)
class FlightLog:
    """A flight log read for evaluation: the samples (``run``, with phases and sources), the vehicle the log
    describes (the preset given, with what the log's parameters say of its rotors and thrust model applied), and
    ``flag_phases``: the phases by the log's own flags alone (arming and land detector), to compare with
    run.phases (which also checks thrust and height, since a land detector lags)."""

    run: RecordedRun
    vehicle: object
    flag_phases: tuple[tuple[float, float, str], ...] = ()


def _in_force(t: np.ndarray, control_t: np.ndarray) -> np.ndarray:
    """Index of the latest control stamped strictly before each t (-1: none)."""
    control_t = np.asarray(control_t, dtype=float)
    if (np.diff(control_t) < 0).any():
        raise ValueError("inputs_applied: control stamps must be non-decreasing")
    return np.searchsorted(control_t, np.asarray(t, dtype=float), side="left") - 1


def inputs_applied(t: np.ndarray, control_t: np.ndarray, control_u: np.ndarray, hover: Sequence[float]) -> np.ndarray:
    """u[k] for samples at t: the latest control stamped strictly before t_k (held over (t_{k-1}, t_k]; a control
    stamped t_k answers sample k and acts after it), or ``hover`` before the first control. control_t must be
    non-decreasing (s); control_u is (M, 4)."""
    control_u = np.asarray(control_u, dtype=float).reshape(-1, 4)
    if np.shape(control_t) != (control_u.shape[0],):
        raise ValueError(f"inputs_applied: {np.shape(control_t)[0]} control stamps for {control_u.shape[0]} inputs")
    table = np.vstack([np.asarray(hover, dtype=float).reshape(1, 4), control_u])
    return table[_in_force(t, control_t) + 1]


def control_stamps_applied(t: np.ndarray, control_t: np.ndarray) -> np.ndarray:
    """The stamp (s) of the control :func:`inputs_applied` takes for each t (nan before the first control): a
    RecordedRun's control_t."""
    index = _in_force(t, control_t)
    return np.where(index >= 0, np.asarray(control_t, dtype=float)[np.maximum(index, 0)], np.nan)


@dataclass(frozen=True)
class EvaluationLog:
    """Result of :func:`evaluate`: the run's arrays plus every estimate ([f world, M body] and CHANNELS world) as a
    subscriber of the node holds it (the last one published by each sample; zeros before the first),
    ``published[name]`` (N,) bool: whether sample k got an estimate of its own, ``counts[name]``: the node's
    counters (samples, duplicates_ignored, resets, withheld_*, gap_reinits, odometry_* / estimate_* rejections...),
    each estimator's mean update cost (us), the run's flight phases and ``scored`` (N,) bool: the rows scored (the
    airborne phase when the run has flight phases; every row otherwise; a re-sent sample once). Same attribute names as
    simulation.SimulationLog where they mean the same, so cli.write_outputs writes both."""

    scenario: str
    t: np.ndarray
    eta: np.ndarray
    eta_dot: np.ndarray
    u: np.ndarray
    truth_world: np.ndarray | None
    estimates: dict[str, np.ndarray]
    estimates_world: dict[str, np.ndarray]
    us_per_step: dict[str, float]
    phases: tuple[tuple[float, float, str], ...] = ()
    published: dict[str, np.ndarray] = field(default_factory=dict)
    counts: dict[str, dict[str, int]] = field(default_factory=dict)
    scored: np.ndarray | None = None
    sources: tuple[tuple[str, str], ...] = ()

    def arrays(self) -> dict[str, np.ndarray]:
        out = {"t": self.t, "eta": self.eta, "eta_dot": self.eta_dot, "u": self.u}
        if self.truth_world is not None:
            out["truth_world"] = self.truth_world
        if self.scored is not None:
            out["scored"] = self.scored
        for name, est in self.estimates.items():
            out[f"estimate_{name}"] = est
            out[f"estimate_world_{name}"] = self.estimates_world[name]
            if name in self.published:
                out[f"published_{name}"] = self.published[name]
        return out


def default_timing(dt: float) -> SampleTiming:
    """The node's defaults (max_gap 0.1 s, max_control_age 0.05 s) for a source of period dt <= 10 ms; a slower
    source gets 10 dt and 5 dt (its samples would otherwise all be gaps or too old)."""
    return SampleTiming(dt, max_gap=max(0.1, 10 * dt), max_control_age=max(0.05, 5 * dt))


def nominal_period(t: np.ndarray) -> float:
    """The median step (s) between consecutive increasing stamps, to whole ns: a log's sample period (a float's
    0.019999999999999574 s would make a control exactly 5 periods old "older than 5 dt")."""
    steps = np.diff(np.asarray(t, dtype=float))
    steps = steps[steps > 0]
    if steps.size == 0:
        raise ValueError("no two increasing stamps: cannot tell the sample period")
    return round(float(np.median(steps)), 9)


def screened_estimates(run: RecordedRun, estimator: WrenchEstimator, hover, timing: SampleTiming,
                       limits: InputLimits, max_stamp_jump: float = 5.0
                       ) -> tuple[np.ndarray, np.ndarray, dict[str, int], float]:
    """One estimator over the run's rows in log order, under the estimator node's rules (the same core
    StreamClock, InputLimits and online.ScreenedEstimator the node runs): (held estimates (N, 6), published (N,)
    bool, counts, seconds spent). Row k's control is u[k], stamped control_t[k] (default: the previous row's t); a
    u that InputLimits refuses (non-finite, beyond the rotors' range) withholds row k, counted per row (the node
    counts the control message once, then withholds the sample paired with it)."""
    counts: dict[str, int] = {}

    def note(counter: str, _text: str) -> None:
        counts[counter] = counts.get(counter, 0) + 1

    screen = ScreenedEstimator(estimator, hover, note)
    stream = StreamClock(max_stamp_jump)
    n = len(run.t)
    keys = np.round(run.t * 1e9).astype(np.int64).tolist()
    if run.control_t is None:
        control_keys = [None, *keys[:-1]]
    else:
        control_keys = [None if not math.isfinite(c) else round(c * 1e9) for c in run.control_t.tolist()]
    held, out, published = np.zeros(6), np.empty((n, 6)), np.zeros(n, dtype=bool)
    seconds = 0.0
    for k, (key, eta, eta_dot, u) in enumerate(zip(keys, run.eta, run.eta_dot, run.u)):
        verdict = stream.classify(key)
        if verdict == "duplicate":
            note("duplicates_ignored", "")
        elif verdict == "far":
            note("odometry_far_stamp", "")
        else:
            if verdict in StreamClock.RESTART:
                note("resets", "")
                screen.restart()
            sample = screen.admit(key, float(run.t[k]), eta, eta_dot)
            if sample is not None:
                control = None
                if control_keys[k] is not None:
                    try:
                        control = (control_keys[k], limits.check(u))
                    except RejectedInput as err:
                        screen.reject("control", err)
                        control = (control_keys[k], None)
                start = time.perf_counter()
                wrench = screen.estimate(key, sample, control, timing)
                seconds += time.perf_counter() - start
                if wrench is not None:
                    held, published[k] = wrench, True
                    note("samples", "")
        out[k] = held
    return out, published, counts, seconds


def evaluate(run: RecordedRun, estimators: Sequence[str], params=VehicleParams(), dt: float | None = None,
             options: Mapping[str, Mapping] | None = None, timing: SampleTiming | None = None,
             score_ground: bool = False) -> EvaluationLog:
    """Run each estimator over the recorded samples (open loop: the recorded inputs, in log order) under the
    estimator node's screening rules (:func:`screened_estimates`). ``dt`` is the estimators' nominal period
    (default: the log's median step; each update uses the measured stamp difference), ``timing`` the node's
    SampleTiming (default :func:`default_timing`), ``options`` per estimator (make_estimator keyword options).
    ``params``: the estimators' model, VehicleParams or a vehicles.Vehicle (its own or scaled gains, as
    make_estimator). World channels use the recorded (measured) attitude, as the nodes do. With flight phases, only
    the airborne rows are scored (``score_ground``: every row)."""
    names = list(dict.fromkeys(estimators))
    if not names:
        raise ValueError("evaluate: no estimators given")
    dt = nominal_period(run.t) if dt is None else dt
    timing = default_timing(dt) if timing is None else timing
    options = options or {}
    body = params.to_params() if hasattr(params, "to_params") else params
    hover = hover_input(body)
    limits = InputLimits(vehicle=params) if hasattr(params, "to_params") else InputLimits(params)  # the node's
    estimates, world, cost, published, counts = {}, {}, {}, {}, {}
    finite_attitude = np.where(np.isfinite(run.eta[:, 3:]), run.eta[:, 3:], 0.0)
    for name in names:
        estimator = make_estimator(name, params, dt, **options.get(name, {}))
        out, published[name], counts[name], seconds = screened_estimates(run, estimator, hover, timing, limits)
        cost[name] = 1e6 * seconds / max(1, counts[name].get("samples", 0))
        estimates[name] = out
        world[name] = np.array([world_channels(e, x) for e, x in zip(out, finite_attitude)])
    scored = ~repeated_stamps(run.t)  # a re-sent sample is scored once
    if run.phases and not score_ground:
        scored = phase_at(run.phases, run.t) == AIRBORNE
    return EvaluationLog(run.name, run.t, run.eta, run.eta_dot, run.u, run.truth, estimates, world, cost,
                         run.phases, published, counts, scored, run.sources)


def repeated_stamps(t: np.ndarray) -> np.ndarray:
    """(N,) bool: the rows the node ignores as re-sends (StreamClock "duplicate": the newest stamp again)."""
    stream = StreamClock()
    return np.array([stream.classify(key) == "duplicate" for key in np.round(np.asarray(t) * 1e9).astype(np.int64)
                     .tolist()], dtype=bool)


# ---------------------------------------------------------------------------- reports without truth, input alignment

def flight_report(log: EvaluationLog) -> dict[str, dict]:
    """Per estimator, per phase (one "all" phase when the run has none), over the rows that got an estimate of their
    own: samples, mean (the bias when nothing pushes), std and p99 of |value| of each CHANNELS value (world N, N m);
    and over the scored rows the largest event: peak |f| (N) and its time (s). Plain floats (JSON)."""
    labels = phase_at(log.phases, log.t) if log.phases else np.full(len(log.t), "all", dtype=object)
    report: dict[str, dict] = {}
    for name, est in log.estimates_world.items():
        mine = log.published.get(name, np.ones(len(log.t), dtype=bool))
        phases = {}
        for label in dict.fromkeys(labels.tolist()):
            rows = est[mine & (labels == label)]
            if label == "" or len(rows) == 0:
                continue
            phases[label] = {"samples": int(len(rows)), **{
                c: {"mean": float(np.mean(rows[:, i])), "std": float(np.std(rows[:, i])),
                    "p99_abs": float(np.percentile(np.abs(rows[:, i]), 99))} for i, c in enumerate(CHANNELS)}}
        scored = mine if log.scored is None else mine & log.scored
        peak = None
        if scored.any():
            force = np.linalg.norm(est[:, :3], axis=1)
            k = int(np.argmax(np.where(scored, force, -1.0)))
            peak = {"force": float(force[k]), "t": float(log.t[k])}
        report[name] = {"phases": phases, "largest_event": peak, "counts": dict(log.counts.get(name, {}))}
    return report


def format_flight_report(report: Mapping[str, dict]) -> str:
    """The report as a fixed-width table: one line per estimator and phase (mean +- std per channel)."""
    lines = [f"{'estimator':<12}{'phase':<11}{'n':>7}" + "".join(f"{c + (' [N m]' if c == 'mz' else ' [N]'):>20}"
                                                               for c in CHANNELS)]
    for name, entry in report.items():
        for label, stats in entry["phases"].items():
            lines.append(f"{name:<12}{label:<11}{stats['samples']:>7}" + "".join(
                f"{stats[c]['mean']:>11.3f} +-{stats[c]['std']:>6.3f}" for c in CHANNELS))
        peak = entry["largest_event"]
        if peak is not None:
            lines.append(f"{'':<12}largest scored event: |f| = {peak['force']:.3f} N at t = {peak['t']:.3f} s")
    return "\n".join(lines)


def input_alignment(run: RecordedRun, params, shifts: Sequence[int] = (-1, 0, 1)) -> dict[int, float]:
    """How well u[k + s] explains the motion over (t_{k-1}, t_k], for each shift s: the momentum balance of the
    rigid body, m dv = dt (T R e3 - m g e3) (world) and J d(omega) = dt (tau - omega x J omega) (body), leaves
    dt x the external wrench plus noise; its sample-to-sample change removes a slowly varying push. Returns the RMS
    of that change per channel relative to s = 0, averaged over the six channels (1.0 at s = 0): a shift that fits
    better is below 1. Uses the rows with finite values and increasing stamps; ``params``: the vehicle's body."""
    body = params.to_params() if hasattr(params, "to_params") else params
    mass, inertia = body.mass, np.asarray(body.inertia, dtype=float)
    ok = np.isfinite(run.eta).all(axis=1) & np.isfinite(run.eta_dot).all(axis=1) & np.isfinite(run.u).all(axis=1)
    ok &= np.r_[True, np.diff(run.t) > 0]
    t, eta, eta_dot, u = run.t[ok], run.eta[ok], run.eta_dot[ok], run.u[ok]
    reach = max(abs(s) for s in shifts)
    if len(t) < 2 * reach + 8:
        raise ValueError(f"input alignment: {len(t)} usable rows, too few")
    z_axis = np.array([rotation_matrix(x)[:, 2] for x in eta[:, 3:]])
    omega = np.array([euler_rate_matrix(x) @ r for x, r in zip(eta[:, 3:], eta_dot[:, 3:])])
    dt = np.diff(t)[:, None]
    gyro = np.cross(omega, omega * inertia)
    rows = slice(reach, len(t) - 1 - reach)  # intervals k = 1.. whose shifted inputs all exist
    spread = {}
    for s in shifts:
        applied = u[np.clip(np.arange(1, len(t)) + s, 0, len(t) - 1)]  # interval k takes u[k + s]
        force = mass * np.diff(eta_dot[:, :3], axis=0) - dt * (applied[:, :1] * z_axis[:-1]
                                                              - [0.0, 0.0, mass * body.g])
        torque = inertia * np.diff(omega, axis=0) - dt * (applied[:, 1:] - gyro[:-1])
        residual = np.hstack([force, torque])[rows]
        spread[s] = np.sqrt(np.mean(np.diff(residual, axis=0) ** 2, axis=0))
    base = np.where(spread[0] > 0, spread[0], 1.0) if 0 in spread else 1.0
    return {s: float(np.mean(v / base)) for s, v in spread.items()}


def shifted_inputs(run: RecordedRun, shift: int) -> RecordedRun:
    """The run with u[k] (and control_t[k]) replaced by row k + shift's (held at the ends): --input-shift."""
    if shift == 0:
        return run
    index = np.clip(np.arange(len(run.t)) + shift, 0, len(run.t) - 1)
    control_t = None if run.control_t is None else run.control_t[index]
    return replace(run, u=run.u[index], control_t=control_t)


# ---------------------------------------------------------------------------- CSV / NPZ logs

def _group_names(columns: Mapping[str, str] | None) -> dict[str, str]:
    columns = dict(columns or {})
    unknown = sorted(set(columns) - {"t", *COMPONENTS})
    if unknown:
        raise ValueError(f"unknown column group(s) {unknown}; groups: t, {', '.join(COMPONENTS)}")
    return {group: columns.get(group, group) for group in ("t", *COMPONENTS)}


def read_log(path: Path | str, columns: Mapping[str, str] | None = None) -> RecordedRun:
    """A RecordedRun from a .npz or .csv log (see the module docstring); errors name the file and the column."""
    path = Path(path)
    names = _group_names(columns)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        with np.load(path) as data:
            available = set(data.files)

            def group(key: str, required: bool) -> np.ndarray | None:
                name = names[key]
                if name not in available:
                    if required:
                        raise ValueError(f"{path}: no array {name!r} (for {key}); arrays: {sorted(available)}")
                    return None
                return data[name]

            values = {key: group(key, key != "truth") for key in names}
    elif suffix == ".csv":
        with path.open() as stream:
            header = [h.strip() for h in stream.readline().strip().split(",")]
        try:
            table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        except ValueError as err:
            raise ValueError(f"{path}: not a numeric CSV table after the header: {err}") from None
        if table.shape[1] != len(header):
            raise ValueError(f"{path}: {len(header)} header names but {table.shape[1]} columns")
        index = {h: i for i, h in enumerate(header)}

        def group(key: str, required: bool) -> np.ndarray | None:
            wanted = [names[key]] if key == "t" else [f"{names[key]}_{c}" for c in COMPONENTS[key]]
            missing = [w for w in wanted if w not in index]
            if missing:
                if required or len(missing) < len(wanted):
                    raise ValueError(f"{path}: missing column(s) {missing} (for {key})")
                return None
            picked = table[:, [index[w] for w in wanted]]
            return picked[:, 0] if key == "t" else picked

        values = {key: group(key, key != "truth") for key in names}
    else:
        raise ValueError(f"{path}: unknown log format {suffix!r} (expected .npz or .csv)")
    return RecordedRun(name=path.stem, **values)

