"""Closed-loop offline run: plant + allocation + flight control + admittance, driven by one estimator,
with every requested estimator evaluated on the same measured data.

Per control step k (t_k = k dt): measure (noisy) eta_k, eta_dot_k; every estimator updates with the
input applied over (t_{k-1}, t_k]; the driving estimate moves the admittance reference; the
controller and allocator compute per-UAV commands; the plant integrates to t_{k+1} and reports the
input it actually produced (after rotor saturation), which is what estimators are told next step.

The loop runs as one compiled kernel (loop_kernels.run, the parts' own kernels in this order) for the paper's carrier
without faults or an admittance dead band, and in Python otherwise (or with ``compiled=False``): the same bits.

With ``faults`` (a :class:`~agno_msgs_free_pkg.faults.FaultConfig`) the estimators do not get the samples
directly but through lossy odometry and control links, each reacting as its ROS node would
(:class:`~agno_msgs_free_pkg.faults.EstimatorLinks`); estimates[name][k] is then the estimate that node has
published by t_k (held when none arrived), and the admittance uses the driver's held estimate. The plant,
controller and admittance links stay perfect, so only the estimators' view is faulty.

With ``latency`` (a :class:`~agno_msgs_free_pkg.faults.OdometryLatency`) the odometry pipeline itself is late: the
sample measured at t_j reaches every consumer at t_j + latency (+ jitter), in order. The estimators update on it when
it arrives (stamp t_j, with the input applied over (t_{j-1}, t_j]: the plant's report, stamped when it started to
apply, as a flight stack's input is), the driver's estimate moves the admittance (stamp t_j, converted to world with
the sample's attitude) and the controller answers it (time t_j); its command holds until the next sample arrives,
the hover command before the first. The loop runs every dt, so a sample is used at the first step at or after its
arrival: without jitter a latency acts as its next multiple of dt. The plant, the truth and the eta/eta_meas columns
stay at t_k (eta_meas[k] is the sample measured at t_k, whenever it arrives); estimates[name][k] is the newest
estimate computed by t_k (zeros before the first) and odometry_stamp[k] the stamp of the newest sample that had
arrived (NaN before the first).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .admittance import AdmittanceConfig, AdmittanceFilter
from .allocation import CarrierActuators, ControlAllocator
from .control import FlightController
from .estimators import make_estimator
from .faults import DelayLine, EstimatorLinks, FaultConfig, OdometryLatency
from .metrics import world_channels
from .model import VehicleParams, hover_input
from .plant import PlantState, RigidBodyPlant, RotorErrors, ShiftingCom
from .scenarios import MeasurementNoise, Scenario
from .vehicles import RigidBodyParams, RotorAllocator, Vehicle, scaled_controller_gains

MAX_TILT = 1.2  # rad (69 deg): a roll or pitch beyond it is a loop that has lost control


class ClosedLoopDiverged(RuntimeError):
    """The plant left control: a non-finite state, or roll or pitch beyond MAX_TILT."""


@dataclass(frozen=True)
class SimulationLog:
    """Time series of one run; arrays have one row per control step.

    t (s); eta/eta_dot: true state; eta_meas/eta_dot_meas: what estimators saw; u: [T, tau] applied over
    (t_{k-1}, t_k]; reference: eta_r; truth: [f world, M body]; truth_world/estimates_world[name]:
    [f_x, f_y, f_z, m_z world]; estimates[name]: [f world, M body]; us_per_step[name]: mean update cost;
    link_stats[name]: with faults, the node model's counts (faults.NodeModel.stats: samples, withheld,
    re-initializations, exact/stale pairs, longest gap in s between published estimates), else empty;
    odometry_stamp: stamp (s) of the newest odometry sample the estimators and the controller had by t_k (= t
    without latency, NaN before the first arrival); compiled: whether the loop ran as one kernel (loop_kernels).
    """

    scenario: str
    driver: str
    t: np.ndarray
    eta: np.ndarray
    eta_dot: np.ndarray
    eta_meas: np.ndarray
    eta_dot_meas: np.ndarray
    u: np.ndarray
    reference: np.ndarray
    truth: np.ndarray
    truth_world: np.ndarray
    estimates: dict[str, np.ndarray]
    estimates_world: dict[str, np.ndarray]
    us_per_step: dict[str, float]
    phases: tuple[tuple[float, float, str], ...] = ()
    link_stats: dict[str, dict[str, float]] = field(default_factory=dict)
    odometry_stamp: np.ndarray | None = None
    compiled: bool = False

    def arrays(self) -> dict[str, np.ndarray]:
        """Flat name -> array mapping (for NPZ/CSV)."""
        out = {name: getattr(self, name) for name in
               ("t", "eta", "eta_dot", "eta_meas", "eta_dot_meas", "u", "reference", "truth", "truth_world")}
        for name, est in self.estimates.items():
            out[f"estimate_{name}"] = est
            out[f"estimate_world_{name}"] = self.estimates_world[name]
        return out


class MeasuredPlant:
    """The plant, the scenario's push and the measurement-noise stream of one run, in the closed loop's order:
    ``measure()`` the current sample (one noise draw), then ``step(u_q, dt)``. ``run_closed_loop`` and the
    ROS simulator node both use it, so their measurements agree sample for sample for the same seed."""

    def __init__(self, scenario: Scenario, params: VehicleParams = VehicleParams(),
                 noise: MeasurementNoise | None = None, rng: np.random.Generator | None = None,
                 substeps: int = 2, actuators=None, com_offset=(0.0, 0.0, 0.0),
                 rotor_errors: RotorErrors | None = None) -> None:
        if noise is not None and rng is None:
            raise ValueError("MeasuredPlant: noise needs an rng (numpy.random.Generator)")
        self.scenario, self.noise, self.rng = scenario, noise, rng
        self.plant = RigidBodyPlant(params, PlantState.at_rest(), substeps=substeps, actuators=actuators,
                                    com_offset=com_offset, rotor_errors=rotor_errors)

    def measure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(eta, eta_dot) true and as measured (equal without noise), for the current state."""
        eta, eta_dot = self.plant.state.measurement()
        measured = (eta, eta_dot) if self.noise is None else self.noise.sample(eta, eta_dot, self.rng)
        return eta, eta_dot, *measured

    def step(self, u_q: np.ndarray, dt: float) -> np.ndarray:
        """Apply per-UAV commands for dt (s) under the scenario's push; the total [T, tau] actually produced."""
        return self.plant.step(u_q, dt, self.scenario.wrench)


def run_closed_loop(scenario: Scenario, estimators: Sequence[str], *, driver: str = "agno",
                    noise: MeasurementNoise | None = None, rng: np.random.Generator | None = None,
                    params: VehicleParams = VehicleParams(), dt: float = 0.01,
                    admittance: AdmittanceConfig = AdmittanceConfig(),
                    estimator_options: dict[str, dict] | None = None,
                    progress: Callable[[float], None] | None = None,
                    faults: FaultConfig | None = None, fault_rng: np.random.Generator | None = None,
                    model: VehicleParams | None = None, driver_offset=None,
                    com_offset=(0.0, 0.0, 0.0), body: RigidBodyParams | None = None,
                    rotor_errors: RotorErrors | None = None, latency: OdometryLatency | None = None,
                    latency_rng: np.random.Generator | None = None, compiled: bool = True) -> SimulationLog:
    """Run ``scenario`` in closed loop; see the module docstring. rng is required when noise is given,
    fault_rng (its own stream, so faults leave the noise draws unchanged) when faults are. ``params`` is the
    plant: the paper's carrier (model.VehicleParams) or any vehicles.Vehicle with rotors (its rotors are then the
    actuators and the allocator, vehicles.RotorAllocator, and the controller takes vehicles.scaled_controller_gains);
    ``model`` (default: params, of the same kind) what the estimators, the controller and the allocator assume (model
    mismatch); ``driver_offset`` (6 values, [f world N, M body N m]) is subtracted from the driver's estimate before
    the admittance, as the estimator node's calibrated ``wrench_offset`` (the logged estimates stay raw);
    ``com_offset`` (body m; 3 values, or a plant.ShiftingCom: a payload that slides) shifts the plant's true CoM from
    where the model has it (RigidBodyPlant). Model mismatch at the plant, each None = none: ``body`` (mass kg,
    inertia kg m^2, g: a vehicles.RigidBodyParams) the rigid body the plant integrates instead of params' (params'
    rotors and geometry stay: a payload heavier or distributed otherwise); ``rotor_errors`` (plant.RotorErrors) what
    the rotors really produce. ``latency`` (faults.OdometryLatency; jitter needs ``latency_rng``, its own stream): the
    odometry pipeline's delay (module docstring); it is refused together with faults (their links model a node's own
    view, not a late pipeline). ``compiled``: run the loop as one kernel (loop_kernels: the same bits, without the
    Python around each part) where it covers the run (the carrier without faults or a dead band); False runs it in
    Python, as every other run does."""
    if faults is not None and fault_rng is None:
        raise ValueError("run_closed_loop: faults need a fault_rng (numpy.random.Generator)")
    if faults is not None and latency is not None:
        raise ValueError("run_closed_loop: latency and faults together are not modelled; give the estimators' link "
                         "its delay in FaultConfig instead")
    if body is not None:
        body = RigidBodyParams(body.mass, tuple(body.inertia), body.g)  # validated: finite, > 0
    names = list(dict.fromkeys([driver, *estimators]))
    model = params if model is None else model
    if isinstance(params, Vehicle):
        rigid, actuators = params.to_params(), RotorAllocator(params)
        allocator = RotorAllocator(model)
        controller = FlightController(model.to_params(), *scaled_controller_gains(model))
        assumed = model.to_params()
    else:
        # The carrier builds its own actuators from params, unless another rigid body needs them given.
        rigid, actuators = params, None if body is None else CarrierActuators(params)
        allocator = ControlAllocator(model)
        controller = FlightController(model)
        assumed = model
    loop = MeasuredPlant(scenario, rigid if body is None else body, noise, rng, actuators=actuators,
                         com_offset=com_offset, rotor_errors=rotor_errors)
    plant = loop.plant
    offset = np.zeros(6) if driver_offset is None else np.asarray(driver_offset, dtype=float).reshape(6)
    options = estimator_options or {}
    bank = {name: make_estimator(name, model, dt, **options.get(name, {})) for name in names}
    filt = AdmittanceFilter(admittance, plant.state.eta())
    steps = int(round(scenario.duration / dt)) + 1
    cols = {key: np.zeros((steps, width)) for key, width in
            (("eta", 6), ("eta_dot", 6), ("eta_meas", 6), ("eta_dot_meas", 6), ("u", 4), ("reference", 6),
             ("truth", 6))}
    est = {name: np.zeros((steps, 6)) for name in names}
    stamps = np.full(steps, np.nan)
    cost = dict.fromkeys(names, 0.0)
    u = hover_input(assumed)
    links = None if faults is None else EstimatorLinks(faults, fault_rng, bank, u, dt)
    pipeline = None if latency is None else DelayLine(latency, latency_rng, dt, steps)
    # Before the first odometry arrives (latency only) nothing has an estimate and the controller holds hover.
    newest, stamp = {name: np.zeros(6) for name in names}, np.nan
    ref, u_q = filt.reference(), allocator.allocate_within(hover_input(assumed))
    done = (compiled and faults is None and not isinstance(params, Vehicle) and not filt._dead_band
            and _run_compiled(loop, bank, names.index(driver), offset, filt, controller, allocator, pipeline, u, u_q,
                              dt, steps, progress, cols, est, stamps, cost))
    for k in range(0 if done else steps):
        t = k * dt
        eta, eta_dot, eta_m, eta_dot_m = loop.measure()
        truth = plant.true_wrench(scenario.wrench)
        for key, value in (("eta", eta), ("eta_dot", eta_dot), ("eta_meas", eta_m), ("eta_dot_meas", eta_dot_m),
                           ("u", u), ("truth", truth)):
            cols[key][k] = value
        for j in [k] if pipeline is None else pipeline.arrived(k):
            t_j, eta_j, eta_dot_j = j * dt, cols["eta_meas"][j], cols["eta_dot_meas"][j]
            if links is None:
                for name, estimator in bank.items():
                    start = time.perf_counter()
                    newest[name] = estimator.update(t_j, eta_j, eta_dot_j, cols["u"][j])
                    cost[name] += time.perf_counter() - start
            else:
                links.send_odometry(t_j, eta_j, eta_dot_j)
                newest = {name: node.estimate for name, node in links.nodes.items()}
            ref = filt.update(t_j, world_channels(newest[driver] - offset, eta_j[3:]))
            u_q = allocator.allocate_within(controller.update(t_j, eta_j, eta_dot_j, ref))
            stamp = t_j
        stamps[k] = stamp
        for name in names:
            est[name][k] = newest[name]
        cols["reference"][k] = ref.eta
        u = loop.step(u_q, dt)
        if links is not None:
            links.send_control(t, u)
        if progress is not None:
            progress((k + 1) / steps)
    lost = ~np.all(np.isfinite(cols["eta"]), axis=1) | np.any(np.abs(cols["eta"][:, 3:5]) > MAX_TILT, axis=1)
    if lost.any():
        k = int(np.argmax(lost))
        raise ClosedLoopDiverged(f"closed loop diverged on {scenario.name!r} (driver {driver!r}): roll, pitch "
                                 f"{float(cols['eta'][k, 3]):.3g}, {float(cols['eta'][k, 4]):.3g} rad at t = "
                                 f"{k * dt:.2f} s (limit {MAX_TILT:g} rad)")
    if links is not None:
        cost = {name: node.seconds for name, node in links.nodes.items()}
    # Every step at once, as lanes (the same bits per step). World-frame estimates use the measured attitude: that
    # is all an estimator (or a ROS node) knows.
    cols["truth_world"] = world_channels(cols["truth"].T, cols["eta"][:, 3:].T).T
    world = {name: world_channels(est[name].T, cols["eta_meas"][:, 3:].T).T for name in names}
    return SimulationLog(scenario.name, driver, np.arange(steps) * dt, estimates=est, estimates_world=world,
                         us_per_step={name: 1e6 * c / steps for name, c in cost.items()},
                         phases=scenario.phases, **cols, odometry_stamp=stamps, compiled=done,
                         link_stats={} if links is None else {n: node.stats() for n, node in links.nodes.items()})


PROGRESS_STEPS = 500  # steps per compiled call when progress is reported


@functools.cache
def _loop_kernels():
    """The compiled loop (loop_kernels), loaded at the first compiled run (numba compiles it and the kernels it calls
    on a fresh install)."""
    from . import loop_kernels
    return loop_kernels


def _run_compiled(loop: MeasuredPlant, bank: dict, driver: int, offset: np.ndarray, filt: AdmittanceFilter,
                  controller: FlightController, allocator: ControlAllocator, pipeline: DelayLine | None, u: np.ndarray,
                  u_q: np.ndarray, dt: float, steps: int, progress, cols: dict, est: dict, stamps: np.ndarray,
                  cost: dict) -> bool:
    """run_closed_loop's step loop (no faults) as loop_kernels.run: fills cols, est, stamps (every row) and cost (s)
    and returns True; False, with the objects and the noise stream as they were, where the kernel does not cover the
    run (an estimator it does not know) or stopped (the Python loop then raises what it raises)."""
    from .estimators.agno import AdaptiveGainObserver
    from .estimators.ekf import _F_INDEX, ExtendedKalmanFilter
    estimators = list(bank.values())
    if not all(type(e) in (AdaptiveGainObserver, ExtendedKalmanFilter) for e in estimators):
        return False
    kernels, plant = _loop_kernels(), loop.plant
    agno = [(row, e) for row, e in enumerate(estimators) if type(e) is AdaptiveGainObserver]
    ekf = [(row, e) for row, e in enumerate(estimators) if type(e) is ExtendedKalmanFilter]
    com, rotors = plant.com_offset, plant.rotors
    # [start, end, t0, ramp]: a static offset starts and ends where it is.
    com_row = np.array([*com.start, *com.end, com.t0, com.ramp] if isinstance(com, ShiftingCom) else [*com, *com, 0, 0],
                       dtype=float)
    rotor_args = (False, np.zeros((4, 8)), np.ones((8, 1)), np.zeros(1, dtype=bool), np.ones(1), np.zeros((8, 1))) \
        if rotors is None else (True, rotors.matrix, rotors.scale, rotors.lag, rotors.tau, rotors._lagged.copy())
    rng_state = None if loop.noise is None else loop.rng.bit_generator.state
    normals = np.zeros((0, 12)) if loop.noise is None else loop.rng.standard_normal((steps, 12))
    x = np.ascontiguousarray(plant.state.as_vector()[:, None])
    agno_x, ekf_x, ekf_p = np.zeros((len(agno), 31, 1)), np.zeros((len(ekf), 18, 1)), np.zeros((len(ekf), 1, 18, 18))
    ints = lambda rows: np.array(rows, dtype=np.int64)  # noqa: E731
    rec, out, newest = np.zeros((steps, 41)), np.zeros((len(estimators), steps, 6)), np.zeros((len(estimators), 6))
    cycles = np.zeros(len(estimators))
    args = (plant.substeps, np.arange(steps + 1) if pipeline is None else pipeline.bounds, x,
            np.array([plant.time, math.nan]), plant._constants, *plant.actuators.matrices(),
            plant.actuators.limits.max_rotor_thrust, com_row, *rotor_args, *loop.scenario.push_table,
            normals, np.zeros(12) if loop.noise is None else loop.noise.sigmas(),
            np.array([e._constants.values for _, e in agno]).reshape(len(agno), -1), agno_x,
            ints([row for row, _ in agno]),
            np.array([e._constants.q for _, e in ekf]).reshape(len(ekf), 18),
            np.array([e._constants.r for _, e in ekf]).reshape(len(ekf), 12),
            np.array([e._constants.p0 for _, e in ekf]).reshape(len(ekf), 18, 18),
            np.array([e._constants.body for _, e in ekf]).reshape(len(ekf), 5), _F_INDEX, ekf_x, ekf_p,
            ints([row for row, _ in ekf]), driver, offset, filt._pos[:, None].copy(), filt._vel[:, None].copy(),
            filt._acc[:, None].copy(), filt._constants.table, filt._constants.at_start, controller._gains,
            np.zeros((9, 1)), allocator._per_rotor, allocator._lower, allocator._upper, allocator.matrix,
            np.array(u, dtype=float), np.array(u_q, dtype=float)[:, None], rec, out, newest, cycles)
    chunk = steps if progress is None else PROGRESS_STEPS
    start_cycles, start = kernels.cycle_count(), time.perf_counter()
    for begin in range(0, steps, chunk):
        status, _ = kernels.run(begin, min(begin + chunk, steps), dt, *args)
        if status != kernels.OK:
            if rng_state is not None:
                loop.rng.bit_generator.state = rng_state
            return False
        if progress is not None:
            progress(min(begin + chunk, steps) / steps)
    per_cycle = (time.perf_counter() - start) / max(kernels.cycle_count() - start_cycles, 1)
    for key, first in (("eta", 0), ("eta_dot", 6), ("eta_meas", 12), ("eta_dot_meas", 18), ("reference", 28),
                       ("truth", 34)):
        cols[key][:] = rec[:, first:first + 6]
    cols["u"][:], stamps[:] = rec[:, 24:28], rec[:, 40]
    for row, name in enumerate(bank):
        est[name][:] = out[row]
        cost[name] = float(cycles[row] * per_cycle)
    return True
