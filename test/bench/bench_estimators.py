"""Estimator cost per step and closed-loop speed, each beside a baseline measured in the same run.

    python test/bench/bench_estimators.py [--repeats 5]

1. Cost per update of every registered estimator, replaying one noisy paper70 log, against two floors:
   `floor_axpy`, a bare numpy 6-D update x += dt K (y - x) (the cheapest thing an observer step can be in
   numpy), and `floor_solve`, the same with the 6x6 solve a semi-implicit step needs. Best of N repeats.
2. The whole 70-s noisy closed loop with every registered estimator evaluated, as a real-time factor,
   beside the same loop evaluating only the driver (the cost of the plant, control and admittance).
Machines are shared and noisy: read the ratios, not the absolute microseconds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from agno_msgs_free_pkg.estimators import available_estimators, make_estimator
from agno_msgs_free_pkg.scenarios import MeasurementNoise, get_scenario
from agno_msgs_free_pkg.simulation import run_closed_loop


def best_us(fn, calls: int, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return 1e6 * best / calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    log = run_closed_loop(get_scenario("paper70").shortened(20.0), ["agno"], noise=MeasurementNoise(),
                          rng=np.random.default_rng(0))
    samples = list(zip(log.t.tolist(), log.eta_meas, log.eta_dot_meas, log.u))
    n = len(samples)

    rng = np.random.default_rng(1)
    k_mat, y = np.diag(rng.uniform(1, 2, 6)), rng.normal(size=(n, 6))
    eye = np.eye(6)

    def floor_axpy():
        x = np.zeros(6)
        for row in y:
            x = x + 0.01 * (k_mat @ (row - x))

    def floor_solve():
        x = np.zeros(6)
        for row in y:
            x = np.linalg.solve(eye + 0.01 * k_mat, x + 0.01 * (k_mat @ row))

    floors = {"floor_axpy": best_us(floor_axpy, n, args.repeats), "floor_solve": best_us(floor_solve, n, args.repeats)}

    def replay(name):
        def run():
            est = make_estimator(name)
            for t, eta, eta_dot, u in samples:
                est.update(t, eta, eta_dot, u)
        return run

    costs = {name: best_us(replay(name), n, args.repeats) for name in available_estimators()}
    print(f"cost per update, best of {args.repeats} x {n} updates (noisy paper70, first 20 s)")
    print(f"{'':<14}{'us/step':>10}{'x axpy':>10}{'x solve':>10}")
    for name, us in {**floors, **costs}.items():
        print(f"{name:<14}{us:>10.2f}{us / floors['floor_axpy']:>10.2f}{us / floors['floor_solve']:>10.2f}")

    scenario = get_scenario("paper70")
    timings = {}
    for label, names in (("driver only", ["agno"]), ("all estimators", list(available_estimators()))):
        start = time.perf_counter()
        run_closed_loop(scenario, names, noise=MeasurementNoise(), rng=np.random.default_rng(0))
        timings[label] = time.perf_counter() - start
    print(f"\n70-s noisy closed loop ({scenario.duration:g} s simulated)")
    for label, wall in timings.items():
        print(f"{label:<16}{wall:>8.2f} s wall{scenario.duration / wall:>8.1f}x real time")
    print(f"all / driver only: {timings['all estimators'] / timings['driver only']:.2f}")


if __name__ == "__main__":
    main()
