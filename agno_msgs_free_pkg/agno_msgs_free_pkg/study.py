"""A robustness study (ROS-free, numpy only): which model mismatch and perturbations a Monte-Carlo study varies, and
one run's seeded draw.

:class:`StudyConfig` gives each perturbation a range (0 = not varied; ``noise`` 1 = not varied), each checked
against a finite :class:`~agno_msgs_free_pkg.bounds.Bound` and refused with its reason, never clamped.
:func:`draw_run` draws a run's values (:class:`RunParameters`, flat for the table) and
:func:`closed_loop_arguments` turns them into :func:`~agno_msgs_free_pkg.simulation.run_closed_loop`'s arguments.
What the estimators, the controller and the allocator assume (the model) stays nominal; only the plant, the
odometry pipeline, the measurements and the push change:

=============  ==========  ===============================================================================
field          unit        per run
=============  ==========  ===============================================================================
mass           relative    the plant's mass m (1 + U(-mass, mass)) (its rotors stay: a payload's weight)
inertia        relative    each principal inertia I_i (1 + U(-inertia, inertia)), the three independently
com            m           static CoM offset (body FLU): x and y each U(-com, com) (z adds no thrust moment)
com_shift      m           a shifting payload: at t_s = U(0.25, 0.75) duration the offset moves by x, y each
                           U(-com_shift, com_shift), linearly over com_shift_ramp s (plant.ShiftingCom)
thrust         relative    thrust coefficient of each rotor, or of each quadrotor of the paper's carrier (its
                           CarrierActuators take per-UAV commands), times 1 + U(-thrust, thrust)
motor_lag      s           first-order time constant of every rotor's thrust, U(0, motor_lag)
latency        ms          odometry latency U(0, latency): estimators and controller see every sample late
jitter         ms          per-run jitter bound J = U(0, jitter); each sample is late by a further U(0, J)
noise          factor      the MeasurementNoise sigmas times a log-uniform scale in [1/noise, noise]
=============  ==========  ===============================================================================

``scenario``: ``paper70`` (the paper's profile, cut at ``duration``) or ``random`` (a new
:func:`~agno_msgs_free_pkg.scenarios.random_pushes` table per run). On another ``vehicle`` (a preset or a file,
vehicles.load_vehicle) the pushes are scaled to it (vehicles.push_scale) and ``thrust`` is per rotor.

Streams: run k of a study with seed s takes ``SeedSequence(s).spawn(runs)[k]`` (= :func:`run_seed`), spawned again into
draw, push, noise and latency generators (:func:`run_streams`), so no run depends on another, on the order or on
the machine. The draw takes one uniform per scalar every time, varied or not, so a run's mass is the same whether
or not the CoM is varied too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .bounds import Bound
from .estimators import available_estimators
from .faults import OdometryLatency
from .model import VehicleParams
from .plant import RotorErrors, ShiftingCom
from .scenarios import MeasurementNoise, Scenario, get_scenario, random_pushes
from .vehicles import RigidBodyParams, Vehicle, cached_vehicle, push_scale

SCENARIO_KINDS = ("paper70", "random")
PAPER70_DURATION = 70.0  # s
PERTURBATIONS = ("mass", "inertia", "com", "com_shift", "thrust", "motor_lag", "latency", "jitter", "noise")
SHIFT_WINDOW = (0.25, 0.75)  # fraction of the run in which a payload shift starts: away from start and end
STREAMS = ("draw", "push", "noise", "latency")

STUDY_BOUNDS = {
    "mass": Bound(0.0, 0.5, "relative", "half-width of the plant's mass error; < 1 keeps the mass > 0, and beyond "
                  "+-50 % the plant is another vehicle, not a model error (the controller's adaptive bound d_max, "
                  "30 N = 0.78 m g, covers it)"),
    "inertia": Bound(0.0, 0.5, "relative", "half-width of each principal inertia's error; < 1 keeps it > 0; "
                     "+-50 % is a payload distributed quite otherwise"),
    "com": Bound(0.0, 0.1, "m", "static CoM offset per axis; 0.1 m x m g = 3.8 N m is 87 % of the carrier's pitch "
                 "torque authority (4.375 N m): beyond it nothing is left to fly with"),
    "com_shift": Bound(0.0, 0.1, "m", "CoM shift per axis; the same authority limit as com"),
    "com_shift_ramp": Bound(0.0, 10.0, "s", "how long the payload takes to slide (0 = a jump)"),
    "thrust": Bound(0.0, 0.3, "relative", "half-width of the thrust-coefficient error; 30 % is a wrong propeller "
                    "(plant.RotorErrors takes 0.5..2)"),
    "motor_lag": Bound(0.0, 0.2, "s", "largest motor time constant; 0.2 s = 20 control steps, beyond any multirotor "
                       "motor (typically 0.02-0.08 s)"),
    "latency": Bound(0.0, 200.0, "ms", "largest odometry latency; 200 ms = 20 samples (motion capture: 5-30 ms)"),
    "jitter": Bound(0.0, 50.0, "ms", "largest per-sample jitter bound"),
    "noise": Bound(1.0, 10.0, "factor", "noise scales are log-uniform in [1/noise, noise]; 1 = the nominal "
                   "motion-capture noise, 10 = from 0.3 mm to 3 cm position sigma"),
    "duration": Bound(2.0, 600.0, "s", "run length; random_pushes needs >= 2 s, 600 s bounds a run's memory"),
}


@dataclass(frozen=True)
class StudyConfig:
    """One study: the push scenario, the vehicle, the driving estimator and the perturbation ranges (module
    docstring). duration: s (None: 70 s, paper70's length; paper70 cannot run longer). vehicle: None = the paper's
    carrier (model.VehicleParams), else a preset name or a YAML file (vehicles.load_vehicle). measurement_noise:
    motion-capture noise (MeasurementNoise) on the measurements, scaled per run by ``noise``."""

    name: str = "study"
    scenario: str = "paper70"
    duration: float | None = None
    vehicle: str | None = None
    driver: str = "agno"
    measurement_noise: bool = True
    mass: float = 0.0
    inertia: float = 0.0
    com: float = 0.0
    com_shift: float = 0.0
    com_shift_ramp: float = 0.5
    thrust: float = 0.0
    motor_lag: float = 0.0
    latency: float = 0.0
    jitter: float = 0.0
    noise: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"StudyConfig.name must be a non-empty string, got {self.name!r}")
        if self.scenario not in SCENARIO_KINDS:
            raise ValueError(f"StudyConfig.scenario must be one of {', '.join(SCENARIO_KINDS)}, got {self.scenario!r}")
        if self.driver not in available_estimators():
            raise ValueError(f"StudyConfig.driver must be a registered estimator ({', '.join(available_estimators())}"
                             f"), got {self.driver!r}")
        if not isinstance(self.measurement_noise, bool):
            raise ValueError(f"StudyConfig.measurement_noise must be true or false, got {self.measurement_noise!r}")
        if self.duration is None:
            object.__setattr__(self, "duration", PAPER70_DURATION)
        for name, bound in STUDY_BOUNDS.items():
            try:
                object.__setattr__(self, name, bound.check(f"StudyConfig.{name}", getattr(self, name)))
            except ValueError as err:
                raise ValueError(f"{err}: {bound.why}") from None
        if self.scenario == "paper70" and self.duration > PAPER70_DURATION:
            raise ValueError(f"StudyConfig.duration must be <= {PAPER70_DURATION:g} s for paper70 (its length), "
                             f"got {self.duration:g} s")
        if self.vehicle is not None:
            if not isinstance(self.vehicle, str) or not self.vehicle:
                raise ValueError(f"StudyConfig.vehicle must be a preset name or a file path, got {self.vehicle!r}")
            if not cached_vehicle(self.vehicle).rotors:
                raise ValueError(f"StudyConfig.vehicle {self.vehicle!r} has no rotors: it cannot fly in closed loop")

    def nominal(self) -> VehicleParams | Vehicle:
        """The vehicle the model describes (and the plant's rotors): the carrier's VehicleParams or the Vehicle."""
        return VehicleParams() if self.vehicle is None else cached_vehicle(self.vehicle)

    def thrust_groups(self) -> int:
        """How many thrust scales a run draws: 2 (one per quadrotor) on the carrier, else one per rotor."""
        return 2 if self.vehicle is None else len(cached_vehicle(self.vehicle).rotors)

    def varied(self) -> tuple[str, ...]:
        """The perturbations this study varies (PERTURBATIONS order), and "push" for random pushes."""
        names = tuple(n for n in PERTURBATIONS if getattr(self, n) != STUDY_BOUNDS[n].lo)
        return names + (("push",) if self.scenario == "random" else ())


@dataclass(frozen=True)
class RunParameters:
    """Every value drawn for one run (module docstring for their laws): mass_scale, inertia_scale (x, y, z) and
    thrust_scale (true / model, one per thrust group), com and com_shift (body x, y, m), com_shift_time (s, when the
    payload starts to slide), motor_lag (s), latency_ms and jitter_ms (ms), noise_scale (x the sigmas, 0 without
    measurement noise), and the push table ``scenario`` (what the run flies, scaled to the vehicle)."""

    run: int
    mass_scale: float
    inertia_scale: tuple[float, float, float]
    com: tuple[float, float]
    com_shift: tuple[float, float]
    com_shift_time: float
    thrust_scale: tuple[float, ...]
    motor_lag: float
    latency_ms: float
    jitter_ms: float
    noise_scale: float
    scenario: Scenario

    def row(self) -> dict[str, float]:
        """The drawn values as flat columns (parameter_columns), with "run" first; the push as its peaks over its
        keyframes: force |f| (N), torque |m_z| (N m) and force rate |df/dt| (N/s)."""
        table = np.asarray(self.scenario.keyframes)
        steps = np.diff(table, axis=0)
        values = {"mass": [self.mass_scale], "inertia": self.inertia_scale, "com": self.com,
                  "com_shift": [*self.com_shift, self.com_shift_time], "thrust": self.thrust_scale,
                  "motor_lag": [self.motor_lag], "latency": [self.latency_ms], "jitter": [self.jitter_ms],
                  "noise": [self.noise_scale],
                  "push": [float(np.linalg.norm(table[:, 1:4], axis=1).max()), float(np.abs(table[:, 4]).max()),
                           float((np.linalg.norm(steps[:, 1:4], axis=1) / steps[:, 0]).max())]}
        out: dict[str, float] = {"run": self.run}
        for group, names in parameter_columns(len(self.thrust_scale)).items():
            out.update(zip(names, values[group], strict=True))
        return out


def parameter_columns(thrust_groups: int) -> dict[str, list[str]]:
    """The table's columns of each perturbation (PERTURBATIONS, then "push"), for RunParameters.row and plots."""
    return {"mass": ["mass_scale"], "inertia": [f"inertia_scale_{a}" for a in "xyz"], "com": ["com_x", "com_y"],
            "com_shift": ["com_shift_x", "com_shift_y", "com_shift_time"],
            "thrust": [f"thrust_scale_{i + 1}" for i in range(thrust_groups)], "motor_lag": ["motor_lag"],
            "latency": ["latency_ms"], "jitter": ["jitter_ms"], "noise": ["noise_scale"],
            "push": ["push_peak_force", "push_peak_torque", "push_peak_rate"]}


def varied_columns(study: StudyConfig) -> dict[str, list[str]]:
    """The columns of each perturbation the study varies (StudyConfig.varied)."""
    columns = parameter_columns(study.thrust_groups())
    return {name: columns[name] for name in study.varied()}


def run_seed(seed: int, runs: int, run: int) -> np.random.SeedSequence:
    """Run ``run``'s SeedSequence: ``SeedSequence(seed).spawn(runs)[run]`` (built directly: spawn_key (run,))."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"run_seed: seed must be an integer >= 0, got {seed!r}")
    if not 0 <= run < runs:
        raise ValueError(f"run_seed: run must be in [0, {runs}), got {run}")
    return np.random.SeedSequence(int(seed), spawn_key=(int(run),))


def run_streams(seed: int, runs: int, run: int) -> dict[str, np.random.Generator]:
    """Run ``run``'s independent generators, one per STREAMS entry (draw, push, noise, latency)."""
    return dict(zip(STREAMS, (np.random.default_rng(s) for s in run_seed(seed, runs, run).spawn(len(STREAMS)))))


def _symmetric(half: float, u: float) -> float:
    return half * (2.0 * u - 1.0) + 0.0  # + 0.0: no -0.0 in the table when half is 0


def draw_run(study: StudyConfig, rng: np.random.Generator, push_rng: np.random.Generator | None = None,
             run: int = 0) -> RunParameters:
    """One run's values from ``rng`` (13 + thrust_groups uniforms, always), the random push table from ``push_rng``
    (required for scenario "random"); ``run`` is the run's index for the table."""
    if study.scenario == "random" and push_rng is None:
        raise ValueError("draw_run: scenario 'random' needs a push_rng (numpy.random.Generator)")
    u = rng.random(13 + study.thrust_groups()).tolist()
    duration = study.duration
    if study.scenario == "random":
        scenario = random_pushes(push_rng, duration, name=f"random#{run}")
    else:
        base = get_scenario("paper70")
        scenario = base if duration == PAPER70_DURATION else base.shortened(duration)
    if study.vehicle is not None:
        scenario = scenario.scaled(*push_scale(study.nominal()), name=f"{scenario.name}@{study.vehicle}")
    noise = math.exp(_symmetric(math.log(study.noise), u[12])) if study.measurement_noise else 0.0
    return RunParameters(
        run=run, mass_scale=1.0 + _symmetric(study.mass, u[0]),
        inertia_scale=tuple(1.0 + _symmetric(study.inertia, v) for v in u[1:4]),
        com=(_symmetric(study.com, u[4]), _symmetric(study.com, u[5])),
        com_shift=(_symmetric(study.com_shift, u[6]), _symmetric(study.com_shift, u[7])),
        com_shift_time=duration * (SHIFT_WINDOW[0] + (SHIFT_WINDOW[1] - SHIFT_WINDOW[0]) * u[8]),
        thrust_scale=tuple(1.0 + _symmetric(study.thrust, v) for v in u[13:]),
        motor_lag=study.motor_lag * u[9], latency_ms=study.latency * u[10], jitter_ms=study.jitter * u[11],
        noise_scale=noise, scenario=scenario)


def closed_loop_arguments(study: StudyConfig, parameters: RunParameters, noise_rng: np.random.Generator | None,
                          latency_rng: np.random.Generator | None) -> dict:
    """run_closed_loop's keyword arguments (all but ``estimators``) for one run. A perturbation the study does not
    vary is left out (run_closed_loop's default), so a study that varies nothing is the plain nominal run."""
    nominal = study.nominal()
    p = parameters
    args = {"scenario": p.scenario, "driver": study.driver, "params": nominal}
    if study.measurement_noise:
        base = MeasurementNoise()
        args.update(rng=noise_rng, noise=MeasurementNoise(*(p.noise_scale * getattr(base, f.name)
                                                            for f in fields(MeasurementNoise))))
    if "mass" in study.varied() or "inertia" in study.varied():
        body = nominal.to_params() if isinstance(nominal, Vehicle) else nominal
        args["body"] = RigidBodyParams(body.mass * p.mass_scale,
                                       tuple(i * s for i, s in zip(body.inertia, p.inertia_scale)), body.g)
    if study.com_shift > 0:
        start = (*p.com, 0.0)
        args["com_offset"] = ShiftingCom(start, (p.com[0] + p.com_shift[0], p.com[1] + p.com_shift[1], 0.0),
                                         p.com_shift_time, study.com_shift_ramp)
    elif study.com > 0:
        args["com_offset"] = (*p.com, 0.0)
    if study.thrust > 0 or study.motor_lag > 0:
        args["rotor_errors"] = RotorErrors(p.thrust_scale if study.thrust > 0 else (), p.motor_lag)
    if study.latency > 0 or study.jitter > 0:
        args.update(latency=OdometryLatency(p.latency_ms / 1e3, p.jitter_ms / 1e3), latency_rng=latency_rng)
    return args
