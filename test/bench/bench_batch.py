"""agno-batch speed: one closed-loop run, and whole batches on each engine, side by side in one process.

* single run: noisy paper70 (70 s), agno, agno_tuned and ekf, driver agno, in this process (one core): x real time.
* batch: the published robustness study (the package's studies/robustness.yaml: random pushes, every perturbation)
  cut to --runs runs, on local with 1 worker (in process), local with 2 workers and dask with 2 workers (a LocalCluster
  on 127.0.0.1 started and closed by run_batch; its start-up is in the wall time): runs x 70 s / wall, the speed-up
  over 1 worker, and whether the table is bit-identical to the 1-worker one (it must be).

    .venv/bin/python test/bench/bench_batch.py [--runs 8] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from agno_msgs_free_pkg.batch import load_study, run_batch
from agno_msgs_free_pkg.scenarios import MeasurementNoise, get_scenario
from agno_msgs_free_pkg.simulation import run_closed_loop

ESTIMATORS = ["agno", "agno_tuned", "ekf"]


def same_table(a, b) -> bool:
    def bits(row: dict) -> list:
        return [np.float64(v).tobytes() if isinstance(v, float) else v for v in row.values()]

    return len(a.rows) == len(b.rows) and all(bits(x) == bits(y) and list(x) == list(y)
                                              for x, y in zip(a.rows, b.rows))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=8, help="runs per batch (default 8)")
    parser.add_argument("--workers", type=int, default=2, help="workers of the parallel engines (default 2)")
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} cores visible; load average {os.getloadavg()[0]:.2f} at start")
    scenario = get_scenario("paper70")
    start = time.perf_counter()
    log = run_closed_loop(scenario, ESTIMATORS, noise=MeasurementNoise(), rng=np.random.default_rng(0))
    wall = time.perf_counter() - start
    costs = ", ".join(f"{n} {log.us_per_step[n]:.0f}" for n in ESTIMATORS)
    print(f"single run: paper70 {scenario.duration:g} s, {'+'.join(ESTIMATORS)}, one core: {wall:.2f} s wall = "
          f"{scenario.duration / wall:.1f}x real time (estimator us/step: {costs})")
    study, _ = load_study("robustness")
    print(f"batch: study {study.name} ({study.scenario}, {study.duration:g} s, varied {', '.join(study.varied())}), "
          f"{args.runs} runs, seed 0")
    print(f"{'engine':<8}{'workers':>8}{'wall s':>10}{'x real time':>13}{'s/run':>8}{'speed-up':>10}"
          f"{'failed':>8}  same table as local/1")
    base = None
    for engine, workers in (("local", 1), ("local", args.workers), ("dask", args.workers)):
        result = run_batch(study, args.runs, ESTIMATORS, 0, workers=workers, engine=engine, progress=False)
        base = base or result
        failed = sum(row["status"] != "ok" for row in result.rows)
        print(f"{engine:<8}{workers:>8}{result.wall:>10.1f}{result.simulated / result.wall:>13.1f}"
              f"{result.wall / args.runs:>8.2f}{base.wall / result.wall:>10.2f}{failed:>8}  "
              f"{'yes' if same_table(base, result) else 'NO'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
