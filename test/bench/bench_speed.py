"""Speed of the offline closed loop and of its per-step kernels, for Monte-Carlo batches.

    python test/bench/bench_speed.py [--repeats 5] [--duration 70]

1. Wall time of ``run_closed_loop`` on noisy paper70 (seed 1; estimators agno, agno_tuned, ekf; driver agno; 7001
   steps of 10 ms), its compiled loop and its Python loop, best of --repeats, and their ratios to real time
   (simulated s / wall s).
2. Per-kernel cost (us/call, best of --repeats): each kernel replays, in the loop's order, the inputs it got in that
   run (the estimators the logged measurements and inputs, the admittance the driver's logged estimate, the
   controller the admittance's references, the allocator the controller's demands, the plant the per-UAV commands),
   and the replay is checked to reproduce the run (max abs difference printed), so each number is the part's
   share of the Python loop (which calls the parts as the nodes do); "in loop" is the estimators' own cost measured
   inside that run (SimulationLog.us_per_step).
   "loop rest" is the wall time minus the replayed kernels: measurement noise, truth, logging, and the kernels'
   extra cost inside the loop (cold caches).
3. Start-up of a node's core: a fresh interpreter's ``import agno_msgs_free_pkg.estimators`` and the first two
   updates of each estimator (best of --repeats).

Machines are shared: numbers are the best of the repeats; read the ratios, not the last microsecond.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np
from agno_msgs_free_pkg.admittance import AdmittanceConfig, AdmittanceFilter
from agno_msgs_free_pkg.allocation import ControlAllocator
from agno_msgs_free_pkg.control import FlightController
from agno_msgs_free_pkg.estimators import make_estimator
from agno_msgs_free_pkg.metrics import world_channels
from agno_msgs_free_pkg.model import VehicleParams
from agno_msgs_free_pkg.plant import PlantState, RigidBodyPlant
from agno_msgs_free_pkg.scenarios import MeasurementNoise, Scenario, get_scenario
from agno_msgs_free_pkg.simulation import SimulationLog, run_closed_loop

ESTIMATORS = ("agno", "agno_tuned", "ekf")
DRIVER = "agno"
DT = 0.01  # s, the loop's control period
SEED = 1


def closed_loop(scenario: Scenario, compiled: bool = True) -> SimulationLog:
    """The benchmarked run: noisy scenario, seed SEED, ESTIMATORS, driver DRIVER; its compiled or Python loop."""
    return run_closed_loop(scenario, ESTIMATORS, driver=DRIVER, noise=MeasurementNoise(),
                           rng=np.random.default_rng(SEED), dt=DT, compiled=compiled)


def best_of(repeats: int, run: Callable[[], object]) -> tuple[float, object]:
    """(smallest wall time in s, the last result) over ``repeats`` calls of run."""
    best, result = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        result = run()
        best = min(best, time.perf_counter() - start)
    return best, result


def replay_estimator(name: str, log: SimulationLog) -> np.ndarray:
    """The estimates of a fresh ``name`` on the run's measured samples and inputs, (N, 6)."""
    est = make_estimator(name, VehicleParams(), DT)
    return np.array([est.update(t, e, ed, u) for t, e, ed, u in zip(log.t, log.eta_meas, log.eta_dot_meas, log.u)])


def replay_admittance(log: SimulationLog, wrenches: list) -> list:
    """The references of a fresh admittance fed the driver's world-channel estimates."""
    filt = AdmittanceFilter(AdmittanceConfig(), log.eta[0])
    return [filt.update(t, w) for t, w in zip(log.t, wrenches)]


def replay_controller(log: SimulationLog, refs: list) -> list:
    """The [T, tau] demands of a fresh controller on the measured states and the references."""
    ctrl = FlightController(VehicleParams())
    return [ctrl.update(t, e, ed, r) for t, e, ed, r in zip(log.t, log.eta_meas, log.eta_dot_meas, refs)]


def replay_allocator(demands: list) -> list:
    """The per-UAV commands (8,) of the allocator for each demand."""
    alloc = ControlAllocator(VehicleParams())
    return [alloc.allocate_within(w) for w in demands]


def replay_plant(scenario: Scenario, commands: list) -> np.ndarray:
    """The produced inputs [T, tau] of a fresh plant stepped with the commands (the true state follows)."""
    plant = RigidBodyPlant(VehicleParams(), PlantState.at_rest())
    return np.array([plant.step(c, DT, scenario.wrench) for c in commands])


def kernel_table(log: SimulationLog, scenario: Scenario, repeats: int) -> tuple[dict[str, float], dict[str, float]]:
    """({kernel: us/call}, {check: max abs difference of the replay against the run})."""
    n = len(log.t)
    cost, check = {}, {}
    for name in ESTIMATORS:
        seconds, estimates = best_of(repeats, lambda name=name: replay_estimator(name, log))
        cost[f"{name}.update"], check[name] = 1e6 * seconds / n, float(np.max(np.abs(estimates - log.estimates[name])))
    wrenches = [world_channels(w, e[3:]) for w, e in zip(log.estimates[DRIVER], log.eta_meas)]
    seconds, refs = best_of(repeats, lambda: replay_admittance(log, wrenches))
    cost["AdmittanceFilter.update"] = 1e6 * seconds / n
    check["reference"] = float(np.max(np.abs(np.array([r.eta for r in refs]) - log.reference)))
    seconds, demands = best_of(repeats, lambda: replay_controller(log, refs))
    cost["FlightController.update"] = 1e6 * seconds / n
    seconds, commands = best_of(repeats, lambda: replay_allocator(demands))
    cost["ControlAllocator.allocate_within"] = 1e6 * seconds / n
    seconds, produced = best_of(repeats, lambda: replay_plant(scenario, commands))
    cost["RigidBodyPlant.step"] = 1e6 * seconds / n
    # The input applied over (t_{k-1}, t_k] is what the plant produced at step k-1.
    check["plant input"] = float(np.max(np.abs(produced[:-1] - log.u[1:])))
    return cost, check


def startup(repeats: int) -> tuple[float, dict[str, float]]:
    """(import time of agno_msgs_free_pkg.estimators in a fresh interpreter, {estimator: first two updates}) in s."""
    code = ("import time; s = time.perf_counter(); import agno_msgs_free_pkg.estimators; "
            "print(time.perf_counter() - s)")
    imports = min(float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
                        .stdout) for _ in range(repeats))
    eta, eta_dot, u = np.zeros(6), np.zeros(6), np.array([VehicleParams().mass * VehicleParams().g, 0.0, 0.0, 0.0])
    first = {}
    for name in ESTIMATORS:
        def two_updates(name=name) -> None:
            est = make_estimator(name, VehicleParams(), DT)
            est.update(0.0, eta, eta_dot, u)
            est.update(DT, eta, eta_dot, u)
        first[name], _ = best_of(repeats, two_updates)
    return imports, first


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="timings are the best of this many runs")
    parser.add_argument("--duration", type=float, default=70.0, help="cut paper70 at this time (s)")
    args = parser.parse_args()
    scenario = get_scenario("paper70")
    if args.duration < scenario.duration:
        scenario = scenario.shortened(args.duration)
    walls = {}
    for compiled in (True, False):
        walls[compiled], log = best_of(args.repeats, lambda compiled=compiled: closed_loop(scenario, compiled))
    wall, n = walls[False], len(log.t)
    print(f"closed loop: {scenario.name}, noise seed {SEED}, estimators {','.join(ESTIMATORS)}, driver {DRIVER}, "
          f"{n} steps of {DT * 1e3:g} ms")
    for compiled, name in ((True, "compiled loop (loop_kernels)"), (False, "Python loop (compiled=False)")):
        print(f"  {name}: wall {walls[compiled]:.3f} s (best of {args.repeats}), "
              f"{scenario.duration / walls[compiled]:.1f}x real time, {1e6 * walls[compiled] / n:.1f} us/step")
    cost, check = kernel_table(log, scenario, args.repeats)
    # The Python loop calls each part as the nodes do; kernels run slower inside it than replayed alone (each finds
    # the caches full of the others): the rest holds that besides the loop's own work.
    cost["loop rest (noise, truth, logging, caches)"] = 1e6 * wall / n - sum(cost.values())
    print(f"  {'part (replayed alone, as a node calls it)':<42}{'us/call':>9}{'share':>8}{'in loop':>9}")
    for name, us in cost.items():
        in_loop = log.us_per_step.get(name.removesuffix(".update"))
        print(f"  {name:<42}{us:>9.1f}{us / (1e6 * wall / n):>8.1%}" + ("" if in_loop is None else f"{in_loop:>9.1f}"))
    print("  (share: of the Python loop's step; in loop: that loop's own measure)")
    print("  replay vs run, max abs difference: " + ", ".join(f"{k} {v:.1e}" for k, v in check.items()))
    imports, first = startup(args.repeats)
    print(f"start-up: import agno_msgs_free_pkg.estimators {1e3 * imports:.0f} ms (fresh interpreter); "
          "first two updates " + ", ".join(f"{k} {1e3 * v:.2f} ms" for k, v in first.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
