"""agno-batch speed: one closed-loop run, study runs, and whole batches on each engine, side by side.

* single run: noisy paper70 (70 s), agno, agno_tuned and ekf, driver agno, in this process (one core): x real time,
  after a 0.1-s run that loads the compiled kernels (its time is printed too); run_closed_loop's compiled loop
  (loop_kernels) and its Python loop (compiled=False) side by side, and whether their logs are bit-identical.
* study runs: the published robustness study's runs (studies/robustness.yaml: random pushes, every perturbation) cut
  to --study-duration s, flown one by one in this process (one core), compiled loop against Python loop.
* batch: the study cut to --runs runs (70 s each), on local with 1 worker (in process), local with 2 workers and
  dask with 2 workers (a LocalCluster on 127.0.0.1 started and closed by run_batch; its start-up is in the wall
  time): runs x 70 s / wall, the speed-up over 1 worker, and whether the table is bit-identical to the 1-worker one
  (it must be).

    .venv/bin/python test/bench/bench_batch.py [--runs 64] [--workers 2] [--chunk 16]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np
from agno_msgs_free_pkg.batch import load_study, run_arguments, run_batch
from agno_msgs_free_pkg.scenarios import MeasurementNoise, Scenario, get_scenario
from agno_msgs_free_pkg.simulation import run_closed_loop

ESTIMATORS = ["agno", "agno_tuned", "ekf"]


def same_table(a, b) -> bool:
    def bits(row: dict) -> list:
        return [np.float64(v).tobytes() if isinstance(v, float) else v for v in row.values()]

    return len(a.rows) == len(b.rows) and all(bits(x) == bits(y) and list(x) == list(y)
                                              for x, y in zip(a.rows, b.rows))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=64, help="runs per batch (default 64)")
    parser.add_argument("--workers", type=int, default=2, help="workers of the parallel engines (default 2)")
    parser.add_argument("--chunk", type=int, default=None, help="runs per task of the batches (default: "
                        "runs / workers)")
    parser.add_argument("--study-runs", type=int, default=8, help="study runs of the one-core comparison")
    parser.add_argument("--study-duration", type=float, default=20.0, help="their run length, s")
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} cores visible; load average {os.getloadavg()[0]:.2f} at start")
    scenario = get_scenario("paper70")
    start = time.perf_counter()
    run_closed_loop(Scenario("warm-up", ((0.0, 0.0, 0.0, 0.0, 0.0), (0.1, 0.0, 0.0, 0.0, 0.0))), ESTIMATORS)
    print(f"first 0.1-s run (imports numba, loads or compiles the kernels): {time.perf_counter() - start:.2f} s")
    start = time.perf_counter()
    log = run_closed_loop(scenario, ESTIMATORS, noise=MeasurementNoise(), rng=np.random.default_rng(0))
    wall = time.perf_counter() - start
    start = time.perf_counter()
    python = run_closed_loop(scenario, ESTIMATORS, noise=MeasurementNoise(), rng=np.random.default_rng(0),
                             compiled=False)
    python_wall = time.perf_counter() - start
    same = all(v.tobytes() == python.arrays()[k].tobytes() for k, v in log.arrays().items())
    for what, seconds, run in (("compiled", wall, log), ("python", python_wall, python)):
        costs = ", ".join(f"{n} {run.us_per_step[n]:.1f}" for n in ESTIMATORS)
        print(f"single run ({what} loop): paper70 {scenario.duration:g} s, {'+'.join(ESTIMATORS)}, one core: "
              f"{seconds:.3f} s wall = {scenario.duration / seconds:.1f}x real time (estimator us/step: {costs})")
    print(f"compiled vs python loop: {python_wall / wall:.1f}x faster, bit-identical: {same}")
    study, _ = load_study("robustness")
    short = dataclasses.replace(study, duration=args.study_duration)
    walls = {}
    for compiled in (True, False):
        start = time.perf_counter()
        for k in range(args.study_runs):
            run_closed_loop(**run_arguments(short, ESTIMATORS, 0, args.study_runs, k)[1], compiled=compiled)
        walls[compiled] = (time.perf_counter() - start) / args.study_runs
    print(f"study runs ({study.name} cut to {short.duration:g} s, {args.study_runs} runs, one core): compiled loop "
          f"{walls[True]:.3f} s/run ({short.duration / walls[True]:.0f}x real time), python loop {walls[False]:.3f} "
          f"s/run ({short.duration / walls[False]:.0f}x): {walls[False] / walls[True]:.1f}x")
    chunk = args.chunk or -(-args.runs // args.workers)
    print(f"batch: study {study.name} ({study.scenario}, {study.duration:g} s, varied {', '.join(study.varied())}), "
          f"{args.runs} runs, seed 0, {chunk} runs per task")
    print(f"{'engine':<8}{'workers':>8}{'wall s':>10}{'x real time':>13}{'s/run':>8}{'speed-up':>10}"
          f"{'failed':>8}  same table as local/1")
    base = None
    for engine, workers in (("local", 1), ("local", args.workers), ("dask", args.workers)):
        result = run_batch(study, args.runs, ESTIMATORS, 0, workers=workers, engine=engine, progress=False,
                           chunk=chunk)
        base = base or result
        failed = sum(row["status"] != "ok" for row in result.rows)
        print(f"{engine:<8}{workers:>8}{result.wall:>10.1f}{result.simulated / result.wall:>13.1f}"
              f"{result.wall / args.runs:>8.2f}{base.wall / result.wall:>10.2f}{failed:>8}  "
              f"{'yes' if same_table(base, result) else 'NO'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
